//! The one reader of a finished run: an OUT_DIR (its `reference.semseq.mcap` and
//! `query.semseq.mcap`) or a single sidecar. [`read_run`] is what `semseq eval` needs (the run
//! metadata and the matches of every method, from the query sidecar); [`read_output`] is
//! everything `semseq diff` compares (both sidecars: metadata, matches, segments, matrices).
//! The messages are the [`crate::format`] structs the sidecar writer serialises.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use foxglove::Decode;

use super::Recording;
use crate::error::{Error, Result};
use crate::format::{
    candidates_topic, match_topic, run_keys, DifferenceRowProto, LegacyDifferenceRow, PlaceCandidates, PlaceMatch,
    SegmentBoundary, SegmentLabel, DIFFERENCE_MATRIX_TOPIC, DIFFERENCE_ROW_TOPIC, GROUND_TRUTH_TOPIC, QUERY_SIDECAR,
    REFERENCE_SIDECAR, RUN_METADATA, SEGMENT_BOUNDARY_TOPIC, SEGMENT_TOPIC, TOPIC_PREFIX,
};
use crate::types::{Candidate, Match};

/// What `semseq run` left in OUT_DIR, as `semseq eval` reads it.
#[derive(Debug, Clone)]
pub struct FinishedRun {
    /// The `semseq.run` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// Per method (in the run's order), the match of every query frame.
    pub methods: Vec<(String, Vec<Match>)>,
    /// Per method (in the order of `methods`), the candidates of every query frame, in query
    /// order; `None` when the run has no `/semseq/<method>/candidates` channel (a run with
    /// `search.candidates` 0, or made before semseq wrote it).
    pub candidates: Vec<Option<Vec<Vec<Candidate>>>>,
    /// How many candidates the run kept per query at most (`search.candidates`; the default when
    /// its parameters do not name it).
    pub kept_candidates: usize,
    /// Frames of the query traversal used (run metadata `query_frames`).
    pub query_frames: usize,
    /// Frames of the reference traversal used (run metadata `reference_frames`).
    pub reference_frames: usize,
    /// The run's `search.threshold`.
    pub threshold: f64,
    /// The run's ground-truth tolerance, in reference frames (`tolerance`).
    pub tolerance: usize,
}

/// Read the run metadata and the matches of every method from `out_dir`.
pub fn read_run(out_dir: &Path) -> Result<FinishedRun> {
    let path = out_dir.join(QUERY_SIDECAR);
    let not_run = |reason: String| Error::NotARun { path: out_dir.to_path_buf(), reason };
    if !path.is_file() {
        return Err(not_run(format!("no {QUERY_SIDECAR}")));
    }
    read_run_recording(&Recording::open(&path)?, out_dir)
}

