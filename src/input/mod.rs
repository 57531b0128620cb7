//! Stage 0, the input edge: an MCAP recording -> the frames of one traversal.
//!
//! Finds the image channel (automatically when there is exactly one) and the
//! `semseq.SceneAttributes` channel, reads their messages in log-time order, decodes and
//! preprocesses the frames in parallel, and pairs every attribute vector with the image of the
//! same log time (else of the same header time). Only this module knows MCAP on the way in.

pub mod ground_truth;
pub mod image_msg;
pub mod outdir;

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::params::PreprocessParams;
use crate::preprocess::preprocess_owned;
use crate::types::GreyImage;
use image_msg::ImageSchema;
use rayon::prelude::*;

use crate::format::SCENE_ATTRIBUTES_SCHEMA as ATTRIBUTE_SCHEMA;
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
    /// The pixel budget the frames were decoded with (`--max-frame-pixels`), for stages that
    /// decode them again (an attribute model's colour frames).
    pub max_frame_pixels: u64,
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
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// `--image-topic` (or the per-side flag); `None`: the only image channel.
    pub image_topic: Option<String>,
    /// The setting that gives the topic, for error messages (default
    /// [`Setting::ImageTopic`](crate::setting::Setting::ImageTopic)).
    pub image_topic_setting: crate::setting::Setting,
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
    /// The largest frame decoded, in pixels (`--max-frame-pixels`; default
    /// [`image_msg::DEFAULT_MAX_FRAME_PIXELS`]): a larger one is a bad frame, refused from its
    /// header before its pixels are allocated.
    pub max_frame_pixels: u64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            image_topic: None,
            image_topic_setting: crate::setting::Setting::ImageTopic,
            attribute_topic: None,
            need_attributes: false,
            attribute_transform: Default::default(),
            method_name: String::new(),
            every: 0,
            skip_bad_frames: false,
            jpeg_scaled_decode: false,
            max_frame_pixels: image_msg::DEFAULT_MAX_FRAME_PIXELS,
        }
    }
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
    /// Why a complete file's summary is not used (it lists channels without their schemas):
    /// then everything is read from the data section, where any damage is still an error.
    summary_unused: Option<String>,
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
    let mut at = MCAP_MAGIC.len();
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let Some(len) = u64_at(bytes, at + 1) else { break };
        let body = at + 9;
        if len > (bytes.len() - body) as u64 {
            break;
        }
        if op == 0x06 {
            largest = largest.max(check_chunk(bytes, at)?);
        }
        if op == 0x02 {
            break; // the footer
        }
        at = body + len as usize;
    }
    Ok(largest)
}

fn u64_at(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(at..at.checked_add(8)?)?.try_into().ok()?))
}

