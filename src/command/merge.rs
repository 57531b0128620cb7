//! `semseq merge PART... --out OUT_DIR`: the parts of a sharded run (`semseq run --query-shard
//! K/N`, [`crate::output::part`]) assembled into the sidecars of the one-process run, byte for
//! byte.
//!
//! The reduce step: OpenSeqSLAM's global shift of the enhanced matrix (`DD - min(DD(:))`,
//! `doContrastEnhancement.m`) is the smallest z-score over every column of the run, so the
//! merge takes the smallest of the parts' minima (each part saw its own columns), subtracts it
//! from every part's sums and rows ([`crate::search::Unshifted::shifted`],
//! [`crate::enhance::shifted`]) and writes the query sidecar in query order from the parts'
//! rows; the reference sidecar, the same in every part, is copied.
//!
//! Refused, before anything is written: a directory that is not a finished part, parts of
//! different runs (inputs, parameters or semseq versions: the part is named, with the first
//! metadata entry that differs), a shard given twice, a shard missing.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::format::{QUERY_SIDECAR, REFERENCE_SIDECAR};
use crate::output::commit::{Input, Target};
use crate::output::part::{self, PartHeader};
use crate::output::rows::RowShape;
use crate::output::sidecar::{self, ChunkCompression};
use crate::output::spill::SpillReader;
use crate::pipeline::{MethodResult, PipelineResult};
use crate::search::Unshifted;
use crate::setting::Setting;
use crate::types::{Matrix, Method};

/// A `semseq merge` request.
#[derive(Debug, Clone)]
pub struct MergeConfig {
    /// The part directories, in any order.
    pub parts: Vec<PathBuf>,
    /// The OUT_DIR to write.
    pub out: PathBuf,
    /// Replace an OUT_DIR semseq wrote.
    pub force: bool,
}

/// What a merge wrote.
#[derive(Debug, Clone)]
pub struct MergeReport {
    /// The OUT_DIR written.
    pub out: PathBuf,
    /// Shards merged.
    pub shards: usize,
    /// Reference frames.
    pub reference_frames: usize,
    /// Query frames.
    pub query_frames: usize,
    /// Per method: its matches after the shift, and the shift.
    pub methods: Vec<MethodResult>,
    /// The files written, relative to `out`.
    pub files: Vec<String>,
}

impl std::fmt::Display for MergeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "merged {} shards: {} query frames against {} reference frames",
            self.shards, self.query_frames, self.reference_frames
        )?;
        for r in &self.methods {
            let defined = r.matches.iter().filter(|m| m.score.is_some()).count();
            let accepted = r.matches.iter().filter(|m| m.accepted).count();
            writeln!(
                f,
                "{:<9} {accepted} of {} queries accepted ({defined} with a defined match; shift {})",
                format!("{}:", r.method.name()),
                r.matches.len(),
                r.shift
            )?;
        }
        writeln!(f, "written: {}", crate::display::display_path(&self.out))?;
        for file in &self.files {
            writeln!(f, "  {file}")?;
        }
        write!(f, "evaluate with: semseq eval {} --ground-truth ...", crate::display::display_path(&self.out))
    }
}

fn bad(path: &Path, reason: String) -> Error {
    Error::Part { path: path.to_path_buf(), reason }
}

/// The first metadata entry in which `b` differs from `a`, for the message.
fn first_difference(a: &PartHeader, b: &PartHeader) -> String {
    let keys: std::collections::BTreeSet<&String> = a.metadata.keys().chain(b.metadata.keys()).collect();
    for k in keys {
        let (x, y) = (a.metadata.get(k), b.metadata.get(k));
        if x != y {
            let show = |v: Option<&String>| v.map_or("(absent)".to_string(), |v| crate::display::display_name(v));
            return format!("metadata {k}: {} here, {} there", show(y), show(x));
        }
    }
    if a.shards != b.shards {
        return format!("a run of {} shards, there of {}", b.shards, a.shards);
    }
    "the frame times differ (other inputs)".into()
}

