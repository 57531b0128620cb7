//! A ROS 1 bag, format 2.0 (ROS wiki, "Bags/Format/2.0"), read linearly from its start.
//!
//! After the line `#ROSBAG V2.0\n`, every record is `header_len: u32`, a header of fields
//! (`field_len: u32`, `name=value`), `data_len: u32`, data (all little endian). The `op` field
//! gives the record: 0x03 bag header (`index_pos`, ...), 0x05 chunk (`compression` = `none`,
//! `bz2` or `lz4` (the LZ4 frame format, roslz4), `size` = uncompressed size; data = the
//! records of the chunk), 0x07 connection (`conn`, `topic`; data = a header with `type`,
//! `md5sum`, `message_definition`, ...), 0x02 message data (`conn`, `time` = u32 sec + u32 nsec;
//! data = the ROS 1 serialized message), 0x04 index data and 0x06 chunk info (skipped: the
//! linear read needs no index). Each connection becomes a channel with schema name = its type
//! (e.g. `sensor_msgs/Image`), schema encoding `ros1msg`, schema data = its message definition,
//! message encoding `ros1` (how `mcap convert` maps ROS 1 bags), metadata `md5sum` (and
//! `callerid`, `latching` when present); the record time is the log and publish time, the
//! sequence 0.
//!
//! A bag cut off (by a crash, before `rosbag` wrote its index, `index_pos` 0 or past the end)
//! keeps every message of its complete chunks, with a warning, as a cut-off MCAP does; cut off
//! before its first complete chunk it is an error.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::Path;

use super::merge::{ChannelDef, Collector};
use super::ROSBAG_MAGIC;
use crate::display::display_path;
use crate::error::{Error, Result};

/// Largest chunk decompressed: above both 1 GiB and 1000 times its compressed size a declared
/// size is damage (as for MCAP chunks, `src/input/recording.rs`).
const MAX_CHUNK_BYTES: u64 = 1 << 30;
const MAX_CHUNK_RATIO: u64 = 1000;

type Fields<'a> = BTreeMap<&'a str, &'a [u8]>;

/// One record: its header fields and its data.
struct Record<'a> {
    fields: Fields<'a>,
    data: &'a [u8],
}

/// The record at `at` and where the next one starts; `Ok(None)` when the bytes end inside it
/// (a cut-off bag).
fn record(bytes: &[u8], at: usize) -> std::result::Result<Option<(Record<'_>, usize)>, String> {
    let u32_at = |i: usize| -> Option<usize> {
        Some(u32::from_le_bytes(bytes.get(i..i.checked_add(4)?)?.try_into().ok()?) as usize)
    };
    let Some(hlen) = u32_at(at) else { return Ok(None) };
    let Some(header) = bytes.get(at + 4..(at + 4).saturating_add(hlen)) else { return Ok(None) };
    let Some(dlen) = u32_at(at + 4 + hlen) else { return Ok(None) };
    let start = at + 8 + hlen;
    let Some(data) = bytes.get(start..start.saturating_add(dlen)) else { return Ok(None) };
    let fields = fields(header).map_err(|e| format!("record at byte {at}: {e}"))?;
    Ok(Some((Record { fields, data }, start + dlen)))
}

/// `field_len: u32` + `name=value` pairs.
fn fields(mut b: &[u8]) -> std::result::Result<Fields<'_>, String> {
    let mut out = BTreeMap::new();
    while !b.is_empty() {
        let len = b.get(..4).map(|l| u32::from_le_bytes(l.try_into().unwrap()) as usize);
        let Some(field) = len.and_then(|l| b.get(4..4usize.saturating_add(l))) else {
            return Err("a header field runs past its header".into());
        };
        let Some(eq) = field.iter().position(|&c| c == b'=') else {
            return Err("a header field without `=`".into());
        };
        let name = std::str::from_utf8(&field[..eq]).map_err(|_| "a header field name is not UTF-8".to_string())?;
        out.insert(name, &field[eq + 1..]);
        b = &b[4 + field.len()..];
    }
    Ok(out)
}

fn field_u32(f: &Fields<'_>, name: &str) -> std::result::Result<u32, String> {
    let v = f.get(name).ok_or_else(|| format!("no `{name}` field"))?;
    Ok(u32::from_le_bytes((*v).try_into().map_err(|_| format!("`{name}` is not 4 bytes"))?))
}

