//! Stage 0, the input edge: an MCAP recording -> the frames of one traversal.
//!
//! Finds the image channel (automatically when there is exactly one) and the
//! `semseq.SceneAttributes` channel, reads their messages in log-time order, decodes and
//! preprocesses the frames in parallel, and pairs every attribute vector with the image of the
//! same log time (else of the same header time). Only this module knows MCAP on the way in.

pub mod image_msg;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use serde::Deserialize;

use crate::error::{Error, Result};
use crate::params::PreprocessParams;
use crate::preprocess::preprocess_owned;
use crate::types::GreyImage;
use image_msg::ImageSchema;

/// Schema name of the attribute channel.
pub const ATTRIBUTE_SCHEMA: &str = "semseq.SceneAttributes";
/// The first bytes of every MCAP file.
pub const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Scene-attribute vectors of a traversal, one row per kept frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Attributes {
    pub topic: String,
    /// D, the length of every vector.
    pub dims: usize,
    /// Names of the D attributes, from the channel metadata `labels` (a JSON array).
    pub labels: Option<Vec<String>>,
    /// frames x D, row-major.
    pub values: Vec<f64>,
    /// Which model made them, when known: `model` (file name) and `model_sha256`, from the
    /// channel metadata `semseq attributes` writes, or from the model run inline.
    pub model: Option<(String, String)>,
}

/// One traversal, ready for the numeric stages.
#[derive(Debug, Clone)]
pub struct Traversal {
    /// The file as the user named it.
    pub path: PathBuf,
    pub image_topic: String,
    /// Log time of each kept frame (ns).
    pub log_times: Vec<u64>,
    /// Header stamp of each kept frame (ns), where the message has one.
    pub header_times: Vec<Option<u64>>,
    /// Recorded frame size (width, height).
    pub source_size: (usize, usize),
    /// Grey images after resize and crop (for viewing).
    pub images: Vec<GreyImage>,
    /// Patch-normalised images (what SeqSLAM compares).
    pub normalised: Vec<Vec<u8>>,
    pub attributes: Option<Attributes>,
    /// What was unusual about the recording (also logged as warnings): no summary, messages
    /// out of order, duplicate log times, skipped frames.
    pub warnings: Vec<String>,
    /// Wall time of reading and decoding, and of preprocessing.
    pub decode_time: std::time::Duration,
    pub preprocess_time: std::time::Duration,
    /// For each kept frame, its index among the channel's frames after `--every` (the index
    /// ground truth uses); equal to the position unless bad frames were skipped.
    pub recorded_index: Vec<usize>,
    /// Frames dropped by `--skip-bad-frames`, in order.
    pub skipped: Vec<SkippedFrame>,
    /// The `--every` the frames were read with (frame k is image message
    /// `recorded_index[k] * every` of the channel, in log-time order).
    pub every: usize,
}

/// A frame that could not be decoded and was dropped (`--skip-bad-frames`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SkippedFrame {
    /// Index among the channel's frames after `--every`.
    pub index: usize,
    pub log_time: u64,
    pub reason: String,
}

/// What to read from a recording.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// `--image-topic` (or the per-side flag); `None`: the only image channel.
    pub image_topic: Option<String>,
    /// The flag the user sets the topic with, for error messages.
    pub image_flag: String,
    /// `--attribute-topic`; `None`: the channel with schema `semseq.SceneAttributes`.
    pub attribute_topic: Option<String>,
    /// Whether attributes must be present (semantic method on the reference).
    pub need_attributes: bool,
    /// How recorded attribute values become [0, 1] (`--attribute-transform`, default none).
    pub attribute_transform: crate::model::Transform,
    /// The method needing them, for error messages.
    pub method_name: String,
    /// Keep every N-th image.
    pub every: usize,
    /// Drop frames that cannot be decoded (reported) instead of failing.
    pub skip_bad_frames: bool,
    /// Decode JPEG frames at reduced DCT scale, no smaller than the resize target
    /// (`--jpeg-scaled-decode`, [`image_msg::decode_jpeg_scaled`]).
    pub jpeg_scaled_decode: bool,
}

