//! The rows of a streamed run, held on disk until OpenSeqSLAM's global shift is known.
//!
//! The streaming mode ([`crate::pipeline::run_streaming`]) sees each query's rows once, before
//! the minimum of the whole enhanced matrix is known; the query sidecar is written at the end,
//! in query order, with matches and shifted rows. Meanwhile the rows (as written: full or pooled,
//! [`crate::output::rows`]) wait in a file of fixed-size records, one per query: the
//! difference row, then one z-score row per method, f32 little-endian. The file lives in the
//! run's staging directory and is removed before the outputs are committed.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Rows written, one fixed-size record per query, in query order.
pub struct RowSpill {
    path: PathBuf,
    out: BufWriter<File>,
    /// Values per row.
    len: usize,
    /// Rows per record (1 + methods).
    rows: usize,
    records: usize,
}

fn io(path: &Path, e: std::io::Error) -> Error {
    Error::Io { path: path.to_path_buf(), source: e }
}

impl RowSpill {
    /// A new spill file at `path` for records of `rows` rows of `len` values.
    pub fn create(path: &Path, rows: usize, len: usize) -> Result<RowSpill> {
        let file = File::create(path).map_err(|e| io(path, e))?;
        Ok(RowSpill { path: path.to_path_buf(), out: BufWriter::with_capacity(1 << 20, file), len, rows, records: 0 })
    }

    /// Appends one query's record: its rows, each of the spill's length.
    pub fn push(&mut self, rows: &[&[f32]]) -> Result<()> {
        debug_assert_eq!(rows.len(), self.rows);
        let mut bytes = Vec::with_capacity(self.rows * self.len * 4);
        for row in rows {
            debug_assert_eq!(row.len(), self.len);
            for v in *row {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        self.out.write_all(&bytes).map_err(|e| io(&self.path, e))?;
        self.records += 1;
        Ok(())
    }

    /// Records written.
    pub fn records(&self) -> usize {
        self.records
    }

    /// Done writing: a reader from the first record, which removes the file when dropped.
    pub fn into_reader(self) -> Result<SpillReader> {
        let (path, rows, len, records) = (self.path.clone(), self.rows, self.len, self.records);
        self.finish()?;
        SpillReader::open(&path, rows, len, records, true)
    }

    /// Done writing: the file stays (a shard's `rows.bin`). Returns the records written.
    pub fn finish(self) -> Result<usize> {
        let RowSpill { path, out, records, .. } = self;
        out.into_inner().map_err(|e| io(&path, e.into_error()))?;
        Ok(records)
    }
}

/// Reads a [`RowSpill`]'s records back in order; the file is removed when the reader is
/// dropped.
pub struct SpillReader {
    path: PathBuf,
    input: BufReader<File>,
    len: usize,
    rows: usize,
    left: usize,
    remove: bool,
}

impl SpillReader {
    /// Reads `records` records of `rows` rows of `len` values from `path`, which must hold
    /// exactly that many; `remove`: the file is removed when the reader is dropped.
    pub fn open(path: &Path, rows: usize, len: usize, records: usize, remove: bool) -> Result<SpillReader> {
        let file = File::open(path).map_err(|e| io(path, e))?;
        let size = file.metadata().map_err(|e| io(path, e))?.len();
        let want = records.checked_mul(rows).and_then(|v| v.checked_mul(len)).and_then(|v| v.checked_mul(4));
        let want = want.map_or(u64::MAX, |v| v as u64);
        if size != want {
            return Err(Error::Part {
                path: path.to_path_buf(),
                reason: format!(
                    "{size} bytes of rows, expected {want} ({records} queries x {rows} rows x {len} values)"
                ),
            });
        }
        let input = BufReader::with_capacity(1 << 20, file);
        Ok(SpillReader { path: path.to_path_buf(), input, len, rows, left: records, remove })
    }

    /// Records not read yet.
    pub fn left(&self) -> usize {
        self.left
    }

    /// The next `count` records (fewer at the end), each as its rows.
    pub fn next_records(&mut self, count: usize) -> Result<Vec<Vec<Vec<f32>>>> {
        let count = count.min(self.left);
        let mut bytes = vec![0u8; self.rows * self.len * 4];
        let mut out: Vec<Vec<Vec<f32>>> = Vec::with_capacity(count);
        for _ in 0..count {
            self.input.read_exact(&mut bytes).map_err(|e| io(&self.path, e))?;
            let values: Vec<f32> =
                bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            out.push(values.chunks(self.len.max(1)).take(self.rows).map(<[f32]>::to_vec).collect());
            if self.len == 0 {
                out.last_mut().expect("just pushed").resize(self.rows, Vec::new());
            }
        }
        self.left -= count;
        Ok(out)
    }
}

impl Drop for SpillReader {
    fn drop(&mut self) {
        if self.remove {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_come_back_in_order() {
        let dir = std::env::temp_dir().join(format!("semseq-spill-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rows.spill");
        let mut s = RowSpill::create(&path, 2, 3).unwrap();
        for q in 0..5 {
            let a = [q as f32, 1.0, f32::NAN];
            let b = [-(q as f32), 2.0, 3.0];
            s.push(&[&a, &b]).unwrap();
        }
        let mut r = s.into_reader().unwrap();
        let first = r.next_records(3).unwrap();
        let rest = r.next_records(10).unwrap();
        assert_eq!((first.len(), rest.len()), (3, 2));
        assert_eq!(rest[1][1], vec![-4.0, 2.0, 3.0]);
        assert!(first[0][0][2].is_nan());
        drop(r);
        assert!(!path.exists(), "the spill is removed with its reader");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
