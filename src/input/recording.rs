//! The container: one MCAP recording, memory-mapped from its file or held in memory, read
//! through guarded readers (every chunk's declared size checked before anything is
//! decompressed, record lengths limited, chunk CRCs checked), with or without a summary.
//! Every MCAP read of semseq goes through [`Recording`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
pub use crate::files::check_regular_file;

/// The first bytes of every MCAP file.
pub const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// One message, copied out of the recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    /// The channel id.
    pub channel: u16,
    /// Log time (ns).
    pub log_time: u64,
    /// The message bytes.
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
    /// What the user named, when it is not one MCAP file read as it is (a bag, several files,
    /// a time window: transcoded by [`crate::input::container::open_input`]).
    container: Option<String>,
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

impl Recording {
    /// Open the MCAP file at `path` (a regular file, not empty), mapped read-only, its chunk sizes checked and its summary read.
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
        Ok(Recording {
            path: path.to_path_buf(),
            mmap,
            summary,
            truncated,
            summary_unused,
            record_limit,
            container: None,
        })
    }

    /// The file as the user named it (or the name given to [`Recording::from_bytes`]).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What the recording was transcoded from (e.g. `ROS 1 bag`), when it was.
    pub fn container(&self) -> Option<&str> {
        self.container.as_deref()
    }

    /// Record what the recording was transcoded from ([`Recording::container`]).
    pub fn set_container(&mut self, what: String) {
        self.container = Some(what);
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

    /// The whole file.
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

/// A channel as error messages list it: `topic (schema, message encoding)`.
pub(crate) fn describe_channel(ch: &mcap::Channel) -> String {
    match &ch.schema {
        Some(s) => format!("{} ({}, {})", ch.topic, s.name, ch.message_encoding),
        None => format!("{} (no schema, {})", ch.topic, ch.message_encoding),
    }
}

/// One part of a recording, in the order a whole-recording copy writes it ([`for_each_part`]).
pub enum Part<'a> {
    /// A schema the summary lists (with its id).
    Schema(&'a mcap::Schema<'a>),
    /// A channel the summary lists (with its id; also one without messages).
    Channel(&'a mcap::Channel<'a>),
    /// A message, in file order.
    Message(mcap::Message<'a>),
    /// A metadata record the summary indexes.
    Metadata(mcap::records::Metadata),
    /// An attachment the summary indexes.
    Attachment(mcap::Attachment<'a>),
}

/// Every part of the recording at `path`, for a copy that keeps the ids (`--embed`): the
/// summary's schemas and channels by id, every message in file order (chunk CRCs checked), then
/// the metadata records and attachments the summary indexes. An error of `on_part` stops the
/// copy; one on a message is returned once the messages are read (a read error comes first).
pub fn for_each_part(path: &Path, mut on_part: impl FnMut(Part<'_>) -> Result<()>) -> Result<()> {
    let rec = Recording::open(path)?;
    let summary = rec.summary();
    if let Some(s) = summary {
        let schemas: BTreeMap<_, _> = s.schemas.iter().collect();
        for schema in schemas.into_values() {
            on_part(Part::Schema(schema))?;
        }
        let channels: BTreeMap<_, _> = s.channels.iter().collect();
        for channel in channels.into_values() {
            on_part(Part::Channel(channel))?;
        }
    }
    let mut failed = None;
    rec.for_each_message(|msg| {
        if failed.is_none() {
            failed = on_part(Part::Message(msg)).err();
        }
    })?;
    if let Some(e) = failed {
        return Err(e);
    }
    if let Some(s) = summary {
        for mi in &s.metadata_indexes {
            on_part(Part::Metadata(mcap::read::metadata(rec.bytes(), mi).map_err(|e| rec.mcap_err(e))?))?;
        }
        for ai in &s.attachment_indexes {
            on_part(Part::Attachment(mcap::read::attachment(rec.bytes(), ai).map_err(|e| rec.mcap_err(e))?))?;
        }
    }
    Ok(())
}

/// The `library` of the header record of the MCAP file at `path` (the writer, e.g.
/// [`crate::format::LIBRARY`] for semseq), read from its first 64 bytes only: `None` when the
/// file cannot be read, is not MCAP, or its header record does not fit.
pub fn header_library(path: &Path) -> Option<String> {
    use std::io::Read;
    let mut head = [0u8; 64];
    let mut f = std::fs::File::open(path).ok()?;
    let mut n = 0;
    while n < head.len() {
        match f.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(_) => return None,
        }
    }
    library_of(&head[..n]).map(String::from)
}

/// The `library` of an MCAP header record at the start of `bytes` (MCAP specification,
/// "Header" record: opcode 0x01, u64 length, profile and library as u32-length strings).
fn library_of(bytes: &[u8]) -> Option<&str> {
    let rest = bytes.strip_prefix(MCAP_MAGIC)?;
    let (&op, rest) = rest.split_first()?;
    if op != 0x01 {
        return None;
    }
    let rest = rest.get(8..)?;
    let string = |b: &[u8]| -> Option<(usize, usize)> {
        let len = u32::from_le_bytes(b.get(..4)?.try_into().ok()?) as usize;
        b.get(4..4 + len).map(|_| (4, len))
    };
    let (o, len) = string(rest)?;
    let rest = rest.get(o + len..)?;
    let (o, len) = string(rest)?;
    std::str::from_utf8(&rest[o..o + len]).ok()
}
