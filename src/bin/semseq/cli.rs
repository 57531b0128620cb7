//! Command-line arguments (clap derive) and their translation into a validated [`RunConfig`]
//! (`semseq run`) or [`ImportOptions`] (`semseq import`); `semseq info` takes a file.
//!
//! The library's named choices (preset, normalisation mode, ...) are parsed with their own
//! `FromStr` (see [`named`]); only the choices that exist on the command line alone are mirrored
//! here: `--method both`, `--compression auto` and `--model-backend` (whose library value
//! carries the library path).

use std::path::PathBuf;

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use clap::{Args, Parser, Subcommand, ValueEnum};

use semseq::attributes::SourceKind;
use semseq::command::eval::EvalConfig;
use semseq::command::import::{ImportOptions, Timing, DEFAULT_TOPIC, DEFAULT_VIDEO_TOPIC};
use semseq::command::request::DescriptorConfig;
use semseq::command::run::RunConfig;
use semseq::command::sweep::{RValue, SweepConfig};
use semseq::descriptor::Distance;
use semseq::descriptor_source::DescriptorSource;
use semseq::error::{Error, Result};
use semseq::input::ground_truth::GroundTruthSource;
use semseq::input::{InputSpec, SourceCrop, TimeWindow};
use semseq::model::{Backend, Transform};
use semseq::output::sidecar::ChunkCompression;
use semseq::params::{
    Arithmetic, Decoding, DifferenceScale, NormMode, Params, Preset, ReportedIndex, VarianceRule, ZeroVariance,
};
use semseq::setting::Setting;
use semseq::types::Method;

/// A value parser for one of the library's named choices: the names are listed in `--help` and
/// in clap's error for a wrong one, with `help[i]` beside the i-th (if given), and parsed by
/// the library's `FromStr`.
fn named<T>(
    all: &'static [T],
    name: fn(T) -> &'static str,
    help: &'static [&'static str],
) -> impl TypedValueParser<Value = T>
where
    T: Copy + Send + Sync + 'static + std::str::FromStr<Err = String>,
{
    let values = all.iter().enumerate().map(move |(i, v)| {
        let pv = PossibleValue::new(name(*v));
        match help.get(i) {
            Some(h) => pv.help(*h),
            None => pv,
        }
    });
    PossibleValuesParser::new(values).try_map(|s: String| s.parse::<T>())
}

#[derive(Debug, Parser)]
#[command(name = "semseq", version, about = "Semantic SeqSLAM over MCAP traversals (Garg et al., IROS 2017)")]
pub struct Cli {
    /// More log output on stderr (-v info, -vv debug).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

// RunArgs is large, but the enum is built once per process: boxing would only add noise.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Match a query traversal against a reference traversal and write the results.
    Run(RunArgs),
    /// Precision-recall of a finished OUT_DIR against ground truth: JSON report and PNG plots.
    Eval(EvalArgs),
    /// Vanilla and semantic over a grid of window R and patch side P: max F1 against R (Fig. 6).
    Sweep(SweepArgs),
    /// Pack an image folder (foxglove.CompressedImage, bytes copied) or an MP4 video (foxglove.CompressedVideo, not
    /// re-encoded) into a traversal recording.
    Import(ImportArgs),
    /// Describe a recording: channels, counts, duration, images, attributes, semseq outputs.
    Info(InfoArgs),
    /// Run an ONNX scene-attribute model on every frame of a recording and write the vectors as
    /// a semseq.SceneAttributes channel (what `semseq run --attributes ATTRS.mcap` reads).
    Attributes(AttributesArgs),
    /// Run an ONNX descriptor model (NetVLAD, CosPlace, ...) on every frame of a recording and
    /// write the vectors: DESC.mcap (semseq.Descriptor) or DESC.npy (N x D float32, frame order),
    /// what `semseq run --descriptor` reads.
    Descriptors(DescriptorsArgs),
    /// Compare two semseq outputs (OUT_DIRs or sidecars) for regression tests: exit 0 equal
    /// within tolerance, 1 they differ, 2 error.
    Diff(DiffArgs),
    /// Write a Foxglove (or Lichtblick) layout for a run's sidecars: the query image beside each
    /// method's matched image (run with --matched-images), score, matched reference index,
    /// acceptance and the reference's segments (docs/foxglove.md).
    Layout(LayoutArgs),
    /// Assemble the parts of a sharded run (`semseq run --query-shard K/N`, one OUT_DIR per shard)
    /// into the OUT_DIR of the one-process run, byte for byte (docs/distributed.md).
    Merge(MergeArgs),
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The part directories, one per shard, in any order.
    #[arg(value_name = "PART", required = true)]
    pub parts: Vec<PathBuf>,
    /// The output directory (refused if it exists, unless --force).
    #[arg(long, value_name = "OUT_DIR")]
    pub out: PathBuf,
    /// Replace OUT_DIR if semseq wrote it (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
}

impl MergeArgs {
    pub fn into_config(self) -> semseq::command::merge::MergeConfig {
        semseq::command::merge::MergeConfig { parts: self.parts, out: self.out, force: self.force }
    }
}

#[derive(Debug, Args)]
pub struct LayoutArgs {
    /// The layout file to write (refused if it exists, unless --force).
    #[arg(short = 'o', long = "out", value_name = "FILE.json")]
    pub out: PathBuf,
    /// The methods of the run the layout is for: semantic, vanilla or both (as `semseq run --method`).
    #[arg(long, value_enum, default_value = "both")]
    pub method: MethodArg,
    /// Replace FILE if it is a layout semseq wrote (unchanged); anything else is refused.
    #[arg(long)]
    pub force: bool,
}

impl LayoutArgs {
    pub fn into_config(self) -> semseq::command::layout::LayoutConfig {
        semseq::command::layout::LayoutConfig { out: self.out, methods: self.method.methods(), force: self.force }
    }
}

