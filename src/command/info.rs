//! `semseq info`: what a user asks first about a recording.
//!
//! [`describe`] returns a [`RecordingInfo`]: the header, whether a summary is present, the
//! messages per channel with schema and encodings, the time range, which channels semseq reads
//! as images (the first frame decoded with [`crate::input::image_msg::decode`] for its size and
//! encoding) and as scene attributes (with D), the `/semseq/...` channels of a semseq output or
//! import, and the run's parameters (metadata record `semseq.run`). Its `Display` is the human
//! form; it serialises (serde, fields in declaration order, maps sorted) for `--json`.
//!
//! With a summary holding statistics, every channel, and the index of every attachment and
//! metadata record the statistics count, counts and times come from it and only the first
//! message of each image and attribute channel is read (from the earliest chunks that hold it).
//! Otherwise (a recording cut off by a crash, a writer that skips the summary or leaves out some
//! of it: MCAP makes each part optional), the whole file is streamed, up to the last complete
//! record.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use foxglove::Decode;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::format::{
    run_keys, SceneAttributes, Time, LABELS_METADATA, RUN_METADATA, SCENE_ATTRIBUTES_SCHEMA, TOPIC_PREFIX,
};
use crate::input::image_msg::{self, ImageSchema};
use crate::input::recording::summary_lists_channels;
use crate::input::{Recording, MCAP_MAGIC};

/// Everything `semseq info` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingInfo {
    /// The file as the user named it.
    pub file: String,
    pub size_bytes: u64,
    /// Header `profile` (e.g. `ros2`; empty for none) and `library` (the writer).
    pub profile: String,
    pub library: String,
    pub summary: SummaryInfo,
    pub messages: u64,
    /// Log time of the first and last message (absent without messages).
    pub start_time: Option<Time>,
    pub end_time: Option<Time>,
    /// end - start, seconds.
    pub duration_s: f64,
    /// Every channel, by id.
    pub channels: Vec<ChannelInfo>,
    /// The channels semseq reads as images (semseq's own `/semseq/...` matrices excluded).
    pub images: Vec<ImageInfo>,
    /// The channels semseq reads as scene attributes (schema `semseq.SceneAttributes`).
    pub attributes: Vec<AttributeInfo>,
    /// Topics under `/semseq/`: the derived channels of `semseq run`, the ground truth of `semseq import`.
    pub semseq_channels: Vec<String>,
    /// The metadata record `semseq.run` of a semseq output, `parameters` parsed as JSON.
    pub run: Option<BTreeMap<String, serde_json::Value>>,
    /// Every metadata record.
    pub metadata: Vec<MetadataInfo>,
    pub attachments: usize,
    /// Problems met while reading (a cut-off file, an undecodable first frame, ...).
    pub warnings: Vec<String>,
}

