//! The settings of a request, as the library names them in messages.
//!
//! The library speaks of its own fields ([`Params`](crate::params::Params),
//! [`RunConfig`](crate::command::run::RunConfig)), never of command-line flags: a message that names a
//! setting carries a [`Setting`] in a [`Message`], and a front end words it its own way (the
//! `semseq` binary as the flag that sets it, see [`Error::render`](crate::Error::render)).
//!
//! Some messages are made into plain text before they reach a front end: the free-text reason
//! inside an error (a CSV line that is wrong, a frame that cannot be decoded) and the warnings
//! the library logs. Those are worded when they are made, by [`Message::worded`], with the
//! wording a front end installed once at start-up ([`set_wording`]; the `semseq` binary installs
//! its flags). Without one, settings read as their fields.

use std::fmt;
use std::sync::OnceLock;

/// The wording [`set_wording`] installed.
static WORDING: OnceLock<fn(Setting) -> String> = OnceLock::new();

/// Install how settings are worded in messages made into text inside the library
/// ([`Message::worded`]). The first call wins; later calls are ignored, so a front end calls it
/// once, before any work.
pub fn set_wording(word: fn(Setting) -> String) {
    let _ = WORDING.set(word);
}

/// A setting a message can name. [`Setting::field`] is the library's name for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Setting {
    /// [`Params::every`](crate::params::Params::every).
    Every,
    /// `preprocess.crop`.
    Crop,
    /// `preprocess.patch_size` (P).
    PatchSize,
    /// `enhance.window` (R).
    Window,
    /// `search.ds`, the sequence length.
    Ds,
    /// `search.vmin`.
    Vmin,
    /// `search.vmax`.
    Vmax,
    /// `search.threshold`.
    Threshold,
    /// `search.candidates`, the sequence candidates kept per query.
    Candidates,
    /// `segment.n_states`.
    States,
    /// `segment.max_states`.
    MaxStates,
    /// `segment.max_iter`.
    HmmMaxIter,
    /// `segment.restarts`.
    HmmRestarts,
    /// `segment.covars_prior`, the HMM's variance prior.
    HmmCovarsPrior,
    /// `segment.tol_rel`, the relative part of the HMM's stopping rule.
    HmmTolRel,
    /// `difference.offset`, image-offset matching.
    OffsetSearch,
    /// The crop of each decoded frame before the resize (`ReadOptions::source_crop`).
    SourceCrop,
    /// The methods run ([`RunConfig::methods`](crate::command::run::RunConfig::methods)).
    Method,
    /// The image topic of a recording read alone (e.g. by `attributes`).
    ImageTopic,
    /// [`RunConfig::reference_image_topic`](crate::command::run::RunConfig::reference_image_topic).
    ReferenceImageTopic,
    /// [`RunConfig::query_image_topic`](crate::command::run::RunConfig::query_image_topic).
    QueryImageTopic,
    /// [`RunConfig::attribute_topic`](crate::command::run::RunConfig::attribute_topic).
    AttributeTopic,
    /// Replacing an existing output (`force`).
    Force,
    /// Not writing the Rerun recording (`rrd = false`).
    NoRrd,
    /// [`RunConfig::block_queries`](crate::command::run::RunConfig::block_queries), the streaming mode.
    BlockQueries,
    /// `--difference-rows`.
    DifferenceRows,
    /// `--memory-budget`.
    MemoryBudget,
    /// `--query-shard`.
    QueryShard,
    /// The part directories of `semseq merge`.
    Parts,
    /// `--segment-only`.
    SegmentOnly,
    /// `--segmentation-from`.
    SegmentationFrom,
    /// [`RunConfig::matrix_images`](crate::command::run::RunConfig::matrix_images).
    MatrixImages,
    /// [`RunConfig::matched_images`](crate::command::run::RunConfig::matched_images).
    MatchedImages,
    /// `matched_images.max_side`: the largest side of a thumbnail.
    MatchedImageMaxSide,
    /// `matched_images.quality`: the JPEG quality of the thumbnails.
    MatchedImageQuality,
    /// [`RunConfig::segments`](crate::command::run::RunConfig::segments), a given segmentation file.
    Segments,
    /// The file-name pattern of an import (`ImportOptions::glob`).
    Glob,
    /// The CSV of log times of an import (`ImportOptions::timing`).
    Times,
    /// The CSV of scene attributes of an import (`ImportOptions::attributes`).
    ImportAttributes,
    /// The frame rate of an imported folder (`ImportOptions::timing`, `Timing::Rate::hz`).
    ImportRate,
    /// The log time of an imported folder's first image (`Timing::Rate::start_ns`).
    ImportStart,
    /// The image topic an import writes (`ImportOptions::topic`).
    ImportTopic,
    /// The crop an import records (`ImportOptions::crop`).
    ImportCrop,
    /// [`RunConfig::ground_truth`](crate::command::run::RunConfig::ground_truth).
    GroundTruth,
    /// [`RunConfig::position_topic`](crate::command::run::RunConfig::position_topic): the
    /// position channel of `--ground-truth gps:` / `pose:`.
    PositionTopic,
    /// `enhance.zero_variance`: the enhanced row of a one-frame segment.
    ZeroVariance,
    /// The windows R a sweep runs (`SweepConfig::r_values`).
    SweepWindows,
    /// The patch sizes P a sweep runs (`SweepConfig::p_values`).
    SweepPatchSizes,
    /// Counting a different semseq version as a difference (`DiffConfig::strict_version`).
    StrictVersion,
    /// The largest frame decoded, in pixels (`ReadOptions::max_frame_pixels`).
    MaxFramePixels,
    /// Dropping frames that cannot be decoded instead of failing (`ReadOptions::skip_bad_frames`).
    SkipBadFrames,
    /// [`RunConfig::reference`](crate::command::run::RunConfig::reference), the reference recording.
    Reference,
    /// [`RunConfig::query`](crate::command::run::RunConfig::query), the query recording.
    Query,
    /// The reference's time window (`InputSpec::window` of `RunConfig::reference`).
    ReferenceRange,
    /// The query's time window (`InputSpec::window` of `RunConfig::query`).
    QueryRange,
    /// Copying the input recordings into the sidecars (`RunConfig::embed`).
    Embed,
    /// [`RunConfig::attributes`](crate::command::run::RunConfig::attributes) when it names a file.
    Attributes,
    /// [`RunConfig::attributes`](crate::command::run::RunConfig::attributes) when it names an
    /// attribute model.
    AttributeModel,
    /// The recording an attribute model is run on (`AttributesConfig::recording`).
    Recording,
    /// The attribute model of `semseq attributes` (`AttributesConfig::model`).
    Model,
    /// The image folder of an import (`ImportOptions::folder`).
    Folder,
    /// An output directory (`RunConfig::out`, `SweepConfig::out`).
    OutDir,
    /// An output recording (`ImportOptions::out`, `AttributesConfig::out`).
    OutFile,
    /// How raw attribute responses become [0, 1]
    /// ([`RunConfig::attribute_transform`](crate::command::run::RunConfig::attribute_transform),
    /// a [`Transform`](crate::model::Transform)).
    AttributeTransform,
    /// The engine of an attribute model
    /// ([`RunConfig::model_backend`](crate::command::run::RunConfig::model_backend), a
    /// [`Backend`](crate::model::Backend)).
    ModelBackend,
    /// The ONNX Runtime shared library ([`Backend::Onnxruntime`](crate::model::Backend::Onnxruntime)'s path).
    OnnxruntimeLib,
    /// Where the descriptors of both traversals come from
    /// ([`DescriptorConfig::reference`](crate::command::request::DescriptorConfig::reference)).
    Descriptor,
    /// Where the query's descriptors come from, when not from the same source
    /// ([`DescriptorConfig::query`](crate::command::request::DescriptorConfig::query)).
    QueryDescriptor,
    /// How descriptors are compared
    /// ([`DescriptorConfig::distance`](crate::command::request::DescriptorConfig::distance)).
    DescriptorDistance,
}

