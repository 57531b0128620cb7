//! Rerun recording (`.rrd`) of one run, for looking at a place-recognition result in the Rerun
//! viewer (Rerun 0.36).
//!
//! What the file holds:
//!
//! * Per query frame, on the sequence timeline [`QUERY_FRAME`] plus the timestamp timeline
//!   [`MESSAGE_LOG_TIME`] (the query frame's MCAP log time): `query/image`, and per method
//!   `matches/<method>/reference_image` (the matched reference image; cleared where there is no
//!   valid match), `matches/<method>/score` (uniqueness ratio, only where defined),
//!   `matches/<method>/accepted` (0 or 1) and `matches/<method>/reference_index` (only where
//!   defined; may exceed the last reference frame with the `openseqslam` preset).
//! * Per reference frame, on [`REFERENCE_FRAME`] plus [`MESSAGE_LOG_TIME`] (the reference frame's
//!   log time): `reference/image`; at each segment start a `reference/segment` state change (state
//!   value = the HMM label as a decimal string, styled by a static `StateConfiguration` that names
//!   and colours every state) and a `reference/segment_name` text naming the segment's state by
//!   its top attributes.
//! * Static: `matrix/difference` and `matrix/<method>/enhanced` as grey images (width = reference
//!   frames, height = query frames; finite values scaled linearly to 0..=255, dark = small;
//!   non-finite values are 0), block-averaged down to at most [`MAX_MATRIX_SIDE`] pixels a side.
//!   Under each of them, `<matrix>/boundaries` draws every segment start column as a vertical line
//!   in the colour of the segment's state (also given by an `AnnotationContext` on `matrix`, class
//!   id = HMM label), and `matrix/<method>/enhanced/matches` marks each valid match (green =
//!   accepted, red = rejected).
//! * A blueprint: query and matched reference images side by side, the matrices, the score /
//!   index / acceptance plots and the segment state timeline; the time panel starts on
//!   [`QUERY_FRAME`].
//!
//! Reproducibility: the recording id comes from the caller, no `log_time` (wall-clock) timeline is
//! written and no recording properties (which would carry a start time) are sent. Rerun still
//! gives chunks and blueprint views random ids, so two runs give equal content but not equal
//! bytes (compare with `rerun rrd compare --unordered`).

use std::path::{Path, PathBuf};

use rerun::blueprint::{
    Blueprint, ContainerLike, Horizontal, Spatial2DView, StateTimelineView, TextLogView, TimePanel, TimeSeriesView,
    Vertical,
};
use rerun::components::{InterpolationMode, Radius};
use rerun::{
    AnnotationContext, ClassDescription, Clear, ColorModel, Image, LineStrips2D, Points2D, RecordingStream,
    RecordingStreamBuilder, RecordingStreamError, Rgba32, Scalars, SeriesLines, SeriesPoints, StateChange,
    StateConfiguration, TextLog, TimeColumn,
};

use crate::pipeline::{MethodResult, RunResult, SegmentationResult, TraversalView};
use crate::types::{GreyImage, Match, Matrix};

/// Largest width or height of a matrix image; larger matrices are block-averaged down.
pub const MAX_MATRIX_SIDE: usize = 2048;
/// Number of attributes named per HMM state.
pub const TOP_ATTRIBUTES: usize = 3;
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
    pub reference: TraversalView<'a>,
    pub query: TraversalView<'a>,
    pub run: &'a RunResult,
    /// Names of the attribute dimensions, used to name the HMM states by their top attributes.
    pub attribute_labels: Option<&'a [String]>,
    /// Deterministic recording id derived from the inputs (no randomness or wall clock).
    pub recording_id: &'a str,
}

/// Why an `.rrd` could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RrdError {
    /// The input slices disagree with each other (a bug upstream).
    #[error("inconsistent input for the Rerun recording: {0}")]
    Input(String),
    /// The recording (file sink) could not be created.
    #[error("cannot create the Rerun recording {}: {source}", path.display())]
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
    #[error("cannot write the Rerun recording {}: {source}", path.display())]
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

    let w = Writer { rec: &rec };
    w.statics(input, names.as_deref())?;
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

