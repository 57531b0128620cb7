//! `semseq run`: the edges around the pipeline. Reads both recordings, runs the stages, writes
//! the outputs into a temporary directory next to OUT_DIR and renames it into place only when
//! everything is complete; inputs are never modified.
#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use crate::attributes::SourceKind;
use crate::error::{Error, Result};
use crate::evaluate::{evaluate, Evaluation, GroundTruth};
use crate::format::{run_keys, QUERY_SIDECAR, REFERENCE_SIDECAR, RRD_FILE};
use crate::input::ground_truth::{self, GroundTruthSource};
use crate::input::{read_traversal, ReadOptions, Traversal};
use crate::output::commit::{Input, Target};
use crate::output::sidecar::{self, ChunkCompression};
use crate::output::staging::file_name;
use crate::params::Params;
use crate::pipeline::{
    difference_timed, enhance_and_search, given_segmentation, run_streaming, segment_for, AttributeMatrix,
    PipelineResult, SegmentationResult, SegmentationSource,
};
use crate::setting::Setting;
use crate::timing::{peak_rss_bytes, StageTimes};
use crate::types::Method;

pub use crate::output::DEFAULT_RRD_MAX_SIDE;

/// A validated `semseq run` request.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The reference (database) recording.
    pub reference: PathBuf,
    /// The query recording.
    pub query: PathBuf,
    /// The output directory (created; replaced only with `force`).
    pub out: PathBuf,
    /// The methods run, in order (vanilla before semantic for both).
    pub methods: Vec<Method>,
    /// Every stage's parameters (checked by [`Params::validate`] when the run starts).
    pub params: Params,
    /// Image topic of the reference; `None`: its only image channel.
    pub reference_image_topic: Option<String>,
    /// Image topic of the query; `None`: its only image channel.
    pub query_image_topic: Option<String>,
    /// Attribute topic of the reference; `None`: the channel with schema `semseq.SceneAttributes`.
    pub attribute_topic: Option<String>,
    /// Where the reference's scene attributes come from (`--attributes`).
    pub attributes: SourceKind,
    /// `--attribute-transform`: how recorded (or a model's) raw responses become [0, 1].
    pub attribute_transform: Option<crate::model::Transform>,
    /// `--model-backend`: the engine of `--attributes model:M.onnx`.
    pub model_backend: crate::model::Backend,
    /// `--segments FILE`: a given segmentation of the reference instead of the HMM (CSV or
    /// MCAP, [`crate::segment::file::parse_segments`]); the semantic method then needs no
    /// attributes.
    pub segments: Option<PathBuf>,
    /// Ground truth to evaluate the matches against; `None`: no evaluation.
    pub ground_truth: Option<GroundTruthSource>,
    /// `--skip-bad-frames`: drop undecodable frames instead of failing.
    pub skip_bad_frames: bool,
    /// `--jpeg-scaled-decode`: JPEG frames decoded at reduced DCT scale.
    pub jpeg_scaled_decode: bool,
    /// `--max-frame-pixels`: the largest frame decoded (width x height).
    pub max_frame_pixels: u64,
    /// Write full copies of the inputs with the derived channels added, instead of sidecars.
    pub embed: bool,
    /// Write the Rerun recording (`semseq.rrd`).
    pub rrd: bool,
    /// Largest width or height of a matrix or image in the Rerun recording (`--rrd-max-side`).
    pub rrd_max_side: usize,
    /// Replace an OUT_DIR semseq wrote (only once the new one is complete).
    pub force: bool,
    /// Streaming mode (`--block-queries N`): D in blocks of N queries, never held whole; no
    /// .rrd is written.
    pub block_queries: Option<usize>,
    /// `--matrix-images`: also write D and the enhanced matrices whole, as one `32FC1`
    /// `foxglove.RawImage` each (the rows hold the same values); not with streaming.
    pub matrix_images: bool,
    /// `--compression`: how the output files' chunks are compressed. `None` is `auto`,
    /// resolved when the run starts: [`ChunkCompression::auto`] of `embed`.
    pub compression: Option<ChunkCompression>,
}