impl MethodArg {
    /// The methods, in the order `semseq run` runs them.
    pub fn methods(self) -> Vec<Method> {
        match self {
            MethodArg::Semantic => vec![Method::Semantic],
            MethodArg::Vanilla => vec![Method::Vanilla],
            MethodArg::Both => vec![Method::Vanilla, Method::Semantic],
        }
    }
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The image folder (not searched recursively); files are taken in natural order
    /// (Image2.jpg before Image10.jpg). Files that are not JPEG, PNG or WebP are skipped. Or an
    /// MP4 file with H.264 or AV1 video: its access units become foxglove.CompressedVideo messages,
    /// copied (not re-encoded), logged at the MP4's own times from --start.
    #[arg(value_name = "FOLDER|VIDEO.mp4")]
    pub folder: PathBuf,
    /// The recording to write (refused if it exists, unless --force).
    #[arg(short = 'o', long = "out", value_name = "OUT.mcap")]
    pub out: PathBuf,
    /// Import only the files whose name matches: * any run, ? one character, [a-z] [!0-9] sets,
    /// e.g. '*.png' (quote it). Default: every file except hidden ones.
    #[arg(long, value_name = "PATTERN")]
    pub glob: Option<String>,
    /// Frame rate of the folder in Hz: image k is logged at START + k / HZ (with --every the kept
    /// frames are N / HZ apart). Default 1. Not for a video (it has its own times).
    #[arg(long, value_name = "HZ", conflicts_with = "times")]
    pub rate: Option<f64>,
    /// Log time of the first image (of a video: its first frame), in seconds since the Unix
    /// epoch (decimal allowed). Default 0.
    #[arg(long, value_name = "SECONDS", value_parser = parse_seconds_arg, conflicts_with = "times")]
    pub start: Option<u64>,
    /// CSV of log times instead of --rate: one time in seconds per image (first column), in
    /// natural file order (a video: per frame, in decoding order), before --every; a header line
    /// is allowed.
    #[arg(long, value_name = "CSV")]
    pub times: Option<PathBuf>,
    /// Keep every N-th image. A video keeps all its access units (inter frames depend on
    /// earlier ones) and records N as channel metadata semseq.every: semseq run keeps every
    /// N-th decoded frame.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub every: usize,
    /// Image topic. Default /camera/image/compressed, for a video /camera/video.
    #[arg(long)]
    pub topic: Option<String>,
    /// Scene attributes: one row of D numbers in [0, 1] per image (natural order, before
    /// --every), optionally a header line of D names; written as semseq.SceneAttributes.
    #[arg(long, value_name = "CSV")]
    pub attributes: Option<PathBuf>,
    /// Ground truth (query_index,reference_index, or query_index then a space-separated list),
    /// indexing the imported frames; written on /semseq/ground_truth.
    #[arg(long, value_name = "CSV")]
    pub ground_truth: Option<PathBuf>,
    /// Crop x0,y0,x1,y1 (0-based, inclusive, source pixels): checked against the images and
    /// recorded as channel metadata semseq.crop (the encoded bytes are copied whole); semseq run
    /// crops each decoded frame to it before the resize (--source-crop overrides).
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = parse_crop)]
    pub crop: Option<[usize; 4]>,
    /// Replace OUT.mcap if it exists (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub frames: FrameBudgetArgs,
}

/// `--max-frame-pixels`, where frames are decoded (or, for `semseq import`, their headers read).
#[derive(Debug, Args)]
pub struct FrameBudgetArgs {
    /// Largest frame, width x height in pixels: a larger one is refused from its header before
    /// anything is allocated for it (a PNG of a few KB can declare 20000x20000).
    #[arg(long, value_name = "PIXELS", default_value_t = semseq::input::image::DEFAULT_MAX_FRAME_PIXELS,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub max_frame_pixels: u64,
}

fn parse_seconds_arg(s: &str) -> std::result::Result<u64, String> {
    semseq::command::import::parse_seconds(s)
        .ok_or_else(|| format!("{s:?}: expected non-negative decimal seconds, e.g. 1700000000.5"))
}

impl ImportArgs {
    /// The import request these arguments stand for (checked by [`semseq::command::import::import`]):
    /// a file is a video, whose times are its own unless --rate (refused there) or --times.
    pub fn into_options(self) -> ImportOptions {
        let video = self.folder.is_file();
        let start_ns = self.start.unwrap_or(0);
        let timing = match (self.times, self.rate) {
            (Some(p), _) => Timing::Times(p),
            (None, Some(hz)) => Timing::Rate { hz, start_ns },
            (None, None) if video => Timing::Stamps { start_ns },
            (None, None) => Timing::Rate { hz: 1.0, start_ns },
        };
        let default_topic = if video { DEFAULT_VIDEO_TOPIC } else { DEFAULT_TOPIC };
        ImportOptions {
            folder: self.folder,
            out: self.out,
            glob: self.glob,
            timing,
            every: self.every,
            topic: self.topic.unwrap_or_else(|| default_topic.to_string()),
            attributes: self.attributes,
            ground_truth: self.ground_truth,
            crop: self.crop,
            force: self.force,
            max_frame_pixels: self.frames.max_frame_pixels,
        }
    }
}

#[derive(Debug, Args)]
pub struct AttributesArgs {
    /// The recording whose frames are labelled (an MCAP file or a ROS bag, as --reference).
    #[arg(value_name = "REC.mcap")]
    pub recording: PathBuf,
    /// The ONNX model: one float32 input [N, 3, H, W], D outputs per frame; MODEL.json beside
    /// it (if present) gives mean, std, names, input_size, labels and transform (docs/models.md).
    #[arg(long, value_name = "MODEL.onnx")]
    pub model: PathBuf,
    /// The attribute recording to write (refused if it exists, unless --force).
    #[arg(short = 'o', long = "out", value_name = "ATTRS.mcap")]
    pub out: PathBuf,
    /// Image topic (when the recording has more than one image channel).
    #[arg(long)]
    pub image_topic: Option<String>,
    /// Topic of the attribute channel written.
    #[arg(long, default_value = semseq::format::SCENE_ATTRIBUTES_TOPIC)]
    pub topic: String,
    /// Map the outputs to [0, 1]: none, sigmoid, softmax or minmax (overrides the manifest).
    #[arg(long, value_name = "none|sigmoid|softmax|minmax")]
    pub attribute_transform: Option<Transform>,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Label every N-th frame only.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub every: u64,
    /// Replace ATTRS.mcap if it exists (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub frames: FrameBudgetArgs,
}

