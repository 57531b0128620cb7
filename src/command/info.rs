//! `semseq info`: what a user asks first about a recording.
//!
//! [`describe`] returns a [`RecordingInfo`]: the header, whether a summary is present, the
//! messages per channel with schema and encodings, the time range, which channels semseq reads
//! as images (the first frame decoded with [`crate::input::image::decode`] for its size and
//! encoding) and as scene attributes (with D), the `/semseq/...` channels of a semseq output or
//! import, and the run's parameters (metadata record `semseq.run`). Its `Display` is the human
//! form; it serialises (serde, fields in declaration order, maps sorted) for `--json`.
//!
//! The records are read by [`crate::input::survey`] (from the summary when it holds all that is
//! reported, else by streaming the file); this module makes the report of them.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use foxglove::Decode;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::format::{
    run_keys, DescriptorProto, SceneAttributes, Time, DESCRIPTOR_SCHEMA, LABELS_METADATA, RUN_METADATA,
    SCENE_ATTRIBUTES_SCHEMA, TOPIC_PREFIX,
};
use crate::input::image::{self, ImageSchema};
use crate::input::survey::{self, ChannelRecord, SummaryFacts, Survey};
use crate::input::Recording;

/// Everything `semseq info` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingInfo {
    /// The file as the user named it.
    pub file: String,
    /// What the input is when it is not one MCAP file (a ROS 2 bag directory, a ROS 1 bag, a
    /// directory of MCAP files): it was read as one in-memory MCAP, whose size, library and
    /// summary the other fields describe. Left out of `--json` for an MCAP file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub container: Option<String>,
    /// The file's length in bytes.
    pub size_bytes: u64,
    /// Header `profile` (e.g. `ros2`; empty for none) and `library` (the writer).
    pub profile: String,
    /// See `profile`.
    pub library: String,
    /// What the summary section holds.
    pub summary: SummaryInfo,
    /// Messages in all.
    pub messages: u64,
    /// Log time of the first and last message (absent without messages).
    pub start_time: Option<Time>,
    /// See `start_time`.
    pub end_time: Option<Time>,
    /// end - start, seconds.
    pub duration_s: f64,
    /// Every channel, by id.
    pub channels: Vec<ChannelInfo>,
    /// The channels semseq reads as images (semseq's own `/semseq/...` matrices excluded).
    pub images: Vec<ImageInfo>,
    /// The channels semseq reads as scene attributes (schema `semseq.SceneAttributes`).
    pub attributes: Vec<AttributeInfo>,
    /// The channels semseq reads as descriptors (schema `semseq.Descriptor`, `--descriptor
    /// DESC.mcap`); left out of `--json` when there is none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub descriptors: Vec<AttributeInfo>,
    /// Topics under `/semseq/`: the derived channels of `semseq run`, the ground truth of `semseq import`.
    pub semseq_channels: Vec<String>,
    /// The metadata record `semseq.run` of a semseq output, `parameters` parsed as JSON.
    pub run: Option<BTreeMap<String, serde_json::Value>>,
    /// Every metadata record.
    pub metadata: Vec<MetadataInfo>,
    /// How many attachments.
    pub attachments: usize,
    /// Problems met while reading (a cut-off file, an undecodable first frame, ...).
    pub warnings: Vec<String>,
}

/// The summary section.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SummaryInfo {
    /// Whether there is one (a footer pointing at it, or records read from it).
    pub present: bool,
    /// Whether it has a statistics record (then counts and times come from it).
    pub statistics: bool,
    /// Chunks listed in the chunk index.
    pub chunks: usize,
    /// Chunk compressions, e.g. `zstd` (empty string: uncompressed).
    pub compression: Vec<String>,
    /// How the counts were obtained: `summary` or `stream`.
    pub counted_by: String,
}

/// One channel of the recording, as `info` lists it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelInfo {
    /// The channel id.
    pub id: u16,
    /// The channel's topic.
    pub topic: String,
    /// Schema name and encoding (absent for a schema-less channel).
    pub schema: Option<String>,
    /// See `schema`.
    pub schema_encoding: Option<String>,
    /// The message encoding (`protobuf`, `json`, `cdr`, ...).
    pub message_encoding: String,
    /// How many messages it holds.
    pub messages: u64,
    /// The channel's metadata.
    pub metadata: BTreeMap<String, String>,
}