impl Setting {
    /// The library's name for the setting: the field that holds it.
    pub fn field(self) -> &'static str {
        match self {
            Setting::Every => "every",
            Setting::Crop => "preprocess.crop",
            Setting::PatchSize => "preprocess.patch_size",
            Setting::Window => "enhance.window",
            Setting::Ds => "search.ds",
            Setting::Vmin => "search.vmin",
            Setting::Vmax => "search.vmax",
            Setting::Threshold => "search.threshold",
            Setting::Candidates => "search.candidates",
            Setting::States => "segment.n_states",
            Setting::MaxStates => "segment.max_states",
            Setting::HmmMaxIter => "segment.max_iter",
            Setting::HmmRestarts => "segment.restarts",
            Setting::HmmCovarsPrior => "segment.covars_prior",
            Setting::HmmTolRel => "segment.tol_rel",
            Setting::OffsetSearch => "difference.offset",
            Setting::SourceCrop => "source_crop",
            Setting::Method => "methods",
            Setting::ImageTopic => "image_topic",
            Setting::ReferenceImageTopic => "reference_image_topic",
            Setting::QueryImageTopic => "query_image_topic",
            Setting::AttributeTopic => "attribute_topic",
            Setting::Force => "force",
            Setting::NoRrd => "rrd = false",
            Setting::BlockQueries => "block_queries",
            Setting::DifferenceRows => "difference_rows",
            Setting::MemoryBudget => "memory_budget",
            Setting::QueryShard => "query_shard",
            Setting::Parts => "parts",
            Setting::SegmentOnly => "segment_only",
            Setting::SegmentationFrom => "segmentation_from",
            Setting::MatrixImages => "matrix_images",
            Setting::MatchedImages => "matched_images",
            Setting::MatchedImageMaxSide => "matched_images.max_side",
            Setting::MatchedImageQuality => "matched_images.quality",
            Setting::Segments => "segments",
            Setting::Glob => "glob",
            Setting::Times => "times",
            Setting::ImportAttributes => "attributes",
            Setting::ImportRate => "timing.hz",
            Setting::ImportStart => "timing.start_ns",
            Setting::ImportTopic => "topic",
            Setting::ImportCrop => "crop",
            Setting::GroundTruth => "ground_truth",
            Setting::PositionTopic => "position_topic",
            Setting::ZeroVariance => "enhance.zero_variance",
            Setting::SweepWindows => "r_values",
            Setting::SweepPatchSizes => "p_values",
            Setting::StrictVersion => "strict_version",
            Setting::MaxFramePixels => "max_frame_pixels",
            Setting::SkipBadFrames => "skip_bad_frames",
            Setting::Reference => "reference",
            Setting::Query => "query",
            Setting::ReferenceRange => "reference.window",
            Setting::QueryRange => "query.window",
            Setting::Embed => "embed",
            Setting::Attributes => "attributes",
            Setting::AttributeModel => "attributes (model)",
            Setting::Recording => "recording",
            Setting::Model => "model",
            Setting::Folder => "folder",
            Setting::OutDir | Setting::OutFile => "out",
            Setting::AttributeTransform => "attribute_transform",
            Setting::ModelBackend => "model_backend",
            Setting::OnnxruntimeLib => "Backend::Onnxruntime(Some(path))",
            Setting::Descriptor => "descriptors.reference",
            Setting::QueryDescriptor => "descriptors.query",
            Setting::DescriptorDistance => "descriptors.distance",
        }
    }

    /// [`Setting::field`] as a `String`, the library's wording for [`Message::render`].
    pub fn field_words(self) -> String {
        self.field().to_string()
    }
}