/// One message, copied out of the recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    pub channel: u16,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// A recording: memory-mapped from its file, or held in memory ([`Recording::from_bytes`]).
///
/// A recording cut off by a crash has no end magic and no summary: it is read by streaming,
/// record by record, and reading stops at the first incomplete record, keeping every message of
/// the complete chunks before it (with a warning that says how many). In a complete file any
/// damage (a bad chunk CRC, a bad record) is an error.
pub struct Recording {
    path: PathBuf,
    mmap: Bytes,
    summary: Option<mcap::Summary>,
    /// The file does not end with the MCAP magic (cut off).
    truncated: bool,
    /// The longest record the reader accepts (see [`check_chunk_sizes`]).
    record_limit: usize,
}

/// Largest chunk the reader decompresses: above both 1 GiB and 1000 times its compressed size,
/// a declared size is damage (the mcap crate allocates the declared size before decompressing,
/// so a flipped bit there would abort the process).
const MAX_CHUNK_BYTES: u64 = 1 << 30;
const MAX_CHUNK_RATIO: u64 = 1000;

/// Walk the top-level records (opcode, length) and check every chunk's declared uncompressed
/// size against its compressed size (MCAP specification, "Chunk" record: message_start_time,
/// message_end_time, uncompressed_size, uncompressed_crc, compression, records). Stops quietly at
/// a record that runs past the end (a cut-off file; the streaming reader reports it). Returns the
/// largest declared uncompressed size.
fn check_chunk_sizes(bytes: &[u8]) -> std::result::Result<u64, String> {
    let mut largest = 0u64;
    let u64_at = |at: usize| -> Option<u64> { Some(u64::from_le_bytes(bytes.get(at..at + 8)?.try_into().ok()?)) };
    let u32_at = |at: usize| -> Option<u32> { Some(u32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?)) };
    let mut at = MCAP_MAGIC.len();
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let Some(len) = u64_at(at + 1) else { break };
        let body = at + 9;
        if len > (bytes.len() - body) as u64 {
            break;
        }
        if op == 0x06 {
            let fields = || -> Option<(u64, String, u64)> {
                let uncompressed = u64_at(body + 16)?;
                let name_len = u32_at(body + 28)? as usize;
                let name = bytes.get(body + 32..body + 32 + name_len)?;
                let records = u64_at(body + 32 + name_len)?;
                Some((uncompressed, String::from_utf8_lossy(name).into_owned(), records))
            };
            let Some((uncompressed, compression, records)) = fields() else {
                return Err(format!("the chunk at byte {at} has a malformed header"));
            };
            let bad = if compression.is_empty() {
                uncompressed != records
            } else {
                uncompressed > MAX_CHUNK_BYTES.max(records.saturating_mul(MAX_CHUNK_RATIO))
            };
            largest = largest.max(uncompressed);
            if bad {
                return Err(format!(
                    "the chunk at byte {at} declares {uncompressed} uncompressed bytes for {records} bytes of {} records",
                    if compression.is_empty() { "uncompressed".to_string() } else { compression }
                ));
            }
        }
        if op == 0x02 {
            break; // the footer
        }
        at = body + len as usize;
    }
    Ok(largest)
}

/// The bytes of a recording: mapped from a file, or owned.
#[derive(Debug)]
enum Bytes {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Bytes::Mapped(m) => m,
            Bytes::Owned(v) => v,
        }
    }
}

impl Recording {
    pub fn open(path: &Path) -> Result<Self> {
        let io = |source| Error::Io { path: path.to_path_buf(), source };
        let file = std::fs::File::open(path).map_err(io)?;
        if file.metadata().map_err(io)?.len() == 0 {
            return Err(Error::EmptyFile { path: path.to_path_buf() });
        }
        // SAFETY: the file is opened read-only; semseq never writes to its inputs. A file
        // truncated by another process while mapped would fault, as with any mmap reader.
        let mmap = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        Self::parse(path, Bytes::Mapped(mmap))
    }