impl RunConfig {
    /// A request for `methods` with `params` and everything else as the library's plain
    /// default: topics found automatically, recorded attributes, no ground truth, no
    /// `--skip-bad-frames` or `--jpeg-scaled-decode`, sidecars only (no `--embed`, no `.rrd`),
    /// no `--force`, the whole matrix at once. Set fields with struct update syntax.
    pub fn new(reference: PathBuf, query: PathBuf, out: PathBuf, methods: Vec<Method>, params: Params) -> Self {
        RunConfig {
            reference,
            query,
            out,
            methods,
            params,
            reference_image_topic: None,
            query_image_topic: None,
            attribute_topic: None,
            attributes: SourceKind::Recorded,
            attribute_transform: None,
            model_backend: Default::default(),
            segments: None,
            ground_truth: None,
            skip_bad_frames: false,
            jpeg_scaled_decode: false,
            max_frame_pixels: crate::input::image_msg::DEFAULT_MAX_FRAME_PIXELS,
            embed: false,
            rrd: false,
            rrd_max_side: DEFAULT_RRD_MAX_SIDE,
            force: false,
            block_queries: None,
            matrix_images: false,
            compression: None,
        }
    }
}

/// What a run found, for the summary on stdout.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The output directory written.
    pub out: PathBuf,
    /// Reference frames kept.
    pub reference_frames: usize,
    /// Query frames kept.
    pub query_frames: usize,
    /// The reference's image topic.
    pub reference_topic: String,
    /// The query's image topic.
    pub query_topic: String,
    /// Frames dropped by `--skip-bad-frames`, per side.
    pub reference_skipped: usize,
    /// Query frames dropped by `skip_bad_frames`.
    pub query_skipped: usize,
    /// Everything the pipeline computed.
    pub result: PipelineResult,
    /// Precision and recall per method, when ground truth was given.
    pub evaluations: Vec<(Method, Evaluation)>,
    /// The files written, relative to `out`.
    pub files: Vec<String>,
    /// Wall time of each stage (logged at info level, `-v`).
    pub stages: StageTimes,
    /// Where the reference's attributes came from, when they were used: e.g. `model:tiny.onnx,
    /// D = 6` or `recorded /scene_attributes, D = 102`.
    pub attributes: Option<String>,
}

