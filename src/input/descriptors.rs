//! Per-frame descriptors from files (`--descriptor FILE`): the `semseq.Descriptor` channel of
//! an MCAP recording (what `semseq descriptors` writes), paired with the frames by log time,
//! else header time; or an N x D `.npy` array of float32 or float64 in frame order (what VPR
//! evaluation tools export).

use std::path::Path;

use prost::Message;

use super::attributes::{pair_all, Vectors};
use super::recording::{describe_channel, RawMessage, Recording};
use crate::error::{Error, Result};
use crate::format::DESCRIPTOR_SCHEMA;

/// The descriptors of a file, one row per frame of the traversal it is paired with.
#[derive(Debug, Clone, PartialEq)]
pub struct FileDescriptors {
    /// D.
    pub dims: usize,
    /// frames x D, row-major.
    pub values: Vec<f32>,
    /// The model that made them (file name, sha256), from the channel metadata
    /// `semseq descriptors` writes.
    pub model: Option<(String, String)>,
}

/// An error about the descriptor file `path`.
fn bad(path: &Path, reason: impl Into<String>) -> Error {
    Error::Descriptors { path: path.to_path_buf(), reason: reason.into() }
}

/// The `semseq.Descriptor` channel of the recording at `path` (the only one with that schema),
/// each vector paired with the frame of the same log time, else of the same header time.
/// `recording` is the traversal's, for the messages.
pub fn read_descriptor_file(
    path: &Path,
    recording: &Path,
    log_times: &[u64],
    header_times: &[Option<u64>],
) -> Result<FileDescriptors> {
    let rec = Recording::open(path)?;
    let channels = rec.channels()?;
    let found: Vec<_> =
        channels.values().filter(|c| c.schema.as_ref().is_some_and(|s| s.name == DESCRIPTOR_SCHEMA)).cloned().collect();
    let ch = match found.as_slice() {
        [one] => one.clone(),
        [] => {
            let present: Vec<String> = channels.values().map(|c| describe_channel(c)).collect();
            return Err(bad(
                path,
                format!(
                    "no {DESCRIPTOR_SCHEMA} channel (what `semseq descriptors` writes); channels present: {}",
                    if present.is_empty() { "(none)".into() } else { present.join(", ") }
                ),
            ));
        }
        many => {
            let topics: Vec<&str> = many.iter().map(|c| c.topic.as_str()).collect();
            return Err(bad(path, format!("{} {DESCRIPTOR_SCHEMA} channels ({topics:?}); keep one", many.len())));
        }
    };
    if ch.message_encoding != "protobuf" {
        return Err(bad(path, format!("channel {:?} is {:?}, expected protobuf", ch.topic, ch.message_encoding)));
    }
    let (messages, notes) = rec.messages(&[ch.id])?;
    for n in &notes {
        log::warn!("{n}");
    }
    let vectors = parse_messages(path, &ch.topic, &messages)?;
    let dims = vectors.rows.first().map_or(0, Vec::len);
    let (values, _, note) =
        pair_all(path, &ch, &vectors, log_times, header_times, "descriptor", false).map_err(|e| match e {
            Error::MissingAttributes { missing, total, examples, .. } => bad(
                path,
                format!(
                    "{} descriptors on {:?}, and {missing} of the {total} frames of {} have none (neither the same \
                     log time nor the same header time), e.g. log times {examples:?} ns",
                    vectors.rows.len(),
                    ch.topic,
                    crate::display::display_path(recording)
                ),
            ),
            other => other,
        })?;
    if let Some(n) = note {
        log::warn!("{n}");
    }
    let model = match (ch.metadata.get("model"), ch.metadata.get("model_sha256")) {
        (Some(m), Some(h)) => Some((m.clone(), h.clone())),
        _ => None,
    };
    Ok(FileDescriptors { dims, values: values.into_iter().map(|v| v as f32).collect(), model })
}