/// [`read_run`] of the query sidecar already open (or held in memory:
/// [`Recording::from_bytes`]); `out_dir` names the run in messages.
pub fn read_run_recording(rec: &Recording, out_dir: &Path) -> Result<FinishedRun> {
    let not_run = |reason: String| Error::NotARun { path: out_dir.to_path_buf(), reason };
    if rec.summary().is_none() {
        return Err(not_run(format!("{QUERY_SIDECAR} has no summary")));
    }
    let metadata = rec
        .last_metadata(RUN_METADATA)?
        .ok_or_else(|| not_run(format!("{QUERY_SIDECAR} has no {RUN_METADATA} metadata")))?;
    let params: serde_json::Value = metadata
        .get(run_keys::PARAMETERS)
        .and_then(|p| serde_json::from_str(p).ok())
        .ok_or_else(|| not_run("the run metadata has no parameters".into()))?;
    let threshold = params["search"]["threshold"].as_f64().ok_or_else(|| not_run("no search.threshold".into()))?;
    let tolerance = params["tolerance"].as_u64().ok_or_else(|| not_run("no tolerance".into()))? as usize;
    let count =
        |k: &str| metadata.get(k).and_then(|v| v.parse::<usize>().ok()).ok_or_else(|| not_run(format!("no {k}")));
    let (query_frames, reference_frames) = (count(run_keys::QUERY_FRAMES)?, count(run_keys::REFERENCE_FRAMES)?);
    let names: Vec<String> =
        metadata.get(run_keys::METHODS).map(|m| m.split(',').map(str::to_string).collect()).unwrap_or_default();
    let channels = rec.channels()?;
    let kept_candidates = params["search"]["candidates"]
        .as_u64()
        .map_or(crate::params::DEFAULT_CANDIDATES, |k| usize::try_from(k).unwrap_or(usize::MAX));
    let mut methods = Vec::new();
    let mut candidates = Vec::new();
    for name in names {
        candidates.push(read_candidates(rec, &channels, &name, query_frames, out_dir)?);
        let topic = match_topic(&name);
        let Some(ch) = channels.values().find(|c| c.topic == topic) else {
            return Err(not_run(format!("no {topic} channel")));
        };
        let (messages, _) = rec.messages(&[ch.id])?;
        let mut matches = messages
            .iter()
            .map(|m| {
                let msg: PlaceMatch = serde_json::from_slice(&m.data)
                    .map_err(|e| not_run(format!("{topic}: not a semseq.PlaceMatch message: {e}")))?;
                Ok(Match {
                    query_index: msg.query_index,
                    reference_index: msg.reference_index,
                    score: msg.score,
                    accepted: msg.accepted,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        matches.sort_by_key(|m| m.query_index);
        // One match per kept query frame: the frame count is checked before anything is sized by it.
        if matches.len() != query_frames {
            return Err(not_run(format!(
                "the run metadata says {query_frames} query frames but {topic} has {} messages",
                matches.len()
            )));
        }
        methods.push((name, matches));
    }
    if methods.is_empty() {
        return Err(not_run("the run metadata names no method".into()));
    }
    Ok(FinishedRun {
        metadata,
        methods,
        candidates,
        kept_candidates,
        query_frames,
        reference_frames,
        threshold,
        tolerance,
    })
}

/// The `/semseq/<method>/candidates` messages of a run, in query order (`None` without the
/// channel): one per kept query frame, query indices `0 .. query_frames`.
fn read_candidates(
    rec: &Recording,
    channels: &BTreeMap<u16, std::sync::Arc<mcap::Channel<'_>>>,
    method: &str,
    query_frames: usize,
    out_dir: &Path,
) -> Result<Option<Vec<Vec<Candidate>>>> {
    let not_run = |reason: String| Error::NotARun { path: out_dir.to_path_buf(), reason };
    let topic = candidates_topic(method);
    let Some(ch) = channels.values().find(|c| c.topic == topic) else {
        return Ok(None);
    };
    let (messages, _) = rec.messages(&[ch.id])?;
    let mut lists = messages
        .iter()
        .map(|m| {
            let msg: PlaceCandidates = serde_json::from_slice(&m.data)
                .map_err(|e| not_run(format!("{topic}: not a semseq.PlaceCandidates message: {e}")))?;
            let list = msg
                .candidates
                .iter()
                .map(|c| Candidate { reference_index: c.reference_index, score: c.score.unwrap_or(f64::INFINITY) })
                .collect();
            Ok((msg.query_index, list))
        })
        .collect::<Result<Vec<(usize, Vec<Candidate>)>>>()?;
    lists.sort_by_key(|(q, _)| *q);
    if lists.len() != query_frames || lists.iter().enumerate().any(|(k, (q, _))| *q != k) {
        return Err(not_run(format!(
            "{topic} does not hold one message for each of the {query_frames} query frames (query indices 0 to {})",
            query_frames.saturating_sub(1)
        )));
    }
    Ok(Some(lists.into_iter().map(|(_, l)| l).collect()))
}

/// A matrix read back: `height` query rows of `width` reference values.
#[derive(Debug, Clone, PartialEq)]
pub struct MatrixRecord {
    /// Reference frames (columns).
    pub width: usize,
    /// Query frames (rows).
    pub height: usize,
    /// height x width values, row-major.
    pub data: Vec<f32>,
}

/// Everything `semseq diff` compares, read from one side.
#[derive(Debug, Clone, Default)]
pub struct Output {
    /// The `semseq.run` metadata record.
    pub metadata: Option<BTreeMap<String, String>>,
    /// Per method name, sorted by query index.
    pub matches: BTreeMap<String, Vec<PlaceMatch>>,
    /// Per method name, the `/semseq/<method>/candidates` messages sorted by query index (no
    /// entry for a method without the channel).
    pub candidates: BTreeMap<String, Vec<PlaceCandidates>>,
    /// The segment label of every reference frame, when segmented.
    pub segments: Option<Vec<SegmentLabel>>,
    /// The segment boundaries, when segmented.
    pub boundaries: Option<Vec<SegmentBoundary>>,
    /// `difference` and `<method>/enhanced`.
    pub matrices: BTreeMap<String, MatrixRecord>,
    /// The role of a single sidecar file; `None` for an OUT_DIR (both sidecars).
    pub role: Option<Role>,
}

/// Which side of a run a sidecar holds, read from its channels: a query sidecar has the
/// difference rows (or matrix) and the matches, a reference sidecar neither (the segments at
/// most). The `semseq.run` metadata is the same in both, so it cannot tell them apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `reference.semseq.mcap`.
    Reference,
    /// `query.semseq.mcap`.
    Query,
}

impl Role {
    /// What such a sidecar holds, for messages.
    pub fn describe(self) -> &'static str {
        match self {
            Role::Reference => "a reference sidecar (no matches, no difference rows)",
            Role::Query => "a query sidecar (matches and difference rows)",
        }
    }

    /// The file name this role has in an OUT_DIR.
    pub fn file_name(self) -> &'static str {
        match self {
            Role::Reference => REFERENCE_SIDECAR,
            Role::Query => QUERY_SIDECAR,
        }
    }
}

fn role_of<'a>(mut topics: impl Iterator<Item = &'a str>) -> Role {
    let query = topics.any(|t| {
        t == DIFFERENCE_ROW_TOPIC
            || t == DIFFERENCE_MATRIX_TOPIC
            || (t.starts_with(TOPIC_PREFIX) && t.ends_with("/match"))
    });
    if query {
        Role::Query
    } else {
        Role::Reference
    }
}