/// FNV-1a, for a recording id that depends on the inputs only.
fn fnv1a(parts: &[&[u8]]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for p in parts {
        for &b in *p {
            h ^= b as u64;
            h = h.wrapping_mul(0x100_0000_01b3);
        }
        h ^= 0xff;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

fn run_metadata(
    cfg: &RunConfig,
    reference: &Traversal,
    query: &Traversal,
    segmentation: Option<&SegmentationResult>,
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    put(run_keys::SEMSEQ_VERSION, env!("CARGO_PKG_VERSION").into());
    put("preset", cfg.params.preset.name().into());
    put(run_keys::METHODS, cfg.methods.iter().map(|m| m.name()).collect::<Vec<_>>().join(","));
    put(run_keys::PARAMETERS, serde_json::to_string(&cfg.params).expect("params serialise"));
    put("reference_file", file_name(&cfg.reference));
    put("query_file", file_name(&cfg.query));
    put("reference_image_topic", reference.image_topic.clone());
    put("query_image_topic", query.image_topic.clone());
    put(run_keys::REFERENCE_FRAMES, reference.log_times.len().to_string());
    put(run_keys::QUERY_FRAMES, query.log_times.len().to_string());
    put("effective_ds", crate::search::effective_ds(cfg.params.search.ds).to_string());
    if cfg.jpeg_scaled_decode {
        put("jpeg_scaled_decode", "true".into());
    }
    for (side, t) in [("reference", reference), ("query", query)] {
        if !t.skipped.is_empty() {
            // [[recorded index, log time ns], ...]: indices in the outputs count the kept frames.
            let list: Vec<(usize, u64)> = t.skipped.iter().map(|s| (s.index, s.log_time)).collect();
            put(&run_keys::skipped_frames(side), serde_json::to_string(&list).expect("numbers serialise"));
        }
    }
    put("attribute_source", cfg.attributes.name());
    if let Some(t) = cfg.attribute_transform {
        put("attribute_transform", t.name().into());
    }
    if let Some(a) = &reference.attributes {
        if cfg.attributes.needs_channel() {
            put("attribute_topic", a.topic.clone());
        }
        put("attribute_dims", a.dims.to_string());
        if let Some((name, sha)) = &a.model {
            put("attribute_model", name.clone());
            put("attribute_model_sha256", sha.clone());
        }
    }
    if let Some(b) = cfg.block_queries {
        put("block_queries", b.to_string());
    }
    if cfg.matrix_images {
        put("matrix_images", "true".into());
    }
    if let Some(s) = segmentation {
        put("segmentation", s.source.describe());
        put("segments", s.segments.len().to_string());
        if s.source == SegmentationSource::Hmm {
            put("hmm_states", s.n_states.to_string());
            put("min_segment", cfg.params.min_segment().to_string());
            put("merged_frames", s.merged_frames.to_string());
            if !s.model_selection.is_empty() {
                // N:held-out log-likelihood:BIC:runs before merging, per N tried.
                let rows: Vec<String> = s
                    .model_selection
                    .iter()
                    .map(|c| format!("{}:{:.3}:{:.3}:{}", c.n_states, c.heldout.unwrap_or(f64::NAN), c.bic, c.runs))
                    .collect();
                put("hmm_state_criterion", crate::segment::select::DEFAULT_CRITERION.name());
                put("hmm_state_selection", rows.join(","));
            }
            put("hmm_log_likelihood", format!("{:.6}", s.log_likelihood));
        }
    }
    m
}

/// The reference segmentation `cfg` asks for, `None` without the semantic method: the
/// `--segments` file (checked against the kept reference frames), else the HMM on the
/// reference attributes. Its time is added to `times.hmm`.
pub fn reference_segmentation(
    cfg: &RunConfig,
    reference: &Traversal,
    times: &mut StageTimes,
) -> Result<Option<SegmentationResult>> {
    if !cfg.methods.contains(&Method::Semantic) {
        return Ok(None);
    }
    let s = if let Some(path) = &cfg.segments {
        crate::input::check_regular_file(path)?;
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.clone(), source })?;
        let n = reference.log_times.len();
        let segs = crate::segment::file::parse_segments(&bytes, n)
            .map_err(|source| Error::SegmentsFile { path: path.clone(), source })?;
        log::info!("segmentation from {}: {} segments", crate::display::display_path(path), segs.len());
        Some(given_segmentation(segs, SegmentationSource::File(file_name(path))))
    } else {
        let attributes = reference.attributes.as_ref().map(|a| AttributeMatrix { values: &a.values, dims: a.dims });
        segment_for(&cfg.methods, attributes, &cfg.params, times)?
    };
    if let Some(s) = &s {
        warn_one_frame_segments(s, cfg.params.enhance.zero_variance);
    }
    Ok(s)
}

/// A one-frame segment has no variance (paper Eq. 11 over one row): say what its enhanced row
/// becomes, so that a NaN row never goes unnoticed.
fn warn_one_frame_segments(s: &SegmentationResult, zero: crate::params::ZeroVariance) {
    let single: Vec<usize> = s.segments.iter().filter(|g| g.len() == 1).map(|g| g.start).collect();
    if single.is_empty() {
        return;
    }
    let what = match zero {
        crate::params::ZeroVariance::Zero => "0 (before the global shift) in every query column (--zero-variance zero)",
        crate::params::ZeroVariance::Nan => {
            "NaN in every query column (--zero-variance nan): trajectories through it are skipped"
        }
    };
    log::warn!(
        "{} one-frame segment(s), at reference frame(s) {:?}: no variance, so the semantic enhanced row is {what}",
        single.len(),
        &single[..single.len().min(10)]
    );
}