    /// A recording held in memory; `name` stands for it in messages (fuzzing, tests).
    pub fn from_bytes(name: &Path, bytes: Vec<u8>) -> Result<Self> {
        if bytes.is_empty() {
            return Err(Error::EmptyFile { path: name.to_path_buf() });
        }
        Self::parse(name, Bytes::Owned(bytes))
    }

    fn parse(path: &Path, mmap: Bytes) -> Result<Self> {
        if !mmap.starts_with(MCAP_MAGIC) {
            return Err(Error::NotMcap { path: path.to_path_buf() });
        }
        let largest_chunk =
            check_chunk_sizes(&mmap).map_err(|reason| Error::Damaged { path: path.to_path_buf(), reason })?;
        let record_limit = usize::try_from(largest_chunk).unwrap_or(usize::MAX).max(mmap.len());
        let truncated = mmap.len() < 2 * MCAP_MAGIC.len() || !mmap.ends_with(MCAP_MAGIC);
        let summary = if truncated {
            None
        } else {
            mcap::Summary::read(&mmap).map_err(|source| Error::Mcap { path: path.to_path_buf(), source })?
        };
        Ok(Recording { path: path.to_path_buf(), mmap, summary, truncated, record_limit })
    }

    /// The summary section, when the file has one.
    pub fn summary(&self) -> Option<&mcap::Summary> {
        self.summary.as_ref()
    }

    /// Whether the file is cut off (no end magic).
    pub fn is_truncated(&self) -> bool {
        self.truncated
    }

    /// Every message in file order, chunk CRCs checked. `on_message` sees each one; returns how
    /// many were read and, for a cut-off or summary-less file, the reason reading stopped early.
    pub fn for_each_message<'s>(
        &'s self,
        mut on_message: impl FnMut(mcap::Message<'s>),
    ) -> Result<(usize, Option<String>)> {
        // The sans-io reader, for its record length limit: `mcap::MessageStream` sets none, so a
        // damaged length inside a chunk made it allocate whatever the garbage said (found by
        // tests/mutation_fuzz.rs). No record is longer than the largest chunk's declared size,
        // which `check_chunk_sizes` has bounded.
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(self.record_limit);
        let mut reader = mcap::sans_io::MessageReader::new_with_options(options);
        let (bytes, mut at) = (&self.mmap[..], 0usize);
        let mut count = 0;
        while let Some(event) = reader.next_event() {
            match event {
                Ok(mcap::sans_io::MessageReadEvent::ReadRequest(need)) => {
                    let n = need.min(bytes.len() - at);
                    reader.insert(n).copy_from_slice(&bytes[at..at + n]);
                    reader.notify_read(n);
                    at += n;
                }
                Ok(mcap::sans_io::MessageReadEvent::Message(m)) => {
                    count += 1;
                    on_message(m);
                }
                // A file without summary may end in the middle of a record: keep what came before.
                Err(e) if self.summary.is_none() => return Ok((count, Some(e.to_string()))),
                Err(e) => return Err(self.mcap_err(e)),
            }
        }
        Ok((count, None))
    }

    pub fn bytes(&self) -> &[u8] {
        &self.mmap
    }

    /// The entries of the last metadata record called `name`, from the summary's metadata
    /// index (`None` without one). The last, because an `--embed` copy carries the input's
    /// older records before semseq's own.
    pub fn last_metadata(&self, name: &str) -> Result<Option<BTreeMap<String, String>>> {
        let Some(summary) = &self.summary else { return Ok(None) };
        match summary.metadata_indexes.iter().rfind(|m| m.name == name) {
            None => Ok(None),
            Some(mi) => Ok(Some(mcap::read::metadata(&self.mmap, mi).map_err(|e| self.mcap_err(e))?.metadata)),
        }
    }

    fn mcap_err(&self, source: mcap::McapError) -> Error {
        Error::Mcap { path: self.path.clone(), source }
    }

