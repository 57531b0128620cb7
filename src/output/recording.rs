//! Writing traversal recordings (images and scene attributes) as users log them: used by the
//! fixture generator in `tools/`, by the tests that pack image folders into MCAP, and by
//! `semseq import` (which also writes a ground-truth channel and an import metadata record).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use std::borrow::Cow;

use base64::Engine;
use foxglove::Encode;

use crate::error::{Error, Result};
use crate::format::{
    self, schemas, GroundTruthMessage, JsonCompressedImage, JsonRawImage, Refs, SceneAttributes, Time,
};

/// How images are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageEncoding {
    /// `foxglove.CompressedImage`, protobuf.
    CompressedProtobuf,
    /// `foxglove.CompressedImage`, JSON (data base64).
    CompressedJson,
    /// `foxglove.RawImage` mono8, protobuf.
    RawProtobuf,
    /// `foxglove.RawImage` mono8, JSON.
    RawJson,
    /// `foxglove.CompressedVideo`, protobuf: one access unit per message (`semseq import
    /// VIDEO.mp4`).
    VideoProtobuf,
}

/// A new MCAP file at `path` as semseq writes recordings: its library string, zstd chunks
/// compressed on one thread (the same bytes on any machine).
fn recording_writer(path: &Path) -> Result<mcap::Writer<BufWriter<File>>> {
    let file = File::create(path).map_err(|source| Error::Write { path: path.to_path_buf(), source })?;
    mcap::WriteOptions::new()
        .library(format::LIBRARY)
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(1)
        .create(BufWriter::new(file))
        .map_err(|source| Error::McapWrite { path: path.to_path_buf(), source })
}

/// Writes one traversal: an image channel and optionally an attribute channel.
pub struct TraversalWriter {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    encoding: ImageEncoding,
    image_channel: u16,
    attr_channel: Option<u16>,
    truth_channel: Option<u16>,
    seq: u32,
}

fn foxglove_time(t: u64) -> foxglove::messages::Timestamp {
    foxglove::messages::Timestamp::new((t / 1_000_000_000) as u32, (t % 1_000_000_000) as u32)
}

impl TraversalWriter {
    /// `attribute_labels`: `Some(names)` adds a `semseq.SceneAttributes` channel on
    /// `/scene_attributes` (names may be empty: no `labels` metadata).
    pub fn create(
        path: &Path,
        image_topic: &str,
        encoding: ImageEncoding,
        attribute_labels: Option<&[String]>,
    ) -> Result<Self> {
        Self::create_with_metadata(path, image_topic, encoding, &BTreeMap::new(), attribute_labels)
    }