#[derive(Debug, Args)]
pub struct DescriptorsArgs {
    /// The recording whose frames are described (every frame of its image channel; an MCAP
    /// file or a ROS bag, as --reference).
    #[arg(value_name = "REC.mcap")]
    pub recording: PathBuf,
    /// The ONNX model: one float32 input [N, 3, H, W], one vector [N, D] out; MODEL.json beside
    /// it (if present) gives mean, std, input, output and input_size (docs/descriptors.md).
    #[arg(long, value_name = "MODEL.onnx")]
    pub model: PathBuf,
    /// The file to write (refused if it exists, unless --force): DESC.mcap or DESC.npy.
    #[arg(short = 'o', long = "out", value_name = "DESC.mcap|DESC.npy")]
    pub out: PathBuf,
    /// Image topic (when the recording has more than one image channel).
    #[arg(long)]
    pub image_topic: Option<String>,
    /// Topic of the descriptor channel written (DESC.mcap).
    #[arg(long, default_value = semseq::format::DESCRIPTOR_TOPIC)]
    pub topic: String,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Replace the output if it exists (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub frames: FrameBudgetArgs,
}

impl DescriptorsArgs {
    pub fn into_config(self) -> semseq::command::descriptors::DescriptorsConfig {
        semseq::command::descriptors::DescriptorsConfig {
            recording: self.recording,
            model: self.model,
            out: self.out,
            image_topic: self.image_topic,
            topic: self.topic,
            backend: self.engine.backend(),
            force: self.force,
            max_frame_pixels: self.frames.max_frame_pixels,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    Tract,
    Onnxruntime,
}

/// The engine of an attribute model (`semseq attributes`, `--attributes model:M.onnx`).
#[derive(Debug, Args)]
pub struct EngineArgs {
    /// Engine that runs the model: tract (pure Rust, built in) or onnxruntime (the ONNX
    /// Runtime library given by --onnxruntime-lib or ORT_DYLIB_PATH, loaded at run time).
    #[arg(long, value_enum, default_value = "tract")]
    pub model_backend: BackendArg,
    /// The ONNX Runtime shared library for --model-backend onnxruntime (default: $ORT_DYLIB_PATH),
    /// e.g. .../site-packages/onnxruntime/capi/libonnxruntime.so.1.32.0 from pip install onnxruntime.
    #[arg(long, value_name = "LIB.so")]
    pub onnxruntime_lib: Option<PathBuf>,
}

impl EngineArgs {
    pub fn backend(self) -> Backend {
        match self.model_backend {
            BackendArg::Tract => Backend::Tract,
            BackendArg::Onnxruntime => Backend::Onnxruntime(self.onnxruntime_lib),
        }
    }
}

impl AttributesArgs {
    pub fn into_config(self) -> semseq::command::attributes::AttributesConfig {
        semseq::command::attributes::AttributesConfig {
            recording: self.recording,
            model: self.model,
            out: self.out,
            image_topic: self.image_topic,
            topic: self.topic,
            transform: self.attribute_transform,
            backend: self.engine.backend(),
            every: self.every as usize,
            force: self.force,
            max_frame_pixels: self.frames.max_frame_pixels,
        }
    }
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// The recording to describe: an MCAP file, a ROS 2 bag directory, a directory of .mcap
    /// files or a ROS 1 .bag.
    #[arg(value_name = "FILE.mcap|BAG")]
    pub file: PathBuf,
    /// Print JSON (keys in a fixed order) instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    Semantic,
    Vanilla,
    Both,
}

/// One side's paths and its `--*-range` window.
fn input_spec(paths: Vec<PathBuf>, range: Option<String>, setting: Setting) -> Result<InputSpec> {
    let window = range.map(|r| TimeWindow::parse(&r, setting)).transpose()?;
    Ok(InputSpec { paths, window })
}

#[derive(Debug, Args)]
/// The inputs and options `semseq run` and `semseq sweep` share.
pub struct CommonArgs {
    /// The reference (database) traversal: an MCAP file, a ROS 2 bag directory (mcap or sqlite3
    /// storage), a directory of .mcap files or a ROS 1 .bag; repeat the flag to read several as
    /// one traversal, merged by log time (docs/inputs.md).
    #[arg(long, value_name = "REF", required = true)]
    pub reference: Vec<PathBuf>,
    /// The query traversal: the same forms as --reference.
    #[arg(long, value_name = "QUERY", required = true)]
    pub query: Vec<PathBuf>,
    /// Read only the reference's messages with START <= log time < END: seconds from its first
    /// message (either end may be omitted, e.g. 10..25.5, 10.., ..60), or absolute Unix seconds
    /// with the suffix u (1700000000.5u..).
    #[arg(long, value_name = "START..END", allow_hyphen_values = true)]
    pub reference_range: Option<String>,
    /// The query's time window, as --reference-range.
    #[arg(long, value_name = "START..END", allow_hyphen_values = true)]
    pub query_range: Option<String>,
    /// Which contrast enhancement: the HMM segment (semantic), the fixed window R (vanilla), or both.
    #[arg(long, value_enum, default_value = "both")]
    pub method: MethodArg,
    /// Parameter set; every parameter below overrides it.
    #[arg(long, default_value = "paper",
          value_parser = named(Preset::ALL, Preset::name, &["Garg et al. 2017, Table I.", "OpenSeqSLAM 2013, exactly."]))]
    pub preset: Preset,
    /// Image topic of both recordings (when a recording has more than one image channel).
    #[arg(long)]
    pub image_topic: Option<String>,
    /// Image topic of the reference recording.
    #[arg(long)]
    pub reference_image_topic: Option<String>,
    /// Image topic of the query recording.
    #[arg(long)]
    pub query_image_topic: Option<String>,
    /// Attribute topic of the reference (default: the channel with schema semseq.SceneAttributes).
    #[arg(long)]
    pub attribute_topic: Option<String>,
    /// Where the reference's scene attributes come from: `recorded` (its semseq.SceneAttributes
    /// channel), `model:MODEL.onnx` (an ONNX image model run on its colour frames, with
    /// MODEL.json beside it if present), ATTRS.mcap (the attribute channel of another recording,
    /// e.g. from `semseq attributes`), or `image-statistics` (a built-in lighting/texture
    /// stand-in, not a place classifier).
    #[arg(long, value_name = "recorded|model:M.onnx|ATTRS.mcap|image-statistics", default_value = "recorded")]
    pub attributes: SourceKind,
    /// Map raw attribute responses to [0, 1] instead of refusing values outside it: sigmoid,
    /// softmax (over a frame's D values), minmax (per frame, as the paper normalises them) or
    /// none. For a model it overrides the manifest's "transform".
    #[arg(long, value_name = "none|sigmoid|softmax|minmax")]
    pub attribute_transform: Option<Transform>,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Keep every N-th image of each traversal.
    #[arg(long, value_name = "N")]
    pub every: Option<usize>,
    /// Drop frames that cannot be decoded (corrupt JPEG/PNG, broken messages) and report how
    /// many, instead of failing; ground truth keeps indexing the recorded frames.
    #[arg(long)]
    pub skip_bad_frames: bool,
    /// Decode JPEG frames at reduced scale in the inverse DCT (1/2, 1/4 or 1/8, never below the
    /// resize target): faster on large JPEGs, grey values differ slightly from a full decode.
    #[arg(long)]
    pub jpeg_scaled_decode: bool,
    /// Crop each decoded frame before the resize, both traversals: x0,y0,x1,y1 (inclusive source
    /// pixels), or `none` for the whole frame. Default: the crop the image channel records
    /// (semseq import --crop), else none.
    #[arg(long, value_name = "X0,Y0,X1,Y1|none", value_parser = parse_source_crop)]
    pub source_crop: Option<SourceCrop>,
    #[command(flatten)]
    pub frames: FrameBudgetArgs,
    /// Number of HMM states N, or `auto`: the N in 1..=--max-states with the highest held-out
    /// log-likelihood (5 folds of interleaved 20-frame blocks).
    #[arg(long, value_name = "N|auto", value_parser = parse_states)]
    pub states: Option<StatesArg>,
    /// Largest N tried by --states auto.
    #[arg(long, value_name = "N")]
    pub max_states: Option<usize>,
    /// Minimum segment length L: runs of the HMM labels shorter than L frames (flicker) are
    /// merged into the neighbour with more posterior mass (default 4; 0 or 1 = off).
    #[arg(long, value_name = "L")]
    pub min_segment: Option<usize>,
    /// A given segmentation of the reference instead of the HMM: CSV rows first,last or first,last,label
    /// (0-based inclusive indices of the kept reference frames, covering them exactly; a header
    /// line is allowed) or an MCAP file with a /semseq/segment_boundary channel (e.g. a
    /// reference.semseq.mcap). The semantic method then needs no attributes.
    #[arg(long, value_name = "CSV|MCAP")]
    pub segments: Option<PathBuf>,
    /// Seed of the HMM's deterministic initialisation.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Baum-Welch iterations at most.
    #[arg(long, value_name = "N")]
    pub hmm_max_iter: Option<usize>,
    /// Restarts of the whole HMM fit (the best log-likelihood is kept).
    #[arg(long, value_name = "N")]
    pub hmm_restarts: Option<usize>,
    /// How the HMM labels the reference frames: posterior (the state of highest posterior per
    /// frame, default) or viterbi (the most likely state sequence).
    #[arg(long, value_parser = named(Decoding::ALL, Decoding::name, &[]))]
    pub hmm_decoding: Option<Decoding>,
    /// The HMM's variance update: hmmlearn (default) or murphy (Murphy's mixgauss_Mstep).
    #[arg(long, value_parser = named(VarianceRule::ALL, VarianceRule::name, &[]))]
    pub hmm_variance_rule: Option<VarianceRule>,
    /// The variance prior of the HMM's M-step (default 0.01).
    #[arg(long, value_name = "PRIOR")]
    pub hmm_covars_prior: Option<f64>,
    /// Baum-Welch stops when the gain in log-likelihood is below max(1e-3, TOL x |L|) (default
    /// 1e-8; Murphy's mhmm_em uses a relative change of 1e-4).
    #[arg(long, value_name = "TOL")]
    pub hmm_tol_rel: Option<f64>,
    /// Target image width after resizing.
    #[arg(long)]
    pub width: Option<usize>,
    /// Target image height after resizing.
    #[arg(long)]
    pub height: Option<usize>,
    /// Crop after resizing: x0,y0,x1,y1 (inclusive, 0-based).
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = parse_crop)]
    pub crop: Option<[usize; 4]>,
    /// Patch normalisation side P.
    #[arg(long, value_name = "P")]
    pub patch_size: Option<usize>,
    /// Patch normalisation mode.
    #[arg(long, value_parser = named(NormMode::ALL, NormMode::name,
          &["OpenSeqSLAM mode 1: 127 + round(z).", "OpenSeqSLAM mode 0: min..max -> 0..255."]))]
    pub norm_mode: Option<NormMode>,
    /// Precision of the contrast-enhancement window statistics.
    #[arg(long, value_parser = named(Arithmetic::ALL, Arithmetic::name, &[]))]
    pub arithmetic: Option<Arithmetic>,
    /// Contrast-enhancement window R (vanilla).
    #[arg(long, value_name = "R")]
    pub window: Option<usize>,
    /// What a zero-variance window gives.
    #[arg(long, value_parser = named(ZeroVariance::ALL, ZeroVariance::name, &[]))]
    pub zero_variance: Option<ZeroVariance>,
    /// What the difference matrix is divided by.
    #[arg(long, value_parser = named(DifferenceScale::ALL, DifferenceScale::name, &[]))]
    pub difference_scale: Option<DifferenceScale>,
    /// Image-offset matching: compare each pair over horizontal shifts of up to PX pixels and
    /// keep the smallest difference (default 0: off). Not with --block-queries.
    #[arg(long, value_name = "PX")]
    pub offset_search: Option<usize>,
    /// Sequence length ds (rounded up to even, as OpenSeqSLAM does).
    #[arg(long)]
    pub ds: Option<usize>,
    /// Lowest trajectory velocity.
    #[arg(long)]
    pub vmin: Option<f64>,
    /// Highest trajectory velocity.
    #[arg(long)]
    pub vmax: Option<f64>,
    /// Half-width of the window excluded around the best match for the uniqueness ratio (Rwindow/2).
    #[arg(long)]
    pub exclusion_radius: Option<usize>,
    /// Accept a match when its uniqueness ratio is at most this.
    #[arg(long)]
    pub threshold: Option<f64>,
    /// Which reference index a match reports.
    #[arg(long, value_parser = named(ReportedIndex::ALL, ReportedIndex::name, &[]))]
    pub reported_index: Option<ReportedIndex>,
    /// Sequence candidates kept per query, distinct places best first, written on
    /// /semseq/<method>/candidates for Recall@K (default 20; 0: no candidates channel).
    #[arg(long, value_name = "K")]
    pub candidates: Option<usize>,
    /// Ground truth: a CSV (query_index,reference_index, or query_index then a space-separated
    /// list), an MCAP file with a semseq.GroundTruth channel, `query` (that channel in the query
    /// recording), `identity` (frame-aligned traversals), or gps:RADIUS / pose:RADIUS (the
    /// reference frames within RADIUS metres of the query frame, from the recordings' GNSS fixes
    /// or poses).
    #[arg(long, value_name = "CSV|MCAP|query|identity|gps:RADIUS|pose:RADIUS")]
    pub ground_truth: Option<GroundTruthSource>,
    /// The position channel of --ground-truth gps:/pose: in both recordings (default: the only
    /// one of its kind).
    #[arg(long, value_name = "TOPIC")]
    pub position_topic: Option<String>,
    /// A match is correct within this many reference frames.
    #[arg(long)]
    pub tolerance: Option<usize>,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Output directory (created; refused if it exists, unless --force).
    #[arg(long, value_name = "OUT_DIR")]
    pub out: PathBuf,
    /// Write full copies of the inputs with the derived channels added, instead of sidecars.
    #[arg(long)]
    pub embed: bool,
    /// Do not write the Rerun recording.
    #[arg(long)]
    pub no_rrd: bool,
    /// Largest width or height, in pixels, of a matrix or image in the Rerun recording; larger
    /// ones are block-averaged down (keeps long traversals viewable).
    #[arg(long, value_name = "PIXELS", default_value_t = semseq::command::run::DEFAULT_RRD_MAX_SIDE, value_parser = parse_max_side)]
    pub rrd_max_side: usize,
    /// Replace OUT_DIR if it exists and semseq wrote it (only once the new one is complete);
    /// anything else is refused.
    #[arg(long)]
    pub force: bool,
    /// Streaming mode for long traversals: compute and write D in blocks of N queries, so that
    /// memory grows with n x (ds + N) instead of n x m. Same matches and rows; needs --no-rrd.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub block_queries: Option<u64>,
    /// The rows of D and of each enhanced matrix in the query sidecar: `pooled` (default: at most
    /// 2048 values per row, the smallest of each group, for display; a reference of at most 2048
    /// frames keeps its full rows), `full` (every value: 3.6 GB per matrix at 30 000 x 30 000) or
    /// `none`. Matches, candidates and segments are always complete
    #[arg(long, value_name = "full|pooled|none", value_parser = parse_rows_mode, default_value = "pooled")]
    pub difference_rows: semseq::output::rows::RowsMode,
    /// Compute only shard K of N of the queries (0 <= K < N; contiguous, as even as possible), with
    /// the ds/2 query frames of context each side, and write a partial OUT_DIR that `semseq merge`
    /// assembles with the others into the sidecars of the one-process run. Streams; needs --no-rrd
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub query_shard: Option<(usize, usize)>,
    /// The phase before the shards of a sharded run: segment the reference once and write the
    /// segmentation (and the reference sidecar) into OUT_DIR for --segmentation-from; no D. Needs
    /// --no-rrd
    #[arg(long)]
    pub segment_only: bool,
    /// With --query-shard: take the segmentation a --segment-only run of the same request wrote
    /// into DIR instead of fitting the HMM in every shard (the same bytes either way)
    #[arg(long, value_name = "DIR")]
    pub segmentation_from: Option<PathBuf>,
    /// Stream (as --block-queries 384) when the whole matrices would take more than this much
    /// memory: 4 bytes x reference x query frames x (1 + methods). Then no .rrd is written.
    /// Bytes, or with a suffix: 512M, 2G, 1.5GiB
    #[arg(long, value_name = "SIZE", value_parser = parse_size, default_value = "2G")]
    pub memory_budget: u64,
    /// Also write D and each enhanced matrix whole, as one 32FC1 foxglove.RawImage each (for
    /// Foxglove's Image panel); the rows already hold every value, so this doubles the sidecar.
    /// Not with --block-queries, which never holds the whole matrix.
    #[arg(long)]
    pub matrix_images: bool,
    /// Also write the query frames and the reference frame each one matched (its best candidate,
    /// accepted or not) as small JPEGs in the query sidecar: /semseq/query_image and
    /// /semseq/<method>/matched_image (foxglove.CompressedImage at the query's log time), so
    /// Foxglove shows query | match | score from that file alone (docs/foxglove.md).
    #[arg(long)]
    pub matched_images: bool,
    /// Largest width or height of a --matched-images thumbnail, in pixels; smaller frames keep
    /// their size.
    #[arg(long, value_name = "PIXELS", default_value_t = semseq::output::thumbnail::DEFAULT_MAX_SIDE, value_parser = parse_max_side, requires = "matched_images")]
    pub matched_image_max_side: usize,
    /// JPEG quality of the --matched-images thumbnails, 1..=100.
    #[arg(long, value_name = "Q", default_value_t = semseq::output::thumbnail::DEFAULT_QUALITY, value_parser = clap::value_parser!(u8).range(1..=100), requires = "matched_images")]
    pub matched_image_quality: u8,
    /// Chunk compression of the outputs: auto (none for sidecars, whose matrix rows are
    /// floats that zstd shrinks by only ~15%; zstd with --embed), zstd (level 1, two workers;
    /// for archiving), lz4, or none.
    #[arg(long, value_enum, default_value_t = CompressionArg::Auto)]
    pub compression: CompressionArg,
    /// Compute D from learned descriptors instead of SeqSLAM's pixel differences:
    /// model:MODEL.onnx (run on both traversals' colour frames, with --model-backend), DESC.mcap
    /// (a semseq.Descriptor channel, as `semseq descriptors` writes) or FILE.npy (N x D, one row
    /// per frame of the image channel). A file holds the reference's: add --query-descriptor.
    #[arg(long, value_name = "SOURCE")]
    pub descriptor: Option<DescriptorSource>,
    /// The query's descriptors, when they come from elsewhere (same forms as --descriptor).
    #[arg(long, value_name = "SOURCE", requires = "descriptor")]
    pub query_descriptor: Option<DescriptorSource>,
    /// How descriptors are compared: cosine (D = 1 - cos, descriptors L2-normalised) or l2.
    #[arg(long, value_name = "cosine|l2", requires = "descriptor")]
    pub distance: Option<Distance>,
}

