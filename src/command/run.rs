//! `semseq run`: the edges around the pipeline. Reads both recordings, runs the stages, writes
//! the outputs into a temporary directory next to OUT_DIR and renames it into place only when
//! everything is complete; inputs are never modified.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use super::request::{read_inputs, reference_segmentation};
pub use super::request::{RunConfig, DEFAULT_RRD_MAX_SIDE};
use crate::attributes::SourceKind;
use crate::display::file_name;
use crate::error::{Error, Result};
use crate::evaluate::{evaluate, recall_at_k, Evaluation, GroundTruth, RECALL_KS};
use crate::format::{run_keys, QUERY_SIDECAR, REFERENCE_SIDECAR, RRD_FILE};
use crate::input::ground_truth;
use crate::input::traversal::ImageMessages;
use crate::input::{InputSpec, Traversal};
use crate::output::commit::Target;
use crate::output::rows::RowShape;
use crate::output::sidecar::{self, ChunkCompression};
use crate::output::thumbnail::{FrameSource, Thumbnails};
use crate::params::Params;
use crate::pipeline::{
    difference_of, enhance_and_search, run_streaming, DifferenceInputs, PipelineResult, SegmentationResult,
    SegmentationSource, StreamRows,
};
use crate::timing::{peak_rss_bytes, StageTimes};
use crate::types::{Match, Method};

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
    /// Reference frames skipped: (dropped by `--skip-bad-frames`, video frames before the
    /// stream's first keyframe).
    pub reference_skipped: (usize, usize),
    /// Query frames skipped, as `reference_skipped`.
    pub query_skipped: (usize, usize),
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
    /// What D was computed from, with descriptors (`--descriptor`).
    pub difference_source: Option<String>,
    /// `--query-shard K/N`: (K, N, the shard's queries); the result then holds no matches (they
    /// are final only once `semseq merge` has every part).
    pub shard: Option<(usize, usize, std::ops::Range<usize>)>,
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

/// `reference_files` / `query_files` (a JSON list of file names, with several files) and
/// `reference_range` / `query_range` (the window as given): only when set, so that runs on one
/// recording keep their metadata (and the goldens) as before.
fn input_entries(cfg: &RunConfig) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (side, spec) in [("reference", &cfg.reference), ("query", &cfg.query)] {
        if spec.paths.len() > 1 {
            let names: Vec<String> = spec.paths.iter().map(|p| file_name(p)).collect();
            out.push((format!("{side}_files"), serde_json::to_string(&names).expect("names serialise")));
        }
        if let Some(w) = &spec.window {
            out.push((format!("{side}_range"), w.text.clone()));
        }
    }
    out
}

/// A position ground truth's kind, radius and topic (`--ground-truth gps:` / `pose:`), recorded
/// only when used, so that runs with other ground truth keep their metadata byte for byte.
fn position_truth_metadata(cfg: &RunConfig, mut m: BTreeMap<String, String>) -> BTreeMap<String, String> {
    if let Some(crate::input::ground_truth::GroundTruthSource::Positions { kind, radius }) = &cfg.ground_truth {
        m.insert("ground_truth_positions".into(), kind.name().into());
        m.insert("ground_truth_radius_m".into(), radius.metres().to_string());
        if let Some(t) = &cfg.position_topic {
            m.insert("position_topic".into(), t.clone());
        }
    }
    m
}