    /// As [`create`](Self::create), with metadata on the image channel (e.g. `semseq.crop`).
    pub fn create_with_metadata(
        path: &Path,
        image_topic: &str,
        encoding: ImageEncoding,
        image_metadata: &BTreeMap<String, String>,
        attribute_labels: Option<&[String]>,
    ) -> Result<Self> {
        let e = |source| Error::McapWrite { path: path.to_path_buf(), source };
        let mut w = recording_writer(path)?;
        let (schema, msg_enc) = match encoding {
            ImageEncoding::CompressedProtobuf => (foxglove::messages::CompressedImage::get_schema(), "protobuf"),
            ImageEncoding::RawProtobuf => (foxglove::messages::RawImage::get_schema(), "protobuf"),
            ImageEncoding::VideoProtobuf => (foxglove::messages::CompressedVideo::get_schema(), "protobuf"),
            ImageEncoding::CompressedJson | ImageEncoding::RawJson => (None, "json"),
        };
        let sid = match (schema, encoding) {
            (Some(s), _) => w.add_schema(&s.name, &s.encoding, &s.data).map_err(e)?,
            (None, ImageEncoding::CompressedJson) => w
                .add_schema(
                    "foxglove.CompressedImage",
                    "jsonschema",
                    br#"{"type":"object","title":"foxglove.CompressedImage"}"#,
                )
                .map_err(e)?,
            (None, _) => w
                .add_schema("foxglove.RawImage", "jsonschema", br#"{"type":"object","title":"foxglove.RawImage"}"#)
                .map_err(e)?,
        };
        let image_channel = w.add_channel(sid, image_topic, msg_enc, image_metadata).map_err(e)?;
        let attr_channel = match attribute_labels {
            None => None,
            Some(labels) => {
                let (name, text) = schemas::SCENE_ATTRIBUTES;
                let sid = w.add_schema(name, "jsonschema", text.as_bytes()).map_err(e)?;
                let mut meta = BTreeMap::new();
                if !labels.is_empty() {
                    meta.insert(
                        format::LABELS_METADATA.to_string(),
                        serde_json::to_string(labels).expect("strings serialise"),
                    );
                }
                Some(w.add_channel(sid, format::SCENE_ATTRIBUTES_TOPIC, "json", &meta).map_err(e)?)
            }
        };
        Ok(TraversalWriter {
            path: path.to_path_buf(),
            w,
            encoding,
            image_channel,
            attr_channel,
            truth_channel: None,
            seq: 0,
        })
    }

    /// Add the `/semseq/ground_truth` channel (schema `semseq.GroundTruth`, JSON); call once,
    /// before [`ground_truth`](Self::ground_truth).
    pub fn add_ground_truth_channel(&mut self) -> Result<()> {
        let path = self.path.clone();
        let e = |source| Error::McapWrite { path: path.clone(), source };
        let (name, text) = schemas::GROUND_TRUTH;
        let sid = self.w.add_schema(name, "jsonschema", text.as_bytes()).map_err(e)?;
        self.truth_channel =
            Some(self.w.add_channel(sid, format::GROUND_TRUTH_TOPIC, "json", &BTreeMap::new()).map_err(e)?);
        Ok(())
    }

    /// The correct reference frames of query frame `query_index`, logged at its image's log time `t`.
    pub fn ground_truth(&mut self, t: u64, query_index: usize, reference_indices: &[usize]) -> Result<()> {
        let ch =
            self.truth_channel.ok_or_else(|| Error::InvalidParameter("writer has no ground-truth channel".into()))?;
        let msg = GroundTruthMessage {
            timestamp: Some(Time::from_nanos(t)),
            query_index,
            reference_index: Refs::Many(reference_indices.to_vec()),
        };
        let data = serde_json::to_vec(&msg).expect("serialises");
        self.put(ch, t, &data)
    }

    /// A metadata record (e.g. `semseq.import`).
    pub fn metadata(&mut self, name: &str, entries: &BTreeMap<String, String>) -> Result<()> {
        let md = mcap::records::Metadata { name: name.to_string(), metadata: entries.clone() };
        let path = self.path.clone();
        self.w.write_metadata(&md).map_err(|source| Error::McapWrite { path, source })
    }

    fn put(&mut self, channel: u16, t: u64, data: &[u8]) -> Result<()> {
        self.seq += 1;
        let h = mcap::records::MessageHeader { channel_id: channel, sequence: self.seq, log_time: t, publish_time: t };
        let path = self.path.clone();
        self.w.write_to_known_channel(&h, data).map_err(|source| Error::McapWrite { path, source })
    }

    /// An encoded image (PNG/JPEG/WebP bytes, copied as they are) at log time `t` (ns). Only
    /// for the compressed encodings.
    pub fn compressed_image(&mut self, t: u64, bytes: &[u8], format: &str) -> Result<()> {
        let data = match self.encoding {
            ImageEncoding::CompressedProtobuf => {
                let m = foxglove::messages::CompressedImage {
                    timestamp: Some(foxglove_time(t)),
                    frame_id: "camera".into(),
                    data: bytes.to_vec().into(),
                    format: format.into(),
                };
                let mut buf = Vec::new();
                m.encode(&mut buf).expect("encoding into a Vec cannot fail");
                buf
            }
            ImageEncoding::CompressedJson => serde_json::to_vec(&JsonCompressedImage {
                timestamp: Some(Time::from_nanos(t)),
                frame_id: Cow::Borrowed("camera"),
                data: base64::engine::general_purpose::STANDARD.encode(bytes),
                format: Cow::Borrowed(format),
            })
            .expect("serialises"),
            _ => return Err(Error::InvalidParameter("compressed_image on a raw-image writer".into())),
        };
        self.put(self.image_channel, t, &data)
    }

    /// One access unit of a video (`format` `h264`: Annex B, parameter sets with each keyframe,
    /// as Foxglove documents `foxglove.CompressedVideo`) at log time `t` (ns), its `timestamp`
    /// `t` too. Only for [`ImageEncoding::VideoProtobuf`].
    pub fn compressed_video(&mut self, t: u64, access_unit: &[u8], format: &str) -> Result<()> {
        if self.encoding != ImageEncoding::VideoProtobuf {
            return Err(Error::InvalidParameter("compressed_video on an image writer".into()));
        }
        let m = foxglove::messages::CompressedVideo {
            timestamp: Some(foxglove_time(t)),
            frame_id: "camera".into(),
            data: access_unit.to_vec().into(),
            format: format.into(),
        };
        let mut buf = Vec::new();
        m.encode(&mut buf).expect("encoding into a Vec cannot fail");
        self.put(self.image_channel, t, &buf)
    }

    /// A raw 8-bit grey image (`mono8`) at log time `t`. Only for the raw encodings.
    pub fn raw_mono8(&mut self, t: u64, width: usize, height: usize, pixels: &[u8]) -> Result<()> {
        let data = match self.encoding {
            ImageEncoding::RawProtobuf => {
                let m = foxglove::messages::RawImage {
                    timestamp: Some(foxglove_time(t)),
                    frame_id: "camera".into(),
                    width: width as u32,
                    height: height as u32,
                    encoding: "mono8".into(),
                    step: width as u32,
                    data: pixels.to_vec().into(),
                };
                let mut buf = Vec::new();
                m.encode(&mut buf).expect("encoding into a Vec cannot fail");
                buf
            }
            ImageEncoding::RawJson => serde_json::to_vec(&JsonRawImage {
                timestamp: Some(Time::from_nanos(t)),
                frame_id: Cow::Borrowed("camera"),
                width,
                height,
                encoding: Cow::Borrowed("mono8"),
                step: width,
                data: base64::engine::general_purpose::STANDARD.encode(pixels),
            })
            .expect("serialises"),
            _ => return Err(Error::InvalidParameter("raw_mono8 on a compressed-image writer".into())),
        };
        self.put(self.image_channel, t, &data)
    }

    /// The scene-attribute vector of the image at log time `t` (its `timestamp` is `t` too).
    pub fn attributes(&mut self, t: u64, probabilities: &[f64]) -> Result<()> {
        self.attributes_stamped(t, t, probabilities)
    }

    /// An attribute vector logged at `log_time` whose `timestamp` field is `stamp` (the header
    /// time of its image, when the classifier logged it later).
    pub fn attributes_stamped(&mut self, log_time: u64, stamp: u64, probabilities: &[f64]) -> Result<()> {
        let ch = self
            .attr_channel
            .ok_or_else(|| Error::InvalidParameter("writer was created without an attribute channel".into()))?;
        let msg =
            SceneAttributes { timestamp: Some(Time::from_nanos(stamp)), probabilities: Cow::Borrowed(probabilities) };
        let data = serde_json::to_vec(&msg).expect("serialises");
        self.put(ch, log_time, &data)
    }

    /// Write the summary and footer: the recording is complete (and readable) once this returns.
    pub fn finish(mut self) -> Result<()> {
        let path = self.path.clone();
        self.w.finish().map_err(|source| Error::McapWrite { path, source })?;
        Ok(())
    }
}

/// Write an attribute recording (`semseq attributes`): one `semseq.SceneAttributes` channel on
/// `topic` with `labels` (when not empty) and `metadata` as channel metadata, and one message per
/// row `(log time, timestamp, values)`. Written next to `out` and renamed into place when
/// complete; an existing `out` is replaced only with `force`, and only if semseq wrote it
/// ([`crate::output::commit`]).
pub fn write_attribute_recording(
    out: &Path,
    topic: &str,
    labels: &[String],
    metadata: &BTreeMap<String, String>,
    rows: &[(u64, u64, &[f64])],
    force: bool,
) -> Result<()> {
    let target =
        super::commit::Target::prepare_file(out, crate::setting::Setting::OutFile, "attributes", force, Vec::new())?;
    write_attribute_file(target.staging(), topic, labels, metadata, rows)?;
    target.commit(&[])
}

/// The attribute recording of [`write_attribute_recording`], written at `path` as it is.
pub fn write_attribute_file(
    path: &Path,
    topic: &str,
    labels: &[String],
    metadata: &BTreeMap<String, String>,
    rows: &[(u64, u64, &[f64])],
) -> Result<()> {
    let e = |source| Error::McapWrite { path: path.to_path_buf(), source };
    let mut w = recording_writer(path)?;
    let (name, text) = schemas::SCENE_ATTRIBUTES;
    let sid = w.add_schema(name, "jsonschema", text.as_bytes()).map_err(e)?;
    let mut meta = metadata.clone();
    if !labels.is_empty() {
        meta.insert(format::LABELS_METADATA.to_string(), serde_json::to_string(labels).expect("strings serialise"));
    }
    let ch = w.add_channel(sid, topic, "json", &meta).map_err(e)?;
    for (seq, &(log_time, stamp, values)) in rows.iter().enumerate() {
        let msg = SceneAttributes { timestamp: Some(Time::from_nanos(stamp)), probabilities: Cow::Borrowed(values) };
        let data = serde_json::to_vec(&msg).expect("serialises");
        let h =
            mcap::records::MessageHeader { channel_id: ch, sequence: seq as u32 + 1, log_time, publish_time: log_time };
        w.write_to_known_channel(&h, &data).map_err(e)?;
    }
    w.finish().map_err(e)?;
    drop(w);
    Ok(())
}

/// Write a descriptor recording: one `semseq.Descriptor` protobuf message per frame `(log time,
/// header stamp, values)` on `topic`, with `metadata` on the channel.
pub fn write_descriptor_file(
    path: &Path,
    topic: &str,
    metadata: &BTreeMap<String, String>,
    rows: &[(u64, u64, &[f32])],
) -> Result<()> {
    use prost::Message;
    let e = |source| Error::McapWrite { path: path.to_path_buf(), source };
    let mut w = recording_writer(path)?;
    let sid = w.add_schema(format::DESCRIPTOR_SCHEMA, "protobuf", &schemas::descriptor_descriptor()).map_err(e)?;
    let ch = w.add_channel(sid, topic, "protobuf", metadata).map_err(e)?;
    for (seq, &(log_time, stamp, values)) in rows.iter().enumerate() {
        let msg = format::DescriptorProto {
            timestamp: Some(prost_types::Timestamp {
                seconds: (stamp / 1_000_000_000) as i64,
                nanos: (stamp % 1_000_000_000) as i32,
            }),
            values: values.to_vec(),
        };
        let h =
            mcap::records::MessageHeader { channel_id: ch, sequence: seq as u32 + 1, log_time, publish_time: log_time };
        w.write_to_known_channel(&h, &msg.encode_to_vec()).map_err(e)?;
    }
    w.finish().map_err(e)?;
    drop(w);
    Ok(())
}