/// A channel semseq reads as images (`--image-topic` can name it).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImageInfo {
    /// The channel's topic.
    pub topic: String,
    /// Its schema name (e.g. `foxglove.CompressedImage`, `sensor_msgs/msg/Image`).
    pub schema: String,
    /// Its message encoding.
    pub message_encoding: String,
    /// How many image messages (frames) it holds.
    pub frames: u64,
    /// The first frame (earliest log time), when it decodes.
    pub first_frame: Option<FrameInfo>,
    /// Why the first frame does not decode (then `semseq run` cannot read this channel either).
    pub first_frame_error: Option<String>,
    /// A video channel of H.264: how many access units hold an IDR slice (where decoding can
    /// start), from their NAL unit headers.
    pub keyframes: Option<u64>,
}

/// The first frame of an image channel, decoded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FrameInfo {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Codec from the bytes (`jpeg`, `png`, `webp`) or the raw pixel encoding (`mono8`, ...),
    /// where semseq knows how to read it for this schema.
    pub encoding: Option<String>,
    /// `CompressedImage.format` as recorded.
    pub format: Option<String>,
}

/// A channel semseq reads as scene attributes (schema `semseq.SceneAttributes`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttributeInfo {
    /// The channel's topic.
    pub topic: String,
    /// How many attribute vectors (messages) it holds.
    pub vectors: u64,
    /// D, the length of the first vector.
    pub dims: Option<usize>,
    /// Channel metadata `labels`, when it is a JSON array of names.
    pub labels: Option<Vec<String>>,
    /// The model that made the vectors, when the channel carries the metadata `model` (as
    /// `semseq attributes` writes it).
    pub model: Option<AttributeModelInfo>,
}

/// The channel metadata `semseq attributes` writes beside a model's vectors
/// ([`crate::model::ImageModel::metadata`]); each field absent when the metadata lacks it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttributeModelInfo {
    /// Metadata `model`: the model's file name.
    pub file: String,
    /// Metadata `model_sha256`.
    pub sha256: Option<String>,
    /// From the metadata `preprocessing` (a JSON object): `input_size` = [height, width].
    pub input_width: Option<u64>,
    /// See `input_width`.
    pub input_height: Option<u64>,
    /// From `preprocessing`: how the raw outputs became [0, 1] (`none`, `sigmoid`, ...).
    pub transform: Option<String>,
    /// From `preprocessing`: the per-channel (RGB) mean and standard deviation.
    pub mean: Option<Vec<f64>>,
    /// See `mean`.
    pub std: Option<Vec<f64>>,
    /// Metadata `source_recording` and `image_topic`: the frames the model ran on.
    pub source_recording: Option<String>,
    /// See `source_recording`.
    pub image_topic: Option<String>,
    /// Metadata `semseq_version`: the semseq that ran the model.
    pub semseq_version: Option<String>,
    /// Metadata `preprocessing` as recorded (parsed; a string when it is not JSON).
    pub preprocessing: Option<serde_json::Value>,
}

impl AttributeModelInfo {
    /// From channel metadata holding `model` (None without it).
    pub fn from_metadata(metadata: &BTreeMap<String, String>) -> Option<Self> {
        let file = metadata.get("model")?.clone();
        let preprocessing = metadata.get("preprocessing").map(|p| {
            serde_json::from_str::<serde_json::Value>(p).unwrap_or_else(|_| serde_json::Value::String(p.clone()))
        });
        let field = |key: &str| preprocessing.as_ref().and_then(|p| p.get(key));
        let numbers = |key: &str| {
            field(key).and_then(|v| v.as_array()).and_then(|a| a.iter().map(serde_json::Value::as_f64).collect())
        };
        let size = field("input_size").and_then(|v| v.as_array()).filter(|a| a.len() == 2);
        let side = |k: usize| size.and_then(|a| a[k].as_u64());
        Some(AttributeModelInfo {
            file,
            sha256: metadata.get("model_sha256").cloned(),
            input_width: side(1),
            input_height: side(0),
            transform: field("transform").and_then(|v| v.as_str()).map(String::from),
            mean: numbers("mean"),
            std: numbers("std"),
            source_recording: metadata.get("source_recording").cloned(),
            image_topic: metadata.get("image_topic").cloned(),
            semseq_version: metadata.get("semseq_version").cloned(),
            preprocessing,
        })
    }
}

