//! Rerun recording (`.rrd`) of one run: the view an engineer opens to understand a run (Rerun 0.36).
//!
//! Entity paths (documented for users in docs/rerun-view.md; `tests/integration/rrd_view.rs` reads a
//! recording back and checks them):
//!
//! * Static: an `AnnotationContext` on `/` (class id = HMM label, named and coloured like the
//!   segment states everywhere); `matrix/difference` and `matrix/<method>/enhanced` as grey images
//!   (width = reference frames, height = query frames, block-averaged down to at most
//!   [`RrdInput::max_side`] pixels a side, dark = small, non-finite = 0; D graded per query row by
//!   rank, the enhanced matrices stretched from their 1st to 99th percentile, see `Stretch`);
//!   under each, `<matrix>/boundaries` (one
//!   vertical line per segment start, in its label's colour; Fig. 5) and, for a method,
//!   `<matrix>/matches` (green = accepted, red = rejected); `reference/segments` (a table of every
//!   segment with its top-5 attributes, Fig. 2, after a line naming the attribute source, e.g.
//!   `attributes: model tiny.onnx (sha256 4ed2718b…, D = 6)`, see `origin_line`); with ground
//!   truth, `eval/pr/<method>` (the PR
//!   curve as a line in a 100 x 100 box: x = recall, y = 1 - precision, so "up" is precise),
//!   `eval/pr/axes` and `eval/summary` (max F1, AUC, ... per method).
//! * On [`REFERENCE_FRAME`] plus [`MESSAGE_LOG_TIME`] (the reference frame's log time):
//!   `reference/image`; at each segment start a `reference/segment` state change (value = HMM label,
//!   styled by a static `StateConfiguration`) and `reference/segment/top_attributes` (the segment's
//!   top-5 attributes, a markdown document starting with the attribute source line); with
//!   attributes, `reference/attributes/<name>` (scalars, one column chunk each) for the
//!   [`PLOTTED_ATTRIBUTES`] attributes that vary most over the traversal (largest standard
//!   deviation; named and coloured by blueprint overrides); at each transition (segment start after the first)
//!   `reference/transitions` (a text log line: a marker in the time panel) and the images just
//!   before and after it, `reference/transition/before` and `reference/transition/after` (Fig. 1).
//! * On [`QUERY_FRAME`] plus [`MESSAGE_LOG_TIME`] (the query frame's log time): `query/image`,
//!   with ground truth `query/true_reference_image` (the first correct reference frame, Fig. 7);
//!   per method `matches/<method>/reference_image` (cleared where there is no valid match),
//!   `matches/<method>/decision` (state: accepted / rejected / no match), `matches/<method>/score`
//!   (uniqueness ratio, where defined), `matches/<method>/accepted` (0 or 1),
//!   `matches/<method>/reference_index` (where defined; may exceed the last reference frame with
//!   the `openseqslam` preset), with ground truth `matches/<method>/error` (signed frames from the
//!   nearest correct reference frame), with a segmentation `matches/<method>/segment` (state: label
//!   of the matched frame's segment); `matrix/difference/query` and
//!   `matrix/<method>/enhanced/window`: the current query row and, on the enhanced matrices, the
//!   normalisation window of the matched reference frame (R frames for vanilla, its segment for
//!   semantic; Eq. 11, Fig. 5).
//! * A blueprint with three tabs: matches (query timeline), segments (reference timeline: the
//!   images, the attribute plot above the segment state timeline, the transitions, the segment
//!   table) and, with ground truth, evaluation; the time panel starts on [`QUERY_FRAME`].
//!
//! Reproducibility: the recording id comes from the caller, no `log_time` (wall-clock) timeline is
//! written and no recording properties (which would carry a start time) are sent. Rerun still
//! gives chunks and blueprint views random ids, so two runs give equal content but not equal
//! bytes (compare with `rerun rrd compare --unordered`).

use std::path::{Path, PathBuf};

use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView, StateTimelineView, Tabs,
    TextDocumentView, TextLogView, TimePanel, TimeSeriesView, Vertical,
};
use rerun::components::Radius;
use rerun::{
    AnnotationContext, ClassDescription, Clear, ColorModel, EntityPath, EntityPathPart, Image, LineStrips2D, Points2D,
    RecordingStream, RecordingStreamBuilder, RecordingStreamError, Rgba32, Scalars, SeriesLines, SeriesPoints,
    StateChange, StateConfiguration, TextDocument, TextLog, TimeColumn,
};

use crate::attributes::SourceKind;
use crate::enhance::window_bounds;
use crate::evaluate::{Evaluation, GroundTruth};
use crate::pipeline::{
    method_window, AttributeMatrix, MethodResult, PipelineResult, SegmentationResult, TraversalView,
};
use crate::types::{GreyImage, Match, Matrix, Method};

/// Default largest width or height of a matrix or image in the recording (`--rrd-max-side`).
pub const MAX_MATRIX_SIDE: usize = crate::command::run::DEFAULT_RRD_MAX_SIDE;
/// Number of attributes in the short name of an HMM state.
pub const TOP_ATTRIBUTES: usize = 3;
/// Number of attributes listed per segment (the paper's Fig. 2 shows the top 5).
pub const TOP_SEGMENT_ATTRIBUTES: usize = 5;
/// Number of attributes plotted along the reference timeline: those that vary most over it.
pub const PLOTTED_ATTRIBUTES: usize = 6;
/// The Rerun application id of every recording this module writes.
pub const APPLICATION_ID: &str = "semseq";
/// Sequence timeline of the query traversal (0-based query index).
pub const QUERY_FRAME: &str = "query_frame";
/// Sequence timeline of the reference traversal (0-based reference index).
pub const REFERENCE_FRAME: &str = "reference_frame";
/// Timestamp timeline (MCAP log time); the name Rerun's own MCAP importer uses, so the `.rrd`
/// lines up with the recordings opened next to it.
pub const MESSAGE_LOG_TIME: &str = "message_log_time";
/// Percentiles of the finite values mapped to black and white in the matrix images.
const STRETCH: (f64, f64) = (0.01, 0.99);

/// What [`write_rrd`] draws.
#[derive(Debug, Clone, Copy)]
pub struct RrdInput<'a> {
    pub reference: TraversalView<'a>,
    pub query: TraversalView<'a>,
    pub run: &'a PipelineResult,
    /// Names of the attribute dimensions, used to name the HMM states by their top attributes.
    pub attribute_labels: Option<&'a [String]>,
    /// The reference's attribute vectors (one per reference frame), for each segment's top-5
    /// attributes (mean over its frames). Without them the HMM state means are used.
    pub attributes: Option<AttributeMatrix<'a>>,
    /// Where [`Self::attributes`] came from: the first line of the segment documents.
    pub attribute_origin: Option<AttributeOrigin<'a>>,
    /// OpenSeqSLAM's fixed window R of the vanilla method (`params.enhance.window`).
    pub window: usize,
    /// Correct reference frames per query, when ground truth was given.
    pub ground_truth: Option<&'a GroundTruth>,
    /// Evaluation of each method against [`Self::ground_truth`] (empty without it).
    pub evaluations: &'a [(Method, Evaluation)],
    /// Largest width or height of a matrix or image; larger ones are block-averaged down.
    pub max_side: usize,
    /// Deterministic recording id derived from the inputs (no randomness or wall clock).
    pub recording_id: &'a str,
}

/// Where the reference's attributes came from (`--attributes` and what it read).
#[derive(Debug, Clone, Copy)]
pub struct AttributeOrigin<'a> {
    /// `--attributes`.
    pub source: &'a SourceKind,
    /// The channel read (`recorded` and attribute files); a built-in source's name otherwise.
    pub topic: &'a str,
    /// The model that made them, when known: (file name, sha256).
    pub model: Option<(&'a str, &'a str)>,
}