/// The parts checked against each other, in shard order.
fn check_parts(dirs: &[PathBuf]) -> Result<Vec<(PathBuf, PartHeader)>> {
    if dirs.is_empty() {
        return Err(Error::InvalidParameter("semseq merge needs the part directories of a sharded run".into()));
    }
    let mut parts: Vec<(PathBuf, PartHeader)> = Vec::new();
    for dir in dirs {
        let h = part::read_header(dir)?;
        if let Some((first_dir, first)) = parts.first() {
            let same = (&h.compression, h.candidates, h.reference_frames, h.query_frames, h.row_len)
                == (&first.compression, first.candidates, first.reference_frames, first.query_frames, first.row_len);
            if h.fingerprint != first.fingerprint || h.shards != first.shards || h.methods != first.methods || !same {
                return Err(bad(
                    dir,
                    format!(
                        "from a different run than {} ({})",
                        crate::display::display_path(first_dir),
                        first_difference(first, &h)
                    ),
                ));
            }
        }
        if let Some((other, _)) = parts.iter().find(|(_, p)| p.shard == h.shard) {
            return Err(bad(
                dir,
                format!("shard {}/{} given twice (also {})", h.shard, h.shards, crate::display::display_path(other)),
            ));
        }
        if h.shard >= h.shards {
            return Err(bad(dir, format!("shard {}/{}: K must be below N", h.shard, h.shards)));
        }
        let want = super::request::shard_queries(h.shard, h.shards, h.query_frames);
        if h.queries != [want.start, want.end] {
            return Err(bad(dir, format!("holds queries {:?}, shard {}/{} is {want:?}", h.queries, h.shard, h.shards)));
        }
        parts.push((dir.clone(), h));
    }
    let shards = parts[0].1.shards;
    let missing: Vec<String> =
        (0..shards).filter(|k| !parts.iter().any(|(_, h)| h.shard == *k)).map(|k| k.to_string()).collect();
    if !missing.is_empty() {
        return Err(Error::InvalidParameter(format!(
            "shard{} {} of {shards} missing: give every part of the run (semseq run --query-shard K/{shards})",
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", ")
        )));
    }
    parts.sort_by_key(|(_, h)| h.shard);
    Ok(parts)
}

/// The `(ds, threshold)` of the run, from its metadata's parameters.
fn search_params(h: &PartHeader, dir: &Path) -> Result<crate::params::SearchParams> {
    let params: serde_json::Value = h
        .metadata
        .get(crate::format::run_keys::PARAMETERS)
        .and_then(|p| serde_json::from_str(p).ok())
        .ok_or_else(|| bad(dir, "the run metadata has no parameters".into()))?;
    let ds = params["search"]["ds"].as_u64().ok_or_else(|| bad(dir, "no search.ds".into()))? as usize;
    let threshold = params["search"]["threshold"].as_f64().ok_or_else(|| bad(dir, "no search.threshold".into()))?;
    Ok(crate::params::SearchParams {
        ds,
        threshold,
        ..crate::params::Params::preset(crate::params::Preset::Paper).search
    })
}

/// Merge the parts (see the module docs).
pub fn execute(cfg: &MergeConfig) -> Result<MergeReport> {
    let parts = check_parts(&cfg.parts)?;
    let (first_dir, first) = (&parts[0].0, &parts[0].1);
    let methods: Vec<Method> = first
        .methods
        .iter()
        .map(|m| match m.as_str() {
            "vanilla" => Ok(Method::Vanilla),
            "semantic" => Ok(Method::Semantic),
            other => Err(bad(first_dir, format!("unknown method {other:?}"))),
        })
        .collect::<Result<_>>()?;
    let search = search_params(first, first_dir)?;
    let compression = ChunkCompression::parse(&first.compression)
        .ok_or_else(|| bad(first_dir, format!("unknown compression {:?}", first.compression)))?;
    let rows = RowShape::from_metadata(&first.metadata)
        .ok_or_else(|| bad(first_dir, "the run metadata names no row shape semseq knows".into()))?;
    if rows.len(first.reference_frames) != first.row_len {
        return Err(bad(first_dir, format!("rows of {} values, the metadata says {}", first.row_len, rows.describe())));
    }
    let inputs: Vec<Input> = parts
        .iter()
        .flat_map(|(d, _)| part::part_files().into_iter().map(move |f| Input::new(Setting::Parts, &d.join(f))))
        .collect();
    let target = Target::prepare_dir(&cfg.out, Setting::OutDir, "merge", cfg.force, inputs)?;
    let (result, reference_times, query_times) = merged_matches(&parts, &methods, &search)?;
    copy_reference(&parts, target.staging())?;
    let times = (reference_times.as_slice(), query_times.as_slice());
    write_query(&parts, &target.staging().join(QUERY_SIDECAR), &result, times, compression, rows)?;
    let files = vec![REFERENCE_SIDECAR.to_string(), QUERY_SIDECAR.to_string()];
    target.commit(&files)?;
    Ok(MergeReport {
        out: cfg.out.clone(),
        shards: parts.len(),
        reference_frames: first.reference_frames,
        query_frames: first.query_frames,
        methods: result.methods,
        files,
    })
}

