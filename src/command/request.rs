//! The request `semseq run` and `semseq sweep` both answer: a reference and a query recording,
//! the methods and their parameters, how to read the recordings and what to write
//! ([`RunConfig`]); and what both do first with it: read the two traversals
//! ([`read_inputs`]) and segment the reference ([`reference_segmentation`]).

use std::path::PathBuf;

use crate::attributes::SourceKind;
use crate::descriptor::{Descriptors, Distance};
use crate::descriptor_source::DescriptorSource;
use crate::display::file_name;
use crate::error::{Error, Result};
use crate::input::ground_truth::GroundTruthSource;
use crate::input::{read_traversal, InputSpec, ReadOptions, SourceCrop, Traversal};
use crate::output::commit::Input;
use crate::output::sidecar::ChunkCompression;
use crate::params::Params;
use crate::pipeline::{given_segmentation, segment_for, AttributeMatrix, SegmentationResult, SegmentationSource};
use crate::setting::Setting;
use crate::timing::StageTimes;
use crate::types::Method;

pub use crate::output::DEFAULT_RRD_MAX_SIDE;

/// A validated `semseq run` request.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The reference (database) recording: one or more files and an optional time window.
    pub reference: InputSpec,
    /// The query recording: one or more files and an optional time window.
    pub query: InputSpec,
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
    /// MCAP, [`crate::input::segments::parse_segments`]); the semantic method then needs no
    /// attributes.
    pub segments: Option<PathBuf>,
    /// Ground truth to evaluate the matches against; `None`: no evaluation.
    pub ground_truth: Option<GroundTruthSource>,
    /// The position channel of `gps:` / `pose:` ground truth, in both recordings; `None`: the
    /// only one of its kind.
    pub position_topic: Option<String>,
    /// `--skip-bad-frames`: drop undecodable frames instead of failing.
    pub skip_bad_frames: bool,
    /// `--jpeg-scaled-decode`: JPEG frames decoded at reduced DCT scale.
    pub jpeg_scaled_decode: bool,
    /// `--max-frame-pixels`: the largest frame decoded (width x height).
    pub max_frame_pixels: u64,
    /// The rectangle of each decoded frame kept before the resize, on both sides (default: the
    /// one each image channel records, as `semseq import --crop` writes it).
    pub source_crop: SourceCrop,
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
    /// `--difference-rows`: the D and enhanced rows of the query sidecar, full, pooled for
    /// display (the default; [`crate::output::rows`]) or none.
    pub difference_rows: crate::output::rows::RowsMode,
    /// `--query-shard K/N`: compute only the queries of shard K of N (with the ds/2 columns of
    /// context each side) and write a partial OUT_DIR for `semseq merge`
    /// ([`crate::output::part`]); `None`: the whole run.
    pub query_shard: Option<(usize, usize)>,
    /// `--segment-only`: the first phase of a sharded run: read both traversals, segment the
    /// reference and write the segmentation (and the reference sidecar) for the shards; no D.
    pub segment_only: bool,
    /// `--segmentation-from DIR`: a shard takes the segmentation a `--segment-only` run of the
    /// same request wrote into DIR instead of fitting the HMM again.
    pub segmentation_from: Option<PathBuf>,
    /// `--memory-budget`: the whole-matrix mode's estimated memory (bytes) above which a run
    /// without `--block-queries` streams ([`whole_matrix_bytes`]).
    pub memory_budget: u64,
    /// `--matrix-images`: also write D and the enhanced matrices whole, as one `32FC1`
    /// `foxglove.RawImage` each (the rows hold the same values); not with streaming.
    pub matrix_images: bool,
    /// `--matched-images`: the query frames and the reference frames they matched as small JPEGs
    /// (`/semseq/query_image`, `/semseq/<method>/matched_image`, `foxglove.CompressedImage`) in
    /// the query sidecar; `None`: not written (the default).
    pub matched_images: Option<crate::output::thumbnail::ThumbnailOptions>,
    /// `--compression`: how the output files' chunks are compressed. `None` is `auto`,
    /// resolved when the run starts: [`ChunkCompression::auto`] of `embed`.
    pub compression: Option<ChunkCompression>,
    /// `--descriptor`: D from learned per-frame descriptors instead of SeqSLAM's pixel
    /// differences; `None`: the pixel differences (both presets).
    pub descriptors: Option<DescriptorConfig>,
}

/// Default `--memory-budget`: 2 GiB, a laptop's share for one run.
pub const DEFAULT_MEMORY_BUDGET: u64 = 2 << 30;

/// The block size of streaming chosen by `--memory-budget` (the `--block-queries` default): eight
/// tiles of [`crate::difference::QUERY_TILE`] queries, so that 1, 2, 4 or 8 threads share a
/// block of D evenly (256 left one thread a third of a tile on 2 cores).
pub const AUTO_BLOCK_QUERIES: usize = 384;