/// Why an `.rrd` could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RrdError {
    /// The input slices disagree with each other (a bug upstream).
    #[error("inconsistent input for the Rerun recording: {0}")]
    Input(String),
    /// The recording (file sink) could not be created.
    #[error("cannot create the Rerun recording {}: {source}", crate::display::display_path(.path))]
    Create {
        path: PathBuf,
        #[source]
        source: Box<RecordingStreamError>,
    },
    /// Logging data failed.
    #[error("cannot log {entity} to the Rerun recording: {source}")]
    Log {
        entity: String,
        #[source]
        source: Box<RecordingStreamError>,
    },
    /// Turning data into Rerun columns failed.
    #[error("cannot serialize {entity} for the Rerun recording: {source}")]
    Serialize {
        entity: String,
        #[source]
        source: Box<rerun::SerializationError>,
    },
    /// Writing the file failed.
    #[error("cannot write the Rerun recording {}: {source}", crate::display::display_path(.path))]
    Flush {
        path: PathBuf,
        #[source]
        source: rerun::sink::SinkFlushError,
    },
}

/// Write the run to `path` as a Rerun recording (see the module documentation for its layout).
///
/// The file is complete when this returns `Ok`. On error a partial file may be left behind.
pub fn write_rrd(path: &Path, input: &RrdInput) -> Result<(), RrdError> {
    validate(input)?;
    let names = input.run.segmentation.as_ref().map(|seg| state_names(seg, input.attribute_labels));

    // Chunks are cut by row and byte counts only, never by the batcher's clock tick, so the same
    // run gives the same chunks (the default 200 ms tick split them differently run to run).
    let batching = rerun::log::ChunkBatcherConfig {
        flush_tick: std::time::Duration::from_secs(365 * 24 * 3600),
        ..rerun::log::ChunkBatcherConfig::DEFAULT
    };
    let rec = RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_id(input.recording_id)
        .enabled(true)
        .batcher_config(batching)
        .with_blueprint(blueprint(input))
        .save(path)
        .map_err(|e| RrdError::Create { path: path.to_path_buf(), source: Box::new(e) })?;
    // No wall-clock timeline (log_tick is off by default; keep it off explicitly).
    rec.set_log_time_enabled(false);
    rec.set_log_tick_enabled(false);

    let w = Writer { rec: &rec, max_side: input.max_side.max(1) };
    w.statics(input, names.as_deref())?;
    w.evaluation(input)?;
    w.reference(input, names.as_deref())?;
    w.rec.reset_time();
    w.query(input)?;
    w.rec.reset_time();

    rec.flush_blocking().map_err(|e| RrdError::Flush { path: path.to_path_buf(), source: e })?;
    // Dropping the last handle joins the writer threads, which writes the footer.
    drop(rec);
    Ok(())
}

fn validate(input: &RrdInput) -> Result<(), RrdError> {
    let run = input.run;
    let (n_ref, n_query) = (run.difference.n_ref, run.difference.n_query);
    let check_matrix = |what: &str, m: &Matrix| {
        if m.data.len() != m.n_ref * m.n_query {
            return Err(RrdError::Input(format!("{what}: {} values for {} x {}", m.data.len(), m.n_ref, m.n_query)));
        }
        Ok(())
    };
    let check_traversal = |what: &str, t: &TraversalView, n: usize| {
        if t.log_times.len() != n {
            return Err(RrdError::Input(format!(
                "{what}: {} log times for {n} frames of the difference matrix",
                t.log_times.len()
            )));
        }
        if !t.images.is_empty() && t.images.len() != n {
            return Err(RrdError::Input(format!("{what}: {} images for {n} frames", t.images.len())));
        }
        for (i, img) in t.images.iter().enumerate() {
            if img.pixels.len() != img.width * img.height {
                return Err(RrdError::Input(format!(
                    "{what} image {i}: {} pixels for {} x {}",
                    img.pixels.len(),
                    img.width,
                    img.height
                )));
            }
        }
        Ok(())
    };
    check_matrix("difference matrix", &run.difference)?;
    check_traversal("reference", &input.reference, n_ref)?;
    check_traversal("query", &input.query, n_query)?;
    for m in &run.methods {
        let name = m.method.name();
        check_matrix(&format!("{name} enhanced matrix"), &m.enhanced)?;
        if let Some(bad) = m.matches.iter().find(|x| x.query_index >= n_query) {
            return Err(RrdError::Input(format!("{name}: match for query {} of {n_query}", bad.query_index)));
        }
    }
    if let Some(seg) = &run.segmentation {
        if let Some(bad) = seg.segments.iter().find(|s| s.start > s.end || s.end >= n_ref) {
            return Err(RrdError::Input(format!(
                "segment {} spans {}..={} of {n_ref} reference frames",
                bad.id, bad.start, bad.end
            )));
        }
        let covered: usize = seg.segments.iter().map(|s| s.len()).sum();
        if covered != n_ref || seg.segments.windows(2).any(|w| w[1].start != w[0].end + 1) {
            return Err(RrdError::Input(format!("the segments do not tile the {n_ref} reference frames")));
        }
    }
    if let Some(a) = input.attributes {
        if a.dims == 0 || a.values.len() != a.dims * n_ref {
            return Err(RrdError::Input(format!(
                "{} attribute values of {} dimensions for {n_ref} reference frames",
                a.values.len(),
                a.dims
            )));
        }
    }
    Ok(())
}

/// Display names of one HMM state.
#[derive(Debug, Clone, PartialEq)]
struct StateName {
    /// e.g. `S2: road, sky, building` (or `S2` without attribute labels).
    short: String,
    /// e.g. `state 2: road 0.41, sky 0.22, building 0.1`.
    long: String,
}

/// The `k` largest finite values of `row` as (index, value), ties broken by index.
fn top_k(row: &[f64], k: usize) -> Vec<(usize, f64)> {
    let mut order: Vec<(usize, f64)> = row.iter().copied().enumerate().filter(|(_, v)| v.is_finite()).collect();
    order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    order.truncate(k);
    order
}

fn attribute_name(labels: Option<&[String]>, i: usize) -> String {
    labels.and_then(|l| l.get(i)).cloned().unwrap_or_else(|| format!("attribute {i}"))
}

/// The first line of the segment documents: where the attributes came from and their D, e.g.
/// `attributes: model tiny.onnx (sha256 4ed2718b…, D = 6)`, `attributes: recorded
/// (/scene_attributes, D = 102)`, `attributes: image-statistics (stand-in, not a place
/// classifier, D = 14)`.
fn origin_line(origin: &AttributeOrigin, dims: usize) -> String {
    let sha = |s: &str| format!("sha256 {}…", s.get(..8).unwrap_or(s));
    let made_by = origin.model.map_or(String::new(), |(name, s)| format!(", made by model {name} ({})", sha(s)));
    match origin.source {
        SourceKind::Model(_) => match origin.model {
            Some((name, s)) => format!("attributes: model {name} ({}, D = {dims})", sha(s)),
            None => format!("attributes: {} (D = {dims})", origin.source.name()),
        },
        SourceKind::File(p) => {
            format!("attributes: file {} ({}, D = {dims}){made_by}", crate::output::staging::file_name(p), origin.topic)
        }
        SourceKind::Recorded => format!("attributes: recorded ({}, D = {dims}){made_by}", origin.topic),
        SourceKind::ImageStatistics => {
            format!("attributes: image-statistics (stand-in, not a place classifier, D = {dims})")
        }
    }
}

