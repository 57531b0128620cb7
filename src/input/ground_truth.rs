//! Every source of ground truth: a CSV file, an MCAP file with a `semseq.GroundTruth` channel,
//! the query recording's own channel (what `semseq import --ground-truth` carried into it), the
//! identity, and the recordings' positions (`gps:RADIUS`, `pose:RADIUS`: [`super::positions`]).
//! `run`, `sweep`, `eval` and `import` read ground truth only through here; the
//! result is the plain [`GroundTruth`] the numeric evaluation ([`crate::evaluate`]) takes.

use std::path::{Path, PathBuf};

use super::container::{open_input, InputSpec};
use super::positions::{self, PositionKind};
use super::{Recording, Traversal};
use crate::error::{Error, Result};
use crate::evaluate::GroundTruth;
use crate::format::{GroundTruthMessage, GROUND_TRUTH_SCHEMA, GROUND_TRUTH_TOPIC, PLAIN_GROUND_TRUTH_TOPIC};
use crate::setting::Setting;

/// A radius in metres, positive and finite (checked when it is made).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Radius(f64);

// A checked radius is finite, so equality is reflexive.
impl Eq for Radius {}

impl Radius {
    /// `metres` if it is positive and finite, else what is wrong with it.
    pub fn new(metres: f64) -> std::result::Result<Self, String> {
        positions::check_radius(metres).map(Radius)
    }

    /// The radius in metres.
    pub fn metres(self) -> f64 {
        self.0
    }
}

/// Where `--ground-truth` takes the correct matches from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GroundTruthSource {
    /// Query frame q is reference frame q (`identity`).
    Identity,
    /// The `semseq.GroundTruth` channel of the query recording (`query`).
    QueryChannel,
    /// A CSV file, or an MCAP file with a `semseq.GroundTruth` channel.
    File(PathBuf),
    /// The recordings' positions (`gps:RADIUS`, `pose:RADIUS`): the reference frames within
    /// the radius of a query frame are its correct matches ([`positions`]).
    Positions {
        /// GNSS fixes or poses.
        kind: PositionKind,
        /// In metres.
        radius: Radius,
    },
}

impl std::str::FromStr for GroundTruthSource {
    type Err = String;
    /// `identity`, `query`, `gps:RADIUS`, `pose:RADIUS` (metres), else a file (a file called
    /// `gps:...`, `gps` or `pose` is named `./gps:...`).
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        for kind in [PositionKind::Gps, PositionKind::Pose] {
            let name = kind.name();
            let radius = match s.strip_prefix(name) {
                Some("") => "",
                Some(rest) => match rest.strip_prefix(':') {
                    Some(r) => r,
                    None => continue,
                },
                None => continue,
            };
            if radius.trim().is_empty() {
                return Err(format!("{name}: the radius is missing: {name}:RADIUS, in metres (e.g. {name}:10)"));
            }
            let metres: f64 = radius
                .trim()
                .parse()
                .map_err(|_| format!("{name}:{radius}: the radius {radius:?} is not a number of metres"))?;
            let radius = Radius::new(metres).map_err(|e| format!("{name}:{radius}: {e}"))?;
            return Ok(GroundTruthSource::Positions { kind, radius });
        }
        Ok(match s {
            "identity" => GroundTruthSource::Identity,
            "query" => GroundTruthSource::QueryChannel,
            _ => GroundTruthSource::File(PathBuf::from(s)),
        })
    }
}

impl std::fmt::Display for GroundTruthSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GroundTruthSource::Identity => write!(f, "identity"),
            GroundTruthSource::QueryChannel => write!(f, "query"),
            GroundTruthSource::Positions { kind, radius } => write!(f, "{}:{}", kind.name(), radius.metres()),
            GroundTruthSource::File(p) => {
                write!(f, "{}", p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into()))
            }
        }
    }
}

/// Where a row of ground truth came from, for error messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Origin {
    /// 1-based line of a CSV file.
    Line(usize),
    /// 0-based message of a `semseq.GroundTruth` channel.
    Message(usize),
}