/// The memory the whole-matrix mode holds for n reference x m query frames and `methods`
/// methods: D and one enhanced matrix per method, f32 each (the inputs and outputs come on top).
pub fn whole_matrix_bytes(n: usize, m: usize, methods: usize) -> u64 {
    4 * n as u64 * m as u64 * (1 + methods as u64)
}

/// Where a run's descriptors come from and how they are compared (`--descriptor`,
/// `--query-descriptor`, `--distance`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DescriptorConfig {
    /// The reference's descriptors, and the query's too unless `query` is given (a model runs
    /// on both; a file holds one traversal's).
    pub reference: DescriptorSource,
    /// The query's descriptors, when they come from elsewhere.
    pub query: Option<DescriptorSource>,
    /// How two descriptors are compared.
    pub distance: Distance,
}

impl DescriptorConfig {
    /// The query's source: `query`, else the reference's model (a file holds one traversal).
    pub fn query_source(&self) -> Result<&DescriptorSource> {
        match (&self.query, &self.reference) {
            (Some(q), _) => Ok(q),
            (None, r @ DescriptorSource::Model(_)) => Ok(r),
            (None, r) => Err(Error::InvalidSetting(crate::msg![
                Setting::Descriptor,
                format!(
                    " {} holds the descriptors of one traversal (the reference's): give the query's with ",
                    crate::display::display_path(r.path())
                ),
                Setting::QueryDescriptor
            ])),
        }
    }
}

impl RunConfig {
    /// A request for `methods` with `params` and everything else as the library's plain
    /// default: topics found automatically, recorded attributes, no ground truth, no
    /// `--skip-bad-frames` or `--jpeg-scaled-decode`, sidecars only (no `--embed`, no `.rrd`),
    /// no `--force`, the whole matrix at once. Set fields with struct update syntax.
    pub fn new(
        reference: impl Into<InputSpec>,
        query: impl Into<InputSpec>,
        out: PathBuf,
        methods: Vec<Method>,
        params: Params,
    ) -> Self {
        RunConfig {
            reference: reference.into(),
            query: query.into(),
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
            position_topic: None,
            skip_bad_frames: false,
            jpeg_scaled_decode: false,
            max_frame_pixels: crate::input::image::DEFAULT_MAX_FRAME_PIXELS,
            source_crop: SourceCrop::Recorded,
            embed: false,
            rrd: false,
            rrd_max_side: DEFAULT_RRD_MAX_SIDE,
            force: false,
            block_queries: None,
            difference_rows: crate::output::rows::RowsMode::default(),
            memory_budget: DEFAULT_MEMORY_BUDGET,
            query_shard: None,
            segment_only: false,
            segmentation_from: None,
            matrix_images: false,
            matched_images: None,
            compression: None,
            descriptors: None,
        }
    }
}