/// Every part's search, in query order, after the reduce step (the smallest of the parts'
/// minima is the global shift); with the reference times and every query's time.
fn merged_matches(
    parts: &[(PathBuf, PartHeader)],
    methods: &[Method],
    search: &crate::params::SearchParams,
) -> Result<(PipelineResult, Vec<u64>, Vec<u64>)> {
    let mut raw: Vec<Unshifted> = methods.iter().map(|_| Unshifted::default()).collect();
    let mut minima = vec![f64::INFINITY; methods.len()];
    let (mut reference_times, mut query_times) = (Vec::new(), Vec::new());
    for (dir, h) in parts {
        let path = dir.join(part::PART_MATCHES);
        let bytes = std::fs::read(&path).map_err(|source| Error::Io { path: path.clone(), source })?;
        if part::sha256_hex(&bytes) != h.matches_sha256 {
            return Err(bad(dir, format!("{} changed since the shard wrote it", part::PART_MATCHES)));
        }
        let got = part::decode_matches(&bytes, dir)?;
        if got.methods.len() != methods.len()
            || got.reference_times.len() != h.reference_frames
            || got.query_times.len() != h.queries[1] - h.queries[0]
            || got.methods.iter().any(|m| {
                m.matches.len() != got.query_times.len()
                    || m.matches.iter().enumerate().any(|(i, x)| x.query_index != h.queries[0] + i)
            })
            || (!reference_times.is_empty() && got.reference_times != reference_times)
        {
            return Err(bad(dir, format!("{} does not hold what {} says", part::PART_MATCHES, part::PART_FILE)));
        }
        if reference_times.is_empty() {
            reference_times = got.reference_times;
        }
        query_times.extend(got.query_times);
        for ((all, m), (min, &part_min)) in
            raw.iter_mut().zip(got.methods).zip(minima.iter_mut().zip(&h.minima().expect("checked")))
        {
            all.extend(m);
            *min = min.min(part_min);
        }
    }
    let methods = methods
        .iter()
        .zip(raw)
        .zip(&minima)
        .map(|((&method, raw), &min)| {
            let shift = crate::enhance::shift_of(min);
            let s = raw.shifted(shift, search);
            MethodResult { method, enhanced: Matrix::zeros(0, 0), shift, matches: s.matches, candidates: s.candidates }
        })
        .collect();
    let result = PipelineResult { difference: Matrix::zeros(0, 0), segmentation: None, methods };
    let (first_dir, first) = (&parts[0].0, &parts[0].1);
    if part::fingerprint(&first.metadata, &reference_times, &query_times) != first.fingerprint {
        return Err(bad(first_dir, "the parts' frame times are not the run's (a part of another run?)".into()));
    }
    Ok((result, reference_times, query_times))
}

/// The reference sidecar into `staging`: every part's is the same; part 0's is copied, checked.
fn copy_reference(parts: &[(PathBuf, PartHeader)], staging: &Path) -> Result<()> {
    let (first_dir, first) = (&parts[0].0, &parts[0].1);
    let reference = std::fs::read(first_dir.join(REFERENCE_SIDECAR))
        .map_err(|source| Error::Io { path: first_dir.join(REFERENCE_SIDECAR), source })?;
    if part::sha256_hex(&reference) != first.reference_sha256 {
        return Err(bad(first_dir, format!("{REFERENCE_SIDECAR} changed since the shard wrote it")));
    }
    for (dir, h) in &parts[1..] {
        if h.reference_sha256 != first.reference_sha256 {
            let other = crate::display::display_path(first_dir);
            return Err(bad(dir, format!("its {REFERENCE_SIDECAR} differs from {other}'s")));
        }
    }
    let staged = staging.join(REFERENCE_SIDECAR);
    std::fs::write(&staged, &reference).map_err(|source| Error::Write { path: staged.clone(), source })
}

/// The query sidecar at `path`, from every part's rows in order.
fn write_query(
    parts: &[(PathBuf, PartHeader)],
    path: &Path,
    result: &PipelineResult,
    (reference_times, query_times): (&[u64], &[u64]),
    compression: ChunkCompression,
    rows: RowShape,
) -> Result<()> {
    let first = &parts[0].1;
    let mut readers = Vec::new();
    if rows.written() {
        for (dir, h) in parts {
            let (records, len) = (h.queries[1] - h.queries[0], h.row_len);
            readers.push(SpillReader::open(&dir.join(part::PART_ROWS), 1 + first.methods.len(), len, records, false)?);
        }
    }
    let mut readers = readers.into_iter().peekable();
    let next = |count: usize| -> Result<Vec<Vec<Vec<f32>>>> {
        let mut out = Vec::with_capacity(count);
        while out.len() < count {
            let Some(r) = readers.peek_mut() else { break };
            if r.left() == 0 {
                readers.next();
                continue;
            }
            out.extend(r.next_records(count - out.len())?);
        }
        Ok(out)
    };
    let q = sidecar::StreamedQuery {
        embed_from: None,
        compression,
        meta: &first.metadata,
        result,
        reference_times,
        query_times,
        candidates: first.candidates,
        rows,
        images: None,
    };
    sidecar::write_query_streamed(path, q, next)
}