impl std::fmt::Display for Origin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Origin::Line(l) => write!(f, "line {l}"),
            Origin::Message(k) => write!(f, "{GROUND_TRUTH_SCHEMA} message {k}"),
        }
    }
}

/// Ground truth as read from a file or channel, row by row, before it is checked against the
/// frame counts ([`GroundTruthRows::within`]): its memory is that of the rows, whatever the
/// indices say (a query index of 2^64 - 1 in a 16-byte file allocates nothing).
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruthRows {
    path: PathBuf,
    rows: Vec<(Origin, usize, Vec<usize>)>,
}

/// "the query has 20 frames (indices 0..=19)".
fn frames_note(side: &str, n: usize) -> String {
    match n {
        0 => format!("the {side} has no frames"),
        1 => format!("the {side} has 1 frame (index 0)"),
        n => format!("the {side} has {n} frames (indices 0..={})", n - 1),
    }
}

impl GroundTruthRows {
    /// Parse `query_index,reference_index` rows, or `query_index,r1 r2 r3` (a space-separated
    /// list in the second column). A first line that does not start with a number is a header.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let err = |line: usize, reason: String| Error::GroundTruth {
            path: path.to_path_buf(),
            reason: format!("line {line}: {reason}"),
        };
        let mut rows = Vec::new();
        for (k, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut fields = line.split([',', ';', '\t']);
            let first = fields.next().unwrap_or("").trim();
            let Ok(q) = first.parse::<usize>() else {
                if k == 0 {
                    continue; // header
                }
                return Err(err(k + 1, format!("query index {first:?} is not a non-negative integer")));
            };
            let rest: Vec<&str> = fields.collect();
            let refs: Vec<usize> = rest
                .iter()
                .flat_map(|f| f.split_whitespace())
                .map(|s| {
                    s.parse::<usize>()
                        .map_err(|_| err(k + 1, format!("reference index {s:?} is not a non-negative integer")))
                })
                .collect::<Result<_>>()?;
            if refs.is_empty() {
                return Err(err(k + 1, "expected query_index,reference_index".into()));
            }
            rows.push((Origin::Line(k + 1), q, refs));
        }
        if rows.is_empty() {
            return Err(Error::GroundTruth { path: path.to_path_buf(), reason: "no rows".into() });
        }
        Ok(GroundTruthRows { path: path.to_path_buf(), rows })
    }

    /// A ground-truth CSV file.
    pub fn read(path: &Path) -> Result<Self> {
        crate::input::check_regular_file(path)?;
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// Messages of a `semseq.GroundTruth` channel: JSON `{"timestamp": {sec, nsec}, "query_index": i,
    /// "reference_index": r}` or `"reference_index": [r, ...]`.
    pub fn from_messages<'a>(messages: impl IntoIterator<Item = &'a [u8]>, path: &Path) -> Result<Self> {
        let mut rows = Vec::new();
        for (k, data) in messages.into_iter().enumerate() {
            let m: GroundTruthMessage = serde_json::from_slice(data).map_err(|e| Error::GroundTruth {
                path: path.to_path_buf(),
                reason: format!("{GROUND_TRUTH_SCHEMA} message {k}: {e}"),
            })?;
            rows.push((Origin::Message(k), m.query_index, m.reference_index.into_vec()));
        }
        if rows.iter().all(|(_, _, refs)| refs.is_empty()) {
            return Err(Error::GroundTruth {
                path: path.to_path_buf(),
                reason: format!("no {GROUND_TRUTH_SCHEMA} messages with reference indices"),
            });
        }
        Ok(GroundTruthRows { path: path.to_path_buf(), rows })
    }

    /// The `semseq.GroundTruth` channel of an MCAP recording (found by schema name, else by topic
    /// `/semseq/ground_truth` or `/ground_truth`).
    pub fn read_channel(path: &Path) -> Result<Self> {
        Self::read_recording_channel(&Recording::open(path)?)
    }

    /// [`GroundTruthRows::read_channel`] of a recording already open.
    pub fn read_recording_channel(rec: &Recording) -> Result<Self> {
        let path = rec.path();
        let channels = rec.channels()?;
        let ch = channels
            .values()
            .find(|c| c.schema.as_ref().is_some_and(|s| s.name == GROUND_TRUTH_SCHEMA))
            .or_else(|| {
                channels.values().find(|c| c.topic == GROUND_TRUTH_TOPIC || c.topic == PLAIN_GROUND_TRUTH_TOPIC)
            })
            .ok_or_else(|| Error::GroundTruth {
                path: path.to_path_buf(),
                reason: format!("no channel with schema {GROUND_TRUTH_SCHEMA}"),
            })?;
        let (messages, _) = rec.messages(&[ch.id])?;
        Self::from_messages(messages.iter().map(|m| m.data.as_slice()), path)
    }

    /// A ground-truth file: an MCAP recording with a `semseq.GroundTruth` channel, else CSV text.
    pub fn read_file(path: &Path) -> Result<Self> {
        crate::input::check_regular_file(path)?;
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        if bytes.starts_with(crate::input::MCAP_MAGIC) {
            Self::read_channel(path)
        } else {
            let text = String::from_utf8(bytes).map_err(|_| Error::GroundTruth {
                path: path.to_path_buf(),
                reason: "neither an MCAP file nor UTF-8 CSV text".into(),
            })?;
            Self::parse(&text, path)
        }
    }

    /// The ground truth, every index checked before anything is allocated for it: query indices
    /// below `n_query`, reference indices below `n_reference` when it is known (`None`: not
    /// checked, e.g. `semseq import`, which has no reference). An index beyond them is an error
    /// naming the line (or message).
    pub fn within(&self, n_query: usize, n_reference: Option<usize>) -> Result<GroundTruth> {
        let err = |origin: &Origin, reason: String| Error::GroundTruth {
            path: self.path.clone(),
            reason: format!("{origin}: {reason}"),
        };
        for (origin, q, refs) in &self.rows {
            if *q >= n_query {
                return Err(err(
                    origin,
                    format!("query index {q} is beyond the traversal: {}", frames_note("query", n_query)),
                ));
            }
            if let Some(n) = n_reference {
                if let Some(r) = refs.iter().find(|&&r| r >= n) {
                    return Err(err(
                        origin,
                        format!("reference index {r} is beyond the traversal: {}", frames_note("reference", n)),
                    ));
                }
            }
        }
        let len = self.rows.iter().map(|(_, q, _)| q + 1).max().unwrap_or(0);
        let mut correct = vec![Vec::new(); len];
        for (_, q, refs) in &self.rows {
            correct[*q].extend_from_slice(refs);
        }
        Ok(GroundTruth { correct })
    }
}

