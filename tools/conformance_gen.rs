//! The MCAP conformance inputs (the foxglove/mcap suite, `tests/conformance`), regenerated
//! byte for byte from their description: six record lists (inputs), each written with every
//! sensible combination of ten writer features (416 files).
//!
//! Written for semseq from the MCAP specification and the suite's description of its inputs and
//! features; shared by `tests/integration/mcap_conformance.rs` (which checks the bytes against the sha256
//! manifest `tests/data/mcap_conformance.sha256` and reads every file) and the example
//! `mcap-conformance` (which writes the files into a directory).
#![allow(dead_code)]

use std::collections::BTreeSet;

/// A record of an input, as the suite lists it.
#[derive(Debug, Clone)]
pub enum Rec {
    Schema {
        id: u16,
        name: &'static str,
        encoding: &'static str,
        data: Vec<u8>,
    },
    Channel {
        id: u16,
        topic: &'static str,
        schema_id: u16,
        message_encoding: &'static str,
        metadata: Vec<(String, String)>,
    },
    Message {
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: Vec<u8>,
    },
    Attachment {
        name: &'static str,
        media_type: &'static str,
        log_time: u64,
        create_time: u64,
        data: Vec<u8>,
    },
    Metadata {
        name: &'static str,
        metadata: Vec<(String, String)>,
    },
}

/// One input: a base name and its records.
#[derive(Debug, Clone)]
pub struct Input {
    pub name: &'static str,
    pub records: Vec<Rec>,
}

/// The ten features, by the abbreviation that names the files.
pub const FEATURES: [&str; 10] = ["ch", "mx", "st", "rsh", "rch", "ax", "mdx", "chx", "sum", "pad"];

/// One file of the suite.
#[derive(Debug, Clone)]
pub struct Variant {
    /// `<Input>-<features sorted, joined by '-'>`, the file name without `.mcap`.
    pub name: String,
    pub input: Input,
    pub features: BTreeSet<&'static str>,
}

fn kv(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
    pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
}

fn example_schema() -> Rec {
    Rec::Schema { id: 1, name: "Example", encoding: "c", data: vec![4, 5, 6] }
}

fn example_channel(schema_id: u16, message_encoding: &'static str, metadata: Vec<(String, String)>) -> Rec {
    Rec::Channel { id: 1, topic: "example", schema_id, message_encoding, metadata }
}

/// The six inputs of the suite.
pub fn inputs() -> Vec<Input> {
    let one = |sequence| Rec::Message { channel_id: 1, sequence, log_time: 2, publish_time: 1, data: vec![1, 2, 3] };
    let ten = [0u64, 2, 1, 3, 3, 5, 4, 7, 8, 9].into_iter().enumerate().map(|(seq, t)| Rec::Message {
        channel_id: 1,
        sequence: seq as u32,
        log_time: t,
        publish_time: t,
        data: vec![1, 2, 3],
    });
    vec![
        Input { name: "NoData", records: vec![] },
        Input { name: "OneSchemalessMessage", records: vec![example_channel(0, "text", vec![]), one(10)] },
        Input {
            name: "OneMessage",
            records: vec![example_schema(), example_channel(1, "a", kv(&[("foo", "bar")])), one(10)],
        },
        Input {
            name: "OneAttachment",
            records: vec![Rec::Attachment {
                name: "myFile",
                media_type: "application/octet-stream",
                log_time: 2,
                create_time: 1,
                data: vec![1, 2, 3],
            }],
        },
        Input {
            name: "OneMetadata",
            records: vec![Rec::Metadata { name: "myMetadata", metadata: kv(&[("foo", "bar")]) }],
        },
        Input {
            name: "TenMessages",
            records: [example_schema(), example_channel(1, "a", kv(&[("foo", "bar")]))]
                .into_iter()
                .chain(ten)
                .collect(),
        },
    ]
}

