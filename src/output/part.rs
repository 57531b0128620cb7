//! The partial output of one shard of a run (`semseq run --query-shard K/N`), which `semseq
//! merge` assembles ([`crate::command::merge`]).
//!
//! A part directory holds:
//! - `reference.semseq.mcap`: the reference sidecar, complete (every shard writes the same one);
//! - `part.json` ([`PartHeader`]): which run and shard it is, the queries it holds, the run
//!   metadata, each method's smallest z-score (the reduce step: the merge takes the smallest
//!   over the parts as OpenSeqSLAM's global shift), how the query sidecar is to be written;
//! - `matches.bin`: the frame times and, per method and query of the shard, the search before
//!   the shift ([`crate::search::Unshifted`]), little-endian, f64 as their bits;
//! - `rows.bin`: the shard's rows before the shift ([`crate::output::spill`]).
//!
//! Nothing in a part depends on the shard count but the query range, so the merged sidecars are
//! the bytes of the one-process run.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::search::{RawMatch, Unshifted};
use crate::types::Candidate;

/// `part.json`.
pub const PART_FILE: &str = "part.json";
/// `matches.bin`.
pub const PART_MATCHES: &str = "matches.bin";
/// `rows.bin`.
pub const PART_ROWS: &str = "rows.bin";
/// `format` of [`PartHeader`].
pub const PART_FORMAT: &str = "semseq-part";
/// The version of the part layout.
pub const PART_VERSION: u32 = 1;
const MAGIC: &[u8; 8] = b"SEMSEQPM";

/// `part.json` of a part directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartHeader {
    /// Always [`PART_FORMAT`].
    pub format: String,
    /// [`PART_VERSION`].
    pub version: u32,
    /// The semseq version that wrote it.
    pub semseq_version: String,
    /// K of `--query-shard K/N`.
    pub shard: usize,
    /// N of `--query-shard K/N`.
    pub shards: usize,
    /// The queries of this shard, `[first, last)`.
    pub queries: [usize; 2],
    /// Reference frames n.
    pub reference_frames: usize,
    /// Query frames m.
    pub query_frames: usize,
    /// The methods, in order.
    pub methods: Vec<String>,
    /// Per method, the smallest z-score of the columns this shard computed, as Rust prints an
    /// f64 (`inf` when none is finite): exact.
    pub minima: Vec<String>,
    /// The run metadata every sidecar of the run carries.
    pub metadata: BTreeMap<String, String>,
    /// A hash of the metadata and of both traversals' frame times: equal for every shard of one
    /// run.
    pub fingerprint: String,
    /// The sha256 of `reference.semseq.mcap`.
    pub reference_sha256: String,
    /// The sha256 of `matches.bin`.
    pub matches_sha256: String,
    /// How the query sidecar's chunks are compressed (`--compression`, resolved).
    pub compression: String,
    /// Whether the query sidecar has candidate channels.
    pub candidates: bool,
    /// Values per row in `rows.bin` (0 with `--difference-rows none`).
    pub row_len: usize,
}

impl PartHeader {
    /// The minima as numbers.
    pub fn minima(&self) -> Option<Vec<f64>> {
        self.minima.iter().map(|v| v.parse().ok()).collect()
    }
}

/// The sha256 of `bytes`, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The fingerprint of a run: its metadata and both traversals' frame times.
pub fn fingerprint(metadata: &BTreeMap<String, String>, reference_times: &[u64], query_times: &[u64]) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(serde_json::to_vec(metadata).expect("strings serialise"));
    for t in reference_times.iter().chain([u64::MAX].iter()).chain(query_times) {
        h.update(t.to_le_bytes());
    }
    h.finalize().iter().take(16).map(|b| format!("{b:02x}")).collect()
}

/// `matches.bin`: the reference times, the shard's query times and, per method, the search of the
/// shard's queries before the shift.
pub fn encode_matches(reference_times: &[u64], query_times: &[u64], methods: &[&Unshifted]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&PART_VERSION.to_le_bytes());
    for v in [reference_times.len(), query_times.len(), methods.len()] {
        b.extend_from_slice(&(v as u64).to_le_bytes());
    }
    for &t in reference_times.iter().chain(query_times) {
        b.extend_from_slice(&t.to_le_bytes());
    }
    let f = |b: &mut Vec<u8>, v: f64| b.extend_from_slice(&v.to_bits().to_le_bytes());
    for raw in methods {
        for (m, cands) in raw.matches.iter().zip(&raw.candidates) {
            b.extend_from_slice(&(m.query_index as u64).to_le_bytes());
            b.extend_from_slice(&m.reference_index.map_or(u64::MAX, |r| r as u64).to_le_bytes());
            let (flags, best, second) = match m.sums {
                None => (0u8, 0.0, 0.0),
                Some((best, None)) => (1, best, 0.0),
                Some((best, Some(s))) => (3, best, s),
            };
            b.push(flags);
            f(&mut b, best);
            f(&mut b, second);
            b.extend_from_slice(&(cands.len() as u64).to_le_bytes());
            for c in cands {
                b.extend_from_slice(&(c.reference_index as u64).to_le_bytes());
                f(&mut b, c.score);
            }
        }
    }
    b
}