fn field_str(f: &Fields<'_>, name: &str) -> std::result::Result<String, String> {
    let v = f.get(name).ok_or_else(|| format!("no `{name}` field"))?;
    Ok(String::from_utf8_lossy(v).into_owned())
}

/// Add the connections and messages of the ROS 1 bag at `path`.
pub fn read(c: &mut Collector, path: &Path) -> Result<()> {
    crate::files::check_regular_file(path)?;
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    parse(c, path, &bytes)
}

/// [`read`] of the bag's bytes; `path` names it in errors.
fn parse(c: &mut Collector, path: &Path, bytes: &[u8]) -> Result<()> {
    let bad = |reason: String| Error::Bag { path: path.to_path_buf(), reason };
    if !bytes.starts_with(ROSBAG_MAGIC) {
        return Err(bad("not a ROS 1 bag of format 2.0 (it does not start with `#ROSBAG V2.0`)".into()));
    }
    let mut reader = Reader { c, path, conns: HashMap::new(), messages: 0 };
    let (mut at, mut chunks, mut index_pos, mut cut) = (ROSBAG_MAGIC.len(), 0usize, None, false);
    while at < bytes.len() {
        let Some((rec, next)) = record(bytes, at).map_err(&bad)? else {
            cut = true;
            break;
        };
        let op = rec.fields.get("op").and_then(|o| o.first().copied());
        match op {
            Some(0x03) => {
                let v = rec.fields.get("index_pos").and_then(|v| <[u8; 8]>::try_from(*v).ok());
                index_pos =
                    Some(u64::from_le_bytes(v.ok_or_else(|| bad("the bag header has no 8-byte index_pos".into()))?));
            }
            // The chunk rosbag was writing when it stopped: its header is written first with size 0
            // and no data (`Bag::startWritingChunk`, rosbag_storage's bag.cpp) and completed only
            // when the chunk closes, so the chunk's bytes follow the empty record. Uncompressed,
            // they are plain records and are read on; compressed, nothing after it can be read.
            Some(0x05) if rec.data.is_empty() && field_u32(&rec.fields, "size").is_ok_and(|s| s == 0) => {
                if field_str(&rec.fields, "compression").is_ok_and(|c| c != "none") {
                    cut = true;
                    break;
                }
            }
            Some(0x05) => {
                let inner = decompress(&rec).map_err(|e| bad(format!("chunk at byte {at}: {e}")))?;
                let mut i = 0;
                while i < inner.len() {
                    let Some((r, n)) = record(&inner, i).map_err(|e| bad(format!("chunk at byte {at}: {e}")))? else {
                        return Err(bad(format!("chunk at byte {at}: a record runs past the chunk's end")));
                    };
                    reader.record(&r).map_err(|e| bad(format!("chunk at byte {at}: {e}")))?;
                    i = n;
                }
                chunks += 1;
            }
            Some(0x02 | 0x07) => reader.record(&rec).map_err(|e| bad(format!("record at byte {at}: {e}")))?,
            Some(0x04 | 0x06) => {}
            other => return Err(bad(format!("record at byte {at} has an unknown op {other:?}"))),
        }
        at = next;
    }
    let unindexed = index_pos.is_none_or(|p| p == 0 || p >= bytes.len() as u64);
    if cut || (unindexed && index_pos.is_some()) {
        if reader.messages == 0 {
            return Err(bad("the bag is cut off before its first complete chunk: no message to recover".into()));
        }
        log::warn!(
            "{} is cut off (no index{}): {} messages of {chunks} complete chunks recovered",
            display_path(path),
            if cut { ", the last record incomplete" } else { "" },
            reader.messages
        );
    } else if index_pos.is_none() {
        return Err(bad("no bag header record".into()));
    }
    Ok(())
}

struct Reader<'c, 'p> {
    c: &'c mut Collector,
    path: &'p Path,
    /// ROS 1 connection id -> channel id.
    conns: HashMap<u32, u16>,
    messages: usize,
}