/// A matrix row read back.
struct RowRecord {
    query_index: usize,
    values: Vec<f32>,
}

/// Read one side: an OUT_DIR or a single sidecar file.
pub fn read_output(path: &Path) -> Result<Output> {
    let files: Vec<PathBuf> = if path.is_dir() {
        let found: Vec<PathBuf> =
            [REFERENCE_SIDECAR, QUERY_SIDECAR].iter().map(|f| path.join(f)).filter(|p| p.is_file()).collect();
        if found.is_empty() {
            return Err(Error::NotARun {
                path: path.to_path_buf(),
                reason: format!("neither {REFERENCE_SIDECAR} nor {QUERY_SIDECAR} is in it"),
            });
        }
        found
    } else if path.exists() {
        vec![path.to_path_buf()]
    } else {
        let source = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or directory");
        return Err(Error::Io { path: path.to_path_buf(), source });
    };
    let mut out = Output::default();
    for f in &files {
        let role = read_sidecar(f, &mut out)?;
        if path.is_dir() && f.file_name().is_some_and(|n| n != role.file_name()) {
            return Err(Error::NotARun {
                path: path.to_path_buf(),
                reason: format!(
                    "{} is {}, not what its name says (the sidecars are swapped or renamed)",
                    crate::display::display_name(&crate::display::file_name(f)),
                    role.describe()
                ),
            });
        }
        if !path.is_dir() {
            out.role = Some(role);
        }
    }
    if out.metadata.is_none() {
        return Err(Error::NotARun { path: path.to_path_buf(), reason: format!("no {RUN_METADATA} metadata record") });
    }
    Ok(out)
}

/// Read one sidecar into `out`; its role.
fn read_sidecar(path: &Path, out: &mut Output) -> Result<Role> {
    read_recording_into(&Recording::open(path)?, out)
}

/// One sidecar as [`read_output`] reads it, from a recording already open (or held in memory:
/// [`Recording::from_bytes`]); `None` when it has no run metadata.
pub fn read_recording_output(rec: &Recording) -> Result<Option<Output>> {
    let mut out = Output::default();
    out.role = Some(read_recording_into(rec, &mut out)?);
    Ok(out.metadata.is_some().then_some(out))
}

fn read_recording_into(rec: &Recording, out: &mut Output) -> Result<Role> {
    let path = rec.path();
    if rec.summary().is_none() {
        return Err(not_a_run(path, "the file has no summary section (cut off?)".into()));
    }
    if let Some(md) = rec.last_metadata(RUN_METADATA)? {
        out.metadata = Some(md);
    }
    let channels = rec.channels()?;
    let role = role_of(channels.values().map(|c| c.topic.as_str()));
    let wanted: BTreeMap<u16, (String, String)> = channels
        .iter()
        .filter(|(_, c)| c.topic.starts_with(TOPIC_PREFIX) && c.topic != GROUND_TRUTH_TOPIC)
        .map(|(&id, c)| (id, (c.topic.clone(), c.message_encoding.clone())))
        .collect();
    let ids: Vec<u16> = wanted.keys().copied().collect();
    let (messages, _) = rec.messages(&ids)?;
    let mut rows: BTreeMap<String, Vec<RowRecord>> = BTreeMap::new();
    for m in &messages {
        let (topic, encoding) = &wanted[&m.channel];
        read_message(path, topic, encoding, &m.data, out, &mut rows)?;
    }
    for v in out.matches.values_mut() {
        v.sort_by_key(|m| m.query_index);
    }
    for v in out.candidates.values_mut() {
        v.sort_by_key(|m| m.query_index);
    }
    for (key, rs) in rows {
        merge_rows(path, key, rs, out)?;
    }
    Ok(role)
}

