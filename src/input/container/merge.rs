//! Several files (or one file in another container, or a window) -> one in-memory MCAP.
//!
//! Every source adds its channels and messages to a [`Collector`]: channels are unified by
//! (topic, schema name, schema encoding, message encoding), the first file's schema data and
//! channel metadata kept; channels without messages are kept too (so `semseq info` lists them).
//! The messages of all files are then sorted stably by log time (equal log times keep the
//! order of the files as given, then their order inside the file), the window applied, and
//! written with the `mcap` crate's writer into a `Vec` (uncompressed chunks: the bytes are read
//! once, in memory). The whole input's messages are held in memory twice at the peak (the
//! collected copies and the written MCAP). MCAP metadata records and attachments of the source
//! files are not copied (no user recording stage reads them).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::{Source, TimeWindow};
use crate::display::display_path;
use crate::error::{Error, Result};
use crate::input::recording::Recording;

/// A channel of the merged recording.
#[derive(Debug, Clone)]
pub struct ChannelDef {
    /// Topic.
    pub topic: String,
    /// Schema name (e.g. `sensor_msgs/msg/Image`); empty: no schema.
    pub schema_name: String,
    /// Schema encoding (`ros2msg`, `ros1msg`, `protobuf` ...).
    pub schema_encoding: String,
    /// Schema data (the message definition); may be empty.
    pub schema_data: Vec<u8>,
    /// Message encoding (`cdr`, `ros1`, `protobuf`, `json` ...).
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

/// One message of the merged recording.
#[derive(Debug)]
struct Message {
    channel: u16,
    log_time: u64,
    publish_time: u64,
    sequence: u32,
    data: Vec<u8>,
}

/// Channels and messages collected from the sources, in their order.
#[derive(Debug, Default)]
pub struct Collector {
    channels: Vec<ChannelDef>,
    by_key: HashMap<(String, String, String, String), u16>,
    messages: Vec<Message>,
}

impl Collector {
    /// The messages collected so far.
    pub fn message_count(&self) -> usize {
        self.messages.len()
    }

    /// The id of `def`'s channel, added when new; `path` names the file in errors.
    pub fn channel(&mut self, def: ChannelDef, path: &Path) -> Result<u16> {
        let key =
            (def.topic.clone(), def.schema_name.clone(), def.schema_encoding.clone(), def.message_encoding.clone());
        if let Some(&id) = self.by_key.get(&key) {
            return Ok(id);
        }
        let id = u16::try_from(self.channels.len()).map_err(|_| Error::Bag {
            path: path.to_path_buf(),
            reason: "more than 65535 distinct channels across the input files".into(),
        })?;
        self.channels.push(def);
        self.by_key.insert(key, id);
        Ok(id)
    }