/// Every variant the suite holds: each input with each feature set that makes sense for it.
pub fn variants() -> Vec<Variant> {
    let mut out = Vec::new();
    for input in inputs() {
        let has = |pred: fn(&Rec) -> bool| input.records.iter().any(pred);
        let attachment = has(|r| matches!(r, Rec::Attachment { .. }));
        let metadata = has(|r| matches!(r, Rec::Metadata { .. }));
        let schema = has(|r| matches!(r, Rec::Schema { .. }));
        let channel = has(|r| matches!(r, Rec::Channel { .. }));
        let chunkable = has(|r| matches!(r, Rec::Message { .. } | Rec::Channel { .. } | Rec::Schema { .. }));
        for mask in 0u32..(1 << FEATURES.len()) {
            let f: BTreeSet<&'static str> =
                FEATURES.iter().enumerate().filter(|(i, _)| mask & (1 << i) != 0).map(|(_, f)| *f).collect();
            let on = |x: &str| f.contains(x);
            let skip = (on("ax") && !attachment)
                || (on("mdx") && !metadata)
                || (on("rsh") && !schema)
                || (on("rch") && !channel)
                || (!chunkable && (on("ch") || on("chx") || on("mx")))
                || (on("sum") && !["chx", "rsh", "rch", "mdx", "ax", "st"].iter().any(|x| on(x)))
                || ((on("chx") || on("mx")) && !on("ch"));
            if skip {
                continue;
            }
            let name = std::iter::once(input.name).chain(f.iter().copied()).collect::<Vec<_>>().join("-");
            out.push(Variant { name, input: input.clone(), features: f });
        }
    }
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

/// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320), as MCAP uses it.
pub fn crc32(data: &[u8]) -> u32 {
    crc32_update(0xFFFF_FFFF, data) ^ 0xFFFF_FFFF
}

fn crc32_update(mut crc: u32, data: &[u8]) -> u32 {
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    crc
}

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Appends records; with `pad`, the records that may carry unknown trailing fields get three
/// extra bytes (0x01 0xff 0xff), to check that readers skip them.
struct Out {
    buf: Vec<u8>,
    pad: bool,
}

impl Out {
    fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.buf.extend_from_slice(v);
        self
    }
    fn str(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32).bytes(s.as_bytes())
    }
    fn str_map(&mut self, m: &[(String, String)]) -> &mut Self {
        let len: usize = m.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
        self.u32(len as u32);
        for (k, v) in m {
            self.str(k).str(v);
        }
        self
    }

    /// One record: opcode, length, the body `body` writes, padding when allowed. Returns the
    /// record's whole length.
    fn record(&mut self, opcode: u8, paddable: bool, body: impl FnOnce(&mut Self)) -> u64 {
        let start = self.buf.len();
        self.u8(opcode).u64(0);
        body(self);
        if paddable && self.pad {
            self.bytes(&[0x01, 0xff, 0xff]);
        }
        let len = (self.buf.len() - start - 9) as u64;
        self.buf[start + 1..start + 9].copy_from_slice(&len.to_le_bytes());
        (self.buf.len() - start) as u64
    }

    fn schema(&mut self, r: &Rec) {
        if let Rec::Schema { id, name, encoding, data } = r {
            self.record(op::SCHEMA, true, |o| {
                o.u16(*id).str(name).str(encoding).u32(data.len() as u32).bytes(data);
            });
        }
    }

    fn channel(&mut self, r: &Rec) {
        if let Rec::Channel { id, topic, schema_id, message_encoding, metadata } = r {
            self.record(op::CHANNEL, true, |o| {
                o.u16(*id).u16(*schema_id).str(topic).str(message_encoding).str_map(metadata);
            });
        }
    }

    fn message(&mut self, r: &Rec) {
        if let Rec::Message { channel_id, sequence, log_time, publish_time, data } = r {
            self.record(op::MESSAGE, false, |o| {
                o.u16(*channel_id).u32(*sequence).u64(*log_time).u64(*publish_time).bytes(data);
            });
        }
    }

    fn summary_offset(&mut self, opcode: u8, start: u64, len: u64) {
        self.record(op::SUMMARY_OFFSET, true, |o| {
            o.u8(opcode).u64(start).u64(len);
        });
    }
}