/// Read (decode and preprocess) the reference and the query as `cfg` asks.
pub fn read_inputs(cfg: &RunConfig) -> Result<(Traversal, Traversal)> {
    // With --segments the semantic method needs no attributes.
    let semantic = cfg.methods.contains(&Method::Semantic) && cfg.segments.is_none();
    let methods_name = cfg.methods.iter().map(|m| m.name()).collect::<Vec<_>>().join(",");
    let ref_opts = ReadOptions {
        image_topic: cfg.reference_image_topic.clone(),
        image_topic_setting: Setting::ReferenceImageTopic,
        attribute_topic: cfg.attribute_topic.clone(),
        need_attributes: semantic && cfg.attributes.needs_channel(),
        attribute_transform: cfg.attribute_transform.unwrap_or_default(),
        method_name: methods_name,
        every: cfg.params.every,
        skip_bad_frames: cfg.skip_bad_frames,
        jpeg_scaled_decode: cfg.jpeg_scaled_decode,
        max_frame_pixels: cfg.max_frame_pixels,
    };
    let query_opts = ReadOptions {
        image_topic: cfg.query_image_topic.clone(),
        image_topic_setting: Setting::QueryImageTopic,
        attribute_topic: None,
        need_attributes: false,
        attribute_transform: Default::default(),
        method_name: String::new(),
        every: cfg.params.every,
        skip_bad_frames: cfg.skip_bad_frames,
        jpeg_scaled_decode: cfg.jpeg_scaled_decode,
        max_frame_pixels: cfg.max_frame_pixels,
    };
    log::info!("reading {}", crate::display::display_path(&cfg.reference));
    let mut reference = read_traversal(&cfg.reference, &ref_opts, &cfg.params.preprocess)?;
    if semantic && !cfg.attributes.needs_channel() {
        let source =
            cfg.attributes.source(cfg.attribute_topic.as_deref(), cfg.attribute_transform, &cfg.model_backend)?;
        let clock = std::time::Instant::now();
        reference.attributes = Some(source.compute(&reference)?);
        log::info!("attributes from {}: {:.2?}", source.name(), clock.elapsed());
    }
    log::info!("reading {}", crate::display::display_path(&cfg.query));
    let query = read_traversal(&cfg.query, &query_opts, &cfg.params.preprocess)?;
    // A sequence of ds frames must fit in both traversals (OpenSeqSLAM's search has no
    // trajectory otherwise: every match would be undefined).
    let ds = crate::search::effective_ds(cfg.params.search.ds);
    for t in [&reference, &query] {
        if t.log_times.len() < ds {
            return Err(Error::TooFewFrames { path: t.path.clone(), frames: t.log_times.len(), ds });
        }
    }
    Ok((reference, query))
}

impl RunConfig {
    /// The files this run reads, which its outputs may never replace or remove.
    pub fn inputs(&self) -> Vec<Input> {
        let mut v = vec![Input::new(Setting::Reference, &self.reference), Input::new(Setting::Query, &self.query)];
        if let Some(p) = &self.segments {
            v.push(Input::new(Setting::Segments, p));
        }
        if let Some(GroundTruthSource::File(p)) = &self.ground_truth {
            v.push(Input::new(Setting::GroundTruth, p));
        }
        match &self.attributes {
            SourceKind::File(p) => v.push(Input::new(Setting::Attributes, p)),
            SourceKind::Model(p) => {
                v.push(Input::new(Setting::AttributeModel, p));
                v.push(Input::manifest(Setting::AttributeModel, &p.with_extension("json")));
            }
            SourceKind::Recorded | SourceKind::ImageStatistics => {}
        }
        v
    }
}