/// One metadata record of the recording.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MetadataInfo {
    /// The record's name (e.g. `semseq.run`).
    pub name: String,
    /// Its key-value entries.
    pub entries: BTreeMap<String, String>,
}

fn format_size(bytes: u64) -> String {
    match bytes {
        b if b >= 1 << 30 => format!("{:.1} GiB", b as f64 / (1u64 << 30) as f64),
        b if b >= 1 << 20 => format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64),
        b if b >= 1 << 10 => format!("{:.1} KiB", b as f64 / 1024.0),
        b => format!("{b} B"),
    }
}

#[derive(Deserialize)]
struct JsonCompressedFields {
    #[serde(default)]
    format: Option<String>,
}

/// The `format` string a compressed image message records (which may disagree with its bytes).
fn recorded_format(schema: &str, message_encoding: &str, data: &[u8]) -> Option<String> {
    match (schema, message_encoding) {
        ("foxglove.CompressedImage", "protobuf") => {
            foxglove::messages::CompressedImage::decode(data).ok().map(|m| m.format)
        }
        ("foxglove.CompressedImage", "json") => {
            serde_json::from_slice::<JsonCompressedFields>(data).ok().and_then(|m| m.format)
        }
        _ => None,
    }
}

/// Describe a recording. Errors only when the file cannot be opened or is not MCAP; damage
/// further in is reported in [`RecordingInfo::warnings`].
pub fn describe(path: &Path) -> Result<RecordingInfo> {
    describe_recording(&crate::input::container::open_path(path)?)
}

/// [`describe`] of a recording already open (or held in memory: [`Recording::from_bytes`]).
pub fn describe_recording(rec: &Recording) -> Result<RecordingInfo> {
    let mut info = RecordingInfo::from_survey(survey::survey_recording(rec)?);
    info.container = rec.container().map(str::to_string);
    count_keyframes(rec, &mut info)?;
    Ok(info)
}

/// [`ImageInfo::keyframes`] of the video channels semseq decodes: every access unit's headers read
/// (nothing decoded). A recording whose messages cannot all be read gets no counts (a warning).
fn count_keyframes(rec: &Recording, info: &mut RecordingInfo) -> Result<()> {
    use crate::input::video::{is_keyframe, Codec};
    let mut videos: BTreeMap<u16, (usize, ImageSchema, Codec)> = BTreeMap::new();
    for (k, img) in info.images.iter().enumerate() {
        let codec = img.first_frame.as_ref().and_then(|f| Codec::parse(f.encoding.as_deref()?));
        let ch = info.channels.iter().find(|c| c.topic == img.topic && c.schema.as_deref() == Some(&img.schema));
        let kind = ch.and_then(|c| {
            ImageSchema::detect(c.schema.as_deref()?, c.schema_encoding.as_deref()?, &c.message_encoding)
        });
        if let (Some(codec), Some(c), Some(kind)) = (codec, ch, kind.filter(|k| k.is_video())) {
            videos.insert(c.id, (k, kind, codec));
        }
    }
    if videos.is_empty() {
        return Ok(());
    }
    let mut counts = vec![0u64; info.images.len()];
    let read = rec.for_each_message(|m| {
        if let Some(&(k, kind, codec)) = videos.get(&m.channel.id) {
            let unit = kind.access_unit(&m.data).and_then(|u| u.ok());
            if unit.is_some_and(|u| Codec::parse(&u.format) == Some(codec) && is_keyframe(codec, &u.data)) {
                counts[k] += 1;
            }
        }
    });
    // The rest of the description stands without the counts (a damaged chunk, a cut-off file).
    match read {
        Ok((_, None)) => {}
        Ok((_, Some(stopped))) => {
            log::warn!("keyframes not counted: {stopped}");
            return Ok(());
        }
        Err(e) => {
            log::warn!("keyframes not counted: {e}");
            return Ok(());
        }
    }
    for (k, _, _) in videos.values() {
        info.images[*k].keyframes = Some(counts[*k]);
    }
    Ok(())
}