/// The rows `source` names, not yet checked against the frame counts (`None` for
/// `identity` and the positions, which have none): `query` is the query recording.
pub fn rows(source: &GroundTruthSource, query: &InputSpec) -> Result<Option<GroundTruthRows>> {
    match source {
        GroundTruthSource::Identity | GroundTruthSource::Positions { .. } => Ok(None),
        GroundTruthSource::QueryChannel => GroundTruthRows::read_recording_channel(&open_input(query)?).map(Some),
        GroundTruthSource::File(p) => GroundTruthRows::read_file(p).map(Some),
    }
}

/// Load the ground truth `source` names; `query` is the query recording and `n_*` the
/// recorded frame counts (for `identity`, and every index is checked against them). Not for
/// the positions, which need the frames' stamps ([`positions_truth`]).
pub fn load(source: &GroundTruthSource, query: &InputSpec, n_query: usize, n_reference: usize) -> Result<GroundTruth> {
    if let GroundTruthSource::Positions { .. } = source {
        return Err(Error::InvalidSetting(crate::msg![
            Setting::GroundTruth,
            format!(" {source}: positions need the frames' stamps (use positions_truth)")
        ]));
    }
    match rows(source, query)? {
        None => Ok(GroundTruth::identity(n_query, n_reference)),
        Some(rows) => rows.within(n_query, Some(n_reference)),
    }
}