/// A channel and its messages' (log time, offset in the chunk).
type MessageIndex = (u16, Vec<(u64, u64)>);

/// What a reader should find of a channel: id, topic, schema (name, encoding), message encoding,
/// messages, metadata (sorted).
pub type ChannelExpected = (u16, String, Option<(String, String)>, String, u64, Vec<(String, String)>);

/// The records of the one chunk, with a message index per channel (when kept) in the order
/// channels and messages first appear.
struct Chunk {
    out: Out,
    indexes: Option<Vec<MessageIndex>>,
    messages: usize,
    start: u64,
    end: u64,
}

impl Chunk {
    fn index(&mut self, channel: u16) -> Option<&mut Vec<(u64, u64)>> {
        let indexes = self.indexes.as_mut()?;
        if !indexes.iter().any(|(c, _)| *c == channel) {
            indexes.push((channel, Vec::new()));
        }
        indexes.iter_mut().find(|(c, _)| *c == channel).map(|(_, v)| v)
    }

    fn add(&mut self, r: &Rec) {
        match r {
            Rec::Schema { .. } => self.out.schema(r),
            Rec::Channel { id, .. } => {
                self.index(*id);
                self.out.channel(r);
            }
            Rec::Message { channel_id, log_time, .. } => {
                if self.messages == 0 || *log_time < self.start {
                    self.start = *log_time;
                }
                if self.messages == 0 || *log_time > self.end {
                    self.end = *log_time;
                }
                let offset = self.out.buf.len() as u64;
                if let Some(index) = self.index(*channel_id) {
                    index.push((*log_time, offset));
                }
                self.messages += 1;
                self.out.message(r);
            }
            _ => {}
        }
    }
}

