//! Recordings taken apart into messages and written again, to build valid variants of a
//! recording (other chunking, no summary channels, other log times) and mutation seeds.

use std::collections::BTreeMap;

/// One message of a recording with its channel's description.
#[derive(Clone)]
pub struct Msg {
    pub topic: String,
    /// Schema name, encoding and data.
    pub schema: (String, String, Vec<u8>),
    pub encoding: String,
    /// The channel's metadata.
    pub metadata: BTreeMap<String, String>,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// Every message of an MCAP file's bytes, in file order (each channel must have a schema).
pub fn messages(bytes: &[u8]) -> Vec<Msg> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let s = m.channel.schema.as_ref().unwrap();
            Msg {
                topic: m.channel.topic.clone(),
                schema: (s.name.clone(), s.encoding.clone(), s.data.to_vec()),
                encoding: m.channel.message_encoding.clone(),
                metadata: m.channel.metadata.clone(),
                log_time: m.log_time,
                data: m.data.into_owned(),
            }
        })
        .collect()
}

/// Write `msgs` in this order with the writer `opts` into `out` (log time = publish time =
/// `time(msg)`; one channel per topic, made at its first message).
pub fn write<W: std::io::Write + std::io::Seek>(
    msgs: &[Msg],
    out: W,
    opts: mcap::WriteOptions,
    time: impl Fn(&Msg) -> u64,
) {
    let mut w = opts.create(out).unwrap();
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    for (seq, m) in msgs.iter().enumerate() {
        let id = match channels.get(&m.topic) {
            Some(&id) => id,
            None => {
                let sid = w.add_schema(&m.schema.0, &m.schema.1, &m.schema.2).unwrap();
                let id = w.add_channel(sid, &m.topic, &m.encoding, &m.metadata).unwrap();
                channels.insert(m.topic.clone(), id);
                id
            }
        };
        let t = time(m);
        let h = mcap::records::MessageHeader { channel_id: id, sequence: seq as u32, log_time: t, publish_time: t };
        w.write_to_known_channel(&h, &m.data).unwrap();
    }
    w.finish().unwrap();
}
