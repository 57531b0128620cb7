//! The attribute channel: the `semseq.SceneAttributes` vectors of a recording (or of another
//! recording, `--attributes ATTRS.mcap`), checked and paired with the frames of the traversal
//! by log time, else by header stamp.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;

use super::recording::{describe_channel, RawMessage, Recording};
use crate::error::{Error, Result};
use crate::format::SCENE_ATTRIBUTES_SCHEMA as ATTRIBUTE_SCHEMA;

/// Scene-attribute vectors of a traversal, one row per kept frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Attributes {
    /// The channel's topic, or the source in parentheses when computed (`(image-statistics)`).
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

/// The attribute channel: the one on `topic` (`--attribute-topic`; an error when there is none),
/// else the first with schema `semseq.SceneAttributes`, if any.
pub(super) fn attribute_channel<'c>(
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
                available: channels.values().map(|c| describe_channel(c)).collect(),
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
pub(super) struct Paired {
    /// One vector per frame, of the first `frames - dropped` frames.
    pub(super) attributes: Attributes,
    /// How many trailing frames have no vector and are to be dropped (only for a cut-off file).
    pub(super) dropped: usize,
    /// How the vectors were paired, when not by log time.
    pub(super) note: Option<String>,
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
pub(super) fn read_attributes(
    path: &Path,
    ch: &mcap::Channel,
    messages: &[RawMessage],
    log_times: &[u64],
    header_times: &[Option<u64>],
    transform: crate::model::Transform,
    truncated_file: bool,
) -> Result<Paired> {
    let vectors = parse_vectors(path, ch, messages, transform)?;
    let (values, dropped, note) = pair_all(path, ch, &vectors, log_times, header_times, "attribute", truncated_file)?;
    let dims = vectors.rows.first().map_or(0, |v| v.len());
    let attributes = channel_attributes(ch, dims, values);
    Ok(Paired { attributes, dropped, note })
}

/// The checked vectors of an attribute (or descriptor) channel, in message order, with where
/// to find them.
#[derive(Default)]
pub(super) struct Vectors {
    /// One vector per message, after the transform.
    pub(super) rows: Vec<Vec<f64>>,
    /// Log time and header stamp (the message's `timestamp`) of each.
    log_times: Vec<u64>,
    stamps: Vec<Option<u64>>,
    /// The first vector of each log time and of each stamp.
    by_log: HashMap<u64, usize>,
    by_stamp: HashMap<u64, usize>,
}

impl Vectors {
    /// Adds the vector of a message of this log time and header stamp.
    pub(super) fn push(&mut self, log_time: u64, stamp: Option<u64>, row: Vec<f64>) {
        self.by_log.entry(log_time).or_insert(self.rows.len());
        if let Some(t) = stamp {
            self.by_stamp.entry(t).or_insert(self.rows.len());
        }
        self.log_times.push(log_time);
        self.stamps.push(stamp);
        self.rows.push(row);
    }
}

/// Each frame's vector, frames x D row-major: paired by log time when the log times tell the
/// messages apart, else by header stamp (with the note that says so); every frame must have one.
/// With `truncated_file`, frames at the end without a vector (their vectors were lost with the
/// cut-off chunk) are left out: how many is the second value; a missing vector before them is
/// an error.
pub(super) fn pair_all(
    path: &Path,
    ch: &mcap::Channel,
    vectors: &Vectors,
    log_times: &[u64],
    header_times: &[Option<u64>],
    what: &'static str,
    truncated_file: bool,
) -> Result<(Vec<f64>, usize, Option<String>)> {
    let by_log_time = all_unique(vectors.log_times.iter().copied()) && all_unique(log_times.iter().copied());
    let note = if by_log_time { None } else { Some(stamp_pairing(path, ch, vectors, log_times, header_times, what)?) };
    let (values, mut missing) = pair_rows(vectors, log_times, header_times, by_log_time);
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
            what,
            missing: missing.len(),
            total: log_times.len(),
            examples: missing.iter().take(5).map(|m| m.1).collect(),
        });
    }
    Ok((values, dropped, note))
}