/// One piece of a [`Message`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Piece {
    /// Words as they are.
    Text(String),
    /// A setting, worded by whoever renders the message.
    Setting(Setting),
}

impl From<&str> for Piece {
    fn from(s: &str) -> Self {
        Piece::Text(s.to_string())
    }
}

impl From<String> for Piece {
    fn from(s: String) -> Self {
        Piece::Text(s)
    }
}

impl From<Setting> for Piece {
    fn from(s: Setting) -> Self {
        Piece::Setting(s)
    }
}

/// A message that may name settings: its [`Display`](fmt::Display) words them as fields
/// ([`Setting::field`]); [`Message::render`] words them as the caller likes.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Message(pub Vec<Piece>);

impl Message {
    /// The message in words, each setting worded by `word`.
    pub fn render(&self, word: &dyn Fn(Setting) -> String) -> String {
        self.0
            .iter()
            .map(|p| match p {
                Piece::Text(t) => t.clone(),
                Piece::Setting(s) => word(*s),
            })
            .collect()
    }

    /// The message in words, each setting worded by the wording a front end installed with
    /// [`set_wording`] (by its field without one). For text that is stored or logged before a
    /// front end sees it: a reason inside an error, a warning.
    pub fn worded(&self) -> String {
        self.render(&|s| WORDING.get().map_or_else(|| s.field_words(), |w| w(s)))
    }

    /// This message followed by `other`.
    pub fn then(mut self, other: Message) -> Message {
        self.0.extend(other.0);
        self
    }
}

impl fmt::Display for Message {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render(&Setting::field_words))
    }
}

impl From<&str> for Message {
    fn from(s: &str) -> Self {
        Message(vec![s.into()])
    }
}

impl From<String> for Message {
    fn from(s: String) -> Self {
        Message(vec![s.into()])
    }
}

/// A [`Message`] from pieces: text (`&str`, `String`) and [`Setting`]s, in order.
///
/// ```
/// use semseq::{msg, Setting};
/// let m = msg![Setting::Ds, " must be at least 1"];
/// assert_eq!(m.to_string(), "search.ds must be at least 1");
/// assert_eq!(m.render(&|_| "--ds".to_string()), "--ds must be at least 1");
/// ```
#[macro_export]
macro_rules! msg {
    ($($piece:expr),* $(,)?) => {
        $crate::setting::Message(vec![$($crate::setting::Piece::from($piece)),*])
    };
}