/// The (at most) `k` attributes whose values vary most over the frames (population standard
/// deviation of the finite values, largest first, ties by index); constant ones are left out.
fn varying_attributes(a: AttributeMatrix, k: usize) -> Vec<usize> {
    let frames = a.values.len() / a.dims.max(1);
    let mut spread: Vec<(usize, f64)> = (0..a.dims)
        .map(|i| {
            let column = (0..frames).map(|r| a.values[r * a.dims + i]).filter(|v| v.is_finite());
            let (n, sum, sq) = column.fold((0usize, 0.0, 0.0), |(n, s, q), v| (n + 1, s + v, q + v * v));
            let mean = sum / n.max(1) as f64;
            (i, (sq / n.max(1) as f64 - mean * mean).max(0.0).sqrt())
        })
        .filter(|&(_, sd)| sd > 1e-12)
        .collect();
    spread.sort_by(|x, y| y.1.total_cmp(&x.1).then(x.0.cmp(&y.0)));
    spread.into_iter().take(k).map(|(i, _)| i).collect()
}

/// The entity `reference/attributes/<name>` of each attribute in `indices` (a name met twice gets
/// its index appended, so that every attribute has its own entity).
fn attribute_entities(indices: &[usize], labels: Option<&[String]>) -> Vec<(usize, String, EntityPath)> {
    let mut seen = std::collections::BTreeSet::new();
    indices
        .iter()
        .map(|&i| {
            let mut name = attribute_name(labels, i);
            if !seen.insert(name.clone()) {
                name = format!("{name} ({i})");
                seen.insert(name.clone());
            }
            let path =
                EntityPath::new(vec!["reference".into(), "attributes".into(), EntityPathPart::new(name.as_str())]);
            (i, name, path)
        })
        .collect()
}

/// Line colour of the `k`-th plotted attribute (not the segment colours: a line is no segment).
fn series_color(k: usize) -> Rgba32 {
    const COLORS: [(u8, u8, u8); 8] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (188, 189, 34),
    ];
    let (r, g, b) = COLORS[k % COLORS.len()];
    Rgba32::from_rgb(r, g, b)
}

/// Names every state by its [`TOP_ATTRIBUTES`] largest finite mean attributes (ties broken by
/// attribute index). Without labels, the states are just numbered.
fn state_names(seg: &SegmentationResult, labels: Option<&[String]>) -> Vec<StateName> {
    let d = seg.n_attributes;
    (0..seg.n_states)
        .map(|s| {
            if labels.is_none() {
                return StateName { short: format!("S{s}"), long: format!("state {s}") };
            }
            let row = seg.means.get(s * d..(s + 1) * d).unwrap_or(&[]);
            let order = top_k(row, TOP_ATTRIBUTES);
            let short: Vec<String> = order.iter().map(|&(i, _)| attribute_name(labels, i)).collect();
            let long: Vec<String> =
                order.iter().map(|&(i, v)| format!("{} {}", attribute_name(labels, i), round3(v))).collect();
            StateName {
                short: if short.is_empty() { format!("S{s}") } else { format!("S{s}: {}", short.join(", ")) },
                long: if long.is_empty() { format!("state {s}") } else { format!("state {s}: {}", long.join(", ")) },
            }
        })
        .collect()
}

/// Top [`TOP_SEGMENT_ATTRIBUTES`] attributes of every segment (paper Fig. 2): the mean of each
/// attribute over the segment's frames, or the state's HMM mean without per-frame attributes.
fn segment_attributes(seg: &SegmentationResult, attributes: Option<AttributeMatrix>) -> Vec<Vec<(usize, f64)>> {
    seg.segments
        .iter()
        .map(|s| match attributes {
            Some(a) => {
                let mut mean = vec![0.0; a.dims];
                for r in s.start..=s.end {
                    for (m, &v) in mean.iter_mut().zip(&a.values[r * a.dims..(r + 1) * a.dims]) {
                        *m += v;
                    }
                }
                mean.iter_mut().for_each(|m| *m /= s.len() as f64);
                top_k(&mean, TOP_SEGMENT_ATTRIBUTES)
            }
            None => {
                let d = seg.n_attributes;
                top_k(seg.means.get(s.label * d..(s.label + 1) * d).unwrap_or(&[]), TOP_SEGMENT_ATTRIBUTES)
            }
        })
        .collect()
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// A distinct, deterministic colour per HMM label (hues spaced by the golden angle).
fn label_color(label: usize) -> Rgba32 {
    let h = (label as f64 * 0.618_033_988_749_895).fract() * 6.0;
    let (s, v) = (0.7, 0.95);
    let c = v * s;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    let to8 = |f: f64| ((f + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    Rgba32::from_rgb(to8(r), to8(g), to8(b))
}

fn method_color(index: usize) -> Rgba32 {
    const COLORS: [(u8, u8, u8); 4] = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189)];
    let (r, g, b) = COLORS[index % COLORS.len()];
    Rgba32::from_rgb(r, g, b)
}

const ACCEPTED: &str = "accepted";
const REJECTED: &str = "rejected";
const NO_MATCH: &str = "no match";

fn decision(x: &Match) -> &'static str {
    match (x.reference_index, x.accepted) {
        (None, _) => NO_MATCH,
        (Some(_), true) => ACCEPTED,
        (Some(_), false) => REJECTED,
    }
}

/// A matrix as a downsampled grey image.
#[derive(Debug, Clone, PartialEq)]
struct MatrixImage {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
    /// Reference frames per pixel column.
    step_ref: usize,
    /// Query frames per pixel row.
    step_query: usize,
}

impl MatrixImage {
    /// Pixel x of the left edge of reference column `r`.
    fn x(&self, r: usize) -> f32 {
        r as f32 / self.step_ref as f32
    }

    /// Pixel y of the centre of query row `q`.
    fn y(&self, q: usize) -> f32 {
        (q as f32 + 0.5) / self.step_query as f32
    }
}

/// Value at fraction `p` of the sorted finite values (nearest rank).
fn percentile(sorted: &[f32], p: f64) -> f32 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// How a matrix's values become grey levels.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stretch {
    /// One range for the whole matrix: its [`STRETCH`] percentiles (the enhanced matrices).
    Global,
    /// Each query row by rank: black = the row's smallest finite value, white = its largest, ties
    /// share a level. For the raw D, whose rows differ in level (day against night) and whose few
    /// very different frames (a dark room) would take most of any linear range, so that a linear
    /// stretch hides the match in each row.
    RowRank,
}

/// Grey level of every value of `row` by its rank among the finite values (ties: the lowest
/// rank); non-finite values -> 0.
fn rank_grey(row: &[f32], out: &mut Vec<u8>) {
    let mut sorted: Vec<f32> = row.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    let last = sorted.len().saturating_sub(1).max(1) as f64;
    out.extend(row.iter().map(|&v| {
        if !v.is_finite() {
            return 0;
        }
        let rank = sorted.partition_point(|&s| s < v);
        (rank as f64 / last * 255.0).round().clamp(0.0, 255.0) as u8
    }));
}

/// The [`STRETCH`] percentile range of the finite values (None: no finite value; the full range
/// when the percentiles coincide).
fn stretch_range(values: &[f32]) -> Option<(f32, f32)> {
    let mut sorted: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f32::total_cmp);
    let (lo, hi) = (percentile(&sorted, STRETCH.0), percentile(&sorted, STRETCH.1));
    // A matrix dominated by one value: fall back to the full range.
    Some(if hi > lo { (lo, hi) } else { (sorted[0], sorted[sorted.len() - 1]) })
}

/// Values in `lo..=hi` to 0..=255, clamped; non-finite values and an empty range give 0.
fn to_grey(values: &[f32], range: Option<(f32, f32)>, out: &mut Vec<u8>) {
    let (lo, hi) = range.unwrap_or((0.0, 0.0));
    let span = f64::from(hi) - f64::from(lo);
    out.extend(values.iter().map(|&v| {
        if v.is_finite() && span > 0.0 {
            ((f64::from(v) - f64::from(lo)) / span * 255.0).round().clamp(0.0, 255.0) as u8
        } else {
            0
        }
    }));
}