/// What `matches.bin` holds.
#[derive(Debug, Clone, PartialEq)]
pub struct PartMatches {
    /// Every reference frame's log time.
    pub reference_times: Vec<u64>,
    /// The log times of the shard's queries.
    pub query_times: Vec<u64>,
    /// Per method, the search of the shard's queries before the shift.
    pub methods: Vec<Unshifted>,
}

/// Reads `matches.bin` (`path` for messages).
pub fn decode_matches(bytes: &[u8], path: &Path) -> Result<PartMatches> {
    let bad = |why: &str| Error::Part { path: path.to_path_buf(), reason: format!("{PART_MATCHES}: {why}") };
    let mut r = Cursor { b: bytes, at: 0 };
    if r.take(8).ok_or_else(|| bad("empty"))? != MAGIC {
        return Err(bad("not a semseq part file"));
    }
    let version = u32::from_le_bytes(r.take(4).ok_or_else(|| bad("cut off"))?.try_into().expect("4 bytes"));
    if version != PART_VERSION {
        return Err(bad(&format!("layout version {version}, this semseq reads {PART_VERSION}")));
    }
    let cut = || bad("cut off");
    let (n, q, k) = (r.u64().ok_or_else(cut)?, r.u64().ok_or_else(cut)?, r.u64().ok_or_else(cut)?);
    if n.saturating_add(q).saturating_mul(8) > bytes.len() as u64 || k > 64 {
        return Err(cut());
    }
    let mut times = Vec::with_capacity((n + q) as usize);
    for _ in 0..n + q {
        times.push(r.u64().ok_or_else(cut)?);
    }
    let query_times = times.split_off(n as usize);
    let mut methods = Vec::new();
    for _ in 0..k {
        let mut raw = Unshifted::default();
        for _ in 0..q {
            let query_index = r.u64().ok_or_else(cut)? as usize;
            let reference_index = Some(r.u64().ok_or_else(cut)?).filter(|&v| v != u64::MAX).map(|v| v as usize);
            let flags = r.take(1).ok_or_else(cut)?[0];
            let (best, second) = (r.f64().ok_or_else(cut)?, r.f64().ok_or_else(cut)?);
            let sums = match flags {
                0 => None,
                1 => Some((best, None)),
                3 => Some((best, Some(second))),
                _ => return Err(bad("damaged (a match of unknown kind)")),
            };
            let count = r.u64().ok_or_else(cut)?;
            if count > (bytes.len() / 16) as u64 {
                return Err(cut());
            }
            let mut cands = Vec::with_capacity(count as usize);
            for _ in 0..count {
                let reference_index = r.u64().ok_or_else(cut)? as usize;
                cands.push(Candidate { reference_index, score: r.f64().ok_or_else(cut)? });
            }
            raw.matches.push(RawMatch { query_index, reference_index, sums });
            raw.candidates.push(cands);
        }
        methods.push(raw);
    }
    if r.at != bytes.len() {
        return Err(bad("has bytes past its end"));
    }
    Ok(PartMatches { reference_times: times, query_times, methods })
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, k: usize) -> Option<&'a [u8]> {
        let s = self.b.get(self.at..self.at.checked_add(k)?)?;
        self.at += k;
        Some(s)
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn f64(&mut self) -> Option<f64> {
        Some(f64::from_bits(self.u64()?))
    }
}

/// `segmentation.bin` of a `semseq run --segment-only` directory: the reference segmentation,
/// exactly (f64 as their bits), for the shards of the run (`--segmentation-from`).
pub const SEGMENTATION_FILE: &str = "segmentation.bin";
/// `segmentation.json` beside it: the run metadata the segmentation was made for.
pub const SEGMENTATION_HEADER: &str = "segmentation.json";
const SEG_MAGIC: &[u8; 8] = b"SEMSEQSG";