/// `--compression` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CompressionArg {
    Auto,
    Zstd,
    Lz4,
    None,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A directory written by `semseq run`.
    #[arg(value_name = "OUT_DIR")]
    pub out_dir: PathBuf,
    /// Ground truth: CSV, an MCAP file with a semseq.GroundTruth channel, `query`, `identity`,
    /// gps:RADIUS or pose:RADIUS (metres; the recordings' positions, --reference and --query).
    #[arg(long, value_name = "CSV|MCAP|query|identity|gps:RADIUS|pose:RADIUS")]
    pub ground_truth: GroundTruthSource,
    /// The query recording, for `--ground-truth query`, gps: or pose: when OUT_DIR holds
    /// sidecars (not --embed); repeat it for a query of several files, as given to the run (the
    /// run's --query-range applies).
    #[arg(long, value_name = "QUERY")]
    pub query: Vec<PathBuf>,
    /// The reference recording, for `--ground-truth gps:` or pose: when OUT_DIR holds sidecars;
    /// repeatable like --query.
    #[arg(long, value_name = "REFERENCE")]
    pub reference: Vec<PathBuf>,
    /// The position channel of gps:/pose: in both recordings (default: the only one of its kind).
    #[arg(long, value_name = "TOPIC")]
    pub position_topic: Option<String>,
    /// A match is correct within this many reference frames (default: the run's).
    #[arg(long)]
    pub tolerance: Option<usize>,
    /// Where to write eval.json and the plots (default: OUT_DIR).
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct DiffArgs {
    /// The expected output: an OUT_DIR of `semseq run`, or one sidecar MCAP.
    #[arg(value_name = "GOLDEN")]
    pub golden: PathBuf,
    /// The output to check, of the same kind.
    #[arg(value_name = "ACTUAL")]
    pub actual: PathBuf,
    /// Largest accepted absolute difference of a match score (uniqueness ratio) or posterior.
    #[arg(long, value_name = "ABS", default_value_t = semseq::command::diff::DEFAULT_SCORE_TOLERANCE)]
    pub score_tolerance: f64,
    /// Largest accepted relative difference of a matrix element: |a - b| <= TOL * max(1, |a|, |b|).
    #[arg(long, value_name = "REL", default_value_t = semseq::command::diff::DEFAULT_MATRIX_TOLERANCE)]
    pub matrix_tolerance: f64,
    /// Count a different semseq version in the run metadata as a difference.
    #[arg(long)]
    pub strict_version: bool,
    /// A run-metadata entry not to compare (repeatable), e.g. reference_file.
    #[arg(long, value_name = "KEY")]
    pub ignore_metadata: Vec<String>,
    /// How many differences to list per section.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub examples: usize,
    /// Print the report as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

impl DiffArgs {
    pub fn into_config(self) -> semseq::command::diff::DiffConfig {
        semseq::command::diff::DiffConfig {
            golden: self.golden,
            actual: self.actual,
            score_tolerance: self.score_tolerance,
            matrix_tolerance: self.matrix_tolerance,
            strict_version: self.strict_version,
            ignore_metadata: self.ignore_metadata,
            examples: self.examples,
        }
    }
}

#[derive(Debug, Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Directory for sweep.json and sweep.png (created; refused if it exists, unless --force).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Replace DIR if it exists and semseq wrote it (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
    /// Windows R of the vanilla method; `n` is the reference length (default 5,...,640 below n, and n).
    #[arg(long, value_name = "R,...", value_delimiter = ',')]
    pub r_values: Option<Vec<RValue>>,
    /// Patch sides P.
    #[arg(long, value_name = "P,...", value_delimiter = ',', default_values_t = [2usize, 4, 8, 16])]
    pub p_values: Vec<usize>,
}