/// The ground truth an import wrote (channel `/semseq/ground_truth` with schema
/// `semseq.GroundTruth`), if the recording has it. Its rows are checked against the frame counts
/// by the caller ([`GroundTruthRows::within`]).
pub fn query_channel(query: impl Into<InputSpec>) -> Result<Option<GroundTruthRows>> {
    let rec = open_input(&query.into())?;
    let has_channel = rec
        .channels()?
        .values()
        .any(|c| c.topic == GROUND_TRUTH_TOPIC && c.schema.as_ref().is_some_and(|s| s.name == GROUND_TRUTH_SCHEMA));
    if !has_channel {
        return Ok(None);
    }
    GroundTruthRows::read_recording_channel(&rec).map(Some)
}

/// The rows of a ground-truth file, read (and its syntax checked) before the heavy work of a
/// run; `None` for the other sources, which need the query's frames.
pub fn read_early(source: Option<&GroundTruthSource>) -> Result<Option<GroundTruthRows>> {
    match source {
        Some(GroundTruthSource::File(p)) => GroundTruthRows::read_file(p).map(Some),
        _ => Ok(None),
    }
}

/// The frames of one side of a position ground truth: their stamps, or where to read them.
#[derive(Debug, Clone, Copy)]
pub enum FrameStamps<'a> {
    /// The stamp (ns) of each kept frame (a traversal already read).
    Given(&'a [u64]),
    /// The image channel `topic` of the recording, read again (`semseq eval`): frame k is
    /// image message `k * every`, the recorded frames `skipped` (sorted) were dropped, and
    /// `kept` frames must remain.
    Channel {
        /// The run's image topic.
        topic: &'a str,
        /// The run's `every`.
        every: usize,
        /// The recorded indices the run dropped (`--skip-bad-frames`), sorted.
        skipped: &'a [usize],
        /// How many frames the run kept.
        kept: usize,
    },
}

/// The stamps of the kept frames of `rec` (its image's header stamp, else its log time).
fn stamps_of(rec: &Recording, frames: FrameStamps<'_>) -> Result<Vec<u64>> {
    let (topic, every, skipped, kept) = match frames {
        FrameStamps::Given(s) => return Ok(s.to_vec()),
        FrameStamps::Channel { topic, every, skipped, kept } => (topic, every, skipped, kept),
    };
    let opts = super::ReadOptions { image_topic: Some(topic.to_string()), ..Default::default() };
    let images = super::image_messages(rec, &opts)?;
    // The run's --every times the step the image channel records (`semseq.every`), as the run
    // read it.
    let channels = rec.channels()?;
    let every = match channels.values().find(|c| c.topic == topic) {
        Some(ch) => super::traversal::effective_every(rec.path(), ch, every)?,
        None => every.max(1),
    };
    let picked: Vec<&super::RawMessage> = images
        .messages
        .iter()
        .step_by(every)
        .enumerate()
        .filter(|(i, _)| skipped.binary_search(i).is_err())
        .map(|(_, m)| m)
        .collect();
    if picked.len() != kept {
        return Err(Error::GroundTruth {
            path: rec.path().to_path_buf(),
            reason: format!(
                "{topic:?} gives {} frames (every {every}, {} skipped) but the run kept {kept}: is this the recording of the run?",
                picked.len(),
                skipped.len()
            ),
        });
    }
    Ok(super::image::frame_stamps(images.schema, &picked)
        .into_iter()
        .map(|(log, stamp)| positions::stamp_or_log(Some(stamp), log))
        .collect())
}