/// The declared uncompressed size of the chunk record at `at`, checked against its compressed
/// size (see [`check_chunk_sizes`]).
fn check_chunk(bytes: &[u8], at: usize) -> std::result::Result<u64, String> {
    let body = at + 9;
    let fields = || -> Option<(u64, String, u64)> {
        let uncompressed = u64_at(bytes, body + 16)?;
        let name_len = u32::from_le_bytes(bytes.get(body + 28..body + 32)?.try_into().ok()?) as usize;
        let name = bytes.get(body + 32..(body + 32).checked_add(name_len)?)?;
        let records = u64_at(bytes, body + 32 + name_len)?;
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
    if bad {
        return Err(format!(
            "the chunk at byte {at} declares {uncompressed} uncompressed bytes for {records} bytes of {} records",
            if compression.is_empty() { "uncompressed".to_string() } else { compression }
        ));
    }
    Ok(uncompressed)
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

/// Refuse anything but a regular file (or a link to one) before it is opened: opening a FIFO
/// blocks until a writer comes (forever, or it reads as empty), and mapping a directory fails
/// with "No such device".
pub fn check_regular_file(path: &Path) -> Result<()> {
    let meta = std::fs::metadata(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let ft = meta.file_type();
    if ft.is_file() {
        return Ok(());
    }
    let kind = if ft.is_dir() { "directory" } else { special_kind(&ft) };
    Err(Error::NotAFile { path: path.to_path_buf(), kind: kind.into() })
}

#[cfg(unix)]
fn special_kind(ft: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_fifo() {
        "FIFO"
    } else if ft.is_socket() {
        "socket"
    } else if ft.is_char_device() {
        "character device"
    } else if ft.is_block_device() {
        "block device"
    } else {
        "special file"
    }
}

#[cfg(not(unix))]
fn special_kind(_: &std::fs::FileType) -> &'static str {
    "special file"
}

impl Recording {
    pub fn open(path: &Path) -> Result<Self> {
        check_regular_file(path)?;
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
        let (summary, summary_unused) = if truncated {
            (None, None)
        } else {
            match mcap::Summary::read(&mmap) {
                Ok(s) => (s, None),
                // Valid MCAP: a summary may repeat channels without their schemas, which are
                // then only in the data section (the mcap crate's summary reader refuses it).
                Err(mcap::McapError::UnknownSchema(topic, id)) => (None, Some(unlisted_schema(&topic, id))),
                Err(source) => return Err(Error::Mcap { path: path.to_path_buf(), source }),
            }
        };
        Ok(Recording { path: path.to_path_buf(), mmap, summary, truncated, summary_unused, record_limit })
    }

    /// The file as the user named it (or the name given to [`Recording::from_bytes`]).
    pub fn path(&self) -> &Path {
        &self.path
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
        // tests/integration/mutation_fuzz.rs). No record is longer than the largest chunk's declared size,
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
                Err(e) if self.summary.is_none() && self.summary_unused.is_none() => {
                    return Ok((count, Some(e.to_string())))
                }
                Err(e) => return Err(self.mcap_err(e)),
            }
        }
        Ok((count, None))
    }

    pub fn bytes(&self) -> &[u8] {
        &self.mmap
    }

    /// The longest record the guarded readers accept: the largest declared chunk size (bounded
    /// by the chunk size check of `Recording::open`) or the file size, whichever is larger.
    pub fn record_limit(&self) -> usize {
        self.record_limit
    }

    /// Every record of the file (chunks unpacked into their records), through the same guarded
    /// sans-io reader as [`Recording::for_each_message`]: record lengths limited to
    /// [`Recording::record_limit`], chunk CRCs checked, no end magic needed. `on_record` returns
    /// `false` to stop early. An error ends the walk (the records before it were seen).
    pub fn for_each_record(
        &self,
        on_record: impl FnMut(mcap::records::Record<'_>) -> bool,
    ) -> std::result::Result<(), mcap::McapError> {
        self.walk(&self.mmap, false, on_record)
    }

    /// The records inside the chunk that `index` points at, guarded as [`Recording::for_each_record`]
    /// (what `mcap::Summary::stream_chunk` does without a record length limit).
    pub fn for_each_chunk_record(
        &self,
        index: &mcap::records::ChunkIndex,
        on_record: impl FnMut(mcap::records::Record<'_>) -> bool,
    ) -> std::result::Result<(), mcap::McapError> {
        let start = usize::try_from(index.chunk_start_offset).ok();
        let end = start.zip(usize::try_from(index.chunk_length).ok()).and_then(|(s, l)| s.checked_add(l));
        let bytes = match (start, end) {
            (Some(s), Some(e)) if e <= self.mmap.len() && self.mmap.get(s) == Some(&0x06) => &self.mmap[s..e],
            _ => return Err(mcap::McapError::BadIndex),
        };
        // The index may point anywhere, not only at the chunks `Recording::open` checked.
        match check_chunk(bytes, 0) {
            Ok(size) if usize::try_from(size).is_ok_and(|n| n <= self.record_limit) => {}
            Ok(size) => return Err(mcap::McapError::ChunkTooLarge(size)),
            Err(_) => return Err(mcap::McapError::BadIndex),
        }
        self.walk(bytes, true, on_record)
    }

    fn walk(
        &self,
        bytes: &[u8],
        without_magic: bool,
        mut on_record: impl FnMut(mcap::records::Record<'_>) -> bool,
    ) -> std::result::Result<(), mcap::McapError> {
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_skip_start_magic(without_magic)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(self.record_limit);
        let mut reader = mcap::sans_io::LinearReader::new_with_options(options);
        let mut at = 0usize;
        while let Some(event) = reader.next_event() {
            match event? {
                mcap::sans_io::LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(bytes.len() - at);
                    reader.insert(n).copy_from_slice(&bytes[at..at + n]);
                    reader.notify_read(n);
                    at += n;
                }
                mcap::sans_io::LinearReadEvent::Record { data, opcode } => {
                    if !on_record(mcap::parse_record(opcode, data)?) {
                        return Ok(());
                    }
                }
            }
        }
        Ok(())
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

    /// Every channel, by id: from the summary, or by streaming the file when it has none or
    /// its summary does not list every channel (`summary_lists_channels`); when streamed,
    /// only channels with at least one complete message are known.
    pub fn channels(&self) -> Result<BTreeMap<u16, Arc<mcap::Channel<'_>>>> {
        if let Some(summary) = self.summary.as_ref().filter(|s| summary_lists_channels(s)) {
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
        if self.summary.is_none() && self.summary_unused.is_none() {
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

/// Why the summary of a file is not used: it lists a channel whose schema it does not hold.
pub(crate) fn unlisted_schema(topic: &str, schema_id: u16) -> String {
    format!(
        "the summary lists channel {topic:?} without its schema {schema_id}; the records were read from the data section"
    )
}

/// Whether a summary lists every channel the data section uses. Writers may leave channels out
/// of it (MCAP makes repeating them optional): then the statistics or the chunk indexes name
/// channels it lacks, or, without statistics, it lists none.
pub(crate) fn summary_lists_channels(s: &mcap::Summary) -> bool {
    let known = |id: &u16| s.channels.contains_key(id);
    let by_stats = s
        .stats
        .as_ref()
        .is_none_or(|st| st.channel_count as usize <= s.channels.len() && st.channel_message_counts.keys().all(known));
    let by_chunks = s.chunk_indexes.iter().all(|c| c.message_index_offsets.keys().all(known));
    let nothing_to_list = s.stats.as_ref().is_some_and(|st| st.channel_count == 0 && st.message_count == 0);
    by_stats && by_chunks && (!s.channels.is_empty() || nothing_to_list)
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
                    setting: opts.image_topic_setting,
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
                setting: opts.image_topic_setting,
                available: listed(many),
            }),
        },
    }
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
        crate::progress::bar(images.len() as u64, &format!("decoding {}", crate::display::display_path(path)));
    // Decoded and preprocessed frame by frame: a full-resolution frame lives only until its
    // 64x32 results are made, so memory is threads x one frame, not the whole traversal.
    let results: Vec<std::result::Result<Frame, String>> = images
        .par_iter()
        .map(|&(_, data)| {
            let start = std::time::Instant::now();
            let r = image_msg::decode_with(schema, data, jpeg_min_size, opts.max_frame_pixels).map(|d| {
                let decoded = std::time::Instant::now();
                let size = (d.image.width, d.image.height);
                let (image, normalised) = preprocess_owned(d.image, pre);
                Frame {
                    header_time: d.header_time,
                    size,
                    image,
                    normalised,
                    decode: decoded - start,
                    preprocess: decoded.elapsed(),
                }
            });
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
    let first = decoded[0].size;
    if let Some((index, d)) = decoded.iter().enumerate().find(|(_, d)| d.size != first) {
        return Err(Error::FrameSizeMismatch { path: path.to_path_buf(), index, first, other: d.size });
    }
    // Decoding and preprocessing ran interleaved: the wall time is split between them in
    // proportion to the time the frames spent in each.
    let wall = clock.elapsed();
    let (in_decode, in_preprocess): (std::time::Duration, std::time::Duration) =
        decoded.iter().fold(Default::default(), |(a, b), f| (a + f.decode, b + f.preprocess));
    let total = (in_decode + in_preprocess).as_secs_f64();
    let decode_time = if total > 0.0 { wall.mul_f64(in_decode.as_secs_f64() / total) } else { wall };
    let preprocess_time = wall.saturating_sub(decode_time);
    let header_times: Vec<Option<u64>> = decoded.iter().map(|d| d.header_time).collect();
    let processed: Vec<(GreyImage, Vec<u8>)> = decoded.into_iter().map(|f| (f.image, f.normalised)).collect();
    let log_times: Vec<u64> = recorded_index.iter().map(|&i| images[i].0).collect();

    let (mut log_times, mut header_times, mut recorded_index, mut processed) =
        (log_times, header_times, recorded_index, processed);
    let attributes = match attr_channel {
        None => None,
        Some(ch) => {
            let paired = read_attributes(
                path,
                &ch,
                &messages,
                &log_times,
                &header_times,
                opts.attribute_transform,
                rec.is_truncated(),
            )?;
            if let Some(n) = paired.note {
                log::warn!("{n}");
                notes.push(n);
            }
            if paired.dropped > 0 {
                // The cut-off file lost the vectors of its last frames with the rest of their chunk.
                let keep = log_times.len() - paired.dropped;
                let note = format!(
                    "{}: the recording is cut off: dropped the last {} of {} frames (from log time {} ns), whose attribute vectors are in the lost part",
                    crate::display::display_path(path),
                    paired.dropped,
                    log_times.len(),
                    log_times[keep]
                );
                log::warn!("{note}");
                notes.push(note);
                log_times.truncate(keep);
                header_times.truncate(keep);
                recorded_index.truncate(keep);
                processed.truncate(keep);
            }
            Some(paired.attributes)
        }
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
        max_frame_pixels: opts.max_frame_pixels,
    })
}

/// One frame after decoding and preprocessing: what a traversal keeps of it.
struct Frame {
    header_time: Option<u64>,
    /// Recorded size (width, height).
    size: (usize, usize),
    /// After resize and crop.
    image: GreyImage,
    normalised: Vec<u8>,
    /// Time spent decoding and preprocessing it.
    decode: std::time::Duration,
    preprocess: std::time::Duration,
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
                setting: crate::setting::Setting::AttributeTopic,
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
    let paired = read_attributes(path, &ch, &messages, log_times, header_times, transform, false)?;
    if let Some(n) = &paired.note {
        log::warn!("{n}");
    }
    Ok(paired.attributes)
}

/// The attribute vectors of the frames, as [`read_attributes`] paired them.
struct Paired {
    /// One vector per frame, of the first `frames - dropped` frames.
    attributes: Attributes,
    /// How many trailing frames have no vector and are to be dropped (only for a cut-off file).
    dropped: usize,
    /// How the vectors were paired, when not by log time.
    note: Option<String>,
}

/// Whether no value occurs twice.
fn all_unique(values: impl IntoIterator<Item = u64>) -> bool {
    let mut seen = HashSet::new();
    values.into_iter().all(|v| seen.insert(v))
}

/// Pair each frame with its attribute vector: by log time when the log times tell the messages
/// apart (no two frames and no two vectors share one), else by header stamp (the vector's
/// `timestamp`, the image's header), which must then be unique on both sides. With
/// `truncated_file`, frames at the end without a vector (their vectors were lost with the cut-off
/// chunk) are left out (`dropped`); a missing vector before them is an error.
fn read_attributes(
    path: &Path,
    ch: &mcap::Channel,
    messages: &[RawMessage],
    log_times: &[u64],
    header_times: &[Option<u64>],
    transform: crate::model::Transform,
    truncated_file: bool,
) -> Result<Paired> {
    let bad = |index: usize, reason: String| Error::BadAttributes {
        path: path.to_path_buf(),
        topic: ch.topic.clone(),
        index,
        reason,
    };
    let mut by_log: HashMap<u64, usize> = HashMap::new();
    let mut by_stamp: HashMap<u64, usize> = HashMap::new();
    let mut vectors: Vec<Vec<f64>> = Vec::new();
    let (mut vector_logs, mut vector_stamps) = (Vec::new(), Vec::new());
    for (index, RawMessage { log_time, data, .. }) in messages.iter().filter(|m| m.channel == ch.id).enumerate() {
        let msg: crate::format::SceneAttributes = serde_json::from_slice(data)
            .map_err(|e| bad(index, format!("not a semseq.SceneAttributes JSON message: {e}")))?;
        if !msg.probabilities.iter().all(|x| x.is_finite()) {
            return Err(bad(index, "probabilities must be finite numbers".into()));
        }
        let v: Vec<f64> = msg.probabilities.into_owned();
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
        let stamp = msg.timestamp.as_ref().map(crate::format::Time::nanos);
        if let Some(t) = stamp {
            by_stamp.entry(t).or_insert(vectors.len());
        }
        vector_logs.push(*log_time);
        vector_stamps.push(stamp);
        vectors.push(v);
    }
    let by_log_time = all_unique(vector_logs.iter().copied()) && all_unique(log_times.iter().copied());
    let mut note = None;
    if !by_log_time {
        let stamps_usable = vector_stamps.iter().all(Option::is_some)
            && all_unique(vector_stamps.iter().flatten().copied())
            && header_times.iter().all(Option::is_some)
            && all_unique(header_times.iter().flatten().copied());
        if !stamps_usable {
            return Err(Error::AmbiguousAttributes {
                path: path.to_path_buf(),
                topic: ch.topic.clone(),
                vectors: vectors.len() - by_log.len(),
                frames: log_times.len() - log_times.iter().collect::<HashSet<_>>().len(),
            });
        }
        note = Some(format!(
            "{}: {}: log times are not unique among the frames or the attribute vectors; paired by header stamp",
            crate::display::display_path(path),
            ch.topic
        ));
    }
    let dims = vectors.first().map_or(0, |v| v.len());
    let mut values = Vec::with_capacity(log_times.len() * dims);
    let mut missing = Vec::new();
    for (i, (t, h)) in log_times.iter().zip(header_times).enumerate() {
        let by_stamp_of = |h: &Option<u64>| h.and_then(|h| by_stamp.get(&h));
        let k = if by_log_time { by_log.get(t).or_else(|| by_stamp_of(h)) } else { by_stamp_of(h) };
        match k {
            Some(&k) => values.extend_from_slice(&vectors[k]),
            None => missing.push((i, *t)),
        }
    }
    // Only the frames after the last one with a vector, and never all of them.
    let trailing = missing.last().is_some_and(|&(i, _)| i + 1 == log_times.len())
        && missing.windows(2).all(|w| w[1].0 == w[0].0 + 1)
        && missing.len() < log_times.len();
    let dropped = if truncated_file && trailing { missing.len() } else { 0 };
    if dropped > 0 {
        missing.clear();
    }
    if !missing.is_empty() {
        return Err(Error::MissingAttributes {
            path: path.to_path_buf(),
            missing: missing.len(),
            total: log_times.len(),
            examples: missing.iter().take(5).map(|m| m.1).collect(),
        });
    }
    let labels =
        ch.metadata.get("labels").and_then(|s| serde_json::from_str::<Vec<String>>(s).ok()).filter(|l| l.len() == dims);
    let model = match (ch.metadata.get("model"), ch.metadata.get("model_sha256")) {
        (Some(m), Some(h)) => Some((m.clone(), h.clone())),
        _ => None,
    };
    Ok(Paired { attributes: Attributes { topic: ch.topic.clone(), dims, labels, values, model }, dropped, note })
}