impl Reader<'_, '_> {
    fn record(&mut self, r: &Record<'_>) -> std::result::Result<(), String> {
        match r.fields.get("op").and_then(|o| o.first().copied()) {
            Some(0x07) => {
                let conn = field_u32(&r.fields, "conn")?;
                if self.conns.contains_key(&conn) {
                    return Ok(()); // repeated in the index section
                }
                let topic = field_str(&r.fields, "topic")?;
                let f = fields(r.data).map_err(|e| format!("connection {conn}: {e}"))?;
                let mut metadata = BTreeMap::new();
                for key in ["md5sum", "callerid", "latching"] {
                    if let Ok(v) = field_str(&f, key) {
                        metadata.insert(key.to_string(), v);
                    }
                }
                let def = ChannelDef {
                    topic,
                    schema_name: field_str(&f, "type").map_err(|e| format!("connection {conn}: {e}"))?,
                    schema_encoding: "ros1msg".into(),
                    schema_data: f.get("message_definition").map_or_else(Vec::new, |d| d.to_vec()),
                    message_encoding: "ros1".into(),
                    metadata,
                };
                let id = self.c.channel(def, self.path).map_err(|e| e.to_string())?;
                self.conns.insert(conn, id);
            }
            Some(0x02) => {
                let conn = field_u32(&r.fields, "conn")?;
                let Some(&channel) = self.conns.get(&conn) else {
                    return Err(format!("a message on connection {conn} before that connection's record"));
                };
                let t = r.fields.get("time").and_then(|v| <[u8; 8]>::try_from(*v).ok());
                let t = t.ok_or_else(|| "a message without an 8-byte time".to_string())?;
                let sec = u32::from_le_bytes(t[..4].try_into().unwrap()) as u64;
                let nsec = u32::from_le_bytes(t[4..].try_into().unwrap()) as u64;
                let time = sec * 1_000_000_000 + nsec;
                self.c.message(channel, time, time, 0, r.data.to_vec());
                self.messages += 1;
            }
            // Inside a chunk only connections and messages are expected; anything else is skipped.
            _ => {}
        }
        Ok(())
    }
}