/// `--states`: a number of states, or `auto`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatesArg {
    Fixed(usize),
    Auto,
}

fn parse_states(s: &str) -> std::result::Result<StatesArg, String> {
    if s.eq_ignore_ascii_case("auto") {
        return Ok(StatesArg::Auto);
    }
    s.trim().parse::<usize>().map(StatesArg::Fixed).map_err(|_| format!("{s:?}: expected a number of states or `auto`"))
}

fn parse_source_crop(s: &str) -> std::result::Result<SourceCrop, String> {
    if s.trim().eq_ignore_ascii_case("none") {
        return Ok(SourceCrop::Whole);
    }
    parse_crop(s).map(SourceCrop::Rect)
}

fn parse_crop(s: &str) -> std::result::Result<[usize; 4], String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|x| x.trim().parse::<usize>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("{s:?}: expected four non-negative integers x0,y0,x1,y1"))?;
    <[usize; 4]>::try_from(v).map_err(|_| format!("{s:?}: expected exactly four numbers x0,y0,x1,y1"))
}

fn parse_max_side(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("{s:?}: expected a positive number of pixels")),
    }
}

/// `--query-shard K/N`.
fn parse_shard(s: &str) -> std::result::Result<(usize, usize), String> {
    let (k, n) = s.split_once('/').ok_or_else(|| format!("{s:?}: expected K/N, e.g. 0/4"))?;
    let num =
        |v: &str| v.trim().parse::<usize>().map_err(|_| format!("{s:?}: expected K/N with whole numbers, e.g. 0/4"));
    Ok((num(k)?, num(n)?))
}