fn run_metadata(
    cfg: &RunConfig,
    plan: &RunPlan,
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
    put("reference_file", file_name(cfg.reference.first()));
    put("query_file", file_name(cfg.query.first()));
    put("reference_image_topic", reference.image_topic.clone());
    put("query_image_topic", query.image_topic.clone());
    put(run_keys::REFERENCE_FRAMES, reference.log_times.len().to_string());
    put(run_keys::QUERY_FRAMES, query.log_times.len().to_string());
    put("effective_ds", crate::search::effective_ds(cfg.params.search.ds).to_string());
    // Recorded only where it applied: a source crop decodes at full scale.
    if cfg.jpeg_scaled_decode && (reference.source_crop.is_none() || query.source_crop.is_none()) {
        put("jpeg_scaled_decode", "true".into());
    }
    for (side, t) in [("reference", reference), ("query", query)] {
        if let Some([x0, y0, x1, y1]) = t.source_crop {
            put(&format!("{side}_source_crop"), format!("{x0},{y0},{x1},{y1}"));
        }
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
    if let (Some(d), Some(r), Some(q)) = (&cfg.descriptors, &reference.descriptors, &query.descriptors) {
        put("descriptor_distance", d.distance.name().into());
        put("descriptor_dims", r.dims.to_string());
        for (side, x) in [("reference", r), ("query", q)] {
            put(&format!("{side}_descriptor_source"), x.source.clone());
            if let Some((name, sha)) = &x.model {
                put(&format!("{side}_descriptor_model"), name.clone());
                put(&format!("{side}_descriptor_model_sha256"), sha.clone());
            }
        }
    }
    m.extend(output_options(cfg, plan));
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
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
    m.into_iter().chain(input_entries(cfg)).collect()
}

/// The metadata of the options that shape the outputs but not the matches, each only when given
/// (a run without them keeps the metadata it always had).
fn output_options(cfg: &RunConfig, plan: &RunPlan) -> Vec<(String, String)> {
    let mut v = Vec::new();
    // As asked (a shard streams whatever it was asked, and records what the one-process run
    // of the same request would).
    if let Some(b) = cfg.block_queries {
        v.push(("block_queries".to_string(), b.to_string()));
    }
    if plan.auto_streaming {
        v.push(("block_queries".to_string(), super::request::AUTO_BLOCK_QUERIES.to_string()));
        v.push(("streaming".to_string(), "memory-budget".to_string()));
    }
    v.extend(plan.rows.metadata());
    if cfg.matrix_images {
        v.push(("matrix_images".to_string(), "true".to_string()));
    }
    if let Some(t) = &cfg.matched_images {
        v.push(("matched_images".to_string(), t.describe()));
    }
    v
}

/// Run everything. Fails before any heavy work when OUT_DIR exists without `force`, or may not
/// be replaced with it (see [`crate::output::commit`]).
pub fn execute(cfg: &RunConfig) -> Result<RunReport> {
    cfg.validate()?;
    // OUT_DIR checked and the staging directory made first: an OUT_DIR that may not or cannot be
    // written fails before the heavy work.
    let mut created = CreatedParents::create(&cfg.out)?;
    let target = Target::prepare_dir(&cfg.out, crate::setting::Setting::OutDir, "run", cfg.force, cfg.inputs())?;
    // A ground-truth file is read (its syntax checked) before the heavy work; its indices are
    // checked against the frame counts once they are known, before anything is sized by them.
    let early_truth = ground_truth::read_early(cfg.ground_truth.as_ref())?;
    let (reference, query) = read_inputs(cfg)?;
    let truth = ground_truth::resolve(
        cfg.ground_truth.as_ref(),
        early_truth,
        cfg.position_topic.as_deref(),
        &query,
        &reference,
    )?;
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
    let plan = RunPlan::new(cfg, reference.log_times.len(), query.log_times.len())?;
    let sides = Sides { cfg, plan: &plan, reference: &reference, query: &query, staging: target.staging() };
    if cfg.segment_only {
        let result = sides.write_segmentation_only(&mut stages)?;
        let files = vec![
            REFERENCE_SIDECAR.to_string(),
            crate::output::part::SEGMENTATION_FILE.to_string(),
            crate::output::part::SEGMENTATION_HEADER.to_string(),
        ];
        target.commit(&files)?;
        created.keep();
        return Ok(RunReport::new(cfg, reference, query, result, Vec::new(), files, stages));
    }
    if let Some((k, count)) = cfg.query_shard {
        let block = plan.block.unwrap_or(super::request::AUTO_BLOCK_QUERIES);
        let (result, queries) = sides.write_shard(k, count, block, &mut stages)?;
        log::info!("stages: {stages}");
        let files = crate::output::part::part_files();
        target.commit(&files)?;
        created.keep();
        let mut report = RunReport::new(cfg, reference, query, result, Vec::new(), files, stages);
        report.shard = Some((k, count, queries));
        return Ok(report);
    }
    let (result, meta) = match plan.block {
        None => sides.match_whole(&mut stages)?,
        Some(block) => sides.match_streaming(block, &mut stages)?,
    };
    sides.write_reference(&result, &meta, &mut stages)?;
    let evaluations = evaluate_methods(&result, truth.as_ref(), &cfg.params);
    let mut files = vec![REFERENCE_SIDECAR.to_string(), QUERY_SIDECAR.to_string()];
    log::info!("MCAP outputs written: {:.2?}", stages.write);
    if plan.rrd {
        let clock = std::time::Instant::now();
        write_rrd(cfg, &sides.staging.join(RRD_FILE), &reference, &query, &result, truth.as_ref(), &evaluations)?;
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
    Ok(RunReport::new(cfg, reference, query, result, evaluations, files, stages))
}

/// Precision and recall of each method's matches against the ground truth, when there is one.
fn evaluate_methods(
    result: &PipelineResult,
    truth: Option<&GroundTruth>,
    params: &Params,
) -> Vec<(Method, Evaluation)> {
    let Some(t) = truth else { return Vec::new() };
    result
        .methods
        .iter()
        .map(|r| {
            let mut e = evaluate(&r.matches, t, params.tolerance, params.search.threshold);
            let kept = params.search.candidates;
            if kept > 0 {
                e.recall_at_k = Some(recall_at_k(&r.candidates, t, params.tolerance, &RECALL_KS, kept));
            }
            (r.method, e)
        })
        .collect()
}

/// What D was computed from, with descriptors: e.g. `D = 1 - cos of model:x.onnx descriptors
/// (D = 16)` (the title of the matrix in the Rerun view and the summary's line).
fn descriptor_label(cfg: &RunConfig, reference: &Traversal, query: &Traversal) -> Option<String> {
    let (d, r, q) = (cfg.descriptors.as_ref()?, reference.descriptors.as_ref()?, query.descriptors.as_ref()?);
    let what = match d.distance {
        crate::descriptor::Distance::Cosine => "1 - cos",
        crate::descriptor::Distance::L2 => "L2 distance",
    };
    let sources = if r.source == q.source { r.source.clone() } else { format!("{} / {}", r.source, q.source) };
    Some(format!("D = {what} of {sources} descriptors ({} values)", r.dims))
}

/// What D is computed from: the descriptors when the run has them (`--descriptor`), else the
/// patch-normalised images.
fn difference_inputs<'a>(cfg: &RunConfig, reference: &'a Traversal, query: &'a Traversal) -> DifferenceInputs<'a> {
    match (&reference.descriptors, &query.descriptors, &cfg.descriptors) {
        (Some(r), Some(q), Some(d)) => DifferenceInputs::Descriptors { reference: r, query: q, distance: d.distance },
        _ => DifferenceInputs::Images { reference: &reference.normalised, query: &query.normalised },
    }
}

/// How a run goes, once the frame counts are known: whole matrix or streaming, which rows it
/// writes, whether it writes the .rrd.
#[derive(Debug, Clone)]
pub struct RunPlan {
    /// Streaming with blocks of this many queries (`--block-queries`, or chosen by
    /// `--memory-budget`); `None`: the whole matrix.
    pub block: Option<usize>,
    /// Streaming was chosen because the whole matrices would exceed `--memory-budget`.
    pub auto_streaming: bool,
    /// The rows of the query sidecar.
    pub rows: crate::output::rows::RowShape,
    /// Whether the Rerun recording is written.
    pub rrd: bool,
}

impl RunPlan {
    /// The plan of `cfg` for n reference and m query frames. A run without `--block-queries`
    /// whose whole matrices ([`super::request::whole_matrix_bytes`]) exceed `--memory-budget`
    /// streams, without the .rrd (it shows the whole matrices; a warning says so); it refuses
    /// what needs the whole matrices (`--matrix-images`, `--offset-search`).
    pub fn new(cfg: &RunConfig, n: usize, m: usize) -> Result<RunPlan> {
        use crate::setting::Setting;
        let rows = crate::output::rows::RowShape::new(cfg.difference_rows, n);
        let need = super::request::whole_matrix_bytes(n, m, cfg.methods.len());
        if cfg.block_queries.is_some() || need <= cfg.memory_budget {
            return Ok(RunPlan { block: cfg.block_queries, auto_streaming: false, rows, rrd: cfg.rrd });
        }
        let size = format!(
            "take {} for {n} x {m} frames, over the budget of {}",
            human_bytes(need),
            human_bytes(cfg.memory_budget)
        );
        let over = format!(", which {size}");
        if cfg.matrix_images {
            return Err(Error::InvalidSetting(crate::msg![
                Setting::MatrixImages,
                " needs the whole matrices",
                over,
                ": raise ",
                Setting::MemoryBudget
            ]));
        }
        if cfg.params.difference.offset > 0 {
            return Err(Error::InvalidSetting(crate::msg![
                Setting::OffsetSearch,
                " needs the whole matrices",
                over,
                ": raise ",
                Setting::MemoryBudget
            ]));
        }
        if cfg.rrd {
            log::warn!(
                "streaming: the whole matrices would {size}; no Rerun recording is written (it shows the \
                 whole matrices): raise --memory-budget to write it, or pass --no-rrd to silence this"
            );
        }
        log::info!(
            "streaming in blocks of {} queries: the whole matrices would {size}",
            super::request::AUTO_BLOCK_QUERIES
        );
        Ok(RunPlan { block: Some(super::request::AUTO_BLOCK_QUERIES), auto_streaming: true, rows, rrd: false })
    }
}

/// `bytes` for people: `7.2 GB`, `400 MB`, `927 KB`.
fn human_bytes(bytes: u64) -> String {
    if bytes >= 1_000_000_000 {
        format!("{:.1} GB", bytes as f64 / 1e9)
    } else if bytes >= 1_000_000 {
        format!("{:.0} MB", bytes as f64 / 1e6)
    } else {
        format!("{:.0} KB", bytes as f64 / 1e3)
    }
}

/// Both traversals of a run, and the staging directory its outputs go to.
struct Sides<'a> {
    cfg: &'a RunConfig,
    plan: &'a RunPlan,
    reference: &'a Traversal,
    query: &'a Traversal,
    staging: &'a Path,
}

impl Sides<'_> {
    /// The input recording to copy into a sidecar (`embed`), if any.
    fn embed<'p>(&self, input: &'p InputSpec) -> Option<&'p Path> {
        self.cfg.embed.then_some(input.first())
    }

    fn compression(&self) -> ChunkCompression {
        self.cfg.compression.unwrap_or(ChunkCompression::auto(self.cfg.embed))
    }

    /// The whole matrix at once: D, the segmentation, enhancement and search, then the query
    /// sidecar from the finished result.
    fn match_whole(&self, stages: &mut StageTimes) -> Result<(PipelineResult, BTreeMap<String, String>)> {
        let (cfg, reference, query) = (self.cfg, self.reference, self.query);
        let difference = difference_of(difference_inputs(cfg, reference, query), &cfg.params, stages);
        let segmentation = reference_segmentation(cfg, reference, stages)?;
        let result = enhance_and_search(difference, segmentation, &cfg.methods, &cfg.params, stages);
        let clock = std::time::Instant::now();
        let meta =
            position_truth_metadata(cfg, run_metadata(cfg, self.plan, reference, query, result.segmentation.as_ref()));
        let thumbs = self.whole_thumbnails(&result)?;
        let images = thumbs.as_ref().map(|(r, q)| sidecar::ImageSource { query: q, reference: r });
        sidecar::write_query(
            &self.staging.join(QUERY_SIDECAR),
            self.embed(&cfg.query),
            &query.log_times,
            &reference.log_times,
            &result,
            sidecar::QueryOptions {
                matrix_images: cfg.matrix_images,
                images: images.as_ref(),
                compression: self.compression(),
                candidates: cfg.params.search.candidates > 0,
                rows: self.plan.rows,
            },
            &meta,
        )?;
        stages.write += clock.elapsed();
        Ok((result, meta))
    }

    /// Streaming: one pass over D in blocks of `block` queries, no whole matrix held. Each
    /// query's rows (as written, before OpenSeqSLAM's shift) wait in a spill file in the staging
    /// directory ([`crate::output::spill`]) until the pass has seen every column; then the
    /// shift is applied ([`crate::pipeline::Streamed::finish`]) and the query sidecar written in
    /// query order, the same bytes as [`Sides::match_whole`]'s.
    fn match_streaming(
        &self,
        block: usize,
        stages: &mut StageTimes,
    ) -> Result<(PipelineResult, BTreeMap<String, String>)> {
        let (cfg, reference, query) = (self.cfg, self.reference, self.query);
        let segmentation = reference_segmentation(cfg, reference, stages)?;
        let meta = position_truth_metadata(cfg, run_metadata(cfg, self.plan, reference, query, segmentation.as_ref()));
        let shape = self.plan.rows;
        let n = reference.log_times.len();
        let spill_path = self.staging.join(SPILL_FILE);
        let mut spill = crate::output::spill::RowSpill::create(&spill_path, 1 + cfg.methods.len(), shape.len(n))?;
        let m = query.log_times.len();
        let streamed = self.stream_into(segmentation, block, 0..m, &mut spill, "matching (streaming)", stages)?;
        let minima = streamed.minima();
        let result = streamed.finish(&minima, &cfg.params);
        let clock = std::time::Instant::now();
        let spilled = spill.into_reader()?;
        self.write_streamed_query(&result, spilled, &meta)?;
        log::info!("query sidecar written from the spill in {:.2?}", clock.elapsed());
        stages.write += clock.elapsed();
        Ok((result, meta))
    }

    /// One shard of the run (`--query-shard k/count`): one streaming pass over the shard's
    /// queries and their context, written as a part directory ([`crate::output::part`]): the
    /// reference sidecar, the search before the shift, the rows before the shift and
    /// `part.json`. Returns the segmentation (no matches) and the shard's queries.
    fn write_shard(
        &self,
        k: usize,
        count: usize,
        block: usize,
        stages: &mut StageTimes,
    ) -> Result<(PipelineResult, std::ops::Range<usize>)> {
        use crate::output::part;
        let (cfg, reference, query) = (self.cfg, self.reference, self.query);
        let m = query.log_times.len();
        let queries = super::request::shard_queries(k, count, m);
        let (segmentation, meta) = match &cfg.segmentation_from {
            Some(dir) => self.given_segmentation(dir)?,
            None => {
                let s = reference_segmentation(cfg, reference, stages)?;
                let meta = self.metadata(s.as_ref());
                (s, meta)
            }
        };
        let shape = self.plan.rows;
        let mut spill = crate::output::spill::RowSpill::create(
            &self.staging.join(part::PART_ROWS),
            1 + cfg.methods.len(),
            shape.len(reference.log_times.len()),
        )?;
        log::info!("shard {k}/{count}: queries {}..{} of {m}", queries.start, queries.end);
        let label = format!("matching (shard {k}/{count})");
        let streamed = self.stream_into(segmentation, block, queries.clone(), &mut spill, &label, stages)?;
        let clock = std::time::Instant::now();
        spill.finish()?;
        let result = PipelineResult {
            difference: crate::types::Matrix::zeros(0, 0),
            segmentation: streamed.segmentation.clone(),
            methods: Vec::new(),
        };
        self.write_reference(&result, &meta, stages)?;
        let written = |name: &str| self.staging.join(name);
        let reference_bytes = std::fs::read(written(REFERENCE_SIDECAR))
            .map_err(|source| Error::Io { path: written(REFERENCE_SIDECAR), source })?;
        let raws: Vec<&crate::search::Unshifted> = streamed.methods.iter().map(|m| &m.raw).collect();
        let matches = part::encode_matches(&reference.log_times, &query.log_times[queries.clone()], &raws);
        let matches_sha256 = part::sha256_hex(&matches);
        std::fs::write(written(part::PART_MATCHES), matches)
            .map_err(|source| Error::Io { path: written(part::PART_MATCHES), source })?;
        let header = part::PartHeader {
            format: part::PART_FORMAT.into(),
            version: part::PART_VERSION,
            semseq_version: env!("CARGO_PKG_VERSION").into(),
            shard: k,
            shards: count,
            queries: [queries.start, queries.end],
            reference_frames: reference.log_times.len(),
            query_frames: m,
            methods: cfg.methods.iter().map(|m| m.name().to_string()).collect(),
            minima: streamed.minima().iter().map(|v| format!("{v:?}")).collect(),
            fingerprint: part::fingerprint(&meta, &reference.log_times, &query.log_times),
            metadata: meta,
            reference_sha256: part::sha256_hex(&reference_bytes),
            matches_sha256,
            compression: self.compression().name().into(),
            candidates: cfg.params.search.candidates > 0,
            row_len: shape.len(reference.log_times.len()),
        };
        let json = serde_json::to_vec_pretty(&header).expect("the header serialises");
        std::fs::write(written(part::PART_FILE), json)
            .map_err(|source| Error::Io { path: written(part::PART_FILE), source })?;
        stages.write += clock.elapsed();
        Ok((result, queries))
    }

    /// The one pass over D of the queries `queries` ([`run_streaming`]), each query's rows (as
    /// written, before the shift) into `spill`, with a progress bar labelled `label`.
    fn stream_into(
        &self,
        segmentation: Option<SegmentationResult>,
        block: usize,
        queries: std::ops::Range<usize>,
        spill: &mut crate::output::spill::RowSpill,
        label: &str,
        stages: &mut StageTimes,
    ) -> Result<crate::pipeline::Streamed> {
        let (cfg, shape) = (self.cfg, self.plan.rows);
        let progress = crate::progress::bar(queries.len() as u64, label);
        let streamed = run_streaming(
            difference_inputs(cfg, self.reference, self.query),
            segmentation,
            &cfg.methods,
            &cfg.params,
            block,
            queries,
            stages,
            |rows| {
                if shape.written() {
                    spill_rows(spill, &rows, shape)?;
                }
                progress.inc(rows.queries.len() as u64);
                Ok(())
            },
        )?;
        progress.finish_and_clear();
        Ok(streamed)
    }

    /// The run metadata for `segmentation`.
    fn metadata(&self, segmentation: Option<&SegmentationResult>) -> BTreeMap<String, String> {
        position_truth_metadata(self.cfg, run_metadata(self.cfg, self.plan, self.reference, self.query, segmentation))
    }

    /// `--segment-only`: the reference segmentation (the HMM's, or `--segments`), written with
    /// the reference sidecar and the run metadata for the shards of the run
    /// (`--segmentation-from`).
    fn write_segmentation_only(&self, stages: &mut StageTimes) -> Result<PipelineResult> {
        use crate::output::part;
        let segmentation = reference_segmentation(self.cfg, self.reference, stages)?;
        let meta = self.metadata(segmentation.as_ref());
        let result =
            PipelineResult { difference: crate::types::Matrix::zeros(0, 0), segmentation, methods: Vec::new() };
        self.write_reference(&result, &meta, stages)?;
        let written = |name: &str| self.staging.join(name);
        let bytes = result.segmentation.as_ref().map(part::encode_segmentation).unwrap_or_default();
        let sha256 = part::sha256_hex(&bytes);
        std::fs::write(written(part::SEGMENTATION_FILE), bytes)
            .map_err(|source| Error::Write { path: written(part::SEGMENTATION_FILE), source })?;
        let header = serde_json::json!({
            "format": "semseq-segmentation",
            "version": part::PART_VERSION,
            "sha256": sha256,
            "fingerprint": part::fingerprint(&meta, &self.reference.log_times, &self.query.log_times),
            "metadata": meta,
        });
        std::fs::write(written(part::SEGMENTATION_HEADER), serde_json::to_vec_pretty(&header).expect("JSON"))
            .map_err(|source| Error::Write { path: written(part::SEGMENTATION_HEADER), source })?;
        Ok(result)
    }

    /// `--segmentation-from DIR`: the segmentation a `--segment-only` run wrote, and the run
    /// metadata; refused when DIR was written for another request (the first metadata entry that
    /// differs is named) or other traversals.
    fn given_segmentation(&self, dir: &Path) -> Result<(Option<SegmentationResult>, BTreeMap<String, String>)> {
        use crate::output::part;
        let bad = |reason: String| Error::Part { path: dir.to_path_buf(), reason };
        let read = |name: &str| {
            std::fs::read(dir.join(name)).map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => {
                    bad(format!("no {name}: not the output of semseq run --segment-only (or not finished)"))
                }
                _ => Error::Io { path: dir.join(name), source: e },
            })
        };
        let header: serde_json::Value = serde_json::from_slice(&read(part::SEGMENTATION_HEADER)?)
            .map_err(|e| bad(format!("{}: {e}", part::SEGMENTATION_HEADER)))?;
        let bytes = read(part::SEGMENTATION_FILE)?;
        if header["sha256"].as_str() != Some(part::sha256_hex(&bytes).as_str()) {
            return Err(bad(format!("{} changed since semseq run --segment-only wrote it", part::SEGMENTATION_FILE)));
        }
        let segmentation = match bytes.is_empty() {
            true => None,
            false => Some(part::decode_segmentation(&bytes, &dir.join(part::SEGMENTATION_FILE))?),
        };
        if let Some(s) = &segmentation {
            part::check_segmentation(s, self.reference.log_times.len())
                .map_err(|why| bad(format!("{}: {why}", part::SEGMENTATION_FILE)))?;
        }
        let meta = self.metadata(segmentation.as_ref());
        let theirs: BTreeMap<String, String> = serde_json::from_value(header["metadata"].clone())
            .map_err(|e| bad(format!("{}: {e}", part::SEGMENTATION_HEADER)))?;
        if let Some(k) = meta.keys().chain(theirs.keys()).find(|k| meta.get(*k) != theirs.get(*k)) {
            let show = |v: Option<&String>| v.map_or("(absent)".to_string(), |v| crate::display::display_name(v));
            return Err(bad(format!(
                "made for another request: metadata {k} is {} there, {} here",
                show(theirs.get(k)),
                show(meta.get(k))
            )));
        }
        let fingerprint = part::fingerprint(&meta, &self.reference.log_times, &self.query.log_times);
        if header["fingerprint"].as_str() != Some(fingerprint.as_str()) {
            return Err(bad("made for other traversals (the frame times differ)".into()));
        }
        log::info!("segmentation from {}", crate::display::display_path(dir));
        Ok((segmentation, meta))
    }

    /// The query sidecar of a streamed run: matches and candidates from `result`, the rows from
    /// the spill ([`sidecar::write_query_streamed`]).
    fn write_streamed_query(
        &self,
        result: &PipelineResult,
        mut spilled: crate::output::spill::SpillReader,
        meta: &BTreeMap<String, String>,
    ) -> Result<()> {
        let thumbs = self.whole_thumbnails(result)?;
        let images = thumbs.as_ref().map(|(r, q)| sidecar::ImageSource { query: q, reference: r });
        sidecar::write_query_streamed(
            &self.staging.join(QUERY_SIDECAR),
            sidecar::StreamedQuery {
                embed_from: self.embed(&self.cfg.query),
                compression: self.compression(),
                meta,
                result,
                reference_times: &self.reference.log_times,
                query_times: &self.query.log_times,
                candidates: self.cfg.params.search.candidates > 0,
                rows: self.plan.rows,
                images: images.as_ref(),
            },
            |count| spilled.next_records(count),
        )
    }

    /// The thumbnails of `--matched-images` for a finished run (`None` without it): every query
    /// frame and every reference frame a match names. Each traversal's frames are read again from
    /// its recording (the traversals hold only the small grey images SeqSLAM compares), made into
    /// JPEGs and dropped before the other's are read.
    fn whole_thumbnails(&self, result: &PipelineResult) -> Result<Option<(Thumbnails, Thumbnails)>> {
        let Some(opts) = self.cfg.matched_images else { return Ok(None) };
        let (mut r, mut q) = (Thumbnails::new(opts), Thumbnails::new(opts));
        let frames = crate::input::traversal::reread_frames(self.reference)?;
        let n = self.reference.log_times.len();
        r.ensure(&source(self.reference, &frames), matched_frames(result.methods.iter().flat_map(|m| &m.matches), n))?;
        drop(frames);
        let frames = crate::input::traversal::reread_frames(self.query)?;
        q.ensure(&source(self.query, &frames), 0..self.query.log_times.len())?;
        log::info!("thumbnails: {} query and {} matched reference frames", q.len(), r.len());
        Ok(Some((r, q)))
    }

    /// The reference sidecar: the segmentation at the reference log times.
    fn write_reference(
        &self,
        result: &PipelineResult,
        meta: &BTreeMap<String, String>,
        stages: &mut StageTimes,
    ) -> Result<()> {
        let clock = std::time::Instant::now();
        sidecar::write_reference(
            &self.staging.join(REFERENCE_SIDECAR),
            self.embed(&self.cfg.reference),
            &self.reference.log_times,
            result.segmentation.as_ref(),
            self.compression(),
            meta,
        )?;
        stages.write += clock.elapsed();
        Ok(())
    }
}