/// The records of a chunk, decompressed and checked against its declared `size`.
fn decompress(rec: &Record<'_>) -> std::result::Result<Vec<u8>, String> {
    let compression = field_str(&rec.fields, "compression")?;
    let size = u64::from(field_u32(&rec.fields, "size")?);
    if size > MAX_CHUNK_BYTES.max((rec.data.len() as u64).saturating_mul(MAX_CHUNK_RATIO)) {
        return Err(format!("declares {size} uncompressed bytes for {} compressed bytes", rec.data.len()));
    }
    if compression == "none" {
        if rec.data.len() as u64 != size {
            return Err(format!("an uncompressed chunk of {} bytes declares {size}", rec.data.len()));
        }
        return Ok(rec.data.to_vec());
    }
    // Grown as the data decompresses: a declared size is not trusted for an allocation.
    let mut out = Vec::with_capacity(rec.data.len().saturating_mul(4).min(size as usize));
    let read = match compression.as_str() {
        "bz2" => bzip2::read::BzDecoder::new(rec.data).take(size + 1).read_to_end(&mut out),
        "lz4" => lz4::Decoder::new(rec.data).and_then(|d| d.take(size + 1).read_to_end(&mut out)),
        other => return Err(format!("compression {other:?} (expected none, bz2 or lz4)")),
    };
    read.map_err(|e| format!("{compression} data cannot be decompressed: {e}"))?;
    if out.len() as u64 != size {
        return Err(format!("{compression} data holds {} bytes, the chunk declares {size}", out.len()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(name: &str, value: &[u8]) -> Vec<u8> {
        let mut f = ((name.len() + 1 + value.len()) as u32).to_le_bytes().to_vec();
        f.extend_from_slice(name.as_bytes());
        f.push(b'=');
        f.extend_from_slice(value);
        f
    }

    fn rec(fields: &[Vec<u8>], data: &[u8]) -> Vec<u8> {
        let header: Vec<u8> = fields.concat();
        let mut r = (header.len() as u32).to_le_bytes().to_vec();
        r.extend(header);
        r.extend((data.len() as u32).to_le_bytes());
        r.extend_from_slice(data);
        r
    }

    /// A small bag laid out by the format page: bag header, one uncompressed chunk holding a
    /// connection and two messages, the connection again in the index section.
    fn small_bag() -> Vec<u8> {
        let conn = [field("op", &[7]), field("conn", &0u32.to_le_bytes()), field("topic", b"/chatter")];
        let conn_data = [
            field("topic", b"/chatter"),
            field("type", b"std_msgs/String"),
            field("md5sum", b"992ce8a1687cec8c8bd883ec73ca41d1"),
            field("message_definition", b"string data\n"),
        ]
        .concat();
        let msg = |sec: u32, body: &[u8]| {
            let time = [sec.to_le_bytes(), 7u32.to_le_bytes()].concat();
            rec(&[field("op", &[2]), field("conn", &0u32.to_le_bytes()), field("time", &time)], body)
        };
        let inner = [rec(&conn, &conn_data), msg(5, b"\x02\0\0\0hi"), msg(3, b"\x01\0\0\0x")].concat();
        let chunk = rec(
            &[field("op", &[5]), field("compression", b"none"), field("size", &(inner.len() as u32).to_le_bytes())],
            &inner,
        );
        let mut bag = ROSBAG_MAGIC.to_vec();
        let header_len = rec(&[field("op", &[3]), field("index_pos", &0u64.to_le_bytes())], &[]).len();
        let index_pos = (bag.len() + header_len + chunk.len()) as u64;
        bag.extend(rec(&[field("op", &[3]), field("index_pos", &index_pos.to_le_bytes())], &[]));
        bag.extend(chunk);
        bag.extend(rec(&conn, &conn_data));
        bag
    }

    #[test]
    fn a_small_bag_and_every_mutation_of_it() {
        let bag = small_bag();
        let path = Path::new("small.bag");
        let mut c = Collector::default();
        parse(&mut c, path, &bag).unwrap();
        let bytes = super::super::merge::write_collected(c, path).unwrap();
        let rec = crate::input::Recording::from_bytes(path, bytes).unwrap();
        let ch = rec.channels().unwrap().into_values().next().unwrap();
        assert_eq!((ch.topic.as_str(), ch.message_encoding.as_str()), ("/chatter", "ros1"));
        let schema = ch.schema.as_ref().unwrap();
        assert_eq!(
            (schema.name.as_str(), schema.encoding.as_str(), &schema.data[..]),
            ("std_msgs/String", "ros1msg", &b"string data\n"[..])
        );
        let (msgs, _) = rec.messages(&[ch.id]).unwrap();
        let got: Vec<(u64, Vec<u8>)> = msgs.into_iter().map(|m| (m.log_time, m.data)).collect();
        assert_eq!(got, vec![(3_000_000_007, b"\x01\0\0\0x".to_vec()), (5_000_000_007, b"\x02\0\0\0hi".to_vec())]);
        // Cut anywhere, or any byte changed: an error or a result, never a panic.
        for n in 0..bag.len() {
            let _ = parse(&mut Collector::default(), path, &bag[..n]);
        }
        for i in 0..bag.len() {
            for v in [0u8, 0xff, bag[i] ^ 1, bag[i].wrapping_add(0x80)] {
                let mut m = bag.clone();
                m[i] = v;
                let _ = parse(&mut Collector::default(), path, &m);
            }
        }
    }

    /// What a crashed `rosbag record` leaves: the bag header's index_pos still 0, a complete
    /// chunk, then the open chunk's record with size 0 and no data followed by its bytes. An
    /// uncompressed open chunk's records are read on; a compressed one ends the bag (cut off).
    #[test]
    fn a_bag_whose_recorder_crashed_keeps_its_messages() {
        let conn = [field("op", &[7]), field("conn", &0u32.to_le_bytes()), field("topic", b"/chatter")];
        let conn_data = [field("topic", b"/chatter"), field("type", b"std_msgs/String")].concat();
        let msg = |sec: u32| {
            let time = [sec.to_le_bytes(), 0u32.to_le_bytes()].concat();
            rec(&[field("op", &[2]), field("conn", &0u32.to_le_bytes()), field("time", &time)], b"\x01\0\0\0x")
        };
        let inner = [rec(&conn, &conn_data), msg(1)].concat();
        let closed = rec(
            &[field("op", &[5]), field("compression", b"none"), field("size", &(inner.len() as u32).to_le_bytes())],
            &inner,
        );
        let open = |compression: &[u8]| {
            rec(&[field("op", &[5]), field("compression", compression), field("size", &0u32.to_le_bytes())], &[])
        };
        let count = |bag: &[u8]| {
            let mut c = Collector::default();
            parse(&mut c, Path::new("crashed.bag"), bag).map(|_| c.message_count())
        };
        let head = [ROSBAG_MAGIC.to_vec(), rec(&[field("op", &[3]), field("index_pos", &0u64.to_le_bytes())], &[])];
        let plain = [head[0].clone(), head[1].clone(), closed.clone(), open(b"none"), msg(2), msg(3)].concat();
        assert_eq!(count(&plain).unwrap(), 3);
        let bz2 = [head[0].clone(), head[1].clone(), closed, open(b"bz2"), b"BZh91AY&SY garbage".to_vec()].concat();
        assert_eq!(count(&bz2).unwrap(), 1);
    }
}