/// `segmentation.bin` of `s` (see [`SEGMENTATION_FILE`]).
pub fn encode_segmentation(s: &crate::pipeline::SegmentationResult) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(SEG_MAGIC);
    b.extend_from_slice(&PART_VERSION.to_le_bytes());
    let u = |b: &mut Vec<u8>, v: usize| b.extend_from_slice(&(v as u64).to_le_bytes());
    let f = |b: &mut Vec<u8>, v: f64| b.extend_from_slice(&v.to_bits().to_le_bytes());
    for v in [s.n_states, s.n_attributes, s.merged_frames] {
        u(&mut b, v);
    }
    f(&mut b, s.log_likelihood);
    u(&mut b, s.labels.len());
    s.labels.iter().for_each(|&v| u(&mut b, v));
    u(&mut b, s.posterior.len());
    s.posterior.iter().for_each(|&v| f(&mut b, v));
    u(&mut b, s.means.len());
    s.means.iter().for_each(|&v| f(&mut b, v));
    u(&mut b, s.segments.len());
    for g in &s.segments {
        [g.id, g.label, g.start, g.end].into_iter().for_each(|v| u(&mut b, v));
    }
    u(&mut b, s.model_selection.len());
    for c in &s.model_selection {
        u(&mut b, c.n_states);
        [c.log_likelihood, c.bic, c.icl, c.heldout.unwrap_or(f64::NAN)].into_iter().for_each(|v| f(&mut b, v));
        b.push(c.heldout.is_some() as u8);
        u(&mut b, c.runs);
        u(&mut b, c.shortest_run);
    }
    match &s.source {
        crate::pipeline::SegmentationSource::Hmm => u(&mut b, usize::MAX),
        crate::pipeline::SegmentationSource::File(name) => {
            u(&mut b, name.len());
            b.extend_from_slice(name.as_bytes());
        }
    }
    b
}

/// Reads [`encode_segmentation`]'s bytes (`path` for messages).
pub fn decode_segmentation(bytes: &[u8], path: &Path) -> Result<crate::pipeline::SegmentationResult> {
    use crate::pipeline::{SegmentationResult, SegmentationSource, StateCandidate};
    let bad = |why: &str| Error::Part { path: path.to_path_buf(), reason: format!("{SEGMENTATION_FILE}: {why}") };
    let mut r = Cursor { b: bytes, at: 0 };
    if r.take(8) != Some(SEG_MAGIC.as_slice()) || r.take(4) != Some(PART_VERSION.to_le_bytes().as_slice()) {
        return Err(bad("not a semseq segmentation of this version"));
    }
    let cut = || bad("cut off");
    let limit = bytes.len() as u64 / 8;
    let len = |r: &mut Cursor| r.u64().filter(|&v| v <= limit).map(|v| v as usize).ok_or_else(cut);
    let (n_states, n_attributes, merged_frames) = (len(&mut r)?, len(&mut r)?, len(&mut r)?);
    let log_likelihood = r.f64().ok_or_else(cut)?;
    let k = len(&mut r)?;
    let labels = (0..k).map(|_| r.u64().map(|v| v as usize).ok_or_else(cut)).collect::<Result<Vec<_>>>()?;
    let k = len(&mut r)?;
    let posterior = (0..k).map(|_| r.f64().ok_or_else(cut)).collect::<Result<Vec<_>>>()?;
    let k = len(&mut r)?;
    let means = (0..k).map(|_| r.f64().ok_or_else(cut)).collect::<Result<Vec<_>>>()?;
    let k = len(&mut r)?;
    let mut segments = Vec::with_capacity(k);
    for _ in 0..k {
        let mut v = [0usize; 4];
        for x in &mut v {
            *x = r.u64().ok_or_else(cut)? as usize;
        }
        segments.push(crate::types::Segment { id: v[0], label: v[1], start: v[2], end: v[3] });
    }
    let k = len(&mut r)?;
    let mut model_selection = Vec::with_capacity(k);
    for _ in 0..k {
        let n_states = r.u64().ok_or_else(cut)? as usize;
        let (log_likelihood, bic, icl, heldout) =
            (r.f64().ok_or_else(cut)?, r.f64().ok_or_else(cut)?, r.f64().ok_or_else(cut)?, r.f64().ok_or_else(cut)?);
        let has = r.take(1).ok_or_else(cut)?[0] == 1;
        let (runs, shortest_run) = (r.u64().ok_or_else(cut)? as usize, r.u64().ok_or_else(cut)? as usize);
        let heldout = has.then_some(heldout);
        model_selection.push(StateCandidate { n_states, log_likelihood, bic, icl, heldout, runs, shortest_run });
    }
    let source = match r.u64().ok_or_else(cut)? {
        u64::MAX => SegmentationSource::Hmm,
        k => {
            let name = r.take(usize::try_from(k).map_err(|_| cut())?).ok_or_else(cut)?;
            SegmentationSource::File(String::from_utf8(name.to_vec()).map_err(|_| bad("damaged"))?)
        }
    };
    if r.at != bytes.len() {
        return Err(bad("has bytes past its end"));
    }
    Ok(SegmentationResult {
        n_states,
        labels,
        posterior,
        segments,
        log_likelihood,
        means,
        n_attributes,
        model_selection,
        merged_frames,
        source,
    })
}