    /// Every channel, by id: from the summary, or by streaming the file when it has none
    /// (then only channels with at least one complete message are known).
    pub fn channels(&self) -> Result<BTreeMap<u16, Arc<mcap::Channel<'_>>>> {
        if let Some(summary) = &self.summary {
            return Ok(summary.channels.iter().map(|(&id, c)| (id, c.clone())).collect());
        }
        let mut out = BTreeMap::new();
        self.for_each_message(|msg| {
            out.entry(msg.channel.id).or_insert_with(|| msg.channel.clone());
        })?;
        Ok(out)
    }

    /// The messages of the given channels, sorted by log time (stable: messages with equal log
    /// times keep their file order), and what was unusual about them, for warnings: a file
    /// without summary, messages out of log-time order, duplicate log times.
    pub fn messages(&self, channel_ids: &[u16]) -> Result<(Vec<RawMessage>, Vec<String>)> {
        let mut out = Vec::new();
        let (read, stopped) = self.for_each_message(|msg| {
            if channel_ids.contains(&msg.channel.id) {
                out.push(RawMessage { channel: msg.channel.id, log_time: msg.log_time, data: msg.data.into_owned() });
            }
        })?;
        let mut notes = Vec::new();
        if self.summary.is_none() {
            let how = if self.truncated { "is cut off (no end magic, no summary)" } else { "has no summary section" };
            let why = stopped.map_or(String::new(), |e| format!("; reading stopped at an incomplete record: {e}"));
            notes.push(format!(
                "{}: the recording {how}: recovered {read} messages by streaming its complete chunks{why}",
                crate::display::display_path(&self.path)
            ));
        }
        for &id in channel_ids {
            let times: Vec<u64> = out.iter().filter(|m| m.channel == id).map(|m| m.log_time).collect();
            let late = times.windows(2).filter(|w| w[1] < w[0]).count();
            if late > 0 {
                notes.push(format!(
                    "{}: channel {id}: {late} messages are out of log-time order in the file; sorted by log time",
                    crate::display::display_path(&self.path)
                ));
            }
        }
        out.sort_by_key(|m| m.log_time);
        for &id in channel_ids {
            let times: Vec<u64> = out.iter().filter(|m| m.channel == id).map(|m| m.log_time).collect();
            let dups = times.windows(2).filter(|w| w[1] == w[0]).count();
            if dups > 0 {
                notes.push(format!(
                    "{}: channel {id}: {dups} messages share their log time with the one before; kept in file order",
                    crate::display::display_path(&self.path)
                ));
            }
        }
        Ok((out, notes))
    }
}

fn describe(ch: &mcap::Channel) -> String {
    match &ch.schema {
        Some(s) => format!("{} ({}, {})", ch.topic, s.name, ch.message_encoding),
        None => format!("{} (no schema, {})", ch.topic, ch.message_encoding),
    }
}

fn image_schema_of(ch: &mcap::Channel) -> Option<ImageSchema> {
    let s = ch.schema.as_ref()?;
    ImageSchema::detect(&s.name, &s.encoding, &ch.message_encoding)
}

/// Pick the image channel: the named topic, or the only one.
fn pick_image_channel(
    path: &Path,
    channels: &BTreeMap<u16, Arc<mcap::Channel<'_>>>,
    opts: &ReadOptions,
) -> Result<(u16, String, ImageSchema)> {
    let images: Vec<_> = channels.values().filter(|c| image_schema_of(c).is_some()).collect();
    let listed = |v: &[&Arc<mcap::Channel>]| v.iter().map(|c| describe(c)).collect::<Vec<_>>();
    match &opts.image_topic {
        Some(topic) => {
            let Some(ch) = channels.values().find(|c| &c.topic == topic) else {
                return Err(Error::TopicNotFound {
                    path: path.to_path_buf(),
                    topic: topic.clone(),
                    flag: opts.image_flag.clone(),
                    kind: "image".into(),
                    available: listed(&images),
                });
            };
            let schema = image_schema_of(ch).ok_or_else(|| Error::UnsupportedSchema {
                path: path.to_path_buf(),
                topic: topic.clone(),
                schema: ch.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                encoding: ch.message_encoding.clone(),
                kind: "images".into(),
            })?;
            Ok((ch.id, ch.topic.clone(), schema))
        }
        None => match images.as_slice() {
            [only] => Ok((only.id, only.topic.clone(), image_schema_of(only).expect("filtered"))),
            [] => Err(Error::NoImageChannel {
                path: path.to_path_buf(),
                available: channels.values().map(|c| describe(c)).collect(),
            }),
            many => Err(Error::AmbiguousImageChannel {
                path: path.to_path_buf(),
                count: many.len(),
                flag: opts.image_flag.clone(),
                available: listed(many),
            }),
        },
    }
}