/// Run everything. Fails before any heavy work when OUT_DIR exists without `force`, or may not
/// be replaced with it (see [`crate::output::commit`]).
pub fn execute(cfg: &RunConfig) -> Result<RunReport> {
    cfg.params.validate()?;
    if cfg.methods.is_empty() {
        return Err(Error::InvalidParameter("no method selected".into()));
    }
    if cfg.block_queries.is_some() && cfg.rrd {
        return Err(Error::InvalidSetting(crate::msg![
            Setting::BlockQueries,
            " (streaming) holds no whole matrix and writes no .rrd: add ",
            Setting::NoRrd
        ]));
    }
    if cfg.block_queries.is_some() && cfg.matrix_images {
        return Err(Error::InvalidSetting(crate::msg![
            Setting::BlockQueries,
            " (streaming) holds no whole matrix, so it cannot write ",
            Setting::MatrixImages,
            "; the rows carry the same values"
        ]));
    }
    // OUT_DIR checked and the staging directory made first: an OUT_DIR that may not or cannot be
    // written fails before the heavy work.
    let mut created = CreatedParents::create(&cfg.out)?;
    let target = Target::prepare_dir(&cfg.out, Setting::OutDir, "run", cfg.force, cfg.inputs())?;
    let staging = target.staging().to_path_buf();
    // A ground-truth file is read (its syntax checked) before the heavy work; its indices are
    // checked against the frame counts once they are known, before anything is sized by them.
    let early_truth = match &cfg.ground_truth {
        Some(src @ GroundTruthSource::File(_)) => ground_truth::rows(src, &cfg.query)?,
        _ => None,
    };
    let compression = cfg.compression.unwrap_or(ChunkCompression::auto(cfg.embed));
    let (reference, query) = read_inputs(cfg)?;
    let recorded = |t: &Traversal| t.log_times.len() + t.skipped.len();
    let (n_query, n_reference) = (recorded(&query), recorded(&reference));
    let truth = match (&cfg.ground_truth, early_truth) {
        (_, Some(rows)) => Some(rows.within(n_query, Some(n_reference))?),
        // No --ground-truth: the channel `semseq import --ground-truth` carried into the query.
        (None, None) => match ground_truth::query_channel(&cfg.query)? {
            Some(rows) => Some(rows.within(n_query, Some(n_reference))?),
            None => None,
        },
        (Some(src), None) => Some(ground_truth::load(src, &cfg.query, n_query, n_reference)?),
    };
    // Ground truth indexes the recorded frames; the pipeline sees the kept ones.
    let truth = truth.map(|t| t.remap(&query.recorded_index, &reference.recorded_index));
    log::info!(
        "matching {} query frames against {} reference frames",
        query.log_times.len(),
        reference.log_times.len()
    );
    let mut stages = StageTimes {
        decode: reference.decode_time + query.decode_time,
        preprocess: reference.preprocess_time + query.preprocess_time,
        ..StageTimes::default()
    };
    // Write into the staging directory, then move it into place.
    let embed = |p: &Path| if cfg.embed { Some(p.to_path_buf()) } else { None };
    let (result, meta) = match cfg.block_queries {
        None => {
            let difference = difference_timed(&reference.normalised, &query.normalised, &cfg.params, &mut stages);
            let segmentation = reference_segmentation(cfg, &reference, &mut stages)?;
            let result = enhance_and_search(difference, segmentation, &cfg.methods, &cfg.params, &mut stages);
            let write_clock = std::time::Instant::now();
            let meta = run_metadata(cfg, &reference, &query, result.segmentation.as_ref());
            sidecar::write_query(
                &staging.join(QUERY_SIDECAR),
                embed(&cfg.query).as_deref(),
                &query.log_times,
                &reference.log_times,
                &result,
                sidecar::QueryOptions { matrix_images: cfg.matrix_images, compression },
                &meta,
            )?;
            stages.write += write_clock.elapsed();
            (result, meta)
        }
        Some(block) => {
            let segmentation = reference_segmentation(cfg, &reference, &mut stages)?;
            let meta = run_metadata(cfg, &reference, &query, segmentation.as_ref());
            let clock = std::time::Instant::now();
            let mut w = sidecar::QueryWriter::start(
                &staging.join(QUERY_SIDECAR),
                embed(&cfg.query).as_deref(),
                &cfg.methods,
                false,
                compression,
                &meta,
            )?;
            stages.write += clock.elapsed();
            let result = run_streaming(
                &reference.normalised,
                &query.normalised,
                segmentation,
                &cfg.methods,
                &cfg.params,
                block,
                &mut stages,
                |rows| {
                    use rayon::prelude::*;
                    let msgs: Vec<_> = rows
                        .queries
                        .clone()
                        .into_par_iter()
                        .map(|q| {
                            let matches: Vec<_> = rows.matches.iter().map(|m| &m[q - rows.queries.start]).collect();
                            let enhanced: Vec<&[f32]> =
                                (0..rows.enhanced.len()).map(|k| rows.enhanced_row(k, q)).collect();
                            sidecar::query_messages(
                                q,
                                query.log_times[q],
                                &reference.log_times,
                                &matches,
                                rows.difference_row(q),
                                &enhanced,
                            )
                        })
                        .collect();
                    msgs.iter().try_for_each(|m| w.query(m))
                },
            )?;
            let clock = std::time::Instant::now();
            w.finish()?;
            stages.write += clock.elapsed();
            (result, meta)
        }
    };
    let clock = std::time::Instant::now();
    sidecar::write_reference(
        &staging.join(REFERENCE_SIDECAR),
        embed(&cfg.reference).as_deref(),
        &reference.log_times,
        result.segmentation.as_ref(),
        compression,
        &meta,
    )?;
    stages.write += clock.elapsed();
    let evaluations = match &truth {
        None => Vec::new(),
        Some(t) => result
            .methods
            .iter()
            .map(|r| (r.method, evaluate(&r.matches, t, cfg.params.tolerance, cfg.params.search.threshold)))
            .collect(),
    };
    let mut files = vec![REFERENCE_SIDECAR.to_string(), QUERY_SIDECAR.to_string()];
    log::info!("MCAP outputs written: {:.2?}", stages.write);
    if cfg.rrd {
        let clock = std::time::Instant::now();
        let truth = truth.as_ref();
        write_rrd(cfg, &staging.join(RRD_FILE), &reference, &query, &result, truth, &evaluations)?;
        log::info!("Rerun recording written: {:.2?}", clock.elapsed());
        files.push(RRD_FILE.into());
    }
    log::info!("stages: {stages}");
    if let Some(rss) = peak_rss_bytes() {
        log::info!("peak RSS: {:.1} MB", rss as f64 / 1e6);
    }
    // The commit refuses to replace anything it was not allowed to at the start (src/output/commit.rs).
    target.commit(&files)?;
    created.keep();
    let attributes = reference.attributes.as_ref().filter(|_| result.segmentation.is_some()).map(|a| {
        let source = match &cfg.attributes {
            SourceKind::Recorded => format!("recorded {}", a.topic),
            other => other.name(),
        };
        format!("{source}, D = {}", a.dims)
    });
    Ok(RunReport {
        out: cfg.out.clone(),
        reference_frames: reference.log_times.len(),
        query_frames: query.log_times.len(),
        reference_topic: reference.image_topic,
        query_topic: query.image_topic,
        reference_skipped: reference.skipped.len(),
        query_skipped: query.skipped.len(),
        result,
        evaluations,
        files,
        stages,
        attributes,
    })
}