/// Whether `s` is a segmentation of `n` reference frames: segments numbered in order, contiguous
/// from frame 0 to n - 1, a label and a posterior per frame, each frame's label its segment's and
/// below the state count, the means N x D.
pub fn check_segmentation(s: &crate::pipeline::SegmentationResult, n: usize) -> std::result::Result<(), String> {
    if s.labels.len() != n || s.posterior.len() != n {
        return Err(format!("{} labels and {} posteriors for {n} reference frames", s.labels.len(), s.posterior.len()));
    }
    if s.means.len() != s.n_states.saturating_mul(s.n_attributes) {
        return Err("means of another shape than states x attributes".into());
    }
    let mut next = 0;
    for (k, g) in s.segments.iter().enumerate() {
        if g.id != k || g.start != next || g.end < g.start || g.end >= n || g.label >= s.n_states.max(1) {
            return Err(format!("segment {k} is not the next of a covering, in-range run"));
        }
        if s.labels[g.start..=g.end].iter().any(|&l| l != g.label) {
            return Err(format!("segment {k}'s frames carry other labels"));
        }
        next = g.end + 1;
    }
    if next != n {
        return Err(format!("the segments cover frames 0..{next}, not the {n} reference frames"));
    }
    Ok(())
}

/// The files of a part directory, in the order they are committed.
pub fn part_files() -> Vec<String> {
    vec![crate::format::REFERENCE_SIDECAR.into(), PART_FILE.into(), PART_MATCHES.into(), PART_ROWS.into()]
}

/// The part directory `dir`'s `part.json`.
pub fn read_header(dir: &Path) -> Result<PartHeader> {
    let path = dir.join(PART_FILE);
    let bad = |reason: String| Error::Part { path: dir.to_path_buf(), reason };
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(bad(format!(
                "no {PART_FILE}: not the output of semseq run --query-shard K/N (or not finished)"
            )))
        }
        Err(source) => return Err(Error::Io { path, source }),
    };
    let h: PartHeader = serde_json::from_slice(&bytes).map_err(|e| bad(format!("{PART_FILE}: {e}")))?;
    if h.format != PART_FORMAT {
        return Err(bad(format!("{PART_FILE}: format {:?}, expected {PART_FORMAT:?}", h.format)));
    }
    if h.version != PART_VERSION {
        return Err(bad(format!("layout version {}, this semseq reads {PART_VERSION}", h.version)));
    }
    if h.minima().is_none() || h.minima.len() != h.methods.len() {
        return Err(bad(format!("{PART_FILE}: damaged minima")));
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_round_trip_bit_for_bit() {
        let raw = Unshifted {
            matches: vec![
                RawMatch { query_index: 4, reference_index: None, sums: None },
                RawMatch { query_index: 5, reference_index: Some(9), sums: Some((-0.0, None)) },
                RawMatch { query_index: 6, reference_index: Some(10), sums: Some((1.5, Some(f64::INFINITY))) },
            ],
            candidates: vec![
                vec![],
                vec![Candidate { reference_index: 9, score: -0.0 }],
                vec![Candidate { reference_index: 10, score: 1.5 }, Candidate { reference_index: 30, score: 2.25 }],
            ],
        };
        let bytes = encode_matches(&[1, 2, 3], &[7, 8, 9], &[&raw, &raw]);
        let got = decode_matches(&bytes, Path::new("p")).unwrap();
        assert_eq!(got.reference_times, vec![1, 2, 3]);
        assert_eq!(got.query_times, vec![7, 8, 9]);
        assert_eq!(got.methods.len(), 2);
        assert_eq!(got.methods[1], raw);
        assert!(got.methods[0].candidates[1][0].score.is_sign_negative());
        for cut in [0, 5, 20, bytes.len() - 1] {
            assert!(decode_matches(&bytes[..cut], Path::new("p")).is_err(), "cut at {cut}");
        }
    }
}