impl RunConfig {
    /// The files this run reads, which its outputs may never replace or remove.
    pub fn inputs(&self) -> Vec<Input> {
        let mut v = Vec::new();
        for (setting, spec) in [(Setting::Reference, &self.reference), (Setting::Query, &self.query)] {
            v.extend(spec.paths.iter().map(|p| Input::new(setting, p)));
        }
        if let Some(p) = &self.segments {
            v.push(Input::new(Setting::Segments, p));
        }
        if let Some(d) = &self.segmentation_from {
            for f in [crate::output::part::SEGMENTATION_FILE, crate::output::part::SEGMENTATION_HEADER] {
                v.push(Input::new(Setting::SegmentationFrom, &d.join(f)));
            }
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
        if let Some(d) = &self.descriptors {
            for (setting, source) in
                [(Setting::Descriptor, Some(&d.reference)), (Setting::QueryDescriptor, d.query.as_ref())]
            {
                match source {
                    Some(DescriptorSource::Model(p)) => {
                        v.push(Input::new(setting, p));
                        v.push(Input::manifest(setting, &p.with_extension("json")));
                    }
                    Some(s) => v.push(Input::new(setting, s.path())),
                    None => {}
                }
            }
        }
        v
    }
}

impl RunConfig {
    /// The request checked before anything is read: the parameters, and settings that cannot
    /// go together.
    pub fn validate(&self) -> Result<()> {
        self.params.validate()?;
        if self.methods.is_empty() {
            return Err(Error::InvalidParameter("no method selected".into()));
        }
        if self.block_queries.is_some() && self.rrd {
            return Err(Error::InvalidSetting(crate::msg![
                Setting::BlockQueries,
                " (streaming) holds no whole matrix and writes no .rrd: add ",
                Setting::NoRrd
            ]));
        }
        self.validate_shards()?;
        if let SourceCrop::Rect([x0, y0, x1, y1]) = self.source_crop {
            if x1 < x0 || y1 < y0 {
                return Err(Error::InvalidSetting(crate::msg![
                    Setting::SourceCrop,
                    format!(" {x0},{y0},{x1},{y1}: expected x0 <= x1 and y0 <= y1 (inclusive corners)")
                ]));
            }
        }
        if self.embed {
            for (setting, spec) in [(Setting::Reference, &self.reference), (Setting::Query, &self.query)] {
                if !spec.is_plain_mcap() {
                    return Err(Error::InvalidSetting(crate::msg![
                        Setting::Embed,
                        " copies one MCAP file into each sidecar: it does not apply to ",
                        setting,
                        format!(
                            " {} (a bag, several files or a time window); convert it to one MCAP file first",
                            crate::display::display_path(&spec.display_name())
                        )
                    ]));
                }
            }
        }
        if self.position_topic.is_some() && !matches!(self.ground_truth, Some(GroundTruthSource::Positions { .. })) {
            return Err(position_topic_without_positions());
        }
        if self.block_queries.is_some() && self.params.difference.offset > 0 {
            return Err(crate::pipeline::streaming_with_offset());
        }
        if let Some(d) = &self.descriptors {
            d.query_source()?;
            if self.params.difference.offset > 0 {
                return Err(Error::InvalidSetting(crate::msg![
                    Setting::OffsetSearch,
                    " shifts images: it does not apply to ",
                    Setting::Descriptor
                ]));
            }
        }
        if let Some(t) = &self.matched_images {
            if t.max_side == 0 {
                return Err(Error::InvalidSetting(crate::msg![
                    Setting::MatchedImageMaxSide,
                    " must be at least 1 pixel"
                ]));
            }
            if !(1..=100).contains(&t.quality) {
                return Err(Error::InvalidSetting(crate::msg![
                    Setting::MatchedImageQuality,
                    format!(" {}: expected a JPEG quality in 1..=100", t.quality)
                ]));
            }
        }
        if self.block_queries.is_some() && self.matrix_images {
            return Err(Error::InvalidSetting(crate::msg![
                Setting::BlockQueries,
                " (streaming) holds no whole matrix, so it cannot write ",
                Setting::MatrixImages,
                "; the rows carry the same values"
            ]));
        }
        Ok(())
    }
}

impl RunConfig {
    /// `--segment-only` and `--segmentation-from` where they apply; `--query-shard K/N`: K below
    /// N, and nothing a part cannot hold (the .rrd and the matrix
    /// images need the whole matrix; thumbnails and embedded copies are not carried by parts).
    fn validate_shards(&self) -> Result<()> {
        if self.segment_only && self.query_shard.is_some() {
            return Err(Error::InvalidSetting(crate::msg![
                Setting::SegmentOnly,
                " is the phase before the shards: not with ",
                Setting::QueryShard
            ]));
        }
        if self.segment_only && self.rrd {
            return Err(Error::InvalidSetting(crate::msg![
                Setting::SegmentOnly,
                " writes the segmentation of a sharded run and no .rrd: add ",
                Setting::NoRrd
            ]));
        }
        if self.segmentation_from.is_some() && self.query_shard.is_none() {
            return Err(Error::InvalidSetting(crate::msg![
                Setting::SegmentationFrom,
                " is for the shards of a run: it needs ",
                Setting::QueryShard
            ]));
        }
        match self.query_shard {
            Some((k, n)) => self.validate_shard(k, n),
            None => Ok(()),
        }
    }