/// The ground truth of the positions of `kind` (channel `position_topic`, else the only one in
/// each recording) over the kept frames of the query and the reference recordings: the one
/// place the recordings are opened for it.
pub fn positions_truth(
    kind: PositionKind,
    radius: Radius,
    position_topic: Option<&str>,
    query: (&InputSpec, FrameStamps<'_>),
    reference: (&InputSpec, FrameStamps<'_>),
) -> Result<GroundTruth> {
    let locate = |(input, frames): (&InputSpec, FrameStamps<'_>)| {
        let rec = open_input(input)?;
        let stamps = stamps_of(&rec, frames)?;
        // Through a time window, the fixes are read from the window widened by the longest gap
        // interpolation bridges, so that a frame at its edge still has a fix on either side
        // (the frames are the window's: `stamps`).
        match &input.window {
            None => positions::locate(&rec, kind, position_topic, &stamps),
            Some(w) => {
                drop(rec);
                let wide =
                    InputSpec { paths: input.paths.clone(), window: Some(w.widened(crate::position::MAX_GAP_NS)) };
                positions::locate(&open_input(&wide)?, kind, position_topic, &stamps)
            }
        }
    };
    let (q, r) = (locate(query)?, locate(reference)?);
    positions::ground_truth(kind, radius.metres(), &q, &r, [&query.0.display_name(), &reference.0.display_name()])
}

/// A run's ground truth over the kept frames of `query` and `reference`: the rows read early
/// ([`read_early`]), else the given source, else (no source) the `semseq.GroundTruth` channel
/// `semseq import` carried into the query, if any. The indices count the recorded frames and
/// are checked against them before they are mapped to the kept ones; positions are taken at
/// the kept frames' stamps (`position_topic`: the channel, else the only one).
pub fn resolve(
    source: Option<&GroundTruthSource>,
    early: Option<GroundTruthRows>,
    position_topic: Option<&str>,
    query: &Traversal,
    reference: &Traversal,
) -> Result<Option<GroundTruth>> {
    if let Some(&GroundTruthSource::Positions { kind, radius }) = source {
        let (qs, rs) = (positions::frame_stamps(query), positions::frame_stamps(reference));
        let (q, r) = ((&query.input, FrameStamps::Given(&qs)), (&reference.input, FrameStamps::Given(&rs)));
        return positions_truth(kind, radius, position_topic, q, r).map(Some);
    }
    let recorded = |t: &Traversal| t.log_times.len() + t.skipped.len();
    let (n_query, n_reference) = (recorded(query), recorded(reference));
    let truth = match (source, early) {
        (_, Some(rows)) => Some(rows.within(n_query, Some(n_reference))?),
        (None, None) => match query_channel(&query.input)? {
            Some(rows) => Some(rows.within(n_query, Some(n_reference))?),
            None => None,
        },
        (Some(src), None) => Some(load(src, &query.input, n_query, n_reference)?),
    };
    if truth.is_some() && !matches!(source, Some(GroundTruthSource::Identity)) {
        for t in [query, reference] {
            if let Some(w) = &t.input.window {
                log::warn!(
                    "{}: with {} the ground-truth indices count the frames inside the window, not those of the whole recording",
                    crate::display::display_path(&t.path),
                    crate::msg![w.setting, format!(" {}", crate::display::display_name(&w.text))]
                );
            }
        }
    }
    Ok(truth.map(|t| t.remap(&query.recorded_index, &reference.recorded_index)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_both_forms() {
        let p = Path::new("gt.csv");
        let a = GroundTruthRows::parse("query_index,reference_index\n0,3\n2,5\n", p).unwrap();
        assert_eq!(a.within(3, Some(6)).unwrap().correct, vec![vec![3], vec![], vec![5]]);
        let b = GroundTruthRows::parse("0,1 2 3\n1,4\n", p).unwrap();
        assert_eq!(b.within(2, Some(5)).unwrap().correct, vec![vec![1, 2, 3], vec![4]]);
        assert!(GroundTruthRows::parse("0,x\n", p).is_err());
        assert!(GroundTruthRows::parse("", p).is_err());
    }

    #[test]
    fn indices_beyond_the_traversals_name_the_line_or_message() {
        let p = Path::new("gt.csv");
        let huge = GroundTruthRows::parse("18446744073709551615,0\n", p).unwrap();
        let e = huge.within(20, Some(20)).unwrap_err().to_string();
        assert!(e.contains("gt.csv: line 1: query index 18446744073709551615 is beyond"), "{e}");
        assert!(e.contains("the query has 20 frames (indices 0..=19)"), "{e}");
        let rows = GroundTruthRows::parse("q,r\n0,1\n1,2 25\n", p).unwrap();
        let e = rows.within(20, Some(20)).unwrap_err().to_string();
        assert!(e.contains("line 3: reference index 25 is beyond the traversal: the reference has 20 frames"), "{e}");
        // Without a reference count (semseq import) only the query side is checked.
        assert_eq!(rows.within(2, None).unwrap().correct, vec![vec![1], vec![2, 25]]);
        let msgs: Vec<&[u8]> = vec![
            br#"{"query_index": 0, "reference_index": 0}"#,
            br#"{"query_index": 4294967296, "reference_index": 1}"#,
        ];
        let e = GroundTruthRows::from_messages(msgs, Path::new("q.mcap")).unwrap().within(1, Some(2)).unwrap_err();
        assert!(e.to_string().contains("semseq.GroundTruth message 1: query index 4294967296"), "{e}");
        assert!(e.to_string().contains("the query has 1 frame (index 0)"), "{e}");
    }

    #[test]
    fn identity_and_channel_messages() {
        let gt = GroundTruth::identity(3, 2);
        assert_eq!(gt.correct, vec![vec![0], vec![1], vec![]]);
        let msgs: Vec<&[u8]> = vec![
            br#"{"timestamp": {"sec": 1, "nsec": 0}, "query_index": 0, "reference_index": 3}"#,
            br#"{"timestamp": {"sec": 2, "nsec": 0}, "query_index": 2, "reference_index": [5, 6]}"#,
        ];
        let gt = GroundTruthRows::from_messages(msgs, Path::new("q.mcap")).unwrap();
        assert_eq!(gt.within(3, Some(7)).unwrap().correct, vec![vec![3], vec![], vec![5, 6]]);
        let bad: Vec<&[u8]> = vec![br#"{"query_index": 0}"#];
        assert!(GroundTruthRows::from_messages(bad, Path::new("q.mcap")).is_err());
        assert_eq!("identity".parse::<GroundTruthSource>().unwrap(), GroundTruthSource::Identity);
        assert_eq!("query".parse::<GroundTruthSource>().unwrap(), GroundTruthSource::QueryChannel);
        assert_eq!("gt.csv".parse::<GroundTruthSource>().unwrap(), GroundTruthSource::File("gt.csv".into()));
    }

    #[test]
    fn position_sources_and_their_radius() {
        let gps = "gps:12.5".parse::<GroundTruthSource>().unwrap();
        assert_eq!(gps, GroundTruthSource::Positions { kind: PositionKind::Gps, radius: Radius::new(12.5).unwrap() });
        assert_eq!(gps.to_string(), "gps:12.5");
        assert_eq!("pose:3".parse::<GroundTruthSource>().unwrap().to_string(), "pose:3");
        for (bad, says) in [
            ("gps:0", "positive"),
            ("gps:-2", "positive"),
            ("pose:NaN", "positive"),
            ("gps:inf", "positive"),
            ("gps:", "missing"),
            ("pose", "missing"),
            ("gps:ten", "not a number"),
        ] {
            let e = bad.parse::<GroundTruthSource>().unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
        // Other names are files.
        assert_eq!("gpsx.csv".parse::<GroundTruthSource>().unwrap(), GroundTruthSource::File("gpsx.csv".into()));
        assert_eq!("./gps:1".parse::<GroundTruthSource>().unwrap(), GroundTruthSource::File("./gps:1".into()));
    }
}