/// `--difference-rows`.
fn parse_rows_mode(s: &str) -> std::result::Result<semseq::output::rows::RowsMode, String> {
    semseq::output::rows::RowsMode::parse(s).ok_or_else(|| format!("{s:?}: expected full, pooled or none"))
}

/// A size in bytes: a number with an optional suffix K, M, G, T (powers of 1024; `KiB`, `MB`
/// and the like read the same), e.g. `512M`, `2G`, `1.5GiB`.
pub fn parse_size(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim();
    let digits = t.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(t.len());
    let (num, unit) = t.split_at(digits);
    let value: f64 = num.parse().map_err(|_| format!("{s:?}: expected a size such as 512M or 2G"))?;
    let scale = match unit.trim().to_ascii_lowercase().trim_end_matches("ib").trim_end_matches('b') {
        "" => 1u64,
        "k" => 1 << 10,
        "m" => 1 << 20,
        "g" => 1 << 30,
        "t" => 1 << 40,
        _ => return Err(format!("{s:?}: unknown unit {unit:?} (K, M, G or T)")),
    };
    let bytes = value * scale as f64;
    if !(bytes >= 1.0 && bytes < u64::MAX as f64) {
        return Err(format!("{s:?}: expected a size of at least 1 byte"));
    }
    Ok(bytes as u64)
}

impl RunArgs {
    /// The checked configuration these arguments stand for.
    pub fn into_config(self) -> Result<RunConfig> {
        let mut cfg = self.common.into_config(self.out, self.embed, !self.no_rrd, self.force)?;
        cfg.block_queries = self.block_queries.map(|b| b as usize);
        cfg.difference_rows = self.difference_rows;
        cfg.memory_budget = self.memory_budget;
        cfg.query_shard = self.query_shard;
        cfg.segment_only = self.segment_only;
        cfg.segmentation_from = self.segmentation_from;
        cfg.rrd_max_side = self.rrd_max_side;
        cfg.matrix_images = self.matrix_images;
        cfg.matched_images = self.matched_images.then_some(semseq::output::thumbnail::ThumbnailOptions {
            max_side: self.matched_image_max_side,
            quality: self.matched_image_quality,
        });
        cfg.descriptors = self.descriptor.map(|reference| DescriptorConfig {
            reference,
            query: self.query_descriptor,
            distance: self.distance.unwrap_or_default(),
        });
        cfg.compression = match self.compression {
            CompressionArg::Auto => None,
            CompressionArg::Zstd => Some(ChunkCompression::Zstd),
            CompressionArg::Lz4 => Some(ChunkCompression::Lz4),
            CompressionArg::None => Some(ChunkCompression::None),
        };
        Ok(cfg)
    }
}