#[derive(Deserialize)]
struct AttributeMsg {
    timestamp: Option<AttrTime>,
    probabilities: Vec<serde_json::Value>,
}

#[derive(Deserialize)]
struct AttrTime {
    sec: u64,
    nsec: u64,
}

/// Read and preprocess one traversal.
pub fn read_traversal(path: &Path, opts: &ReadOptions, pre: &PreprocessParams) -> Result<Traversal> {
    read_recording(&Recording::open(path)?, opts, pre)
}

/// [`read_traversal`] of a recording already open (or held in memory: [`Recording::from_bytes`]).
pub fn read_recording(rec: &Recording, opts: &ReadOptions, pre: &PreprocessParams) -> Result<Traversal> {
    let clock = std::time::Instant::now();
    let path = rec.path.as_path();
    let channels = rec.channels()?;
    if channels.is_empty() && rec.is_truncated() {
        return Err(Error::NothingRecovered { path: path.to_path_buf() });
    }
    let (image_id, image_topic, schema) = pick_image_channel(path, &channels, opts)?;

    // The attribute channel, if any.
    let attr_channel = attribute_channel(path, &channels, opts.attribute_topic.as_deref())?;
    if opts.need_attributes && attr_channel.is_none() {
        return Err(Error::NoAttributeChannel { path: path.to_path_buf(), method: opts.method_name.clone() });
    }
    let attr_channel = attr_channel.filter(|_| opts.need_attributes);

    let mut ids = vec![image_id];
    ids.extend(attr_channel.as_ref().map(|c| c.id));
    let (messages, notes) = rec.messages(&ids)?;
    for n in &notes {
        log::warn!("{n}");
    }
    let images: Vec<(u64, &[u8])> = messages
        .iter()
        .filter(|m| m.channel == image_id)
        .map(|m| (m.log_time, m.data.as_slice()))
        .step_by(opts.every.max(1))
        .collect();
    if images.is_empty() {
        return Err(Error::NoFrames { path: path.to_path_buf(), topic: image_topic });
    }

    let jpeg_min_size = opts.jpeg_scaled_decode.then_some((pre.width, pre.height));
    let progress =
        crate::output::progress::bar(images.len() as u64, &format!("decoding {}", crate::display::display_path(path)));
    let results: Vec<std::result::Result<image_msg::DecodedImage, String>> = images
        .par_iter()
        .map(|&(_, data)| {
            let r = image_msg::decode_with(schema, data, jpeg_min_size);
            progress.inc(1);
            r
        })
        .collect();
    progress.finish_and_clear();
    let mut notes = notes;
    let mut decoded = Vec::with_capacity(images.len());
    let mut recorded_index = Vec::with_capacity(images.len());
    let mut skipped = Vec::new();
    for (index, (r, &(log_time, _))) in results.into_iter().zip(&images).enumerate() {
        match r {
            Ok(d) => {
                decoded.push(d);
                recorded_index.push(index);
            }
            Err(reason) if opts.skip_bad_frames => skipped.push(SkippedFrame { index, log_time, reason }),
            Err(reason) => {
                return Err(Error::BadFrame {
                    path: path.to_path_buf(),
                    topic: image_topic,
                    index,
                    log_time,
                    reason: format!("{reason} (--skip-bad-frames drops such frames)"),
                })
            }
        }
    }
    if !skipped.is_empty() {
        let first: Vec<String> = skipped
            .iter()
            .take(3)
            .map(|s| format!("frame {} at log time {} ns: {}", s.index, s.log_time, s.reason))
            .collect();
        let note = format!(
            "{}: skipped {} of {} frames that could not be decoded (--skip-bad-frames), e.g. {}",
            crate::display::display_path(path),
            skipped.len(),
            images.len(),
            first.join("; ")
        );
        log::warn!("{note}");
        notes.push(note);
    }
    if decoded.is_empty() {
        return Err(Error::BadFrame {
            path: path.to_path_buf(),
            topic: image_topic,
            index: 0,
            log_time: images[0].0,
            reason: format!("none of the {} frames can be decoded: {}", images.len(), skipped[0].reason),
        });
    }
    let first = (decoded[0].image.width, decoded[0].image.height);
    if let Some((index, d)) = decoded.iter().enumerate().find(|(_, d)| (d.image.width, d.image.height) != first) {
        return Err(Error::FrameSizeMismatch {
            path: path.to_path_buf(),
            index,
            first,
            other: (d.image.width, d.image.height),
        });
    }
    let decode_time = clock.elapsed();
    let header_times: Vec<Option<u64>> = decoded.iter().map(|d| d.header_time).collect();
    let clock = std::time::Instant::now();
    let processed: Vec<(GreyImage, Vec<u8>)> =
        decoded.into_par_iter().map(|d| preprocess_owned(d.image, pre)).collect();
    let preprocess_time = clock.elapsed();
    let log_times: Vec<u64> = recorded_index.iter().map(|&i| images[i].0).collect();

    let attributes = match attr_channel {
        None => None,
        Some(ch) => Some(read_attributes(path, &ch, &messages, &log_times, &header_times, opts.attribute_transform)?),
    };
    let (images, normalised) = processed.into_iter().unzip();
    Ok(Traversal {
        path: path.to_path_buf(),
        image_topic,
        log_times,
        header_times,
        source_size: first,
        images,
        normalised,
        attributes,
        warnings: notes,
        decode_time,
        preprocess_time,
        recorded_index,
        skipped,
        every: opts.every.max(1),
    })
}