/// The summary section.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SummaryInfo {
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

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    /// Schema name and encoding (absent for a schema-less channel).
    pub schema: Option<String>,
    pub schema_encoding: Option<String>,
    pub message_encoding: String,
    pub messages: u64,
    pub metadata: BTreeMap<String, String>,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImageInfo {
    pub topic: String,
    pub schema: String,
    pub message_encoding: String,
    pub frames: u64,
    /// The first frame (earliest log time), when it decodes.
    pub first_frame: Option<FrameInfo>,
    /// Why the first frame does not decode (then `semseq run` cannot read this channel either).
    pub first_frame_error: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FrameInfo {
    pub width: usize,
    pub height: usize,
    /// Codec from the bytes (`jpeg`, `png`, `webp`) or the raw pixel encoding (`mono8`, ...),
    /// where semseq knows how to read it for this schema.
    pub encoding: Option<String>,
    /// `CompressedImage.format` as recorded.
    pub format: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttributeInfo {
    pub topic: String,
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
/// ([`crate::command::attributes::model_metadata`]); each field absent when the metadata lacks it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttributeModelInfo {
    /// Metadata `model`: the model's file name.
    pub file: String,
    /// Metadata `model_sha256`.
    pub sha256: Option<String>,
    /// From the metadata `preprocessing` (a JSON object): `input_size` = [height, width].
    pub input_width: Option<u64>,
    pub input_height: Option<u64>,
    /// From `preprocessing`: how the raw outputs became [0, 1] (`none`, `sigmoid`, ...).
    pub transform: Option<String>,
    /// From `preprocessing`: the per-channel (RGB) mean and standard deviation.
    pub mean: Option<Vec<f64>>,
    pub std: Option<Vec<f64>>,
    /// Metadata `source_recording` and `image_topic`: the frames the model ran on.
    pub source_recording: Option<String>,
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

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MetadataInfo {
    pub name: String,
    pub entries: BTreeMap<String, String>,
}

/// `sec.nnnnnnnnn`, the way semseq prints log times.
pub fn format_time(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

fn format_size(bytes: u64) -> String {
    match bytes {
        b if b >= 1 << 30 => format!("{:.1} GiB", b as f64 / (1u64 << 30) as f64),
        b if b >= 1 << 20 => format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64),
        b if b >= 1 << 10 => format!("{:.1} KiB", b as f64 / 1024.0),
        b => format!("{b} B"),
    }
}

/// A channel as read from the file.
struct ChannelRecord {
    topic: String,
    /// Schema name and encoding.
    schema: Option<(String, String)>,
    message_encoding: String,
    metadata: BTreeMap<String, String>,
}

impl ChannelRecord {
    /// Whether semseq reads it as images or attributes (then its first message is kept).
    fn wanted(&self) -> bool {
        self.schema.as_ref().is_some_and(|(name, enc)| {
            name == SCENE_ATTRIBUTES_SCHEMA || ImageSchema::detect(name, enc, &self.message_encoding).is_some()
        })
    }
}

/// What one pass over the file (or its summary) collected.
#[derive(Default)]
struct Scan {
    channels: BTreeMap<u16, ChannelRecord>,
    counts: BTreeMap<u16, u64>,
    messages: u64,
    start: Option<u64>,
    end: Option<u64>,
    /// The earliest message of each image and attribute channel: (log time, data).
    first: BTreeMap<u16, (u64, Vec<u8>)>,
    metadata: Vec<mcap::records::Metadata>,
    attachments: usize,
}

fn keep_first(first: &mut BTreeMap<u16, (u64, Vec<u8>)>, id: u16, t: u64, data: &[u8]) {
    match first.get(&id) {
        Some((t0, _)) if *t0 <= t => {}
        _ => {
            first.insert(id, (t, data.to_vec()));
        }
    }
}

/// Whether the summary holds all that `info` reports: statistics, every channel, an index entry
/// for every attachment and metadata record.
fn summary_is_complete(s: &mcap::Summary) -> bool {
    s.stats.as_ref().is_some_and(|st| {
        summary_lists_channels(s)
            && st.attachment_count as usize == s.attachment_indexes.len()
            && st.metadata_count as usize == s.metadata_indexes.len()
    })
}

/// Counts and times from the statistics; the first messages from the chunks that can hold them.
fn scan_summary(rec: &Recording, s: &mcap::Summary, path: &Path) -> Result<Scan> {
    let bytes = rec.bytes();
    let err = |source| Error::Mcap { path: path.to_path_buf(), source };
    let stats = s.stats.as_ref().expect("checked by the caller");
    let mut scan = Scan {
        counts: stats.channel_message_counts.clone(),
        messages: stats.message_count,
        attachments: s.attachment_indexes.len(),
        ..Scan::default()
    };
    if stats.message_count > 0 {
        scan.start = Some(stats.message_start_time);
        scan.end = Some(stats.message_end_time);
    }
    for (id, ch) in &s.channels {
        let schema = ch.schema.as_ref().map(|sc| (sc.name.clone(), sc.encoding.clone()));
        let record = ChannelRecord {
            topic: ch.topic.clone(),
            schema,
            message_encoding: ch.message_encoding.clone(),
            metadata: ch.metadata.clone(),
        };
        scan.channels.insert(*id, record);
    }
    for mi in &s.metadata_indexes {
        scan.metadata.push(mcap::read::metadata(bytes, mi).map_err(err)?);
    }
    let ids: Vec<u16> = scan
        .channels
        .iter()
        .filter(|(id, c)| c.wanted() && scan.counts.get(id).copied().unwrap_or(0) > 0)
        .map(|(id, _)| *id)
        .collect();
    if ids.is_empty() {
        return Ok(scan);
    }
    if s.chunk_indexes.is_empty() {
        // Unchunked: the first message of each channel in file order (the guarded reader, as
        // everywhere: record lengths limited, so damage cannot make it allocate at will).
        rec.for_each_record(|record| {
            if let mcap::records::Record::Message { header, data } = record {
                let id = header.channel_id;
                if ids.contains(&id) && !scan.first.contains_key(&id) {
                    scan.first.insert(id, (header.log_time, data.into_owned()));
                    return !ids.iter().all(|id| scan.first.contains_key(id));
                }
            }
            true
        })
        .map_err(err)?;
        return Ok(scan);
    }
    // Chunks in start-time order; a chunk can only hold an earlier message of a channel than
    // the best so far if it starts before it (and lists the channel, when it has message indexes).
    let mut chunks: Vec<&mcap::records::ChunkIndex> = s.chunk_indexes.iter().collect();
    chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
    for ci in chunks {
        let may_hold = |id: &u16| {
            (ci.message_index_offsets.is_empty() || ci.message_index_offsets.contains_key(id))
                && scan.first.get(id).is_none_or(|(t, _)| ci.message_start_time < *t)
        };
        if !ids.iter().any(may_hold) {
            continue;
        }
        // Not `Summary::stream_chunk`: it reads the chunk's records without a length limit, so a
        // damaged chunk made it allocate whatever the garbage said (an abort, not an error).
        rec.for_each_chunk_record(ci, |record| {
            if let mcap::records::Record::Message { header, data } = record {
                if ids.contains(&header.channel_id) {
                    keep_first(&mut scan.first, header.channel_id, header.log_time, &data);
                }
            }
            true
        })
        .map_err(err)?;
    }
    Ok(scan)
}

/// Every record of the file, up to the last complete one.
fn scan_stream(rec: &Recording, warnings: &mut Vec<String>) -> Scan {
    let mut scan = Scan::default();
    let mut schemas: BTreeMap<u16, (String, String)> = BTreeMap::new();
    let walked = rec.for_each_record(|record| {
        match record {
            mcap::records::Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            mcap::records::Record::Channel(c) => {
                let schema = schemas.get(&c.schema_id).cloned();
                let record = ChannelRecord {
                    topic: c.topic,
                    schema,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                };
                scan.channels.entry(c.id).or_insert(record);
            }
            mcap::records::Record::Message { header, data } => {
                *scan.counts.entry(header.channel_id).or_insert(0) += 1;
                scan.messages += 1;
                let t = header.log_time;
                scan.start = Some(scan.start.map_or(t, |s| s.min(t)));
                scan.end = Some(scan.end.map_or(t, |e| e.max(t)));
                if scan.channels.get(&header.channel_id).is_some_and(ChannelRecord::wanted) {
                    keep_first(&mut scan.first, header.channel_id, t, &data);
                }
            }
            mcap::records::Record::Metadata(m) => scan.metadata.push(m),
            mcap::records::Record::Attachment { .. } => scan.attachments += 1,
            _ => {}
        }
        true
    });
    if let Err(e) = walked {
        warnings.push(format!(
            "reading stopped at a damaged or incomplete record ({}); the counts cover the records before it",
            crate::error::mcap_reason(&e)
        ));
    }
    scan
}

/// The footer's `summary_start` (0: no summary section), when the file ends with a footer.
fn summary_start(bytes: &[u8]) -> u64 {
    let footer = bytes.len().checked_sub(MCAP_MAGIC.len() + 29).and_then(|at| bytes.get(at..at + 29));
    match footer {
        Some(f) if f[0] == 0x02 && bytes.ends_with(MCAP_MAGIC) => {
            u64::from_le_bytes(f[9..17].try_into().expect("8 bytes"))
        }
        _ => 0,
    }
}

/// Whether the summary section holds statistics, and its chunk indexes: read record by record,
/// for a summary the mcap crate refuses as a whole (channels listed without their schemas).
fn summary_records(bytes: &[u8]) -> Option<(bool, Vec<mcap::records::ChunkIndex>)> {
    let end = bytes.len().checked_sub(MCAP_MAGIC.len() + 29)?;
    let mut at = usize::try_from(summary_start(bytes)).ok().filter(|&s| s != 0)?;
    let (mut stats, mut chunks) = (false, Vec::new());
    while at + 9 <= end {
        let len = usize::try_from(u64::from_le_bytes(bytes[at + 1..at + 9].try_into().ok()?)).ok()?;
        let body = bytes.get(at + 9..(at + 9).checked_add(len)?.min(end))?;
        match mcap::parse_record(bytes[at], body) {
            Ok(mcap::records::Record::Statistics(_)) => stats = true,
            Ok(mcap::records::Record::ChunkIndex(c)) => chunks.push(c),
            Ok(_) => {}
            Err(_) => return None,
        }
        at += 9 + len;
    }
    Some((stats, chunks))
}

/// The header record (profile, library), right after the magic.
fn read_header(bytes: &[u8]) -> mcap::McapResult<mcap::records::Header> {
    let rest = &bytes[MCAP_MAGIC.len()..];
    if rest.len() < 9 {
        return Err(mcap::McapError::UnexpectedEof);
    }
    let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes")) as usize;
    let body = rest.get(9..9usize.saturating_add(len)).ok_or(mcap::McapError::UnexpectedEof)?;
    match mcap::parse_record(rest[0], body)? {
        mcap::records::Record::Header(h) => Ok(h),
        _ => Err(mcap::McapError::BadMagic),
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
    describe_recording(&Recording::open(path)?)
}

/// [`describe`] of a recording already open (or held in memory: [`Recording::from_bytes`]).
pub fn describe_recording(rec: &Recording) -> Result<RecordingInfo> {
    let path = rec.path();
    let bytes = rec.bytes();
    let header = read_header(bytes).map_err(|source| Error::Mcap { path: path.to_path_buf(), source })?;
    let mut warnings = Vec::new();
    let mut unresolved = None;
    let summary = match mcap::Summary::read(bytes) {
        Ok(s) => s,
        // Valid MCAP (the schemas are in the data section): streamed; the summary is still shown.
        Err(mcap::McapError::UnknownSchema(..)) if !rec.is_truncated() => {
            unresolved = summary_records(bytes);
            None
        }
        Err(e) => {
            let why =
                if bytes.ends_with(MCAP_MAGIC) { "" } else { " (the file does not end with the MCAP magic: cut off?)" };
            warnings.push(format!("the summary cannot be read: {e}{why}; the file was streamed instead"));
            None
        }
    };
    let (statistics, chunk_indexes) = match (&summary, unresolved) {
        (Some(s), _) => (s.stats.is_some(), s.chunk_indexes.clone()),
        (None, Some((stats, chunks))) => (stats, chunks),
        (None, None) => (false, Vec::new()),
    };
    let summary_info = SummaryInfo {
        present: summary.is_some() || statistics || !chunk_indexes.is_empty() || summary_start(bytes) != 0,
        statistics,
        chunks: chunk_indexes.len(),
        compression: {
            let set: std::collections::BTreeSet<String> = chunk_indexes.iter().map(|c| c.compression.clone()).collect();
            set.into_iter().collect()
        },
        counted_by: String::new(),
    };
    // Counts come from the summary only when it holds all that is reported.
    let summary = summary.filter(summary_is_complete);
    let (scan, counted_by) = match &summary {
        Some(s) if s.stats.is_some() => (scan_summary(rec, s, path)?, "summary"),
        _ => (scan_stream(rec, &mut warnings), "stream"),
    };
    let summary_info = SummaryInfo { counted_by: counted_by.to_string(), ..summary_info };

    let mut channels = Vec::new();
    let mut images = Vec::new();
    let mut attributes = Vec::new();
    let mut semseq_channels = Vec::new();
    for (&id, ChannelRecord { topic, schema, message_encoding, metadata }) in &scan.channels {
        let messages = scan.counts.get(&id).copied().unwrap_or(0);
        channels.push(ChannelInfo {
            id,
            topic: topic.clone(),
            schema: schema.as_ref().map(|s| s.0.clone()),
            schema_encoding: schema.as_ref().map(|s| s.1.clone()),
            message_encoding: message_encoding.clone(),
            messages,
            metadata: metadata.clone(),
        });
        if topic.starts_with(TOPIC_PREFIX) {
            semseq_channels.push(topic.clone());
        }
        let Some((name, encoding)) = schema else { continue };
        let first = scan.first.get(&id).map(|(_, d)| d.as_slice());
        let derived = topic.starts_with(TOPIC_PREFIX);
        if let Some(kind) = ImageSchema::detect(name, encoding, message_encoding).filter(|_| !derived) {
            let (mut first_frame, mut first_frame_error) = (None, None);
            if let Some(data) = first {
                match image_msg::decode(kind, data) {
                    Ok(d) => {
                        let format = recorded_format(name, message_encoding, data);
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
            images.push(ImageInfo {
                topic: topic.clone(),
                schema: name.clone(),
                message_encoding: message_encoding.clone(),
                frames: messages,
                first_frame,
                first_frame_error,
            });
        } else if name == SCENE_ATTRIBUTES_SCHEMA {
            let dims = first.and_then(|data| match serde_json::from_slice::<SceneAttributes>(data) {
                Ok(m) => Some(m.probabilities.len()),
                Err(e) => {
                    warnings.push(format!("{topic}: the first message is not a semseq.SceneAttributes message: {e}"));
                    None
                }
            });
            let labels = metadata.get(LABELS_METADATA).and_then(|s| serde_json::from_str::<Vec<String>>(s).ok());
            let model = AttributeModelInfo::from_metadata(metadata);
            attributes.push(AttributeInfo { topic: topic.clone(), vectors: messages, dims, labels, model });
        }
    }

    let run = scan.metadata.iter().find(|m| m.name == RUN_METADATA).map(|m| {
        m.metadata
            .iter()
            .map(|(k, v)| {
                let value = match k.as_str() {
                    run_keys::PARAMETERS => {
                        serde_json::from_str(v).unwrap_or_else(|_| serde_json::Value::String(v.clone()))
                    }
                    _ => serde_json::Value::String(v.clone()),
                };
                (k.clone(), value)
            })
            .collect()
    });
    let metadata =
        scan.metadata.iter().map(|m| MetadataInfo { name: m.name.clone(), entries: m.metadata.clone() }).collect();
    Ok(RecordingInfo {
        file: path.display().to_string(),
        size_bytes: bytes.len() as u64,
        profile: header.profile,
        library: header.library,
        summary: summary_info,
        messages: scan.messages,
        start_time: scan.start.map(Time::from_nanos),
        end_time: scan.end.map(Time::from_nanos),
        duration_s: match (scan.start, scan.end) {
            (Some(s), Some(e)) => e.saturating_sub(s) as f64 / 1e9,
            _ => 0.0,
        },
        channels,
        images,
        attributes,
        semseq_channels,
        run,
        metadata,
        attachments: scan.attachments,
        warnings,
    })
}

impl RecordingInfo {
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
        let profile = if self.profile.is_empty() { "(none)" } else { self.profile.as_str() };
        writeln!(
            f,
            "file:        {} ({}), library {:?}, profile {profile}",
            crate::display::display_name(&self.file),
            format_size(self.size_bytes),
            self.library
        )?;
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
                format_time(a.nanos()),
                format_time(b.nanos()),
                self.duration_s
            )?,
            _ => writeln!(f, "messages:    0 on {}", plural(self.channels.len(), "channel"))?,
        }
        let tw = self.channels.iter().map(|c| c.topic.len()).max().unwrap_or(0);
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
            writeln!(f, "  {:<tw$}  {} frames, {} ({}), {first}", i.topic, i.frames, i.schema, i.message_encoding)?;
        }
        if !self.attributes.is_empty() {
            writeln!(f, "attributes:")?;
        }
        for a in &self.attributes {
            let d = a.dims.map_or("D unknown".to_string(), |d| format!("D = {d}"));
            let labels =
                a.labels.as_ref().map_or(String::new(), |l| format!(", labels {}", shorten(&l.join(", "), 70)));
            writeln!(f, "  {:<tw$}  {} vectors, {d}{labels}", a.topic, a.vectors)?;
            if let Some(m) = &a.model {
                write_model(f, m)?;
            }
        }
        if !self.semseq_channels.is_empty() {
            writeln!(f, "semseq channels: {}", self.semseq_channels.join(", "))?;
        }
        if let Some(run) = &self.run {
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