impl From<SummaryFacts> for SummaryInfo {
    fn from(s: SummaryFacts) -> Self {
        SummaryInfo {
            present: s.present,
            statistics: s.statistics,
            chunks: s.chunks,
            compression: s.compression,
            counted_by: s.counted_by,
        }
    }
}

/// The channel lists of a [`RecordingInfo`], filled channel by channel ([`Lists::add`]).
#[derive(Default)]
struct Lists {
    channels: Vec<ChannelInfo>,
    images: Vec<ImageInfo>,
    attributes: Vec<AttributeInfo>,
    descriptors: Vec<AttributeInfo>,
    semseq_channels: Vec<String>,
}

impl Lists {
    /// Channel `id` with `messages` messages, the first of them `first` (kept only for image
    /// and attribute channels): listed, and as images or attributes when semseq reads it so.
    fn add(&mut self, id: u16, ch: &ChannelRecord, messages: u64, first: Option<&[u8]>, warnings: &mut Vec<String>) {
        let ChannelRecord { topic, schema, message_encoding, metadata } = ch;
        self.channels.push(ChannelInfo {
            id,
            topic: topic.clone(),
            schema: schema.as_ref().map(|s| s.0.clone()),
            schema_encoding: schema.as_ref().map(|s| s.1.clone()),
            message_encoding: message_encoding.clone(),
            messages,
            metadata: metadata.clone(),
        });
        let derived = topic.starts_with(TOPIC_PREFIX);
        if derived {
            self.semseq_channels.push(topic.clone());
        }
        let Some((name, encoding)) = schema else { return };
        if let Some(kind) = ImageSchema::detect(name, encoding, message_encoding).filter(|_| !derived) {
            self.images.push(image_info(ch, name, kind, messages, first));
        } else if name == SCENE_ATTRIBUTES_SCHEMA {
            self.attributes.push(attribute_info(ch, messages, first, warnings));
        } else if name == DESCRIPTOR_SCHEMA {
            self.descriptors.push(descriptor_info(ch, messages, first, warnings));
        }
    }
}

/// An image channel (schema `name`, decoded as `kind`), its first frame decoded for its size and
/// encoding.
fn image_info(ch: &ChannelRecord, name: &str, kind: ImageSchema, frames: u64, first: Option<&[u8]>) -> ImageInfo {
    let (mut first_frame, mut first_frame_error) = (None, None);
    if let Some(data) = first.filter(|_| kind.is_video()) {
        match crate::input::video::first_frame(kind, data) {
            Ok((width, height, codec)) => {
                first_frame = Some(FrameInfo { width, height, encoding: Some(codec.clone()), format: Some(codec) })
            }
            Err(reason) => first_frame_error = Some(reason),
        }
    } else if let Some(data) = first {
        match image::decode(kind, data) {
            Ok(d) => {
                let format = recorded_format(name, &ch.message_encoding, data);
                first_frame = Some(FrameInfo {
                    width: d.image.width,
                    height: d.image.height,
                    encoding: Some(d.encoding),
                    format,
                });
            }
            Err(reason) => first_frame_error = Some(reason),
        }
    }
    ImageInfo {
        topic: ch.topic.clone(),
        schema: name.to_string(),
        message_encoding: ch.message_encoding.clone(),
        frames,
        first_frame,
        first_frame_error,
        keyframes: None,
    }
}

/// An attribute channel: D from its first message (a warning when that is no
/// `semseq.SceneAttributes` message), labels and model from its metadata.
fn attribute_info(ch: &ChannelRecord, vectors: u64, first: Option<&[u8]>, warnings: &mut Vec<String>) -> AttributeInfo {
    let dims = first.and_then(|data| match serde_json::from_slice::<SceneAttributes>(data) {
        Ok(m) => Some(m.probabilities.len()),
        Err(e) => {
            warnings.push(format!("{}: the first message is not a semseq.SceneAttributes message: {e}", ch.topic));
            None
        }
    });
    let labels = ch.metadata.get(LABELS_METADATA).and_then(|s| serde_json::from_str::<Vec<String>>(s).ok());
    let model = AttributeModelInfo::from_metadata(&ch.metadata);
    AttributeInfo { topic: ch.topic.clone(), vectors, dims, labels, model }
}