impl CommonArgs {
    /// The checked configuration of these options with the given output settings.
    pub fn into_config(self, out: PathBuf, embed: bool, rrd: bool, force: bool) -> Result<RunConfig> {
        let mut p = Params::preset(self.preset);
        macro_rules! set {
            ($opt:expr, $field:expr) => {
                if let Some(v) = $opt {
                    $field = v;
                }
            };
        }
        set!(self.every, p.every);
        match self.states {
            Some(StatesArg::Fixed(n)) => {
                p.segment.n_states = n;
                p.segment.auto_states = false;
            }
            Some(StatesArg::Auto) => p.segment.auto_states = true,
            None => {}
        }
        set!(self.max_states, p.segment.max_states);
        if self.min_segment.is_some() {
            p.segment.min_segment = self.min_segment;
        }
        set!(self.seed, p.segment.seed);
        set!(self.hmm_max_iter, p.segment.max_iter);
        set!(self.hmm_restarts, p.segment.restarts);
        set!(self.hmm_decoding, p.segment.decoding);
        set!(self.hmm_variance_rule, p.segment.variance_rule);
        set!(self.hmm_covars_prior, p.segment.covars_prior);
        set!(self.hmm_tol_rel, p.segment.tol_rel);
        set!(self.norm_mode, p.preprocess.norm_mode);
        set!(self.arithmetic, p.enhance.arithmetic);
        set!(self.width, p.preprocess.width);
        set!(self.height, p.preprocess.height);
        set!(self.patch_size, p.preprocess.patch_size);
        set!(self.window, p.enhance.window);
        set!(self.ds, p.search.ds);
        set!(self.vmin, p.search.vmin);
        set!(self.vmax, p.search.vmax);
        set!(self.exclusion_radius, p.search.exclusion_radius);
        set!(self.threshold, p.search.threshold);
        set!(self.tolerance, p.tolerance);
        if self.crop.is_some() {
            p.preprocess.crop = self.crop;
        }
        set!(self.zero_variance, p.enhance.zero_variance);
        set!(self.difference_scale, p.difference.scale);
        set!(self.offset_search, p.difference.offset);
        set!(self.reported_index, p.search.reported_index);
        set!(self.candidates, p.search.candidates);
        p.validate()?;
        let methods = self.method.methods();
        if self.image_topic.is_some() && (self.reference_image_topic.is_some() || self.query_image_topic.is_some()) {
            return Err(Error::InvalidParameter(
                "give either --image-topic or the per-side --reference-image-topic / --query-image-topic".into(),
            ));
        }
        // The library's defaults, and what the flags set.
        let reference = input_spec(self.reference, self.reference_range, Setting::ReferenceRange)?;
        let mut cfg =
            RunConfig::new(reference, input_spec(self.query, self.query_range, Setting::QueryRange)?, out, methods, p);
        cfg.reference_image_topic = self.reference_image_topic.or(self.image_topic.clone());
        cfg.query_image_topic = self.query_image_topic.or(self.image_topic);
        cfg.attribute_topic = self.attribute_topic;
        cfg.attributes = self.attributes;
        cfg.attribute_transform = self.attribute_transform;
        cfg.model_backend = self.engine.backend();
        cfg.segments = self.segments;
        cfg.ground_truth = self.ground_truth;
        cfg.position_topic = self.position_topic;
        cfg.skip_bad_frames = self.skip_bad_frames;
        cfg.jpeg_scaled_decode = self.jpeg_scaled_decode;
        cfg.source_crop = self.source_crop.unwrap_or_default();
        cfg.max_frame_pixels = self.frames.max_frame_pixels;
        cfg.embed = embed;
        cfg.rrd = rrd;
        cfg.force = force;
        Ok(cfg)
    }
}

impl EvalArgs {
    pub fn into_config(self) -> EvalConfig {
        EvalConfig {
            out_dir: self.out_dir,
            ground_truth: self.ground_truth,
            query: self.query,
            reference: self.reference,
            position_topic: self.position_topic,
            tolerance: self.tolerance,
            report: self.report,
        }
    }
}