/// The directories above OUT_DIR that a run created; removed again (if still empty) when the
/// run fails, so that a failed run leaves nothing behind.
struct CreatedParents {
    top: Option<PathBuf>,
}

impl CreatedParents {
    fn create(out: &Path) -> Result<Self> {
        let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) else {
            return Ok(CreatedParents { top: None });
        };
        let top = parent.ancestors().take_while(|a| !a.as_os_str().is_empty() && !a.exists()).last();
        let top = top.map(Path::to_path_buf);
        std::fs::create_dir_all(parent).map_err(|source| Error::Write { path: parent.to_path_buf(), source })?;
        Ok(CreatedParents { top })
    }

    fn keep(&mut self) {
        self.top = None;
    }
}

impl Drop for CreatedParents {
    fn drop(&mut self) {
        if let Some(top) = &self.top {
            // Only empty directories: remove_dir refuses anything else.
            let mut dirs: Vec<PathBuf> = Vec::new();
            let mut stack = vec![top.clone()];
            while let Some(d) = stack.pop() {
                if let Ok(rd) = std::fs::read_dir(&d) {
                    stack.extend(rd.flatten().map(|e| e.path()).filter(|p| p.is_dir()));
                }
                dirs.push(d);
            }
            for d in dirs.iter().rev() {
                let _ = std::fs::remove_dir(d);
            }
        }
    }
}

/// The run's evaluation: ground truth and one evaluation per method.
type Truth<'a> = Option<&'a GroundTruth>;

