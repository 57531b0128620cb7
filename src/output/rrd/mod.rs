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
//!   under each, `<matrix>/boundaries` (one vertical line per segment start, in its label's
//!   colour; Fig. 5) and, for a method, `<matrix>/matches` (green = accepted, red = rejected);
//!   `reference/segments` (a table of every segment with its top-5 attributes, Fig. 2, after a
//!   line naming the attribute source, e.g. `attributes: model tiny.onnx (sha256 4ed2718b…, D =
//!   6)`, see `origin_line`); with attributes, `reference/attribute_map` (the
//!   [`MAP_ATTRIBUTES`] that vary most as bands along the reference) with its `names` and
//!   `boundaries`; with ground truth, `eval/pr` (the PR figure `semseq eval` draws, as a PNG) and
//!   `eval/summary` (max F1, AUC, ... per method).
//! * On [`REFERENCE_FRAME`] plus [`MESSAGE_LOG_TIME`] (the reference frame's log time):
//!   `reference/image`; `reference/segment/top_attributes` (a markdown document: the attribute
//!   source, the frame's segment and nearest transition, the top-5 attributes of the frame and of
//!   its segment); `reference/attribute_map/cursor`; at each segment start a `reference/segment`
//!   state change (value = HMM label, styled by a static `StateConfiguration`); with attributes,
//!   `reference/attributes/<name>` (scalars, one column chunk each) for the
//!   [`PLOTTED_ATTRIBUTES`] attributes that vary most over the traversal (largest standard
//!   deviation; named and coloured by blueprint overrides); at each transition (segment start
//!   after the first) `reference/transitions` (a text log line: a marker in the time panel) and
//!   the images just before and after it, `reference/transition/before` and
//!   `reference/transition/after` (Fig. 1).
//! * On [`QUERY_FRAME`] plus [`MESSAGE_LOG_TIME`] (the query frame's log time): `query/image`,
//!   with ground truth `query/true_reference_image` (the first correct reference frame, Fig. 7);
//!   per method `matches/<method>/reference_image` (cleared where there is no valid match, with a
//!   "no match" label in `matches/<method>/reference_image/no_match`),
//!   `matches/<method>/decision` (state: accepted / rejected / no match), `matches/<method>/score`
//!   (uniqueness ratio, where defined), `matches/<method>/accepted` (0 or 1),
//!   `matches/<method>/reference_index` (where defined; may exceed the last reference frame with
//!   the `openseqslam` preset), with ground truth `matches/<method>/error` (signed frames from the
//!   nearest correct reference frame), with a segmentation `matches/<method>/segment` (state: label
//!   of the matched frame's segment); `matrix/difference/query` and
//!   `matrix/<method>/enhanced/window`: the current query row and, on the enhanced matrices, the
//!   normalisation window of the matched reference frame (R frames for vanilla, its segment for
//!   semantic; Eq. 11, Fig. 5).
//! * On [`QUERY_FRAME`] alone: the reference entities above again, for the frame each query
//!   matched (`follow`), and with ground truth `query/true_segment`, so that the segments tab
//!   shows them on the timeline the viewer opens on.
//! * A blueprint with three tabs: matches, segments (reference without a segmentation: the
//!   reference around the current match, or around the cursor on [`REFERENCE_FRAME`]) and, with
//!   ground truth, evaluation; the time panel on [`QUERY_FRAME`], playing in a loop.
//!
//! Reproducibility: the recording id comes from the caller, no `log_time` (wall-clock) timeline is
//! written and no recording properties (which would carry a start time) are sent. Rerun still
//! gives chunks and blueprint views random ids, so two runs give equal content but not equal
//! bytes (compare with `rerun rrd compare --unordered`).

//! The files: `validate` checks the input, `render` turns matrices and images into grey pixels,
//! `style` names and colours the HMM states and decisions, `attributes` picks and describes the
//! attributes and segments, `blueprint` lays out the viewer, `writer` logs to the stream,
//! `statics` writes the timeless entities, `evaluation` the PR figure and its summary,
//! `reference` the reference timeline, `query` the query timeline and `follow` the reference
//! entities on the query timeline.

use std::path::{Path, PathBuf};

use rerun::{RecordingStream, RecordingStreamBuilder, RecordingStreamError};

use crate::attributes::SourceKind;
use crate::evaluate::{Evaluation, GroundTruth};
use crate::pipeline::{AttributeMatrix, MethodResult, PipelineResult, TraversalView};
use crate::types::Method;

mod attributes;
mod blueprint;
mod evaluation;
mod follow;
mod query;
mod reference;
mod render;
mod statics;
mod style;
mod validate;
mod writer;

use writer::Writer;

