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
use crate::preprocess::preprocess;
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
    /// out of order, duplicate log times.
    pub warnings: Vec<String>,
    /// Wall time of reading and decoding, and of preprocessing.
    pub decode_time: std::time::Duration,
    pub preprocess_time: std::time::Duration,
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
    /// The method needing them, for error messages.
    pub method_name: String,
    /// Keep every N-th image.
    pub every: usize,
}

/// One message, copied out of the recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    pub channel: u16,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// A memory-mapped recording.
///
/// A recording cut off by a crash has no end magic and no summary: it is read by streaming,
/// record by record, and reading stops at the first incomplete record, keeping every message of
/// the complete chunks before it (with a warning that says how many). In a complete file any
/// damage (a bad chunk CRC, a bad record) is an error.
pub struct Recording {
    path: PathBuf,
    mmap: memmap2::Mmap,
    summary: Option<mcap::Summary>,
    /// The file does not end with the MCAP magic (cut off).
    truncated: bool,
}

impl Recording {
    pub fn open(path: &Path) -> Result<Self> {
        let io = |source| Error::Io { path: path.to_path_buf(), source };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: the file is opened read-only; semseq never writes to its inputs. A file
        // truncated by another process while mapped would fault, as with any mmap reader.
        let mmap = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        if !mmap.starts_with(MCAP_MAGIC) {
            return Err(Error::NotMcap { path: path.to_path_buf() });
        }
        let truncated = mmap.len() < 2 * MCAP_MAGIC.len() || !mmap.ends_with(MCAP_MAGIC);
        let summary = if truncated {
            None
        } else {
            mcap::Summary::read(&mmap).map_err(|source| Error::Mcap { path: path.to_path_buf(), source })?
        };
        Ok(Recording { path: path.to_path_buf(), mmap, summary, truncated })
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
        use mcap::read::Options;
        let options = Options::IgnoreEndMagic | Options::ValidateChunkCrcs;
        let stream = mcap::MessageStream::new_with_options(&self.mmap, options).map_err(|e| self.mcap_err(e))?;
        let mut count = 0;
        for msg in stream {
            match msg {
                Ok(m) => {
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
                self.path.display()
            ));
        }
        for &id in channel_ids {
            let times: Vec<u64> = out.iter().filter(|m| m.channel == id).map(|m| m.log_time).collect();
            let late = times.windows(2).filter(|w| w[1] < w[0]).count();
            if late > 0 {
                notes.push(format!(
                    "{}: channel {id}: {late} messages are out of log-time order in the file; sorted by log time",
                    self.path.display()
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
                    self.path.display()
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
    let clock = std::time::Instant::now();
    let rec = Recording::open(path)?;
    let channels = rec.channels()?;
    let (image_id, image_topic, schema) = pick_image_channel(path, &channels, opts)?;

    // The attribute channel, if any.
    let attr_channel = match &opts.attribute_topic {
        Some(topic) => {
            Some(channels.values().find(|c| &c.topic == topic).cloned().ok_or_else(|| Error::TopicNotFound {
                path: path.to_path_buf(),
                topic: topic.clone(),
                flag: "--attribute-topic".into(),
                kind: "".into(),
                available: channels.values().map(|c| describe(c)).collect(),
            })?)
        }
        None => channels.values().find(|c| c.schema.as_ref().is_some_and(|s| s.name == ATTRIBUTE_SCHEMA)).cloned(),
    };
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

    let progress = crate::output::progress::bar(images.len() as u64, &format!("decoding {}", path.display()));
    let decoded: Vec<image_msg::DecodedImage> = images
        .par_iter()
        .enumerate()
        .map(|(index, &(log_time, data))| {
            let r = image_msg::decode(schema, data).map_err(|reason| Error::BadFrame {
                path: path.to_path_buf(),
                topic: image_topic.clone(),
                index,
                log_time,
                reason,
            });
            progress.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    progress.finish_and_clear();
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
    let clock = std::time::Instant::now();
    let processed: Vec<(GreyImage, Vec<u8>)> = decoded.par_iter().map(|d| preprocess(&d.image, pre)).collect();
    let preprocess_time = clock.elapsed();
    let log_times: Vec<u64> = images.iter().map(|m| m.0).collect();
    let header_times: Vec<Option<u64>> = decoded.iter().map(|d| d.header_time).collect();

    let attributes = match attr_channel {
        None => None,
        Some(ch) => Some(read_attributes(path, &ch, &messages, &log_times, &header_times)?),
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
    })
}

fn read_attributes(
    path: &Path,
    ch: &mcap::Channel,
    messages: &[RawMessage],
    log_times: &[u64],
    header_times: &[Option<u64>],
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
        if v.is_empty() {
            return Err(bad(index, "probabilities is empty".into()));
        }
        if let Some(first) = vectors.first() {
            if first.len() != v.len() {
                return Err(bad(
                    index,
                    format!("has {} probabilities, the first message has {}", v.len(), first.len()),
                ));
            }
        }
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
    Ok(Attributes { topic: ch.topic.clone(), dims, labels, values })
}