/// A descriptor channel: D from its first message (a warning when that is no
/// `semseq.Descriptor` message), the model from its metadata.
fn descriptor_info(
    ch: &ChannelRecord,
    vectors: u64,
    first: Option<&[u8]>,
    warnings: &mut Vec<String>,
) -> AttributeInfo {
    let dims = first.and_then(|data| match <DescriptorProto as prost::Message>::decode(data) {
        Ok(m) => Some(m.values.len()),
        Err(e) => {
            warnings.push(format!("{}: the first message is not a semseq.Descriptor message: {e}", ch.topic));
            None
        }
    });
    let model = AttributeModelInfo::from_metadata(&ch.metadata);
    AttributeInfo { topic: ch.topic.clone(), vectors, dims, labels: None, model }
}

/// The metadata record `semseq.run`, `parameters` parsed as JSON (a string when it is not).
fn run_record(metadata: &[mcap::records::Metadata]) -> Option<BTreeMap<String, serde_json::Value>> {
    let run = metadata.iter().find(|m| m.name == RUN_METADATA)?;
    let value = |k: &str, v: &String| match k {
        run_keys::PARAMETERS => serde_json::from_str(v).unwrap_or_else(|_| serde_json::Value::String(v.clone())),
        _ => serde_json::Value::String(v.clone()),
    };
    Some(run.metadata.iter().map(|(k, v)| (k.clone(), value(k, v))).collect())
}

impl RecordingInfo {
    /// What `semseq info` prints of a [`Survey`].
    pub fn from_survey(survey: Survey) -> RecordingInfo {
        let mut warnings = survey.warnings;
        let mut lists = Lists::default();
        for (&id, ch) in &survey.channels {
            let messages = survey.counts.get(&id).copied().unwrap_or(0);
            let first = survey.first.get(&id).map(|(_, d)| d.as_slice());
            lists.add(id, ch, messages, first, &mut warnings);
        }
        let run = run_record(&survey.metadata);
        let metadata = survey
            .metadata
            .iter()
            .map(|m| MetadataInfo { name: m.name.clone(), entries: m.metadata.clone() })
            .collect();
        RecordingInfo {
            file: survey.path.display().to_string(),
            container: None,
            size_bytes: survey.size_bytes,
            profile: survey.profile,
            library: survey.library,
            summary: survey.summary.into(),
            messages: survey.messages,
            start_time: survey.start.map(Time::from_nanos),
            end_time: survey.end.map(Time::from_nanos),
            duration_s: match (survey.start, survey.end) {
                (Some(s), Some(e)) => e.saturating_sub(s) as f64 / 1e9,
                _ => 0.0,
            },
            channels: lists.channels,
            images: lists.images,
            attributes: lists.attributes,
            descriptors: lists.descriptors,
            semseq_channels: lists.semseq_channels,
            run,
            metadata,
            attachments: survey.attachments,
            warnings,
        }
    }
    /// The `--json` form: pretty-printed, keys in a fixed order.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("plain data serialises")
    }
}

/// `a.b = v` lines of a JSON value, objects flattened.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    match v {
        serde_json::Value::Object(map) => {
            for (k, x) in map {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, x, out);
            }
        }
        serde_json::Value::String(s) => out.push((prefix.to_string(), s.clone())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

fn plural(n: usize, what: &str) -> String {
    format!("{n} {what}{}", if n == 1 { "" } else { "s" })
}

fn shorten(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        s.to_string()
    } else {
        format!("{}...", s.chars().take(max).collect::<String>())
    }
}

/// `[0.485, 0.456, 0.406]`: numbers as they are, at most 4 decimals.
fn numbers(v: &[f64]) -> String {
    let n: Vec<String> = v.iter().map(|x| format!("{}", (x * 1e4).round() / 1e4)).collect();
    format!("[{}]", n.join(", "))
}