    /// Add a message of channel `channel` (an id from [`Collector::channel`]).
    pub fn message(&mut self, channel: u16, log_time: u64, publish_time: u64, sequence: u32, data: Vec<u8>) {
        self.messages.push(Message { channel, log_time, publish_time, sequence, data });
    }
}

/// The messages of `sources` merged into one MCAP recording (its bytes), `window` applied;
/// `name` is the input's name in errors about the whole (an empty window).
pub fn transcode(sources: &[Source], window: Option<&TimeWindow>, name: &Path) -> Result<Vec<u8>> {
    let mut c = Collector::default();
    for s in sources {
        match s {
            Source::Mcap(p) => add_mcap(&mut c, p)?,
            Source::Sqlite(p) => super::sqlite::read(&mut c, p)?,
            Source::Ros1(p) => super::ros1_bag::read(&mut c, p)?,
        }
    }
    if c.messages.is_empty() {
        return Err(Error::Bag { path: name.to_path_buf(), reason: "no message in the input files".into() });
    }
    c.messages.sort_by_key(|m| m.log_time);
    if let Some(w) = window {
        apply_window(&mut c.messages, w, name)?;
    }
    write(&c, name)
}

/// The MCAP bytes of what `c` collected, in collection order (for tests of one reader).
#[cfg(test)]
pub(crate) fn write_collected(c: Collector, name: &Path) -> Result<Vec<u8>> {
    write(&c, name)
}

fn apply_window(messages: &mut Vec<Message>, w: &TimeWindow, name: &Path) -> Result<()> {
    let (first, last) = (messages[0].log_time, messages[messages.len() - 1].log_time);
    let (start, end) = w.resolve(first);
    messages.retain(|m| m.log_time >= start && end.is_none_or(|e| m.log_time < e));
    if messages.is_empty() {
        return Err(Error::InvalidSetting(crate::msg![
            w.setting,
            format!(
                " {:?} selects no message of {}: its messages span log times {first}..={last} ns ({:.3} s; the window is {start}..{} ns)",
                crate::display::display_name(&w.text),
                display_path(name),
                (last - first) as f64 * 1e-9,
                end.map_or_else(String::new, |e| e.to_string()),
            )
        ]));
    }
    Ok(())
}

fn write(c: &Collector, name: &Path) -> Result<Vec<u8>> {
    let e = |source| Error::McapWrite { path: name.to_path_buf(), source };
    let mut w = mcap::WriteOptions::new()
        .library(crate::format::LIBRARY)
        .compression(None)
        .create(std::io::Cursor::new(Vec::new()))
        .map_err(e)?;
    let mut ids = Vec::with_capacity(c.channels.len());
    let mut schemas: HashMap<(&str, &str, &[u8]), u16> = HashMap::new();
    for ch in &c.channels {
        let schema_id = if ch.schema_name.is_empty() {
            0
        } else {
            let key = (ch.schema_name.as_str(), ch.schema_encoding.as_str(), ch.schema_data.as_slice());
            match schemas.get(&key) {
                Some(&id) => id,
                None => {
                    let id = w.add_schema(&ch.schema_name, &ch.schema_encoding, &ch.schema_data).map_err(e)?;
                    schemas.insert(key, id);
                    id
                }
            }
        };
        ids.push(w.add_channel(schema_id, &ch.topic, &ch.message_encoding, &ch.metadata).map_err(e)?);
    }
    for m in &c.messages {
        let header = mcap::records::MessageHeader {
            channel_id: ids[m.channel as usize],
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data).map_err(e)?;
    }
    w.finish().map_err(e)?;
    Ok(w.into_inner().into_inner())
}

/// An MCAP file's channels (also those without messages, from its summary) and messages, read
/// through [`Recording`]'s guarded reader; a cut-off file gives what it holds, with a warning.
fn add_mcap(c: &mut Collector, path: &Path) -> Result<()> {
    let rec = Recording::open(path)?;
    let mut ids: HashMap<u16, u16> = HashMap::new();
    let def = |ch: &mcap::Channel<'_>| ChannelDef {
        topic: ch.topic.clone(),
        schema_name: ch.schema.as_ref().map_or_else(String::new, |s| s.name.clone()),
        schema_encoding: ch.schema.as_ref().map_or_else(String::new, |s| s.encoding.clone()),
        schema_data: ch.schema.as_ref().map_or_else(Vec::new, |s| s.data.to_vec()),
        message_encoding: ch.message_encoding.clone(),
        metadata: ch.metadata.clone(),
    };
    if !rec.is_truncated() {
        for (id, ch) in rec.channels()? {
            ids.insert(id, c.channel(def(&ch), path)?);
        }
    }
    let mut failed = None;
    let (count, stopped) = rec.for_each_message(|m| {
        if failed.is_some() {
            return;
        }
        let id = match ids.get(&m.channel.id) {
            Some(&id) => id,
            None => match c.channel(def(&m.channel), path) {
                Ok(id) => *ids.entry(m.channel.id).or_insert(id),
                Err(err) => {
                    failed = Some(err);
                    return;
                }
            },
        };
        c.message(id, m.log_time, m.publish_time, m.sequence, m.data.into_owned());
    })?;
    if let Some(err) = failed {
        return Err(err);
    }
    if let Some(reason) = stopped {
        if count == 0 {
            return Err(Error::NothingRecovered { path: path.to_path_buf() });
        }
        log::warn!("{} is cut off ({reason}): {count} messages recovered", display_path(path));
    }
    Ok(())
}