/// Names every state by its [`TOP_ATTRIBUTES`] largest finite mean attributes (ties broken by
/// attribute index). Without labels, the states are just numbered.
fn state_names(seg: &SegmentationResult, labels: Option<&[String]>) -> Vec<StateName> {
    let d = seg.n_attributes;
    (0..seg.n_states)
        .map(|s| {
            let Some(labels) = labels else {
                return StateName { short: format!("S{s}"), long: format!("state {s}") };
            };
            let row = seg.means.get(s * d..(s + 1) * d).unwrap_or(&[]);
            let mut order: Vec<(usize, f64)> = row.iter().copied().enumerate().filter(|(_, v)| v.is_finite()).collect();
            order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            order.truncate(TOP_ATTRIBUTES);
            let label = |i: usize| labels.get(i).cloned().unwrap_or_else(|| format!("attribute {i}"));
            let short: Vec<String> = order.iter().map(|&(i, _)| label(i)).collect();
            let long: Vec<String> = order.iter().map(|&(i, v)| format!("{} {}", label(i), round3(v))).collect();
            StateName {
                short: if short.is_empty() { format!("S{s}") } else { format!("S{s}: {}", short.join(", ")) },
                long: if long.is_empty() { format!("state {s}") } else { format!("state {s}: {}", long.join(", ")) },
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

/// Block-average `m` (finite values only; blocks without any become NaN) so that neither side
/// exceeds `max_side`, then scale finite values linearly to 0..=255 (non-finite -> 0; a constant
/// matrix -> 0). Row = query, column = reference.
fn matrix_image(m: &Matrix, max_side: usize) -> MatrixImage {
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
    let (lo, hi) = values
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let range = f64::from(hi) - f64::from(lo);
    let pixels = values
        .iter()
        .map(|&v| {
            if v.is_finite() && range > 0.0 {
                ((f64::from(v) - f64::from(lo)) / range * 255.0).round().clamp(0.0, 255.0) as u8
            } else {
                0
            }
        })
        .collect();
    MatrixImage { width, height, pixels, step_ref, step_query }
}

fn grey_image(img: &GreyImage) -> Image {
    Image::from_elements(&img.pixels, [dim_u32(img.width), dim_u32(img.height)], ColorModel::L)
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

fn blueprint(input: &RrdInput) -> Blueprint {
    let methods = &input.run.methods;
    let mut images: Vec<ContainerLike> = vec![Spatial2DView::new("query").with_origin("query/image").into()];
    for m in methods {
        images.push(
            Spatial2DView::new(format!("{} match", m.method.name()))
                .with_origin(method_path(m, "reference_image"))
                .into(),
        );
    }
    images.push(Spatial2DView::new("reference").with_origin("reference/image").into());

    let mut matrices: Vec<ContainerLike> =
        vec![Spatial2DView::new("difference matrix").with_origin("matrix/difference").into()];
    for m in methods {
        matrices.push(Spatial2DView::new(format!("{} enhanced", m.method.name())).with_origin(enhanced_path(m)).into());
    }

    let series = |leaf: &str| -> Vec<String> { methods.iter().map(|m| format!("/{}", method_path(m, leaf))).collect() };
    let plots: Vec<ContainerLike> = vec![
        TimeSeriesView::new("score (uniqueness ratio)").with_contents(series("score")).into(),
        TimeSeriesView::new("matched reference index").with_contents(series("reference_index")).into(),
        TimeSeriesView::new("accepted").with_contents(series("accepted")).into(),
    ];

    let mut rows: Vec<ContainerLike> =
        vec![Horizontal::new(images).into(), Horizontal::new(matrices).into(), Horizontal::new(plots).into()];
    let mut shares = vec![3.0, 3.0, 2.0];
    if input.run.segmentation.is_some() {
        rows.push(
            Horizontal::new([
                StateTimelineView::new("segments").with_origin("reference/segment").into(),
                TextLogView::new("segment names").with_origin("reference/segment_name").into(),
            ])
            .with_column_shares([3.0, 1.0])
            .into(),
        );
        shares.push(1.5);
    }
    Blueprint::new(Vertical::new(rows).with_row_shares(shares))
        .with_auto_views(false)
        .with_time_panel(TimePanel::new().with_timeline(QUERY_FRAME))
}

struct Writer<'r> {
    rec: &'r RecordingStream,
}

impl Writer<'_> {
    fn log(&self, entity: &str, data: &impl rerun::AsComponents) -> Result<(), RrdError> {
        self.rec.log(entity, data).map_err(|e| log_err(entity, e))
    }

    fn log_static(&self, entity: &str, data: &impl rerun::AsComponents) -> Result<(), RrdError> {
        self.rec.log_static(entity, data).map_err(|e| log_err(entity, e))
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
            self.log_static("matrix", &AnnotationContext::new(classes))?;
            self.log_static(
                "reference/segment",
                &StateConfiguration::new()
                    .with_values((0..seg.n_states).map(|s| s.to_string()))
                    .with_labels(names.iter().map(|n| n.short.clone()))
                    .with_colors((0..seg.n_states).map(label_color)),
            )?;
        }

        self.matrix("matrix/difference", &run.difference, segmentation, None)?;
        for m in &run.methods {
            self.matrix(&enhanced_path(m), &m.enhanced, segmentation, Some(m))?;
        }

        for (i, m) in run.methods.iter().enumerate() {
            let name = m.method.name();
            let color = method_color(i);
            self.log_static(&method_path(m, "score"), &SeriesLines::new().with_names([name]).with_colors([color]))?;
            self.log_static(
                &method_path(m, "accepted"),
                &SeriesLines::new()
                    .with_names([name])
                    .with_colors([color])
                    .with_interpolation_mode(InterpolationMode::StepAfter),
            )?;
            self.log_static(
                &method_path(m, "reference_index"),
                &SeriesPoints::new().with_names([name]).with_colors([color]).with_marker_sizes([2.0]),
            )?;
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
        let img = matrix_image(m, MAX_MATRIX_SIDE);
        self.log_static(
            entity,
            &Image::from_elements(&img.pixels, [dim_u32(img.width), dim_u32(img.height)], ColorModel::L),
        )?;
        let height = img.height as f32;
        if let Some(seg) = seg.filter(|s| !s.segments.is_empty()) {
            let strips = seg.segments.iter().map(|s| {
                let x = s.start as f32 / img.step_ref as f32;
                [[x, 0.0], [x, height]]
            });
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
                let positions = valid.iter().map(|&(x, r)| {
                    [(r as f32 + 0.5) / img.step_ref as f32, (x.query_index as f32 + 0.5) / img.step_query as f32]
                });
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

    fn reference(&self, input: &RrdInput, names: Option<&[StateName]>) -> Result<(), RrdError> {
        let t = &input.reference;
        let segments = input.run.segmentation.as_ref().map_or(&[][..], |s| &s.segments[..]);
        let mut next_segment = segments.iter().peekable();
        for (r, &time) in t.log_times.iter().enumerate() {
            self.rec.set_time_sequence(REFERENCE_FRAME, seq(r));
            self.rec.set_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, nanos(time));
            if let Some(img) = t.images.get(r) {
                self.log("reference/image", &grey_image(img))?;
            }
            // Segments are in traversal order; log every one that starts here.
            while let Some(s) = next_segment.next_if(|s| s.start <= r) {
                self.log("reference/segment", &StateChange::single(s.label.to_string()))?;
                let state =
                    names.and_then(|n| n.get(s.label)).map_or_else(|| format!("state {}", s.label), |n| n.long.clone());
                self.log(
                    "reference/segment_name",
                    &TextLog::new(format!(
                        "segment {} (reference frames {}..={}, {} frames): {state}",
                        s.id,
                        s.start,
                        s.end,
                        s.len()
                    ))
                    .with_color(label_color(s.label)),
                )?;
            }
        }
        Ok(())
    }

    fn query(&self, input: &RrdInput) -> Result<(), RrdError> {
        let (q_times, methods) = (input.query.log_times, &input.run.methods);
        let (ref_images, n_ref) = (input.reference.images, input.run.difference.n_ref);

        // Per method, the match of each query frame (validated: query_index < n_query).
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

        for (q, &time) in q_times.iter().enumerate() {
            self.rec.set_time_sequence(QUERY_FRAME, seq(q));
            self.rec.set_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, nanos(time));
            if let Some(img) = input.query.images.get(q) {
                self.log("query/image", &grey_image(img))?;
            }
            for (m, matches) in methods.iter().zip(&by_query) {
                let Some(x) = matches[q] else {
                    continue;
                };
                let entity = method_path(m, "reference_image");
                match x.reference_index.filter(|&r| r < n_ref).and_then(|r| ref_images.get(r)) {
                    Some(img) => self.log(&entity, &grey_image(img))?,
                    // Do not leave the previous match on screen.
                    None => self.log(&entity, &Clear::flat())?,
                }
            }
        }

        // Scalars as columns, one chunk per entity.
        for m in methods {
            let score: Vec<(usize, f64)> = m.matches.iter().filter_map(|x| Some((x.query_index, x.score?))).collect();
            self.scalar_columns(&method_path(m, "score"), q_times, &score)?;
            let accepted: Vec<(usize, f64)> =
                m.matches.iter().map(|x| (x.query_index, if x.accepted { 1.0 } else { 0.0 })).collect();
            self.scalar_columns(&method_path(m, "accepted"), q_times, &accepted)?;
            let index: Vec<(usize, f64)> =
                m.matches.iter().filter_map(|x| Some((x.query_index, x.reference_index? as f64))).collect();
            self.scalar_columns(&method_path(m, "reference_index"), q_times, &index)?;
        }
        Ok(())
    }

    /// `rows` = (query index, value); query indices were validated against `q_times`.
    fn scalar_columns(&self, entity: &str, q_times: &[u64], rows: &[(usize, f64)]) -> Result<(), RrdError> {
        if rows.is_empty() {
            return Ok(());
        }
        let frames = TimeColumn::new_sequence(QUERY_FRAME, rows.iter().map(|&(q, _)| seq(q)));
        let times =
            TimeColumn::new_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, rows.iter().map(|&(q, _)| nanos(q_times[q])));
        let columns = Scalars::new(rows.iter().map(|&(_, v)| v))
            .columns_of_unit_batches()
            .map_err(|e| RrdError::Serialize { entity: entity.to_owned(), source: Box::new(e) })?;
        self.rec.send_columns(entity, [frames, times], columns).map_err(|e| log_err(entity, e))
    }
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
        let img = matrix_image(&m, MAX_MATRIX_SIDE);
        assert_eq!((img.width, img.height, img.step_ref, img.step_query), (3, 2, 1, 1));
        assert_eq!(img.pixels, vec![0, 51, 102, 153, 204, 255]);
    }

    #[test]
    fn non_finite_values_are_zero_and_ignored_in_the_range() {
        let m = matrix(4, 1, |r, _| [f32::NAN, 2.0, f32::INFINITY, 4.0][r]);
        let img = matrix_image(&m, MAX_MATRIX_SIDE);
        assert_eq!(img.pixels, vec![0, 0, 0, 255]);
        let constant = matrix(2, 2, |_, _| 7.0);
        assert_eq!(matrix_image(&constant, 8).pixels, vec![0; 4]);
    }

    #[test]
    fn large_matrix_is_block_averaged_over_finite_values() {
        // 5 reference x 3 query, max side 2 -> steps 3 and 2 -> 2 x 2 pixels.
        let m = matrix(5, 3, |r, q| if (r, q) == (0, 0) { f32::NAN } else { (r + 10 * q) as f32 });
        let img = matrix_image(&m, 2);
        assert_eq!((img.width, img.height, img.step_ref, img.step_query), (2, 2, 3, 2));
        // Block means: (1+2+10+11+12)/5 = 7.2, (3+4+13+14)/4 = 8.5, 21, 23.5.
        let expect = |v: f64| ((v - 7.2) / (23.5 - 7.2) * 255.0).round() as u8;
        assert_eq!(img.pixels, vec![expect(7.2), expect(8.5), expect(21.0), expect(23.5)]);
        let big = Matrix::zeros(MAX_MATRIX_SIDE * 2 + 1, 10);
        let img = matrix_image(&big, MAX_MATRIX_SIDE);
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
        };
        let labels: Vec<String> = ["road", "sky", "tree"].map(String::from).to_vec();
        let names = state_names(&seg, Some(&labels));
        assert_eq!(names[0].short, "S0: sky, attribute 3, road");
        assert_eq!(names[0].long, "state 0: sky 0.5, attribute 3 0.5, road 0.1");
        assert_eq!(names[1].short, "S1: road, attribute 3, tree");
        assert_eq!(state_names(&seg, None)[1].short, "S1");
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