/// Parse and check the `semseq.SceneAttributes` messages of `ch`: JSON, finite, all of one
/// length, and in [0, 1] after `transform` (not all zero).
fn parse_vectors(
    path: &Path,
    ch: &mcap::Channel,
    messages: &[RawMessage],
    transform: crate::model::Transform,
) -> Result<Vectors> {
    let bad = |index: usize, reason: String| Error::BadAttributes {
        path: path.to_path_buf(),
        topic: ch.topic.clone(),
        index,
        reason,
    };
    let mut out = Vectors::default();
    for (index, RawMessage { log_time, data, .. }) in messages.iter().filter(|m| m.channel == ch.id).enumerate() {
        let msg: crate::format::SceneAttributes = serde_json::from_slice(data)
            .map_err(|e| bad(index, format!("not a semseq.SceneAttributes JSON message: {e}")))?;
        if !msg.probabilities.iter().all(|x| x.is_finite()) {
            return Err(bad(index, "probabilities must be finite numbers".into()));
        }
        let v: Vec<f64> = msg.probabilities.into_owned();
        if let Some(first) = out.rows.first() {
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
        out.push(*log_time, msg.timestamp.as_ref().map(crate::format::Time::nanos), v);
    }
    Ok(out)
}

/// When log times do not tell the frames or the vectors apart: the note that they are paired by
/// header stamp, or an error when the stamps cannot pair them either (missing or repeated).
fn stamp_pairing(
    path: &Path,
    ch: &mcap::Channel,
    vectors: &Vectors,
    log_times: &[u64],
    header_times: &[Option<u64>],
    what: &'static str,
) -> Result<String> {
    let stamps_usable = vectors.stamps.iter().all(Option::is_some)
        && all_unique(vectors.stamps.iter().flatten().copied())
        && header_times.iter().all(Option::is_some)
        && all_unique(header_times.iter().flatten().copied());
    if !stamps_usable {
        return Err(Error::AmbiguousAttributes {
            path: path.to_path_buf(),
            topic: ch.topic.clone(),
            what,
            vectors: vectors.rows.len() - vectors.by_log.len(),
            frames: log_times.len() - log_times.iter().collect::<HashSet<_>>().len(),
        });
    }
    Ok(format!(
        "{}: {}: log times are not unique among the frames or the {what} vectors; paired by header stamp",
        crate::display::display_path(path),
        ch.topic
    ))
}

/// The vector of each frame, frames x D row-major, and the frames without one (index, log time).
fn pair_rows(
    vectors: &Vectors,
    log_times: &[u64],
    header_times: &[Option<u64>],
    by_log_time: bool,
) -> (Vec<f64>, Vec<(usize, u64)>) {
    let dims = vectors.rows.first().map_or(0, |v| v.len());
    let mut values = Vec::with_capacity(log_times.len() * dims);
    let mut missing = Vec::new();
    for (i, (t, h)) in log_times.iter().zip(header_times).enumerate() {
        let by_stamp_of = |h: &Option<u64>| h.and_then(|h| vectors.by_stamp.get(&h));
        let k = if by_log_time { vectors.by_log.get(t).or_else(|| by_stamp_of(h)) } else { by_stamp_of(h) };
        match k {
            Some(&k) => values.extend_from_slice(&vectors.rows[k]),
            None => missing.push((i, *t)),
        }
    }
    (values, missing)
}

/// The paired values with what the channel metadata says of them: `labels` (a JSON array of D
/// names), `model` and `model_sha256` (as `semseq attributes` writes them).
fn channel_attributes(ch: &mcap::Channel, dims: usize, values: Vec<f64>) -> Attributes {
    let labels =
        ch.metadata.get("labels").and_then(|s| serde_json::from_str::<Vec<String>>(s).ok()).filter(|l| l.len() == dims);
    let model = match (ch.metadata.get("model"), ch.metadata.get("model_sha256")) {
        (Some(m), Some(h)) => Some((m.clone(), h.clone())),
        _ => None,
    };
    Attributes { topic: ch.topic.clone(), dims, labels, values, model }
}