/// Block-average `m` (finite values only; blocks without any become NaN) so that neither side
/// exceeds `max_side`, then map the finite values to 0..=255 as [`Stretch`] says (non-finite -> 0;
/// a constant matrix -> 0). Row = query, column = reference.
fn matrix_image(m: &Matrix, max_side: usize, stretch: Stretch) -> MatrixImage {
    let max_side = max_side.max(1);
    let step_ref = m.n_ref.div_ceil(max_side).max(1);
    let step_query = m.n_query.div_ceil(max_side).max(1);
    let width = m.n_ref.div_ceil(step_ref);
    let height = m.n_query.div_ceil(step_query);
    let mut values = vec![f32::NAN; width * height];
    if step_ref == 1 && step_query == 1 {
        values.copy_from_slice(&m.data);
    } else {
        let mut sum = vec![0.0f64; width];
        let mut count = vec![0u32; width];
        for (y, out_row) in values.chunks_mut(width.max(1)).enumerate() {
            sum.fill(0.0);
            count.fill(0);
            let q_end = ((y + 1) * step_query).min(m.n_query);
            for q in y * step_query..q_end {
                for (r, &v) in m.column(q).iter().enumerate() {
                    if v.is_finite() {
                        sum[r / step_ref] += f64::from(v);
                        count[r / step_ref] += 1;
                    }
                }
            }
            for ((o, &s), &c) in out_row.iter_mut().zip(&sum).zip(&count) {
                if c > 0 {
                    *o = (s / f64::from(c)) as f32;
                }
            }
        }
    }
    let mut pixels = Vec::with_capacity(values.len());
    match stretch {
        Stretch::Global => to_grey(&values, stretch_range(&values), &mut pixels),
        Stretch::RowRank => {
            for row in values.chunks(width.max(1)) {
                rank_grey(row, &mut pixels);
            }
        }
    }
    MatrixImage { width, height, pixels, step_ref, step_query }
}

/// `img` block-averaged by the smallest integer factor that brings both sides to `max_side` or less.
fn downsample(img: &GreyImage, max_side: usize) -> GreyImage {
    let step = img.width.max(img.height).div_ceil(max_side.max(1)).max(1);
    if step == 1 {
        return img.clone();
    }
    let (w, h) = (img.width.div_ceil(step), img.height.div_ceil(step));
    let mut sum = vec![0u32; w * h];
    let mut count = vec![0u32; w * h];
    for y in 0..img.height {
        for x in 0..img.width {
            let o = (y / step) * w + x / step;
            sum[o] += u32::from(img.pixels[y * img.width + x]);
            count[o] += 1;
        }
    }
    let pixels = sum.iter().zip(&count).map(|(&s, &c)| ((s + c / 2) / c.max(1)) as u8).collect();
    GreyImage { width: w, height: h, pixels }
}

fn dim_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// MCAP log time (u64 ns) as a Rerun timestamp (i64 ns), saturating after the year 2262.
fn nanos(t: u64) -> i64 {
    i64::try_from(t).unwrap_or(i64::MAX)
}

fn method_path(m: &MethodResult, leaf: &str) -> String {
    format!("matches/{}/{leaf}", m.method.name())
}

fn enhanced_path(m: &MethodResult) -> String {
    format!("matrix/{}/enhanced", m.method.name())
}

/// Signed distance in frames from `r` to the nearest of `truth` (None without truth).
fn match_error(r: usize, truth: &[usize]) -> Option<i64> {
    truth.iter().map(|&t| seq(r) - seq(t)).min_by_key(|e| (e.unsigned_abs(), *e))
}

/// The attributes drawn along the reference timeline ([`PLOTTED_ATTRIBUTES`] that vary most).
fn plotted_attributes(input: &RrdInput) -> Vec<(usize, String, EntityPath)> {
    input.attributes.map_or_else(Vec::new, |a| {
        attribute_entities(&varying_attributes(a, PLOTTED_ATTRIBUTES), input.attribute_labels)
    })
}

fn blueprint(input: &RrdInput) -> Blueprint {
    let methods = &input.run.methods;
    let segmented = input.run.segmentation.is_some();
    let evaluated = !input.evaluations.is_empty();
    let series = |leaf: &str| -> Vec<String> { methods.iter().map(|m| format!("/{}", method_path(m, leaf))).collect() };

    // Tab 1, query timeline: images side by side (Fig. 7), the matrices (Fig. 5), the plots.
    let mut images: Vec<ContainerLike> = vec![Spatial2DView::new("query").with_origin("query/image").into()];
    for m in methods {
        images.push(
            Spatial2DView::new(format!("{} match", m.method.name()))
                .with_origin(method_path(m, "reference_image"))
                .into(),
        );
    }
    if input.ground_truth.is_some() {
        images.push(Spatial2DView::new("true reference").with_origin("query/true_reference_image").into());
    }
    let mut matrices: Vec<ContainerLike> =
        vec![Spatial2DView::new("difference matrix D").with_origin("matrix/difference").into()];
    for m in methods {
        matrices.push(
            Spatial2DView::new(format!("{} enhanced (window of the match)", m.method.name()))
                .with_origin(enhanced_path(m))
                .into(),
        );
    }
    let mut states = series("decision");
    if segmented {
        states.extend(series("segment"));
    }
    // Series names and colours as view overrides in the blueprint, not as static data: a static
    // SeriesLines without Scalars on the selected timeline is a visualizer error (a red mark on
    // the plots when `reference_frame` is selected; seen in the web viewer).
    let styled = |view: TimeSeriesView, leaf: &str, points: bool| {
        methods.iter().enumerate().fold(view.with_contents(series(leaf)), |view, (i, m)| {
            let (name, color) = (m.method.name(), method_color(i));
            let path = method_path(m, leaf);
            if points {
                view.with_override(
                    path,
                    &SeriesPoints::new().with_names([name]).with_colors([color]).with_marker_sizes([2.0]),
                )
            } else {
                view.with_override(path, &SeriesLines::new().with_names([name]).with_colors([color]))
            }
        })
    };
    let mut plots: Vec<ContainerLike> =
        vec![styled(TimeSeriesView::new("uniqueness ratio (accepted below the threshold)"), "score", false).into()];
    if input.ground_truth.is_some() {
        plots.push(styled(TimeSeriesView::new("match error (frames)"), "error", true).into());
    } else {
        plots.push(styled(TimeSeriesView::new("matched reference index"), "reference_index", true).into());
    }
    plots.push(StateTimelineView::new("decision / matched segment").with_contents(states).into());
    let matches_tab = Vertical::new([
        Horizontal::new(images).into(),
        Horizontal::new(matrices).into(),
        Horizontal::new(plots).into(),
    ])
    .with_row_shares([3.0, 3.5, 2.5])
    .with_name("matches (timeline query_frame)");
    let mut tabs: Vec<ContainerLike> = vec![matches_tab.into()];

    // Tab 2, reference timeline: the traversal, its segments and transitions (Fig. 1, Fig. 2), and
    // the attributes that vary most along it.
    let plotted = plotted_attributes(input);
    let dims = input.attributes.map_or(0, |a| a.dims);
    let attribute_plot = (!plotted.is_empty()).then(|| {
        let title = if plotted.len() == dims {
            format!("attributes along the reference (all {dims})")
        } else {
            format!("attributes along the reference (the {} of {dims} that vary most)", plotted.len())
        };
        plotted.iter().enumerate().fold(
            TimeSeriesView::new(title).with_contents(["/reference/attributes/**"]),
            |view, (k, (_, name, path))| {
                view.with_override(
                    path.clone(),
                    &SeriesLines::new().with_names([name.as_str()]).with_colors([series_color(k)]),
                )
            },
        )
    });
    if segmented {
        let top = Horizontal::new([
            Spatial2DView::new("reference").with_origin("reference/image").into(),
            Spatial2DView::new("before the last transition").with_origin("reference/transition/before").into(),
            Spatial2DView::new("after the last transition").with_origin("reference/transition/after").into(),
            TextDocumentView::new("current segment").with_origin("reference/segment/top_attributes").into(),
        ])
        // The images keep their size (they are wider than tall); the document needs the width.
        .with_column_shares([1.0, 1.0, 1.0, 1.5]);
        let mut timelines: Vec<ContainerLike> = Vec::new();
        let mut shares = Vec::new();
        if let Some(plot) = attribute_plot {
            timelines.push(plot.into());
            shares.push(3.0);
        }
        timelines.push(StateTimelineView::new("segments").with_contents(["/reference/segment"]).into());
        shares.push(1.2);
        let middle = Horizontal::new([
            Vertical::new(timelines).with_row_shares(shares).into(),
            TextLogView::new("transitions").with_origin("reference/transitions").into(),
        ])
        .with_column_shares([2.0, 1.0]);
        let tab = Vertical::new([
            top.into(),
            middle.into(),
            TextDocumentView::new("all segments").with_origin("reference/segments").into(),
        ])
        .with_row_shares([2.7, 3.3, 2.3])
        .with_name("segments (timeline reference_frame)");
        tabs.push(tab.into());
    } else {
        let image = Spatial2DView::new("reference (timeline reference_frame)").with_origin("reference/image");
        match attribute_plot {
            Some(plot) => tabs.push(
                Vertical::new([image.into(), plot.into()])
                    .with_row_shares([3.0, 2.0])
                    .with_name("reference (timeline reference_frame)")
                    .into(),
            ),
            None => tabs.push(image.into()),
        }
    }

    // Tab 3: precision-recall.
    if evaluated {
        tabs.push(
            Horizontal::new([
                Spatial2DView::new("PR curves (x = recall, y = 1 - precision)").with_origin("eval/pr").into(),
                TextDocumentView::new("evaluation").with_origin("eval/summary").into(),
            ])
            .with_column_shares([3.0, 2.0])
            .with_name("evaluation")
            .into(),
        );
    }
    Blueprint::new(Tabs::new(tabs))
        .with_auto_views(false)
        // The views need the room; both panels stay one click away.
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(TimePanel::new().with_timeline(QUERY_FRAME))
}