/// The spill file of a streamed run in the staging directory (removed before the commit).
const SPILL_FILE: &str = "rows.spill";

/// Each query of `rows`: its difference row and its z-score rows, as written (`shape`), into the
/// spill.
fn spill_rows(spill: &mut crate::output::spill::RowSpill, rows: &StreamRows, shape: RowShape) -> Result<()> {
    use rayon::prelude::*;
    let shaped: Vec<Vec<Vec<f32>>> = rows
        .queries
        .clone()
        .into_par_iter()
        .map(|q| {
            let mut rec = vec![shape.apply(rows.difference_row(q)).into_owned()];
            rec.extend((0..rows.z.len()).map(|k| shape.apply(rows.z_row(k, q)).into_owned()));
            rec
        })
        .collect();
    for rec in &shaped {
        let refs: Vec<&[f32]> = rec.iter().map(Vec::as_slice).collect();
        spill.push(&refs)?;
    }
    Ok(())
}

/// Thumbnails of `traversal`'s kept frames (its channel's messages as read again, and the
/// message of each kept frame).
fn source<'a>(traversal: &'a Traversal, (all, frames): &'a (ImageMessages, Vec<usize>)) -> FrameSource<'a> {
    FrameSource {
        path: &traversal.path,
        topic: &all.topic,
        schema: all.schema,
        messages: &all.messages,
        frames,
        max_frame_pixels: traversal.max_frame_pixels,
    }
}