/// The file of one variant.
pub fn generate(v: &Variant) -> Vec<u8> {
    let on = |x: &str| v.features.contains(x);
    let records = &v.input.records;
    let mut b = Out { buf: Vec::new(), pad: on("pad") };
    b.bytes(MAGIC);
    b.record(op::HEADER, true, |o| {
        o.str("").str("");
    });
    let mut chunk = on("ch").then(|| Chunk {
        out: Out { buf: Vec::new(), pad: false },
        indexes: on("mx").then(Vec::new),
        messages: 0,
        start: 0,
        end: 0,
    });
    let (mut schemas, mut channels, mut attachments, mut metadata_count) = (0u16, 0u32, 0u32, 0u32);
    let mut messages = 0u64;
    let (mut start, mut end): (Option<u64>, Option<u64>) = (None, None);
    let mut channel_counts: Vec<(u16, u64)> = Vec::new();
    let mut metadata_indexes: Vec<(u64, u64, &str)> = Vec::new();
    let mut attachment_indexes: Vec<(u64, u64, &Rec)> = Vec::new();
    for r in records {
        match r {
            Rec::Schema { .. } | Rec::Channel { .. } | Rec::Message { .. } => {
                match r {
                    Rec::Schema { .. } => schemas += 1,
                    Rec::Channel { .. } => channels += 1,
                    Rec::Message { channel_id, log_time, .. } => {
                        messages += 1;
                        match channel_counts.iter_mut().find(|(c, _)| c == channel_id) {
                            Some((_, n)) => *n += 1,
                            None => channel_counts.push((*channel_id, 1)),
                        }
                        start = Some(start.map_or(*log_time, |s| s.min(*log_time)));
                        end = Some(end.map_or(*log_time, |e| e.max(*log_time)));
                    }
                    _ => unreachable!(),
                }
                match &mut chunk {
                    Some(c) => c.add(r),
                    None => match r {
                        Rec::Schema { .. } => b.schema(r),
                        Rec::Channel { .. } => b.channel(r),
                        _ => b.message(r),
                    },
                }
            }
            Rec::Attachment { name, media_type, log_time, create_time, data } => {
                attachments += 1;
                let offset = b.buf.len() as u64;
                let len = b.record(op::ATTACHMENT, true, |o| {
                    let from = o.buf.len();
                    o.u64(*log_time).u64(*create_time).str(name).str(media_type).u64(data.len() as u64).bytes(data);
                    let crc = crc32(&o.buf[from..]);
                    o.u32(crc);
                });
                if on("ax") {
                    attachment_indexes.push((offset, len, r));
                }
            }
            Rec::Metadata { name, metadata } => {
                metadata_count += 1;
                let offset = b.buf.len() as u64;
                let len = b.record(op::METADATA, true, |o| {
                    o.str(name).str_map(metadata);
                });
                if on("mdx") {
                    metadata_indexes.push((offset, len, name));
                }
            }
        }
    }
    let mut chunk_index = None;
    if let Some(c) = chunk {
        let records = c.out.buf;
        let chunk_start = b.buf.len() as u64;
        let chunk_len = b.record(op::CHUNK, false, |o| {
            o.u64(c.start).u64(c.end).u64(records.len() as u64).u32(crc32(&records)).str("");
            o.u64(records.len() as u64).bytes(&records);
        });
        let mut offsets = Vec::new();
        let mut index_len = 0;
        for (channel, entries) in c.indexes.unwrap_or_default() {
            offsets.push((channel, b.buf.len() as u64));
            index_len += b.record(op::MESSAGE_INDEX, true, |o| {
                o.u16(channel).u32(entries.len() as u32 * 16);
                for (t, at) in entries {
                    o.u64(t).u64(at);
                }
            });
        }
        if on("chx") {
            chunk_index = Some((c.start, c.end, chunk_start, chunk_len, offsets, index_len, records.len() as u64));
        }
    }
    let data_crc = crc32(&b.buf);
    b.record(op::DATA_END, false, |o| {
        o.u32(data_crc);
    });

    let summary_start = b.buf.len() as u64;
    let group = |b: &mut Out, write: &mut dyn FnMut(&mut Out)| -> (u64, u64) {
        let from = b.buf.len() as u64;
        write(b);
        (from, b.buf.len() as u64 - from)
    };
    let rsh = group(&mut b, &mut |b| {
        if on("rsh") {
            records.iter().filter(|r| matches!(r, Rec::Schema { .. })).for_each(|r| b.schema(r));
        }
    });
    let rch = group(&mut b, &mut |b| {
        if on("rch") {
            records.iter().filter(|r| matches!(r, Rec::Channel { .. })).for_each(|r| b.channel(r));
        }
    });
    let chunk_count = on("ch") as u32;
    let stats = group(&mut b, &mut |b| {
        if on("st") {
            b.record(op::STATISTICS, true, |o| {
                o.u64(messages).u16(schemas).u32(channels).u32(attachments).u32(metadata_count).u32(chunk_count);
                o.u64(start.unwrap_or(0)).u64(end.unwrap_or(0)).u32(channel_counts.len() as u32 * 10);
                for (c, n) in &channel_counts {
                    o.u16(*c).u64(*n);
                }
            });
        }
    });
    let mdx = group(&mut b, &mut |b| {
        for (offset, len, name) in &metadata_indexes {
            b.record(op::METADATA_INDEX, true, |o| {
                o.u64(*offset).u64(*len).str(name);
            });
        }
    });
    let ax = group(&mut b, &mut |b| {
        for (offset, len, r) in &attachment_indexes {
            if let Rec::Attachment { name, media_type, log_time, create_time, data } = r {
                b.record(op::ATTACHMENT_INDEX, true, |o| {
                    o.u64(*offset).u64(*len).u64(*log_time).u64(*create_time).u64(data.len() as u64);
                    o.str(name).str(media_type);
                });
            }
        }
    });
    let chx = group(&mut b, &mut |b| {
        if let Some((s, e, chunk_start, chunk_len, offsets, index_len, size)) = &chunk_index {
            b.record(op::CHUNK_INDEX, true, |o| {
                o.u64(*s).u64(*e).u64(*chunk_start).u64(*chunk_len).u32(offsets.len() as u32 * 10);
                for (c, at) in offsets {
                    o.u16(*c).u64(*at);
                }
                o.u64(*index_len).str("").u64(*size).u64(*size);
            });
        }
    });
    let has_summary = b.buf.len() as u64 != summary_start;
    let mut summary_offset_start = 0;
    if on("sum") {
        summary_offset_start = b.buf.len() as u64;
        for (opcode, (from, len)) in [
            (op::SCHEMA, rsh),
            (op::CHANNEL, rch),
            (op::STATISTICS, stats),
            (op::METADATA_INDEX, mdx),
            (op::ATTACHMENT_INDEX, ax),
            (op::CHUNK_INDEX, chx),
        ] {
            if len != 0 {
                b.summary_offset(opcode, from, len);
            }
        }
    }
    let summary_field = if has_summary { summary_start } else { 0 };
    let mut footer_head = vec![op::FOOTER];
    footer_head.extend_from_slice(&20u64.to_le_bytes());
    footer_head.extend_from_slice(&summary_field.to_le_bytes());
    footer_head.extend_from_slice(&summary_offset_start.to_le_bytes());
    let crc = crc32_update(crc32_update(0xFFFF_FFFF, &b.buf[summary_start as usize..]), &footer_head) ^ 0xFFFF_FFFF;
    b.bytes(&footer_head).u32(crc);
    b.bytes(MAGIC);
    b.buf
}