/// The image messages of one channel (chosen as [`read_traversal`] chooses it), in log-time
/// order, not decoded: every message, before `--every`.
pub struct ImageMessages {
    pub topic: String,
    pub schema: ImageSchema,
    pub messages: Vec<RawMessage>,
}

/// The image channel of `rec` that `opts` names (or the only one) and its messages.
pub fn image_messages(rec: &Recording, opts: &ReadOptions) -> Result<ImageMessages> {
    let channels = rec.channels()?;
    if channels.is_empty() && rec.is_truncated() {
        return Err(Error::NothingRecovered { path: rec.path.clone() });
    }
    let (id, topic, schema) = pick_image_channel(&rec.path, &channels, opts)?;
    let (messages, notes) = rec.messages(&[id])?;
    for n in &notes {
        log::warn!("{n}");
    }
    if messages.is_empty() {
        return Err(Error::NoFrames { path: rec.path.clone(), topic });
    }
    Ok(ImageMessages { topic, schema, messages })
}

/// The attribute channel: the one on `topic` (`--attribute-topic`; an error when there is none),
/// else the first with schema `semseq.SceneAttributes`, if any.
fn attribute_channel<'c>(
    path: &Path,
    channels: &BTreeMap<u16, Arc<mcap::Channel<'c>>>,
    topic: Option<&str>,
) -> Result<Option<Arc<mcap::Channel<'c>>>> {
    Ok(match topic {
        Some(topic) => {
            Some(channels.values().find(|c| c.topic == topic).cloned().ok_or_else(|| Error::TopicNotFound {
                path: path.to_path_buf(),
                topic: topic.to_string(),
                flag: "--attribute-topic".into(),
                kind: "".into(),
                available: channels.values().map(|c| describe(c)).collect(),
            })?)
        }
        None => channels.values().find(|c| c.schema.as_ref().is_some_and(|s| s.name == ATTRIBUTE_SCHEMA)).cloned(),
    })
}