/// Default largest width or height of a matrix or image in the recording (`--rrd-max-side`).
pub const MAX_MATRIX_SIDE: usize = crate::output::DEFAULT_RRD_MAX_SIDE;
/// Number of attributes in the short name of an HMM state.
pub const TOP_ATTRIBUTES: usize = 3;
/// Number of attributes listed per segment (the paper's Fig. 2 shows the top 5).
pub const TOP_SEGMENT_ATTRIBUTES: usize = 5;
/// Number of attributes plotted along the reference timeline: those that vary most over it.
pub const PLOTTED_ATTRIBUTES: usize = 6;
/// Number of attributes drawn as bands of the attribute map along the reference: those that vary
/// most (the plotted ones; more bands leave no room for their names in the view).
pub const MAP_ATTRIBUTES: usize = PLOTTED_ATTRIBUTES;
/// Frames per second of the time panel's playback (Rerun's default, 30, shows a query for too
/// short a time to read the match).
pub const PLAYBACK_FPS: f64 = 8.0;
/// The Rerun application id of every recording this module writes.
pub const APPLICATION_ID: &str = "semseq";
/// Sequence timeline of the query traversal (0-based query index).
pub const QUERY_FRAME: &str = "query_frame";
/// Sequence timeline of the reference traversal (0-based reference index).
pub const REFERENCE_FRAME: &str = "reference_frame";
/// Timestamp timeline (MCAP log time); the name Rerun's own MCAP importer uses, so the `.rrd`
/// lines up with the recordings opened next to it.
pub const MESSAGE_LOG_TIME: &str = "message_log_time";

/// What [`write_rrd`] draws.
#[derive(Debug, Clone, Copy)]
pub struct RrdInput<'a> {
    /// The reference traversal: a log time per column of D (reference frame), and its images
    /// (none when they were not kept).
    pub reference: TraversalView<'a>,
    /// The query traversal: a log time per row of D (query frame), and its images (none when
    /// they were not kept).
    pub query: TraversalView<'a>,
    /// What the pipeline computed: D, the segmentation, each method's enhanced matrix and matches.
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
    /// What D was computed from, when not SeqSLAM's pixel differences: the title of its view
    /// (e.g. `D = 1 - cos of model:cosplace.onnx descriptors (D = 512)`).
    pub difference_source: Option<&'a str>,
    /// Correct reference frames per query, when ground truth was given.
    pub ground_truth: Option<&'a GroundTruth>,
    /// Evaluation of each method against [`Self::ground_truth`] (empty without it).
    pub evaluations: &'a [(Method, Evaluation)],
    /// The precision-recall figure `semseq eval` draws (`pr.png`) of [`Self::evaluations`],
    /// shown as an image in the evaluation tab.
    pub pr_figure: Option<&'a crate::output::plot::Figure>,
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
        /// The `.rrd` being written.
        path: PathBuf,
        /// What Rerun said.
        #[source]
        source: Box<RecordingStreamError>,
    },
    /// Logging data failed.
    #[error("cannot log {entity} to the Rerun recording: {source}")]
    Log {
        /// The entity path being logged.
        entity: String,
        /// What Rerun said.
        #[source]
        source: Box<RecordingStreamError>,
    },
    /// Turning data into Rerun columns failed.
    #[error("cannot serialize {entity} for the Rerun recording: {source}")]
    Serialize {
        /// The entity path being logged.
        entity: String,
        /// What Rerun said.
        #[source]
        source: Box<rerun::SerializationError>,
    },
    /// Writing the file failed.
    #[error("cannot write the Rerun recording {}: {source}", crate::display::display_path(.path))]
    Flush {
        /// The `.rrd` being written.
        path: PathBuf,
        /// What Rerun said.
        #[source]
        source: rerun::sink::SinkFlushError,
    },
}

/// Write the run to `path` as a Rerun recording (see the module documentation for its layout).
///
/// The file is complete when this returns `Ok`. On error a partial file may be left behind.
pub fn write_rrd(path: &Path, input: &RrdInput) -> Result<(), RrdError> {
    validate::validate(input)?;
    let names = input.run.segmentation.as_ref().map(|seg| style::state_names(seg, input.attribute_labels));
    let map = attributes::AttributeMap::new(input, input.max_side);
    let rec = open(path, input, map.is_some())?;
    let w = Writer::new(&rec, input.max_side);
    w.statics(input, names.as_deref(), map.as_ref())?;
    w.evaluation(input)?;
    let segments = reference::Segments::new(input, names.as_deref());
    w.reference(&segments, map.as_ref())?;
    rec.reset_time();
    w.query(input)?;
    rec.reset_time();
    // The reference entities again, on the query timeline only, for the frame each query matched.
    w.follow(&segments, map.as_ref())?;
    rec.reset_time();

    rec.flush_blocking().map_err(|e| RrdError::Flush { path: path.to_path_buf(), source: e })?;
    // Dropping the last handle joins the writer threads, which writes the footer.
    drop(rec);
    Ok(())
}

/// The recording stream saving to `path`, with its id, its blueprint (with an attribute map view
/// where `map`) and no wall-clock timeline.
fn open(path: &Path, input: &RrdInput, map: bool) -> Result<RecordingStream, RrdError> {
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
        .with_blueprint(blueprint::blueprint(input, map))
        .save(path)
        .map_err(|e| RrdError::Create { path: path.to_path_buf(), source: Box::new(e) })?;
    // No wall-clock timeline (log_tick is off by default; keep it off explicitly).
    rec.set_log_time_enabled(false);
    rec.set_log_tick_enabled(false);
    Ok(rec)
}

/// The entity `matches/<method>/<leaf>` of one method's per-query data.
fn method_path(m: &MethodResult, leaf: &str) -> String {
    format!("matches/{}/{leaf}", m.method.name())
}

/// The entity `matrix/<method>/enhanced` of one method's enhanced matrix.
fn enhanced_path(m: &MethodResult) -> String {
    format!("matrix/{}/enhanced", m.method.name())
}