struct Writer<'r> {
    rec: &'r RecordingStream,
    max_side: usize,
}

impl Writer<'_> {
    fn log(&self, entity: &str, data: &impl rerun::AsComponents) -> Result<(), RrdError> {
        self.rec.log(entity, data).map_err(|e| log_err(entity, e))
    }

    fn log_static(&self, entity: &str, data: &impl rerun::AsComponents) -> Result<(), RrdError> {
        self.rec.log_static(entity, data).map_err(|e| log_err(entity, e))
    }

    fn image(&self, entity: &str, img: &GreyImage) -> Result<(), RrdError> {
        let img = downsample(img, self.max_side);
        self.log(entity, &Image::from_elements(&img.pixels, [dim_u32(img.width), dim_u32(img.height)], ColorModel::L))
    }

    fn statics(&self, input: &RrdInput, names: Option<&[StateName]>) -> Result<(), RrdError> {
        let run = input.run;
        let segmentation = run.segmentation.as_ref();
        if let (Some(seg), Some(names)) = (segmentation, names) {
            let classes: Vec<ClassDescription> = names
                .iter()
                .enumerate()
                .filter_map(|(s, n)| {
                    let id = u16::try_from(s).ok()?;
                    Some(ClassDescription::from((id, n.short.as_str(), label_color(s))))
                })
                .collect();
            // On the root, so that every view (matrices, PR plot, ...) shares the segment colours.
            self.log_static("/", &AnnotationContext::new(classes))?;
            let configuration = StateConfiguration::new()
                .with_values((0..seg.n_states).map(|s| s.to_string()))
                .with_labels(names.iter().map(|n| n.short.clone()))
                .with_colors((0..seg.n_states).map(label_color));
            self.log_static("reference/segment", &configuration)?;
            for m in &run.methods {
                self.log_static(&method_path(m, "segment"), &configuration)?;
            }
            let table = segments_table(seg, names, input.attributes, input.attribute_labels);
            self.log_static("reference/segments", &TextDocument::from_markdown(origin_paragraph(input) + &table))?;
        }

        self.matrix("matrix/difference", &run.difference, segmentation, None)?;
        for m in &run.methods {
            self.matrix(&enhanced_path(m), &m.enhanced, segmentation, Some(m))?;
        }

        let decisions = StateConfiguration::new().with_values([ACCEPTED, REJECTED, NO_MATCH]).with_colors([
            Rgba32::from_rgb(0, 170, 0),
            Rgba32::from_rgb(210, 40, 40),
            Rgba32::from_rgb(110, 110, 110),
        ]);
        for m in &run.methods {
            self.log_static(&method_path(m, "decision"), &decisions)?;
        }
        Ok(())
    }

    /// One matrix image plus its segment boundaries and (for a method) its matches.
    fn matrix(
        &self,
        entity: &str,
        m: &Matrix,
        seg: Option<&SegmentationResult>,
        method: Option<&MethodResult>,
    ) -> Result<(), RrdError> {
        if m.n_ref == 0 || m.n_query == 0 {
            return Ok(());
        }
        let stretch = if method.is_some() { Stretch::Global } else { Stretch::RowRank };
        let img = matrix_image(m, self.max_side, stretch);
        self.log_static(
            entity,
            &Image::from_elements(&img.pixels, [dim_u32(img.width), dim_u32(img.height)], ColorModel::L),
        )?;
        let height = img.height as f32;
        if let Some(seg) = seg.filter(|s| !s.segments.is_empty()) {
            let strips = seg.segments.iter().map(|s| [[img.x(s.start), 0.0], [img.x(s.start), height]]);
            self.log_static(
                &format!("{entity}/boundaries"),
                &LineStrips2D::new(strips)
                    .with_colors(seg.segments.iter().map(|s| label_color(s.label)))
                    .with_class_ids(seg.segments.iter().map(|s| u16::try_from(s.label).unwrap_or(u16::MAX)))
                    // The class labels of neighbouring boundaries overlap in the viewer (checked in
                    // the web viewer): the colours, named in the segment view, are enough.
                    .with_show_labels(false)
                    .with_radii([Radius::new_ui_points(0.75)]),
            )?;
        }
        if let Some(method) = method {
            let valid: Vec<_> =
                method.matches.iter().filter_map(|x| Some((x, x.reference_index.filter(|&r| r < m.n_ref)?))).collect();
            if !valid.is_empty() {
                let positions =
                    valid.iter().map(|&(x, r)| [img.x(r) + 0.5 / img.step_ref as f32, img.y(x.query_index)]);
                let colors = valid.iter().map(|(x, _)| {
                    if x.accepted {
                        Rgba32::from_rgb(0, 200, 0)
                    } else {
                        Rgba32::from_rgb(220, 40, 40)
                    }
                });
                self.log_static(
                    &format!("{entity}/matches"),
                    &Points2D::new(positions).with_colors(colors).with_radii([Radius::new_ui_points(1.5)]),
                )?;
            }
        }
        Ok(())
    }

    /// PR curves and the summary (static; only with ground truth).
    fn evaluation(&self, input: &RrdInput) -> Result<(), RrdError> {
        if input.evaluations.is_empty() {
            return Ok(());
        }
        let grey = Rgba32::from_rgb(150, 150, 150);
        self.log_static(
            "eval/pr/axes",
            &LineStrips2D::new([[[0.0f32, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0], [0.0, 0.0]]])
                .with_colors([grey])
                .with_radii([Radius::new_ui_points(0.5)]),
        )?;
        self.log_static(
            "eval/pr/axes/labels",
            &Points2D::new([[0.0f32, 0.0], [100.0, 0.0], [0.0, 100.0], [100.0, 100.0]])
                .with_labels([
                    "recall 0, precision 1",
                    "recall 1, precision 1",
                    "recall 0, precision 0",
                    "recall 1, precision 0",
                ])
                .with_colors([grey])
                .with_radii([Radius::new_ui_points(2.0)]),
        )?;
        let mut md = String::from(
            "| method | max F1 | at threshold | AUC | recall at precision 1 | P / R / F1 at the run's threshold |\n\
             |---|---|---|---|---|---|\n",
        );
        for (i, (method, e)) in input.evaluations.iter().enumerate() {
            let index = input.run.methods.iter().position(|m| m.method == *method).unwrap_or(i);
            let points: Vec<[f32; 2]> =
                e.curve.iter().map(|p| [(p.recall * 100.0) as f32, ((1.0 - p.precision) * 100.0) as f32]).collect();
            let colour = method_color(index);
            if !points.is_empty() {
                self.log_static(
                    &format!("eval/pr/{}", method.name()),
                    &LineStrips2D::new([points]).with_colors([colour]).with_radii([Radius::new_ui_points(1.5)]),
                )?;
            }
            // A legend inside the box (labels on the curves overlap where they share a start).
            self.log_static(
                &format!("eval/pr/{}/legend", method.name()),
                &Points2D::new([[6.0f32, 80.0 + 7.0 * i as f32]])
                    .with_colors([colour])
                    .with_labels([format!("{} (max F1 {:.3}, AUC {:.3})", method.name(), e.max_f1, e.auc)])
                    .with_radii([Radius::new_ui_points(4.0)]),
            )?;
            md.push_str(&format!(
                "| {} | {:.3} | {} | {:.3} | {:.3} | {:.3} / {:.3} / {:.3} at {} |\n",
                method.name(),
                e.max_f1,
                e.max_f1_threshold.map_or("-".into(), |t| format!("{t:.4}")),
                e.auc,
                e.recall_at_full_precision,
                e.precision,
                e.recall,
                e.f1,
                e.threshold
            ));
        }
        if let Some((_, e)) = input.evaluations.first() {
            md.push_str(&format!(
                "\nA match is correct within {} reference frames; recall is over the {} queries with ground truth.\n",
                e.tolerance, e.queries_with_truth
            ));
        }
        self.log_static("eval/summary", &TextDocument::from_markdown(md))
    }

    fn reference(&self, input: &RrdInput, names: Option<&[StateName]>) -> Result<(), RrdError> {
        let t = &input.reference;
        let seg = input.run.segmentation.as_ref();
        let segments = seg.map_or(&[][..], |s| &s.segments[..]);
        let tops = seg.map(|s| segment_attributes(s, input.attributes)).unwrap_or_default();
        let mut next_segment = segments.iter().enumerate().peekable();
        let state_name =
            |label: usize| names.and_then(|n| n.get(label)).map_or(format!("S{label}"), |n| n.short.clone());
        let origin = origin_paragraph(input);
        for (r, &time) in t.log_times.iter().enumerate() {
            self.rec.set_time_sequence(REFERENCE_FRAME, seq(r));
            self.rec.set_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, nanos(time));
            if let Some(img) = t.images.get(r) {
                self.image("reference/image", img)?;
            }
            // Segments are in traversal order; log every one that starts here.
            while let Some((k, s)) = next_segment.next_if(|(_, s)| s.start <= r) {
                self.log("reference/segment", &StateChange::single(s.label.to_string()))?;
                let mut md = format!(
                    "{origin}### Segment {} — {}\n\nReference frames {}..={} ({} frames).\n\nTop attributes (mean over the segment):\n\n",
                    s.id,
                    state_name(s.label),
                    s.start,
                    s.end,
                    s.len()
                );
                for &(i, v) in &tops[k] {
                    md.push_str(&format!("* {} — {:.3}\n", attribute_name(input.attribute_labels, i), v));
                }
                self.log("reference/segment/top_attributes", &TextDocument::from_markdown(md))?;
                if k == 0 {
                    continue;
                }
                let before = &segments[k - 1];
                self.log(
                    "reference/transitions",
                    &TextLog::new(format!(
                        "frame {}: segment {} {} -> segment {} {}",
                        s.start,
                        before.id,
                        state_name(before.label),
                        s.id,
                        state_name(s.label)
                    ))
                    .with_color(label_color(s.label)),
                )?;
                if let (Some(a), Some(b)) = (t.images.get(s.start - 1), t.images.get(s.start)) {
                    self.image("reference/transition/before", a)?;
                    self.image("reference/transition/after", b)?;
                }
            }
        }
        // The attributes that vary most, as columns (one chunk per attribute).
        if let Some(a) = input.attributes {
            for (i, _, path) in plotted_attributes(input) {
                let rows: Vec<(usize, f64)> = (0..t.log_times.len())
                    .map(|r| (r, a.values[r * a.dims + i]))
                    .filter(|(_, v)| v.is_finite())
                    .collect();
                self.scalar_columns(path, REFERENCE_FRAME, t.log_times, &rows)?;
            }
        }
        Ok(())
    }

    fn query(&self, input: &RrdInput) -> Result<(), RrdError> {
        let (q_times, methods) = (input.query.log_times, &input.run.methods);
        let (ref_images, n_ref) = (input.reference.images, input.run.difference.n_ref);
        let seg = input.run.segmentation.as_ref();
        let labels = seg.map(|s| &s.labels[..]);
        let truth = |q: usize| input.ground_truth.and_then(|g| g.correct.get(q)).map_or(&[][..], |c| &c[..]);

        // Per method, the match of each query frame (validated: query_index < n_query), and the
        // normalisation window of every reference row (as `enhance` computed it).
        let by_query: Vec<Vec<Option<&Match>>> = methods
            .iter()
            .map(|m| {
                let mut v = vec![None; q_times.len()];
                for x in &m.matches {
                    v[x.query_index] = Some(x);
                }
                v
            })
            .collect();
        let bounds: Vec<Vec<(usize, usize)>> =
            methods.iter().map(|m| window_bounds(method_window(m.method, seg, input.window), n_ref)).collect();
        let d_img = matrix_image(&input.run.difference, self.max_side, Stretch::RowRank);
        let row_colour = Rgba32::from_unmultiplied_rgba(255, 255, 255, 110);
        let window_colour = Rgba32::from_rgb(255, 215, 0);

        for (q, &time) in q_times.iter().enumerate() {
            self.rec.set_time_sequence(QUERY_FRAME, seq(q));
            self.rec.set_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, nanos(time));
            if let Some(img) = input.query.images.get(q) {
                self.image("query/image", img)?;
            }
            if let Some(img) = truth(q).first().and_then(|&r| ref_images.get(r)) {
                self.image("query/true_reference_image", img)?;
            }
            if n_ref > 0 {
                let y = d_img.y(q);
                self.log(
                    "matrix/difference/query",
                    &LineStrips2D::new([[[0.0, y], [d_img.width as f32, y]]])
                        .with_colors([row_colour])
                        .with_radii([Radius::new_ui_points(0.5)]),
                )?;
            }
            for ((m, matches), bounds) in methods.iter().zip(&by_query).zip(&bounds) {
                let Some(x) = matches[q] else {
                    continue;
                };
                let valid = x.reference_index.filter(|&r| r < n_ref);
                let entity = method_path(m, "reference_image");
                match valid.and_then(|r| ref_images.get(r)) {
                    Some(img) => self.image(&entity, img)?,
                    // Do not leave the previous match on screen.
                    None => self.log(&entity, &Clear::flat())?,
                }
                self.log(&method_path(m, "decision"), &StateChange::single(decision(x)))?;
                if let (Some(r), Some(labels)) = (valid, labels) {
                    self.log(&method_path(m, "segment"), &StateChange::single(labels[r].to_string()))?;
                }
                if n_ref == 0 {
                    continue;
                }
                // The query row, and the window the matched row was normalised over (Eq. 11).
                let y = d_img.y(q);
                let mut strips = vec![vec![[0.0, y], [d_img.width as f32, y]]];
                let mut colours = vec![row_colour];
                let mut radii = vec![Radius::new_ui_points(0.5)];
                if let Some(r) = valid {
                    let (a, b) = bounds[r];
                    let (xa, xb) = (d_img.x(a), d_img.x(b + 1));
                    let tick = 3.0 / d_img.step_query as f32 + 2.0;
                    strips.push(vec![[xa, y - tick], [xa, y], [xb, y], [xb, y - tick]]);
                    colours.push(match (m.method, labels) {
                        (Method::Semantic, Some(l)) => label_color(l[r]),
                        _ => window_colour,
                    });
                    radii.push(Radius::new_ui_points(2.0));
                }
                self.log(
                    &format!("{}/window", enhanced_path(m)),
                    &LineStrips2D::new(strips).with_colors(colours).with_radii(radii),
                )?;
            }
        }

        // Scalars as columns, one chunk per entity.
        for m in methods {
            let score: Vec<(usize, f64)> = m.matches.iter().filter_map(|x| Some((x.query_index, x.score?))).collect();
            self.scalar_columns(method_path(m, "score"), QUERY_FRAME, q_times, &score)?;
            let accepted: Vec<(usize, f64)> =
                m.matches.iter().map(|x| (x.query_index, if x.accepted { 1.0 } else { 0.0 })).collect();
            self.scalar_columns(method_path(m, "accepted"), QUERY_FRAME, q_times, &accepted)?;
            let index: Vec<(usize, f64)> =
                m.matches.iter().filter_map(|x| Some((x.query_index, x.reference_index? as f64))).collect();
            self.scalar_columns(method_path(m, "reference_index"), QUERY_FRAME, q_times, &index)?;
            if input.ground_truth.is_some() {
                let error: Vec<(usize, f64)> = m
                    .matches
                    .iter()
                    .filter_map(|x| {
                        Some((x.query_index, match_error(x.reference_index?, truth(x.query_index))? as f64))
                    })
                    .collect();
                self.scalar_columns(method_path(m, "error"), QUERY_FRAME, q_times, &error)?;
            }
        }
        Ok(())
    }

    /// `rows` = (frame index on `timeline`, value); the indices were validated against `times`
    /// (the log times of that traversal).
    fn scalar_columns(
        &self,
        entity: impl Into<EntityPath>,
        timeline: &'static str,
        times: &[u64],
        rows: &[(usize, f64)],
    ) -> Result<(), RrdError> {
        let entity = entity.into();
        if rows.is_empty() {
            return Ok(());
        }
        let frames = TimeColumn::new_sequence(timeline, rows.iter().map(|&(i, _)| seq(i)));
        let log_times =
            TimeColumn::new_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, rows.iter().map(|&(i, _)| nanos(times[i])));
        let columns = Scalars::new(rows.iter().map(|&(_, v)| v))
            .columns_of_unit_batches()
            .map_err(|e| RrdError::Serialize { entity: entity.to_string(), source: Box::new(e) })?;
        self.rec.send_columns(entity.clone(), [frames, log_times], columns).map_err(|e| log_err(&entity.to_string(), e))
    }
}