    /// `--query-shard k/n` (see [`RunConfig::validate_shards`]).
    fn validate_shard(&self, k: usize, n: usize) -> Result<()> {
        if n == 0 || k >= n {
            return Err(Error::InvalidSetting(crate::msg![
                Setting::QueryShard,
                format!(" {k}/{n}: expected K/N with 0 <= K < N (the shards of N are 0 .. N-1)")
            ]));
        }
        let refuse = |what: Setting, why: &str| {
            Err(Error::InvalidSetting(crate::msg![Setting::QueryShard, " writes a partial output ", why, what]))
        };
        if self.rrd {
            return refuse(Setting::NoRrd, "and no .rrd (it needs the whole matrix): add ");
        }
        if self.matrix_images {
            return refuse(Setting::MatrixImages, "and never holds the whole matrix: it cannot write ");
        }
        if self.matched_images.is_some() {
            return refuse(Setting::MatchedImages, "without thumbnails: it cannot write ");
        }
        if self.embed {
            return refuse(Setting::Embed, "of sidecars: it does not apply to ");
        }
        if self.params.difference.offset > 0 {
            return Err(crate::pipeline::streaming_with_offset());
        }
        Ok(())
    }
}

/// The query range of shard `k` of `n` over `m` queries: `k m / n .. (k + 1) m / n`, so that the
/// shards are contiguous, cover every query once, and differ in size by one at most.
pub fn shard_queries(k: usize, n: usize, m: usize) -> std::ops::Range<usize> {
    let at = |k: usize| (k as u128 * m as u128 / n.max(1) as u128) as usize;
    at(k)..at(k + 1)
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
        let segs = crate::input::segments::parse_segments(&bytes, n)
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

/// `position_topic` given without `gps:` / `pose:` ground truth, which alone reads it.
pub fn position_topic_without_positions() -> Error {
    Error::InvalidSetting(crate::msg![
        Setting::PositionTopic,
        " names the position channel of ",
        Setting::GroundTruth,
        " gps:RADIUS or pose:RADIUS, which is not given"
    ])
}

/// A one-frame segment has no variance (paper Eq. 11 over one row): say what its enhanced row
/// becomes, so that a NaN row never goes unnoticed.
fn warn_one_frame_segments(s: &SegmentationResult, zero: crate::params::ZeroVariance) {
    let single: Vec<usize> = s.segments.iter().filter(|g| g.len() == 1).map(|g| g.start).collect();
    if single.is_empty() {
        return;
    }
    let what = match zero {
        crate::params::ZeroVariance::Zero => {
            crate::msg!["0 (before the global shift) in every query column (", Setting::ZeroVariance, " zero)"]
        }
        crate::params::ZeroVariance::Nan => crate::msg![
            "NaN in every query column (",
            Setting::ZeroVariance,
            " nan): trajectories through it are skipped"
        ],
    }
    .worded();
    log::warn!(
        "{} one-frame segment(s), at reference frame(s) {:?}: no variance, so the semantic enhanced row is {what}",
        single.len(),
        &single[..single.len().min(10)]
    );
}

/// The descriptors of both traversals, from their sources (a model named on both sides is
/// loaded once), checked to be of one length.
fn read_descriptors(
    d: &DescriptorConfig,
    backend: &crate::model::Backend,
    reference: &Traversal,
    query: &Traversal,
) -> Result<(Descriptors, Descriptors)> {
    let query_source = d.query_source()?;
    let load = |s: &DescriptorSource| match s {
        DescriptorSource::Model(p) => crate::model::ImageModel::load_with(p, None, backend).map(Some),
        _ => Ok(None),
    };
    let reference_model = load(&d.reference)?;
    let query_model = if query_source == &d.reference { None } else { load(query_source)? };
    let clock = std::time::Instant::now();
    let r = d.reference.compute(reference, reference_model.as_ref(), d.distance)?;
    let q = query_source.compute(query, query_model.as_ref().or(reference_model.as_ref()), d.distance)?;
    log::info!("descriptors from {} and {}: {:.2?}", r.source, q.source, clock.elapsed());
    if r.dims != q.dims {
        return Err(Error::Descriptors {
            path: query_source.path().to_path_buf(),
            reason: format!(
                "the query's descriptors ({}) have {} values, the reference's ({}) {}: they must be of one length",
                q.source, q.dims, r.source, r.dims
            ),
        });
    }
    Ok((r, q))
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
        source_crop: cfg.source_crop,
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
        source_crop: cfg.source_crop,
    };
    log::info!("reading {}", crate::display::display_path(&cfg.reference.display_name()));
    let mut reference = read_traversal(&cfg.reference, &ref_opts, &cfg.params.preprocess)?;
    if semantic && !cfg.attributes.needs_channel() {
        let source =
            cfg.attributes.source(cfg.attribute_topic.as_deref(), cfg.attribute_transform, &cfg.model_backend)?;
        let clock = std::time::Instant::now();
        reference.attributes = Some(source.compute(&reference)?);
        log::info!("attributes from {}: {:.2?}", source.name(), clock.elapsed());
    }
    log::info!("reading {}", crate::display::display_path(&cfg.query.display_name()));
    let mut query = read_traversal(&cfg.query, &query_opts, &cfg.params.preprocess)?;
    // A sequence of ds frames must fit in both traversals (OpenSeqSLAM's search has no
    // trajectory otherwise: every match would be undefined).
    let ds = crate::search::effective_ds(cfg.params.search.ds);
    for t in [&reference, &query] {
        if t.log_times.len() < ds {
            return Err(Error::TooFewFrames { path: t.path.clone(), frames: t.log_times.len(), ds });
        }
    }
    // After the cheap checks: a model runs over every frame of both.
    if let Some(d) = &cfg.descriptors {
        let (r, q) = read_descriptors(d, &cfg.model_backend, &reference, &query)?;
        reference.descriptors = Some(r);
        query.descriptors = Some(q);
    }
    Ok((reference, query))
}