/// The lines under an attribute channel made by a model (`semseq attributes`).
fn write_model(f: &mut fmt::Formatter<'_>, m: &AttributeModelInfo) -> fmt::Result {
    let sha = m.sha256.as_deref().map_or(String::new(), |s| format!(" (sha256 {}...)", s.get(..12).unwrap_or(s)));
    writeln!(f, "    model:      {}{sha}", crate::display::display_name(&m.file))?;
    let size = match (m.input_width, m.input_height) {
        (Some(w), Some(h)) => format!("{w} x {h} pixels (width x height)"),
        _ => "size unknown".to_string(),
    };
    let transform = m.transform.as_deref().map_or(String::new(), |t| format!(", transform {t}"));
    writeln!(f, "    input:      {size}{transform}")?;
    if m.mean.is_some() || m.std.is_some() {
        let show = |v: &Option<Vec<f64>>| v.as_deref().map_or("unknown".to_string(), numbers);
        writeln!(f, "    normalise:  mean {}, std {}", show(&m.mean), show(&m.std))?;
    }
    if m.source_recording.is_some() || m.image_topic.is_some() {
        let rec = m.source_recording.as_deref().unwrap_or("(recording unknown)");
        let topic = m.image_topic.as_deref().map_or(String::new(), |t| format!(", image topic {t}"));
        let version = m.semseq_version.as_deref().map_or(String::new(), |v| format!(" (semseq {v})"));
        writeln!(f, "    made from:  {}{topic}{version}", crate::display::display_name(rec))?;
    }
    Ok(())
}

impl fmt::Display for RecordingInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.write_overview(f)?;
        let tw = self.channels.iter().map(|c| c.topic.len()).max().unwrap_or(0);
        self.write_channels(f, tw)?;
        self.write_images(f, tw)?;
        self.write_attributes(f, tw)?;
        if !self.semseq_channels.is_empty() {
            writeln!(f, "semseq channels: {}", self.semseq_channels.join(", "))?;
        }
        if let Some(run) = &self.run {
            write_run(f, run)?;
        }
        for m in self.metadata.iter().filter(|m| m.name != RUN_METADATA) {
            let entries: Vec<String> = m
                .entries
                .iter()
                .map(|(k, v)| format!("{k}={}", crate::display::display_name(&shorten(v, 40))))
                .collect();
            writeln!(f, "metadata {}: {}", m.name, entries.join(", "))?;
        }
        if self.attachments > 0 {
            writeln!(f, "attachments: {}", self.attachments)?;
        }
        for w in &self.warnings {
            writeln!(f, "warning: {w}")?;
        }
        Ok(())
    }
}

impl RecordingInfo {
    /// The `file:`, `summary:` and `messages:` lines.
    fn write_overview(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let profile = if self.profile.is_empty() { "(none)" } else { self.profile.as_str() };
        writeln!(
            f,
            "file:        {} ({}), library {:?}, profile {profile}",
            crate::display::display_name(&self.file),
            format_size(self.size_bytes),
            self.library
        )?;
        if let Some(c) = &self.container {
            writeln!(
                f,
                "container:   {}, read as one in-memory MCAP (the size, library and summary above and below are that copy's)",
                crate::display::display_name(c)
            )?;
        }
        let s = &self.summary;
        if s.present {
            let comp: Vec<&str> =
                s.compression.iter().map(|c| if c.is_empty() { "uncompressed" } else { c.as_str() }).collect();
            writeln!(
                f,
                "summary:     present ({}, {}{}{})",
                match (s.statistics, s.counted_by.as_str()) {
                    (true, "summary") => "statistics",
                    (true, _) => "statistics, but channels or indexes missing: counted by streaming",
                    _ => "no statistics: counted by streaming",
                },
                plural(s.chunks, "chunk"),
                if comp.is_empty() { "" } else { ", " },
                comp.join(", ")
            )?;
        } else {
            writeln!(f, "summary:     absent (counted by streaming the whole file)")?;
        }
        match (&self.start_time, &self.end_time) {
            (Some(a), Some(b)) => writeln!(
                f,
                "messages:    {} on {}, log time {} .. {} s (duration {:.3} s)",
                self.messages,
                plural(self.channels.len(), "channel"),
                crate::display::format_time(a.nanos()),
                crate::display::format_time(b.nanos()),
                self.duration_s
            ),
            _ => writeln!(f, "messages:    0 on {}", plural(self.channels.len(), "channel")),
        }
    }