/// [`origin_line`] as a markdown paragraph (empty without an origin).
fn origin_paragraph(input: &RrdInput) -> String {
    let dims = input.attributes.map(|a| a.dims).or(input.run.segmentation.as_ref().map(|s| s.n_attributes));
    match (input.attribute_origin, dims) {
        (Some(o), Some(d)) => format!("{}\n\n", origin_line(&o, d)),
        _ => String::new(),
    }
}

/// Markdown table of every segment and its top attributes (paper Fig. 2).
fn segments_table(
    seg: &SegmentationResult,
    names: &[StateName],
    attributes: Option<AttributeMatrix>,
    labels: Option<&[String]>,
) -> String {
    let mut md = format!(
        "{} segments, {} HMM states. Top {TOP_SEGMENT_ATTRIBUTES} attributes: {}.\n\n\
         | segment | state | frames | top attributes |\n|---|---|---|---|\n",
        seg.segments.len(),
        seg.n_states,
        if attributes.is_some() { "mean over the segment's frames" } else { "HMM state means" }
    );
    for (s, top) in seg.segments.iter().zip(segment_attributes(seg, attributes)) {
        let top: Vec<String> = top.iter().map(|&(i, v)| format!("{} {:.2}", attribute_name(labels, i), v)).collect();
        let state = names.get(s.label).map_or(format!("S{}", s.label), |n| n.short.clone());
        md.push_str(&format!("| {} | {state} | {}..={} | {} |\n", s.id, s.start, s.end, top.join(", ")));
    }
    md
}