/// The reference frames that `matches` name (accepted or not: the viewer shows the best
/// candidate, and the match message says whether it was accepted), among the `n` frames of the
/// reference: OpenSeqSLAM's reported index `start + ds/2` may lie past its last frame (with
/// `vmin < 0.5` a trajectory can start within ds/2 of the end), and such a match has no frame to
/// show (its message has no reference timestamp either).
fn matched_frames<'m>(matches: impl Iterator<Item = &'m Match> + 'm, n: usize) -> impl Iterator<Item = usize> + 'm {
    matches.filter_map(|m| m.reference_index).filter(move |&r| r < n)
}

impl RunReport {
    fn new(
        cfg: &RunConfig,
        reference: Traversal,
        query: Traversal,
        result: PipelineResult,
        evaluations: Vec<(Method, Evaluation)>,
        files: Vec<String>,
        stages: StageTimes,
    ) -> Self {
        let difference_source = descriptor_label(cfg, &reference, &query);
        let attributes = reference.attributes.as_ref().filter(|_| result.segmentation.is_some()).map(|a| {
            let source = match &cfg.attributes {
                SourceKind::Recorded => format!("recorded {}", a.topic),
                other => other.name(),
            };
            format!("{source}, D = {}", a.dims)
        });
        RunReport {
            out: cfg.out.clone(),
            reference_frames: reference.log_times.len(),
            query_frames: query.log_times.len(),
            reference_skipped: skipped_counts(&reference),
            query_skipped: skipped_counts(&query),
            reference_topic: reference.image_topic,
            query_topic: query.image_topic,
            result,
            evaluations,
            files,
            stages,
            attributes,
            difference_source,
            shard: None,
        }
    }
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
    let id = fnv1a(&[
        file_name(cfg.reference.first()).as_bytes(),
        file_name(cfg.query.first()).as_bytes(),
        params.as_bytes(),
    ]);
    let recording_id = format!("semseq-{id:016x}");
    let difference_label = descriptor_label(cfg, reference, query);
    // The figure `semseq eval` writes as pr.png, shown in the evaluation tab.
    let pr_figure = crate::command::eval::pr_figure(evaluations.iter().map(|(m, e)| (m.name(), e)), false);
    let input = rrd::RrdInput {
        reference: TraversalView { log_times: &reference.log_times, images: &reference.images },
        query: TraversalView { log_times: &query.log_times, images: &query.images },
        run: result,
        attribute_labels: reference.attributes.as_ref().and_then(|a| a.labels.as_deref()),
        attributes: reference
            .attributes
            .as_ref()
            .map(|a| crate::pipeline::AttributeMatrix { values: &a.values, dims: a.dims }),
        attribute_origin: reference.attributes.as_ref().map(|a| rrd::AttributeOrigin {
            source: &cfg.attributes,
            topic: &a.topic,
            model: a.model.as_ref().map(|(name, sha)| (name.as_str(), sha.as_str())),
        }),
        window: cfg.params.enhance.window,
        difference_source: difference_label.as_deref(),
        ground_truth: truth,
        evaluations,
        pr_figure: (!evaluations.is_empty()).then_some(&pr_figure),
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
        reason: crate::msg!["this semseq was built without the `rerun` feature; pass ", crate::setting::Setting::NoRrd]
            .worded(),
    })
}