impl SweepArgs {
    /// The checked sweep request (the run options with `--out` as the report directory).
    pub fn into_config(self) -> Result<SweepConfig> {
        if self.common.ground_truth.is_none() {
            return Err(Error::InvalidParameter("semseq sweep needs --ground-truth".into()));
        }
        Ok(SweepConfig {
            run: self.common.into_config(self.out, false, false, self.force)?,
            r_values: self.r_values,
            p_values: self.p_values,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<RunConfig> {
        let cli = Cli::try_parse_from(args).expect("parses");
        match cli.command {
            Command::Run(r) => r.into_config(),
            other => panic!("not run: {other:?}"),
        }
    }

    #[test]
    fn repeated_inputs_and_time_windows() {
        let base = ["semseq", "run", "--reference", "a.mcap", "--reference", "bag/", "--query", "q.bag", "--out", "o"];
        let c = parse(&base).unwrap();
        assert_eq!(c.reference.paths, vec![PathBuf::from("a.mcap"), PathBuf::from("bag/")]);
        assert_eq!((c.reference.window.as_ref(), c.query.paths.len()), (None, 1));
        let c =
            parse(&[&base[..], &["--query-range", "1700000000.5u..", "--reference-range", "..60"]].concat()).unwrap();
        assert_eq!(c.query.window.as_ref().unwrap().resolve(0), (1_700_000_000_500_000_000, None));
        assert_eq!(c.reference.window.as_ref().unwrap().resolve(5), (0, Some(60_000_000_005)));
        let e: anyhow::Error = parse(&[&base[..], &["--query-range", "ten..20"]].concat()).unwrap_err().into();
        assert!(crate::exit::message(&e).contains("--query-range \"ten..20\""), "{}", crate::exit::message(&e));
    }

    #[test]
    fn defaults_and_overrides() {
        let c = parse(&["semseq", "run", "--reference", "a.mcap", "--query", "b.mcap", "--out", "o"]).unwrap();
        assert_eq!(c.params, Params::preset(Preset::Paper));
        assert_eq!(c.methods, vec![Method::Vanilla, Method::Semantic]);
        assert!(c.rrd);
        let c = parse(&[
            "semseq",
            "run",
            "--reference",
            "a",
            "--query",
            "b",
            "--out",
            "o",
            "--preset",
            "openseqslam",
            "--method",
            "vanilla",
            "--ds",
            "12",
            "--crop",
            "1,2,30,20",
            "--image-topic",
            "/cam",
        ])
        .unwrap();
        assert_eq!(c.params.search.ds, 12);
        assert_eq!(c.params.preprocess.patch_size, 8);
        assert_eq!(c.params.preprocess.crop, Some([1, 2, 30, 20]));
        assert_eq!(c.reference_image_topic.as_deref(), Some("/cam"));
        assert_eq!(c.query_image_topic.as_deref(), Some("/cam"));
    }

    #[test]
    fn hmm_offset_and_source_crop_options() {
        use semseq::params::{Decoding, VarianceRule};
        let base = ["semseq", "run", "--reference", "a", "--query", "b", "--out", "o"];
        let c = parse(&base).unwrap();
        assert_eq!(
            (c.params.segment.decoding, c.params.segment.variance_rule),
            (Decoding::Posterior, VarianceRule::Hmmlearn)
        );
        assert_eq!(c.source_crop, SourceCrop::Recorded);
        let mut args = base.to_vec();
        args.extend(["--hmm-decoding", "viterbi", "--hmm-variance-rule", "murphy", "--hmm-covars-prior", "0.05"]);
        args.extend(["--source-crop", "1,2,30,20"]);
        let c = parse(&args).unwrap();
        assert_eq!(
            (c.params.segment.decoding, c.params.segment.variance_rule),
            (Decoding::Viterbi, VarianceRule::Murphy)
        );
        assert_eq!(c.params.segment.covars_prior, 0.05);
        let mut args = base.to_vec();
        args.extend(["--hmm-tol-rel", "1e-4"]);
        assert_eq!(parse(&args).unwrap().params.segment.tol_rel, 1e-4);
        assert_eq!(c.source_crop, SourceCrop::Rect([1, 2, 30, 20]));
        let mut args = base.to_vec();
        args.extend(["--source-crop", "none"]);
        assert_eq!(parse(&args).unwrap().source_crop, SourceCrop::Whole);
        let mut args = base.to_vec();
        args.extend(["--offset-search", "10"]);
        assert_eq!(parse(&args).unwrap().params.difference.offset, 10);
        assert_eq!(c.params.difference.offset, 0, "off by default");
        assert!(Cli::try_parse_from(base.iter().chain(&["--hmm-decoding", "map"])).is_err());
    }

    #[test]
    fn rrd_max_side_option() {
        let base = ["semseq", "run", "--reference", "a", "--query", "b", "--out", "o"];
        assert_eq!(parse(&base).unwrap().rrd_max_side, semseq::command::run::DEFAULT_RRD_MAX_SIDE);
        let c = parse(&[&base[..], &["--rrd-max-side", "300"]].concat()).unwrap();
        assert_eq!(c.rrd_max_side, 300);
        for bad in ["0", "-1", "x"] {
            assert!(Cli::try_parse_from([&base[..], &["--rrd-max-side", bad]].concat()).is_err(), "{bad}");
        }
    }

    #[test]
    fn invalid_values_are_errors() {
        assert!(parse(&["semseq", "run", "--reference", "a", "--query", "b", "--out", "o", "--vmin", "2"]).is_err());
        assert!(
            parse(&["semseq", "run", "--reference", "a", "--query", "b", "--out", "o", "--patch-size", "1"]).is_err()
        );
        assert!(Cli::try_parse_from(["semseq", "run", "--reference", "a"]).is_err());
    }

    fn import(args: &[&str]) -> ImportOptions {
        let cli = Cli::try_parse_from(args).expect("parses");
        let Command::Import(a) = cli.command else { panic!("not the import command") };
        a.into_options()
    }

    #[test]
    fn import_arguments() {
        let o = import(&["semseq", "import", "imgs", "-o", "t.mcap"]);
        assert_eq!(o, ImportOptions::new("imgs", "t.mcap"));
        let o = import(&[
            "semseq",
            "import",
            "imgs",
            "--out",
            "t.mcap",
            "--rate",
            "10",
            "--start",
            "1700000000.25",
            "--every",
            "3",
            "--glob",
            "*.png",
            "--crop",
            "0,0,9,9",
            "--force",
        ]);
        assert_eq!(o.timing, Timing::Rate { hz: 10.0, start_ns: 1_700_000_000_250_000_000 });
        assert_eq!((o.every, o.glob.as_deref(), o.crop, o.force), (3, Some("*.png"), Some([0, 0, 9, 9]), true));
        let o = import(&["semseq", "import", "imgs", "-o", "t.mcap", "--times", "t.csv"]);
        assert_eq!(o.timing, Timing::Times("t.csv".into()));
        assert!(Cli::try_parse_from(["semseq", "import", "i", "-o", "t", "--times", "t.csv", "--rate", "2"]).is_err());
        assert!(Cli::try_parse_from(["semseq", "import", "i", "-o", "t", "--start", "-1"]).is_err());
        assert!(Cli::try_parse_from(["semseq", "import", "i"]).is_err());
        let cli = Cli::try_parse_from(["semseq", "info", "f.mcap", "--json"]).unwrap();
        assert!(matches!(cli.command, Command::Info(InfoArgs { json: true, .. })));
    }

    #[test]
    fn sweep_and_eval_share_the_run_options() {
        let cli = Cli::try_parse_from([
            "semseq",
            "sweep",
            "--reference",
            "a",
            "--query",
            "b",
            "--out",
            "o",
            "--ground-truth",
            "identity",
            "--r-values",
            "5,n",
            "--p-values",
            "4,8",
            "--ds",
            "10",
        ])
        .unwrap();
        let Command::Sweep(args) = cli.command else { panic!("not sweep") };
        let c = args.into_config().unwrap();
        assert_eq!(c.r_values, Some(vec![RValue::Frames(5), RValue::N]));
        assert_eq!(c.p_values, vec![4, 8]);
        assert_eq!(c.run.params.search.ds, 10);
        assert_eq!(c.run.ground_truth, Some(GroundTruthSource::Identity));
        assert!(!c.run.force, "sweep --out is not replaced without --force");
        let cli = Cli::try_parse_from(["semseq", "sweep", "--reference", "a", "--query", "b", "--out", "o"]).unwrap();
        let Command::Sweep(args) = cli.command else { panic!("not sweep") };
        assert_eq!(args.p_values, vec![2, 4, 8, 16]);
        assert!(args.into_config().is_err(), "no ground truth");
        let cli = Cli::try_parse_from(["semseq", "eval", "out", "--ground-truth", "gt.csv"]).unwrap();
        let Command::Eval(args) = cli.command else { panic!("not eval") };
        let c = args.into_config();
        assert_eq!(c.ground_truth, GroundTruthSource::File("gt.csv".into()));
        assert_eq!(c.out_dir, PathBuf::from("out"));
        assert!(Cli::try_parse_from(["semseq", "eval", "out"]).is_err());
    }
}