/// What a reader should find in a variant: computed from the input's records, not from a reader.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Expected {
    /// (id, topic, schema (name, encoding), message encoding, messages, metadata), by id.
    pub channels: Vec<ChannelExpected>,
    pub messages: u64,
    /// Earliest and latest log time.
    pub time_range: Option<(u64, u64)>,
    pub attachments: usize,
    /// (name, entries) of every metadata record, in file order.
    pub metadata: Vec<(String, Vec<(String, String)>)>,
}

pub fn expected(input: &Input) -> Expected {
    let schemas: Vec<(u16, String, String)> = input
        .records
        .iter()
        .filter_map(|r| match r {
            Rec::Schema { id, name, encoding, .. } => Some((*id, name.to_string(), encoding.to_string())),
            _ => None,
        })
        .collect();
    let count = |id: u16| {
        input.records.iter().filter(|r| matches!(r, Rec::Message { channel_id, .. } if *channel_id == id)).count()
            as u64
    };
    let mut channels: Vec<_> = input
        .records
        .iter()
        .filter_map(|r| match r {
            Rec::Channel { id, topic, schema_id, message_encoding, metadata } => {
                let schema = schemas.iter().find(|s| s.0 == *schema_id).map(|s| (s.1.clone(), s.2.clone()));
                let mut metadata = metadata.clone();
                metadata.sort();
                Some((*id, topic.to_string(), schema, message_encoding.to_string(), count(*id), metadata))
            }
            _ => None,
        })
        .collect();
    channels.sort_by_key(|c| c.0);
    let times: Vec<u64> = input
        .records
        .iter()
        .filter_map(|r| match r {
            Rec::Message { log_time, .. } => Some(*log_time),
            _ => None,
        })
        .collect();
    Expected {
        channels,
        messages: times.len() as u64,
        time_range: times.iter().min().zip(times.iter().max()).map(|(a, b)| (*a, *b)),
        attachments: input.records.iter().filter(|r| matches!(r, Rec::Attachment { .. })).count(),
        metadata: input
            .records
            .iter()
            .filter_map(|r| match r {
                Rec::Metadata { name, metadata } => {
                    let mut m = metadata.clone();
                    m.sort();
                    Some((name.to_string(), m))
                }
                _ => None,
            })
            .collect(),
    }
}
