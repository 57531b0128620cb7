//! A survey of a recording's records, for `semseq info` ([`crate::command::info`]): the header,
//! what the summary section holds, every channel with its message count, the time range, the
//! first message of each image and attribute channel, the metadata records and the
//! attachments.
//!
//! With a summary holding statistics, every channel, and the index of every attachment and
//! metadata record the statistics count, counts and times come from it and only the first
//! message of each image and attribute channel is read (from the earliest chunks that hold it).
//! Otherwise (a recording cut off by a crash, a writer that skips the summary or leaves out some
//! of it: MCAP makes each part optional), the whole file is streamed, up to the last complete
//! record. Damage after the header is a warning, not an error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::image::ImageSchema;
use super::recording::{summary_lists_channels, Recording, MCAP_MAGIC};
use crate::error::{Error, Result};
use crate::format::{DESCRIPTOR_SCHEMA, SCENE_ATTRIBUTES_SCHEMA};

/// What [`survey`] found in a recording.
#[derive(Debug, Clone)]
pub struct Survey {
    /// The file as the user named it.
    pub path: PathBuf,
    /// The file's length in bytes.
    pub size_bytes: u64,
    /// Header `profile` (e.g. `ros2`; empty for none).
    pub profile: String,
    /// Header `library` (the writer).
    pub library: String,
    /// What the summary section holds.
    pub summary: SummaryFacts,
    /// Every channel, by id.
    pub channels: BTreeMap<u16, ChannelRecord>,
    /// Messages per channel id.
    pub counts: BTreeMap<u16, u64>,
    /// Messages in all.
    pub messages: u64,
    /// Log time of the first and of the last message (ns; absent without messages).
    pub start: Option<u64>,
    /// See `start`.
    pub end: Option<u64>,
    /// The earliest message of each image and attribute channel ([`ChannelRecord::wanted`]):
    /// (log time, data).
    pub first: BTreeMap<u16, (u64, Vec<u8>)>,
    /// Every metadata record.
    pub metadata: Vec<mcap::records::Metadata>,
    /// How many attachments.
    pub attachments: usize,
    /// Problems met while reading (a summary that cannot be read, a damaged record).
    pub warnings: Vec<String>,
}

/// What the summary section of a recording holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SummaryFacts {
    /// Whether there is one (a footer pointing at it, or records read from it).
    pub present: bool,
    /// Whether it has a statistics record.
    pub statistics: bool,
    /// Chunks listed in the chunk index.
    pub chunks: usize,
    /// Chunk compressions, sorted, e.g. `zstd` (empty string: uncompressed).
    pub compression: Vec<String>,
    /// How the counts were obtained: `summary` (it holds all that is reported) or `stream`.
    pub counted_by: String,
}

/// [`survey_recording`] of the file at `path`. Errors only when the file cannot be opened or is
/// not MCAP (or its header cannot be read); damage further in is in [`Survey::warnings`].
pub fn survey(path: &Path) -> Result<Survey> {
    survey_recording(&crate::input::container::open_path(path)?)
}

/// Survey a recording already open (or held in memory: [`Recording::from_bytes`]).
pub fn survey_recording(rec: &Recording) -> Result<Survey> {
    let path = rec.path();
    let bytes = rec.bytes();
    let header = read_header(bytes).map_err(|source| Error::Mcap { path: path.to_path_buf(), source })?;
    let mut warnings = Vec::new();
    let (summary, mut facts) = read_summary(rec, &mut warnings);
    // Counts come from the summary only when it holds all that is reported.
    let summary = summary.filter(summary_is_complete);
    let (scan, counted_by) = match &summary {
        Some(s) if s.stats.is_some() => (scan_summary(rec, s, path)?, "summary"),
        _ => (scan_stream(rec, &mut warnings), "stream"),
    };
    facts.counted_by = counted_by.to_string();
    Ok(Survey {
        path: path.to_path_buf(),
        size_bytes: bytes.len() as u64,
        profile: header.profile,
        library: header.library,
        summary: facts,
        channels: scan.channels,
        counts: scan.counts,
        messages: scan.messages,
        start: scan.start,
        end: scan.end,
        first: scan.first,
        metadata: scan.metadata,
        attachments: scan.attachments,
        warnings,
    })
}

/// The summary (when the mcap crate reads it) and what it holds (`counted_by` left empty). A
/// summary listing channels without their schemas is valid MCAP: its records are then read one
/// by one for the facts, and the file is streamed.
fn read_summary(rec: &Recording, warnings: &mut Vec<String>) -> (Option<mcap::Summary>, SummaryFacts) {
    let bytes = rec.bytes();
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
    let compression: std::collections::BTreeSet<String> = chunk_indexes.iter().map(|c| c.compression.clone()).collect();
    let facts = SummaryFacts {
        present: summary.is_some() || statistics || !chunk_indexes.is_empty() || summary_start(bytes) != 0,
        statistics,
        chunks: chunk_indexes.len(),
        compression: compression.into_iter().collect(),
        counted_by: String::new(),
    };
    (summary, facts)
}

/// A channel as read from the file (its channel record, with its schema's name).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelRecord {
    /// The channel's topic.
    pub topic: String,
    /// Schema name and encoding (absent for a schema-less channel).
    pub schema: Option<(String, String)>,
    /// The channel's message encoding (`protobuf`, `json`, `cdr`, ...).
    pub message_encoding: String,
    /// The channel's metadata.
    pub metadata: BTreeMap<String, String>,
}

impl ChannelRecord {
    /// Whether semseq reads it as images, attributes or descriptors (then its first message is
    /// kept).
    pub fn wanted(&self) -> bool {
        self.schema.as_ref().is_some_and(|(name, enc)| {
            name == SCENE_ATTRIBUTES_SCHEMA
                || name == DESCRIPTOR_SCHEMA
                || ImageSchema::detect(name, enc, &self.message_encoding).is_some()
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

/// Keep `data` as the first message of channel `id` unless one at `t` or earlier is kept.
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