/// The vectors of the messages, checked to be of one length (finite values are checked with
/// the distance, [`crate::descriptor::check_vectors`]).
fn parse_messages(path: &Path, topic: &str, messages: &[RawMessage]) -> Result<Vectors> {
    let mut out = Vectors::default();
    for (index, m) in messages.iter().enumerate() {
        let msg = crate::format::DescriptorProto::decode(m.data.as_slice()).map_err(|e| {
            bad(path, format!("message {index} on {topic:?} is not a {DESCRIPTOR_SCHEMA} protobuf message: {e}"))
        })?;
        if let Some(first) = out.rows.first() {
            if first.len() != msg.values.len() {
                return Err(bad(
                    path,
                    format!(
                        "message {index} on {topic:?} has {} values, the first has {}: descriptors of mixed lengths",
                        msg.values.len(),
                        first.len()
                    ),
                ));
            }
        }
        let stamp = msg.timestamp.and_then(|t| stamp_nanos(t.seconds, t.nanos));
        out.push(m.log_time, stamp, msg.values.iter().map(|&v| f64::from(v)).collect());
    }
    if out.rows.is_empty() {
        return Err(bad(path, format!("channel {topic:?} has no messages")));
    }
    Ok(out)
}

/// A protobuf `Timestamp` in nanoseconds since the epoch: `None` for a negative or out-of-range
/// one (such a vector then pairs by log time only, and stamp pairing refuses the file).
fn stamp_nanos(seconds: i64, nanos: i32) -> Option<u64> {
    let nanos = u64::try_from(nanos).ok().filter(|&n| n < 1_000_000_000)?;
    u64::try_from(seconds).ok()?.checked_mul(1_000_000_000)?.checked_add(nanos)
}

/// An N x D array read from a `.npy` file, as float32 (float64 arrays are rounded to float32).
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// N, the rows.
    pub rows: usize,
    /// D, the columns.
    pub cols: usize,
    /// N x D, row-major.
    pub values: Vec<f32>,
}

/// Read an N x D float32 or float64 `.npy` file (format versions 1 to 3, either byte order,
/// C or Fortran order).
pub fn read_npy(path: &Path) -> Result<NpyArray> {
    super::check_regular_file(path)?;
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    parse_npy(&bytes).map_err(|reason| bad(path, reason))
}

/// [`read_npy`] of the file's bytes.
pub fn parse_npy(bytes: &[u8]) -> std::result::Result<NpyArray, String> {
    const MAGIC: &[u8] = b"\x93NUMPY";
    if !bytes.starts_with(MAGIC) || bytes.len() < 10 {
        return Err("not a .npy file (it does not start with \\x93NUMPY)".into());
    }
    let (header_len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(format!(".npy format version {v} (versions 1 to 3 are read)")),
    };
    let header =
        bytes.get(start..start.saturating_add(header_len)).ok_or("the .npy header runs past the end of the file")?;
    let header = std::str::from_utf8(header).map_err(|_| "the .npy header is not text")?;
    let descr = header_value(header, "descr").ok_or("the .npy header has no 'descr'")?;
    let fortran = header_value(header, "fortran_order").ok_or("the .npy header has no 'fortran_order'")?;
    let shape = header_value(header, "shape").ok_or("the .npy header has no 'shape'")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let (width, big) = match descr {
        "<f4" | "=f4" | "|f4" => (4, false),
        ">f4" => (4, true),
        "<f8" | "=f8" | "|f8" => (8, false),
        ">f8" => (8, true),
        other => {
            return Err(format!("dtype {other:?}: descriptors are read as float32 ('<f4') or float64 ('<f8')"));
        }
    };
    let dims: Vec<usize> = shape
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("shape {shape}: not a list of sizes")))
        .collect::<std::result::Result<_, _>>()?;
    let [rows, cols] = dims[..] else {
        return Err(format!("shape {shape} has rank {}: expected N x D (one row per frame)", dims.len()));
    };
    let data = &bytes[start + header_len..];
    let count = rows.checked_mul(cols).ok_or_else(|| format!("shape {shape} is too large"))?;
    if data.len() != count.saturating_mul(width) {
        return Err(format!(
            "shape {shape} of {width}-byte values needs {} data bytes, the file has {}",
            count.saturating_mul(width),
            data.len()
        ));
    }
    let mut values: Vec<f32> = match (width, big) {
        (4, false) => data.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes"))).collect(),
        (4, true) => data.chunks_exact(4).map(|b| f32::from_be_bytes(b.try_into().expect("4 bytes"))).collect(),
        (_, false) => data.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")) as f32).collect(),
        (_, true) => data.chunks_exact(8).map(|b| f64::from_be_bytes(b.try_into().expect("8 bytes")) as f32).collect(),
    };
    if fortran.trim() == "True" {
        // Column-major: element (i, j) at j * rows + i.
        values = (0..rows * cols).map(|k| values[(k % cols) * rows + k / cols]).collect();
    }
    Ok(NpyArray { rows, cols, values })
}