    /// The channel table, topics `tw` wide, with each channel's metadata.
    fn write_channels(&self, f: &mut fmt::Formatter<'_>, tw: usize) -> fmt::Result {
        let sw = self
            .channels
            .iter()
            .map(|c| {
                c.schema.as_deref().unwrap_or("(no schema)").len() + c.schema_encoding.as_deref().unwrap_or("").len()
            })
            .max()
            .unwrap_or(0)
            + 3;
        if !self.channels.is_empty() {
            writeln!(f, "channels:")?;
        }
        for c in &self.channels {
            let schema = match (&c.schema, &c.schema_encoding) {
                (Some(n), Some(e)) => format!("{n} ({e})"),
                _ => "(no schema)".to_string(),
            };
            writeln!(
                f,
                "  {:>3}  {:<tw$}  {:<sw$}  {:<9}  {:>8} msgs",
                c.id, c.topic, schema, c.message_encoding, c.messages
            )?;
            for (k, v) in &c.metadata {
                writeln!(f, "       {:<tw$}  metadata {k} = {}", "", shorten(v, 70))?;
            }
        }
        Ok(())
    }

    /// The image channels, with their first frame.
    fn write_images(&self, f: &mut fmt::Formatter<'_>, tw: usize) -> fmt::Result {
        if self.images.is_empty() {
            writeln!(f, "images:      none that semseq can read")?;
        } else {
            writeln!(f, "images:")?;
        }
        for i in &self.images {
            let first = match &i.first_frame {
                Some(fr) => {
                    let enc = fr.encoding.as_deref().unwrap_or("encoding unknown");
                    let format = match &fr.format {
                        Some(x) if !x.is_empty() && Some(x.as_str()) != fr.encoding.as_deref() => {
                            format!(", format {x:?}")
                        }
                        _ => String::new(),
                    };
                    format!("first frame {}x{} {enc}{format}", fr.width, fr.height)
                }
                None => match &i.first_frame_error {
                    Some(e) => format!("the first frame does not decode: {e}"),
                    None => "no frames".to_string(),
                },
            };
            let keyframes = i.keyframes.map_or(String::new(), |n| format!(" ({n} keyframes)"));
            writeln!(
                f,
                "  {:<tw$}  {} frames{keyframes}, {} ({}), {first}",
                i.topic, i.frames, i.schema, i.message_encoding
            )?;
        }
        Ok(())
    }

    /// The attribute channels, then the descriptor channels, with the model that made them.
    fn write_attributes(&self, f: &mut fmt::Formatter<'_>, tw: usize) -> fmt::Result {
        for (title, list) in [("attributes", &self.attributes), ("descriptors", &self.descriptors)] {
            if !list.is_empty() {
                writeln!(f, "{title}:")?;
            }
            Self::write_vector_channels(f, tw, list)?;
        }
        Ok(())
    }

    /// One attribute or descriptor channel per line, the model's lines under it.
    fn write_vector_channels(f: &mut fmt::Formatter<'_>, tw: usize, list: &[AttributeInfo]) -> fmt::Result {
        for a in list {
            let d = a.dims.map_or("D unknown".to_string(), |d| format!("D = {d}"));
            let labels =
                a.labels.as_ref().map_or(String::new(), |l| format!(", labels {}", shorten(&l.join(", "), 70)));
            writeln!(f, "  {:<tw$}  {} vectors, {d}{labels}", a.topic, a.vectors)?;
            if let Some(m) = &a.model {
                write_model(f, m)?;
            }
        }
        Ok(())
    }
}

/// The lines of the run metadata record, its parameters flattened.
fn write_run(f: &mut fmt::Formatter<'_>, run: &BTreeMap<String, serde_json::Value>) -> fmt::Result {
    writeln!(f, "run ({RUN_METADATA}):")?;
    let kw = run.keys().map(String::len).max().unwrap_or(0);
    for (k, v) in run.iter().filter(|(k, _)| k.as_str() != "parameters") {
        writeln!(
            f,
            "  {k:<kw$}  {}",
            crate::display::display_name(&v.as_str().map_or_else(|| v.to_string(), str::to_string))
        )?;
    }
    if let Some(p) = run.get("parameters") {
        let mut lines = Vec::new();
        flatten("", p, &mut lines);
        writeln!(f, "  parameters:")?;
        let pw = lines.iter().map(|l| l.0.len()).max().unwrap_or(0);
        for (k, v) in lines {
            writeln!(f, "    {k:<pw$}  {v}")?;
        }
    }
    Ok(())
}