fn seq(i: usize) -> i64 {
    i64::try_from(i).unwrap_or(i64::MAX)
}

fn log_err(entity: &str, e: RecordingStreamError) -> RrdError {
    RrdError::Log { entity: entity.to_owned(), source: Box::new(e) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Segment;

    fn matrix(n_ref: usize, n_query: usize, f: impl Fn(usize, usize) -> f32) -> Matrix {
        let mut m = Matrix::zeros(n_ref, n_query);
        for q in 0..n_query {
            for r in 0..n_ref {
                m.data[q * n_ref + r] = f(r, q);
            }
        }
        m
    }

    #[test]
    fn small_matrix_is_scaled_not_resampled() {
        let m = matrix(3, 2, |r, q| (q * 3 + r) as f32);
        let img = matrix_image(&m, MAX_MATRIX_SIDE, Stretch::Global);
        assert_eq!((img.width, img.height, img.step_ref, img.step_query), (3, 2, 1, 1));
        assert_eq!(img.pixels, vec![0, 51, 102, 153, 204, 255]);
    }

    #[test]
    fn non_finite_values_are_zero_and_ignored_in_the_range() {
        let m = matrix(4, 1, |r, _| [f32::NAN, 2.0, f32::INFINITY, 4.0][r]);
        let img = matrix_image(&m, MAX_MATRIX_SIDE, Stretch::Global);
        assert_eq!(img.pixels, vec![0, 0, 0, 255]);
        let constant = matrix(2, 2, |_, _| 7.0);
        assert_eq!(matrix_image(&constant, 8, Stretch::Global).pixels, vec![0; 4]);
    }

    #[test]
    fn large_matrix_is_block_averaged_over_finite_values() {
        // 5 reference x 3 query, max side 2 -> steps 3 and 2 -> 2 x 2 pixels.
        let m = matrix(5, 3, |r, q| if (r, q) == (0, 0) { f32::NAN } else { (r + 10 * q) as f32 });
        let img = matrix_image(&m, 2, Stretch::Global);
        assert_eq!((img.width, img.height, img.step_ref, img.step_query), (2, 2, 3, 2));
        // Block means: (1+2+10+11+12)/5 = 7.2, (3+4+13+14)/4 = 8.5, 21, 23.5.
        let expect = |v: f64| ((v - 7.2) / (23.5 - 7.2) * 255.0).round() as u8;
        assert_eq!(img.pixels, vec![expect(7.2), expect(8.5), expect(21.0), expect(23.5)]);
        let big = Matrix::zeros(MAX_MATRIX_SIDE * 2 + 1, 10);
        let img = matrix_image(&big, MAX_MATRIX_SIDE, Stretch::Global);
        assert!(img.width <= MAX_MATRIX_SIDE && img.height == 10);
    }

    #[test]
    fn states_are_named_by_top_finite_attributes() {
        let seg = SegmentationResult {
            n_states: 2,
            labels: vec![0, 1],
            posterior: vec![1.0, 1.0],
            segments: vec![Segment { id: 0, label: 0, start: 0, end: 1 }],
            log_likelihood: 0.0,
            means: vec![0.1, 0.5, f64::NAN, 0.5, 0.9, 0.0, 0.2, 0.3],
            n_attributes: 4,
            model_selection: Vec::new(),
            merged_frames: 0,
            source: Default::default(),
        };
        let labels: Vec<String> = ["road", "sky", "tree"].map(String::from).to_vec();
        let names = state_names(&seg, Some(&labels));
        assert_eq!(names[0].short, "S0: sky, attribute 3, road");
        assert_eq!(names[0].long, "state 0: sky 0.5, attribute 3 0.5, road 0.1");
        assert_eq!(names[1].short, "S1: road, attribute 3, tree");
        assert_eq!(state_names(&seg, None)[1].short, "S1");
    }

    #[test]
    fn row_rank_grades_each_query_row_on_its_own() {
        // Row 1 is row 0 plus 100 with an outlier: by rank it still spreads over 0..=255.
        let m = matrix(4, 2, |r, q| if (r, q) == (3, 1) { 1e6 } else { (r * 2 + q * 100) as f32 });
        let img = matrix_image(&m, MAX_MATRIX_SIDE, Stretch::RowRank);
        assert_eq!(img.pixels, vec![0, 85, 170, 255, 0, 85, 170, 255]);
        let ties = matrix(3, 1, |r, _| [1.0, 1.0, f32::NAN][r]);
        assert_eq!(matrix_image(&ties, MAX_MATRIX_SIDE, Stretch::RowRank).pixels, vec![0, 0, 0]);
    }

    #[test]
    fn outliers_do_not_wash_out_the_stretch() {
        // 200 values 0..=199 plus one huge outlier: the 99th percentile, not the outlier, is white.
        let m = matrix(201, 1, |r, _| if r == 200 { 1e6 } else { r as f32 });
        let img = matrix_image(&m, MAX_MATRIX_SIDE, Stretch::Global);
        assert_eq!(img.pixels[0], 0);
        assert_eq!(img.pixels[200], 255);
        assert!(img.pixels[100] > 120 && img.pixels[100] < 135, "{}", img.pixels[100]);
    }

    #[test]
    fn large_images_are_block_averaged() {
        let img = GreyImage::new(5, 3, (0..15).map(|i| i as u8 * 10).collect());
        assert_eq!(downsample(&img, 8), img);
        let small = downsample(&img, 3);
        assert_eq!((small.width, small.height), (3, 2));
        // Top-left block: 0, 10, 50, 60 -> 30.
        assert_eq!(small.pixels[0], 30);
        // Bottom-right block: the single pixel 140.
        assert_eq!(small.pixels[5], 140);
    }

    #[test]
    fn match_error_is_signed_distance_to_nearest_truth() {
        assert_eq!(match_error(10, &[]), None);
        assert_eq!(match_error(10, &[4, 13]), Some(-3));
        assert_eq!(match_error(10, &[7, 13]), Some(-3));
        assert_eq!(match_error(10, &[12, 30]), Some(-2));
        assert_eq!(match_error(10, &[8]), Some(2));
    }

    #[test]
    fn segment_attributes_average_the_segment_frames() {
        let seg = SegmentationResult {
            n_states: 2,
            labels: vec![0, 0, 1],
            posterior: vec![1.0; 3],
            segments: vec![
                Segment { id: 0, label: 0, start: 0, end: 1 },
                Segment { id: 1, label: 1, start: 2, end: 2 },
            ],
            log_likelihood: 0.0,
            means: vec![0.0, 1.0, 1.0, 0.0],
            n_attributes: 2,
            model_selection: Vec::new(),
            merged_frames: 0,
            source: Default::default(),
        };
        let values = [0.2, 0.6, 0.4, 0.2, 0.9, 0.1];
        let tops = segment_attributes(&seg, Some(AttributeMatrix { values: &values, dims: 2 }));
        assert_eq!(tops[0].len(), 2);
        assert_eq!(tops[0][0].0, 1);
        assert!((tops[0][0].1 - 0.4).abs() < 1e-12 && (tops[0][1].1 - 0.3).abs() < 1e-12);
        assert_eq!(tops[1][0], (0, 0.9));
        // Without per-frame attributes: the state means.
        assert_eq!(segment_attributes(&seg, None)[1][0], (0, 1.0));
    }

    #[test]
    fn origin_line_names_the_source() {
        let sha = "4ed2718b2156f98865723f0cedae410007d908161fc631e7b8cd0747a44f6d71";
        let model = SourceKind::Model("models/tiny.onnx".into());
        let o = AttributeOrigin { source: &model, topic: "(model:tiny.onnx)", model: Some(("tiny.onnx", sha)) };
        assert_eq!(origin_line(&o, 6), "attributes: model tiny.onnx (sha256 4ed2718b…, D = 6)");
        let recorded = AttributeOrigin { source: &SourceKind::Recorded, topic: "/scene_attributes", model: None };
        assert_eq!(origin_line(&recorded, 102), "attributes: recorded (/scene_attributes, D = 102)");
        let stats = AttributeOrigin { source: &SourceKind::ImageStatistics, topic: "(image-statistics)", model: None };
        assert_eq!(origin_line(&stats, 14), "attributes: image-statistics (stand-in, not a place classifier, D = 14)");
        let file = SourceKind::File("/tmp/a.mcap".into());
        let o = AttributeOrigin { source: &file, topic: "/scene_attributes", model: Some(("tiny.onnx", sha)) };
        assert_eq!(
            origin_line(&o, 6),
            "attributes: file a.mcap (/scene_attributes, D = 6), made by model tiny.onnx (sha256 4ed2718b…)"
        );
    }

    #[test]
    fn plotted_attributes_vary_most_and_have_distinct_entities() {
        // 3 frames x 4 attributes: 2 varies most, then 0 and 3 (tie: by index), 1 is constant.
        let values = [0.0, 0.5, 0.0, 0.1, 0.1, 0.5, 0.9, 0.2, 0.2, 0.5, 0.3, 0.3];
        let a = AttributeMatrix { values: &values, dims: 4 };
        assert_eq!(varying_attributes(a, 8), vec![2, 0, 3]);
        assert_eq!(varying_attributes(a, 1), vec![2]);
        let labels: Vec<String> = ["sky", "road", "sky"].map(String::from).to_vec();
        let e = attribute_entities(&[2, 0, 3], Some(&labels));
        let names: Vec<&str> = e.iter().map(|(_, n, _)| n.as_str()).collect();
        assert_eq!(names, ["sky", "sky (0)", "attribute 3"]);
        assert_eq!(e[0].2, EntityPath::from("reference/attributes/sky"));
        assert_ne!(e[0].2, e[1].2);
    }

    #[test]
    fn label_colours_differ() {
        let c: Vec<Rgba32> = (0..8).map(label_color).collect();
        for i in 0..c.len() {
            for j in i + 1..c.len() {
                assert_ne!(c[i], c[j]);
            }
        }
    }
}