/// The text of `key`'s value in a .npy header (a Python dict literal): up to the next `,` at
/// the top level, or the closing `)` of a shape.
fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = header.find(&format!("'{key}'")).or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = header[at + key.len() + 2..].trim_start().strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') { rest.find(')')? + 1 } else { rest.find([',', '}'])? };
    Some(rest[..end].trim())
}

/// The `.npy` header and data of an N x D float32 array (format version 1.0, C order), as
/// numpy's `np.save` writes it.
pub fn npy_bytes(rows: usize, cols: usize, values: &[f32]) -> Vec<u8> {
    assert_eq!(values.len(), rows * cols);
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Magic (6) + version (2) + length (2) + header + '\n', padded to a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + values.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trips_and_refuses_other_arrays() {
        let v = [1.0f32, -2.5, 3.0, 0.0, 5.0, 6.0];
        let bytes = npy_bytes(2, 3, &v);
        assert_eq!((bytes.len() - 6 * 4) % 64, 0, "header padded to 64 bytes");
        assert_eq!(parse_npy(&bytes).unwrap(), NpyArray { rows: 2, cols: 3, values: v.to_vec() });
        let header = |descr: &str, fortran: &str, shape: &str| {
            let h = format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape}, }}\n");
            let mut b = b"\x93NUMPY\x01\x00".to_vec();
            b.extend_from_slice(&(h.len() as u16).to_le_bytes());
            b.extend_from_slice(h.as_bytes());
            b
        };
        // float64, Fortran order: the values come back in row order.
        let mut f = header("<f8", "True", "(2, 3)");
        for x in [1.0f64, 0.0, -2.5, 5.0, 3.0, 6.0] {
            f.extend_from_slice(&x.to_le_bytes());
        }
        assert_eq!(parse_npy(&f).unwrap().values, v.to_vec());
        // Big-endian float32.
        let mut be = header(">f4", "False", "(2, 3)");
        be.extend(v.iter().flat_map(|x| x.to_be_bytes()));
        assert_eq!(parse_npy(&be).unwrap().values, v.to_vec());
        assert_eq!(stamp_nanos(-1, 0), None);
        assert_eq!(stamp_nanos(i64::MAX, 0), None);
        assert_eq!(stamp_nanos(1, -5), None);
        assert_eq!(stamp_nanos(2, 5), Some(2_000_000_005));
        let e = parse_npy(&header("<i8", "False", "(2, 3)")).unwrap_err();
        assert!(e.contains("dtype \"<i8\""), "{e}");
        let mut one = header("<f4", "False", "(6,)");
        one.extend(v.iter().flat_map(|x| x.to_le_bytes()));
        assert!(parse_npy(&one).unwrap_err().contains("rank 1"));
        let mut short = header("<f4", "False", "(2, 3)");
        short.extend_from_slice(&[0; 8]);
        assert!(parse_npy(&short).unwrap_err().contains("needs 24 data bytes, the file has 8"));
        assert!(parse_npy(b"PK\x03\x04 not npy").unwrap_err().contains("not a .npy file"));
    }
}