fn not_a_run(path: &Path, reason: String) -> Error {
    Error::NotARun { path: path.to_path_buf(), reason }
}

/// One message of a `/semseq/...` channel into `out` (a difference row into `rows`, merged
/// once all are read).
fn read_message(
    path: &Path,
    topic: &str,
    encoding: &str,
    data: &[u8],
    out: &mut Output,
    rows: &mut BTreeMap<String, Vec<RowRecord>>,
) -> Result<()> {
    let bad = |reason: String| not_a_run(path, reason);
    let json_err = |e: serde_json::Error| bad(format!("{topic}: unexpected message: {e}"));
    let name = topic.trim_start_matches(TOPIC_PREFIX);
    if let Some(method) = name.strip_suffix("/match") {
        let r: PlaceMatch = serde_json::from_slice(data).map_err(json_err)?;
        out.matches.entry(method.to_string()).or_default().push(r);
    } else if let Some(method) = name.strip_suffix("/candidates") {
        let r: PlaceCandidates = serde_json::from_slice(data).map_err(json_err)?;
        out.candidates.entry(method.to_string()).or_default().push(r);
    } else if name == SEGMENT_TOPIC.trim_start_matches(TOPIC_PREFIX) {
        out.segments.get_or_insert_with(Vec::new).push(serde_json::from_slice(data).map_err(json_err)?);
    } else if name == SEGMENT_BOUNDARY_TOPIC.trim_start_matches(TOPIC_PREFIX) {
        out.boundaries.get_or_insert_with(Vec::new).push(serde_json::from_slice(data).map_err(json_err)?);
    } else if let Some(key) = matrix_key(name, "_matrix") {
        let img = foxglove::messages::RawImage::decode(data)
            .map_err(|e| bad(format!("{topic}: not a foxglove.RawImage: {e}")))?;
        if img.encoding != "32FC1" || img.data.len() != img.width as usize * img.height as usize * 4 {
            return Err(bad(format!(
                "{topic}: expected a 32FC1 image of {}x{} ({} bytes), found {} with {} bytes",
                img.width,
                img.height,
                img.width as usize * img.height as usize * 4,
                img.encoding,
                img.data.len()
            )));
        }
        let data = img.data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        out.matrices.insert(key, MatrixRecord { width: img.width as usize, height: img.height as usize, data });
    } else if let Some(key) = matrix_key(name, "_row") {
        // Protobuf `semseq.DifferenceRow` since 0.2; JSON rows (NaN as null) before.
        let row = if encoding == "protobuf" {
            let r = <DifferenceRowProto as prost::Message>::decode(data)
                .map_err(|e| bad(format!("{topic}: not a semseq.DifferenceRow: {e}")))?;
            RowRecord { query_index: r.query_index as usize, values: r.values }
        } else {
            let r: LegacyDifferenceRow = serde_json::from_slice(data).map_err(json_err)?;
            RowRecord { query_index: r.query_index, values: r.values.iter().map(|v| v.unwrap_or(f32::NAN)).collect() }
        };
        rows.entry(key).or_default().push(row);
    }
    Ok(())
}

/// The rows are the matrix (every 0.2 file has them); an image of the same matrix
/// (`--matrix-images`, or a 0.1 file) must hold the same values, bit for bit, and stands in
/// only where a file has no rows.
fn merge_rows(path: &Path, key: String, mut rs: Vec<RowRecord>, out: &mut Output) -> Result<()> {
    let bad = |reason: String| not_a_run(path, reason);
    rs.sort_by_key(|r| r.query_index);
    let width = rs.first().map_or(0, |r| r.values.len());
    if let Some(r) = rs.iter().find(|r| r.values.len() != width) {
        return Err(bad(format!("{key} row of query {} has {} values, not {width}", r.query_index, r.values.len())));
    }
    let data: Vec<f32> = rs.iter().flat_map(|r| r.values.iter().copied()).collect();
    let from_rows = MatrixRecord { width, height: rs.len(), data };
    if let Some(img) = out.matrices.get(&key) {
        let same_bits = img.data.iter().zip(&from_rows.data).all(|(a, b)| a.to_bits() == b.to_bits());
        if (img.width, img.height) != (width, from_rows.height) || !same_bits {
            return Err(bad(format!("the {key} matrix image differs from its row messages")));
        }
    }
    out.matrices.insert(key, from_rows);
    Ok(())
}

/// `difference_matrix` -> `difference`, `vanilla/enhanced_row` -> `vanilla/enhanced`.
fn matrix_key(name: &str, suffix: &str) -> Option<String> {
    let stem = name.strip_suffix(suffix)?;
    (stem == "difference" || stem.ends_with("/enhanced")).then(|| stem.to_string())
}