/// The attribute channel of another recording (`--attributes ATTRS.mcap`, e.g. what `semseq
/// attributes` writes): found by `topic`, else by its schema name, each vector paired with the
/// frame of the same log time, else of the same header time.
pub fn read_attribute_file(
    path: &Path,
    topic: Option<&str>,
    transform: crate::model::Transform,
    log_times: &[u64],
    header_times: &[Option<u64>],
) -> Result<Attributes> {
    let rec = Recording::open(path)?;
    let channels = rec.channels()?;
    let ch = attribute_channel(path, &channels, topic)?
        .ok_or_else(|| Error::NoAttributeChannel { path: path.to_path_buf(), method: "semantic".into() })?;
    let (messages, notes) = rec.messages(&[ch.id])?;
    for n in &notes {
        log::warn!("{n}");
    }
    read_attributes(path, &ch, &messages, log_times, header_times, transform)
}

fn read_attributes(
    path: &Path,
    ch: &mcap::Channel,
    messages: &[RawMessage],
    log_times: &[u64],
    header_times: &[Option<u64>],
    transform: crate::model::Transform,
) -> Result<Attributes> {
    let bad = |index: usize, reason: String| Error::BadAttributes {
        path: path.to_path_buf(),
        topic: ch.topic.clone(),
        index,
        reason,
    };
    let mut by_log: HashMap<u64, usize> = HashMap::new();
    let mut by_stamp: HashMap<u64, usize> = HashMap::new();
    let mut vectors: Vec<Vec<f64>> = Vec::new();
    for (index, RawMessage { log_time, data, .. }) in messages.iter().filter(|m| m.channel == ch.id).enumerate() {
        let msg: AttributeMsg = serde_json::from_slice(data)
            .map_err(|e| bad(index, format!("not a semseq.SceneAttributes JSON message: {e}")))?;
        let v: Vec<f64> = msg
            .probabilities
            .iter()
            .map(|x| x.as_f64().filter(|f| f.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| bad(index, "probabilities must be finite numbers".into()))?;
        if let Some(first) = vectors.first() {
            if first.len() != v.len() {
                return Err(bad(
                    index,
                    format!("has {} probabilities, the first message has {}", v.len(), first.len()),
                ));
            }
        }
        // Scene-attribute probabilities (the paper's CNN outputs) lie in [0, 1], after the
        // transform for raw responses; a vector of zeros is what a failed inference writes, not
        // a place category.
        let v = transform.apply(&v);
        crate::model::check_probabilities(&v, transform).map_err(|e| bad(index, e))?;
        by_log.entry(*log_time).or_insert(vectors.len());
        if let Some(t) = &msg.timestamp {
            by_stamp.entry(t.sec * 1_000_000_000 + t.nsec).or_insert(vectors.len());
        }
        vectors.push(v);
    }
    let dims = vectors.first().map_or(0, |v| v.len());
    let mut values = Vec::with_capacity(log_times.len() * dims);
    let mut missing = Vec::new();
    for (t, h) in log_times.iter().zip(header_times) {
        let k = by_log.get(t).or_else(|| h.and_then(|h| by_stamp.get(&h)));
        match k {
            Some(&k) => values.extend_from_slice(&vectors[k]),
            None => missing.push(*t),
        }
    }
    if !missing.is_empty() {
        return Err(Error::MissingAttributes {
            path: path.to_path_buf(),
            missing: missing.len(),
            total: log_times.len(),
            examples: missing.iter().take(5).cloned().collect(),
        });
    }
    let labels =
        ch.metadata.get("labels").and_then(|s| serde_json::from_str::<Vec<String>>(s).ok()).filter(|l| l.len() == dims);
    let model = match (ch.metadata.get("model"), ch.metadata.get("model_sha256")) {
        (Some(m), Some(h)) => Some((m.clone(), h.clone())),
        _ => None,
    };
    Ok(Attributes { topic: ch.topic.clone(), dims, labels, values, model })
}