#[cfg(feature = "rerun")]
fn write_rrd(
    cfg: &RunConfig,
    path: &Path,
    reference: &Traversal,
    query: &Traversal,
    result: &PipelineResult,
    truth: Truth,
    evaluations: &[(Method, Evaluation)],
) -> Result<()> {
    use crate::output::rrd;
    use crate::pipeline::TraversalView;
    let params = serde_json::to_string(&cfg.params).expect("params serialise");
    let id = fnv1a(&[file_name(&cfg.reference).as_bytes(), file_name(&cfg.query).as_bytes(), params.as_bytes()]);
    let recording_id = format!("semseq-{id:016x}");
    let input = rrd::RrdInput {
        reference: TraversalView { log_times: &reference.log_times, images: &reference.images },
        query: TraversalView { log_times: &query.log_times, images: &query.images },
        run: result,
        attribute_labels: reference.attributes.as_ref().and_then(|a| a.labels.as_deref()),
        attributes: reference.attributes.as_ref().map(|a| AttributeMatrix { values: &a.values, dims: a.dims }),
        attribute_origin: reference.attributes.as_ref().map(|a| rrd::AttributeOrigin {
            source: &cfg.attributes,
            topic: &a.topic,
            model: a.model.as_ref().map(|(name, sha)| (name.as_str(), sha.as_str())),
        }),
        window: cfg.params.enhance.window,
        ground_truth: truth,
        evaluations,
        max_side: cfg.rrd_max_side,
        recording_id: &recording_id,
    };
    rrd::write_rrd(path, &input).map_err(|e| Error::Rerun { path: path.to_path_buf(), reason: e.to_string() })
}

#[cfg(not(feature = "rerun"))]
fn write_rrd(
    _: &RunConfig,
    path: &Path,
    _: &Traversal,
    _: &Traversal,
    _: &PipelineResult,
    _: Truth,
    _: &[(Method, Evaluation)],
) -> Result<()> {
    let _ = fnv1a;
    Err(Error::Rerun {
        path: path.to_path_buf(),
        reason: "this semseq was built without the `rerun` feature; pass --no-rrd".into(),
    })
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let skipped = |n: usize| if n > 0 { format!("; {n} bad frames skipped") } else { String::new() };
        writeln!(
            f,
            "reference: {} frames ({}){}",
            self.reference_frames,
            self.reference_topic,
            skipped(self.reference_skipped)
        )?;
        writeln!(f, "query:     {} frames ({}){}", self.query_frames, self.query_topic, skipped(self.query_skipped))?;
        if let Some(a) = &self.attributes {
            writeln!(f, "attributes: {}", crate::display::display_name(a))?;
        }
        if let Some(s) = self.result.segmentation.as_ref().filter(|s| s.source != SegmentationSource::Hmm) {
            writeln!(
                f,
                "segments:  {} (given: {})",
                s.segments.len(),
                crate::display::display_name(&s.source.describe())
            )?;
        } else if let Some(s) = &self.result.segmentation {
            writeln!(
                f,
                "segments:  {} (HMM, {} states, log-likelihood {:.1}{}{})",
                s.segments.len(),
                s.n_states,
                s.log_likelihood,
                match s.model_selection.last() {
                    Some(c) => format!(", chosen by held-out likelihood over N = 1..={}", c.n_states),
                    None => String::new(),
                },
                if s.merged_frames > 0 {
                    format!("; {} frames of short runs merged", s.merged_frames)
                } else {
                    String::new()
                }
            )?;
            for seg in &s.segments {
                writeln!(
                    f,
                    "  segment {:>3}  label {}  frames {:>5}..={:<5} ({} frames)",
                    seg.id,
                    seg.label,
                    seg.start,
                    seg.end,
                    seg.len()
                )?;
            }
        }
        for r in &self.result.methods {
            let defined = r.matches.iter().filter(|m| m.score.is_some()).count();
            let accepted = r.matches.iter().filter(|m| m.accepted).count();
            writeln!(
                f,
                "{:<9} {accepted} of {} queries accepted ({defined} with a defined match)",
                format!("{}:", r.method.name()),
                r.matches.len()
            )?;
        }
        for (m, e) in &self.evaluations {
            writeln!(
                f,
                "{:<9} precision {:.3}  recall {:.3}  F1 {:.3} at threshold {}  |  max F1 {:.3}{}  (tolerance +-{}, recall over {} queries with ground truth)  |  lab recall {:.3}, max F1 {:.3}",
                format!("{}:", m.name()),
                e.precision,
                e.recall,
                e.f1,
                e.threshold,
                e.max_f1,
                e.max_f1_threshold.map_or(String::new(), |t| format!(" at {t:.4}")),
                e.tolerance,
                e.queries_with_truth,
                e.recall_lab,
                e.max_f1_lab
            )?;
        }
        write!(f, "wrote {}: {}", crate::display::display_path(&self.out), self.files.join(", "))
    }
}