/// The summary's lines on the segmentation: how it was made and its segments.
fn write_segmentation(f: &mut fmt::Formatter<'_>, segmentation: Option<&SegmentationResult>) -> fmt::Result {
    if let Some(s) = segmentation.filter(|s| s.source != SegmentationSource::Hmm) {
        writeln!(f, "segments:  {} (given: {})", s.segments.len(), crate::display::display_name(&s.source.describe()))?;
    } else if let Some(s) = segmentation {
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
    Ok(())
}

/// A traversal's skipped frames: (bad frames, video frames before the first keyframe).
fn skipped_counts(t: &Traversal) -> (usize, usize) {
    let lead = t.skipped.iter().filter(|s| s.before_keyframe()).count();
    (t.skipped.len() - lead, lead)
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let skipped = |(bad, lead): (usize, usize)| {
            let lead =
                if lead > 0 { format!("; {lead} frames before the first keyframe skipped") } else { String::new() };
            let bad = if bad > 0 { format!("; {bad} bad frames skipped") } else { String::new() };
            lead + &bad
        };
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
        if let Some(d) = &self.difference_source {
            writeln!(f, "difference: {}", crate::display::display_name(d))?;
        }
        write_segmentation(f, self.result.segmentation.as_ref())?;
        if let Some((k, count, queries)) = &self.shard {
            writeln!(
                f,
                "shard {k}/{count}: queries {}..{} of {} (a partial output: merge the parts with semseq merge)",
                queries.start, queries.end, self.query_frames
            )?;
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
        write_recall_at_k(f, &self.evaluations)?;
        write!(f, "wrote {}: {}", crate::display::display_path(&self.out), self.files.join(", "))
    }
}

/// The run summary's Recall@K line of each method (with ground truth and candidates).
fn write_recall_at_k(f: &mut fmt::Formatter<'_>, evaluations: &[(Method, Evaluation)]) -> fmt::Result {
    for (m, e) in evaluations {
        if let Some(rk) = e.recall_at_k.as_ref().filter(|rk| !rk.0.is_empty()) {
            let figures: Vec<String> = rk.0.iter().map(|(k, r)| format!("R@{k} {r:.3}")).collect();
            let name = format!("{}:", m.name());
            writeln!(f, "{name:<9} {}  (the K best sequence candidates, any score)", figures.join("  "))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matched_frames_leave_out_an_index_past_the_reference() {
        let m = |r| Match { query_index: 0, reference_index: r, score: Some(0.5), accepted: true };
        let matches = [m(Some(3)), m(None), m(Some(10)), m(Some(9)), m(Some(12))];
        assert_eq!(matched_frames(matches.iter(), 10).collect::<Vec<_>>(), vec![3, 9]);
    }
}
