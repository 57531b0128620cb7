//! MCAP output: the derived channels, as sidecars (default) or added to full copies of the
//! inputs (`--embed`).
//!
//! Writing is deterministic: a fixed `library` string, channels registered in a fixed order,
//! one compression thread, fixed chunk size, messages written from one thread in order, no
//! wall-clock time, host name or absolute path.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::Encode;
use serde::Serialize;

use super::schemas;
use crate::error::{Error, Result};
use crate::input::Recording;
use crate::pipeline::{RunResult, SegmentationResult};
use crate::types::Matrix;

/// The header `library` string of every file semseq writes (fixed: no version drift in bytes).
pub const LIBRARY: &str = "semseq";
/// Name of the run metadata record.
pub const RUN_METADATA: &str = "semseq.run";

/// `{sec, nsec}` as in every derived message.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn from_nanos(t: u64) -> Self {
        Time { sec: t / 1_000_000_000, nsec: (t % 1_000_000_000) as u32 }
    }
}

#[derive(Serialize)]
struct PlaceMatchMsg {
    timestamp: Time,
    query_index: usize,
    reference_index: Option<usize>,
    reference_timestamp: Option<Time>,
    score: Option<f64>,
    accepted: bool,
}

#[derive(Serialize)]
struct DifferenceRowMsg<'a> {
    timestamp: Time,
    query_index: usize,
    values: &'a [f32],
}

#[derive(Serialize)]
struct SegmentLabelMsg {
    timestamp: Time,
    reference_index: usize,
    label: usize,
    segment_id: usize,
    segment_start: usize,
    segment_end: usize,
    posterior: f64,
}

#[derive(Serialize)]
struct SegmentBoundaryMsg {
    timestamp: Time,
    segment_id: usize,
    label: usize,
    previous_label: Option<usize>,
    segment_start: usize,
    segment_end: usize,
    end_timestamp: Time,
}

/// A deterministic MCAP writer that knows semseq's channels.
struct Out {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    sequence: BTreeMap<u16, u32>,
}

impl Out {
    fn create(path: &Path) -> Result<Self> {
        let file = File::create(path).map_err(|source| Error::Write { path: path.to_path_buf(), source })?;
        let w = mcap::WriteOptions::new()
            .library(LIBRARY)
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(0)
            .compression_threads(1)
            .chunk_size(Some(4 << 20))
            .create(BufWriter::new(file))
            .map_err(|source| Error::McapWrite { path: path.to_path_buf(), source })?;
        Ok(Out { path: path.to_path_buf(), w, sequence: BTreeMap::new() })
    }

    fn err(&self) -> impl Fn(mcap::McapError) -> Error + '_ {
        |source| Error::McapWrite { path: self.path.clone(), source }
    }

    fn json_channel(&mut self, topic: &str, schema: (&str, &str)) -> Result<u16> {
        let path = self.path.clone();
        let e = |source| Error::McapWrite { path: path.clone(), source };
        let sid = self.w.add_schema(schema.0, "jsonschema", schema.1.as_bytes()).map_err(e)?;
        self.w.add_channel(sid, topic, "json", &BTreeMap::new()).map_err(e)
    }

    fn raw_image_channel(&mut self, topic: &str) -> Result<u16> {
        let schema = foxglove::messages::RawImage::get_schema().expect("foxglove types carry their schema");
        let path = self.path.clone();
        let e = |source| Error::McapWrite { path: path.clone(), source };
        let sid = self.w.add_schema(&schema.name, &schema.encoding, &schema.data).map_err(e)?;
        self.w.add_channel(sid, topic, "protobuf", &BTreeMap::new()).map_err(e)
    }

    fn write(&mut self, channel: u16, t: u64, data: &[u8]) -> Result<()> {
        let seq = self.sequence.entry(channel).or_insert(0);
        *seq += 1;
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: *seq, log_time: t, publish_time: t };
        let path = self.path.clone();
        self.w.write_to_known_channel(&header, data).map_err(|source| Error::McapWrite { path, source })
    }

    fn json<T: Serialize>(&mut self, channel: u16, t: u64, msg: &T) -> Result<()> {
        let bytes = serde_json::to_vec(msg).expect("derived messages always serialise");
        self.write(channel, t, &bytes)
    }

    fn metadata(&mut self, meta: &BTreeMap<String, String>) -> Result<()> {
        let md = mcap::records::Metadata { name: RUN_METADATA.into(), metadata: meta.clone() };
        self.w.write_metadata(&md).map_err(self.err())
    }

    /// Copy a whole recording: schemas and channels with their ids (all of them, also those
    /// without messages), every message, metadata and attachments.
    fn copy_from(&mut self, src: &Path) -> Result<()> {
        let rec = Recording::open(src)?;
        let bytes = rec.bytes();
        let rerr = |source| Error::Mcap { path: src.to_path_buf(), source };
        let summary = rec.summary();
        let path = self.path.clone();
        let e = |source| Error::McapWrite { path: path.clone(), source };
        if let Some(s) = summary {
            let schemas: BTreeMap<_, _> = s.schemas.iter().collect();
            for (id, sc) in schemas {
                self.w.add_schema_with_id(*id, &sc.name, &sc.encoding, &sc.data).map_err(e)?;
            }
            let channels: BTreeMap<_, _> = s.channels.iter().collect();
            for (id, ch) in channels {
                let sid = ch.schema.as_ref().map_or(0, |s| s.id);
                self.w.add_channel_with_id(*id, sid, &ch.topic, &ch.message_encoding, &ch.metadata).map_err(e)?;
            }
        }
        let mut failed = None;
        rec.for_each_message(|msg| {
            if failed.is_none() {
                failed = self.w.write(&msg).err();
            }
        })?;
        if let Some(source) = failed {
            return Err(e(source));
        }
        if let Some(s) = summary {
            for mi in &s.metadata_indexes {
                let md = mcap::read::metadata(bytes, mi).map_err(rerr)?;
                self.w.write_metadata(&md).map_err(e)?;
            }
            for ai in &s.attachment_indexes {
                let a = mcap::read::attachment(bytes, ai).map_err(rerr)?;
                self.w.attach(&a).map_err(e)?;
            }
        }
        Ok(())
    }

    /// A new output: a copy of `embed_from` when embedding, then the run metadata.
    fn start(path: &Path, embed_from: Option<&Path>, meta: &BTreeMap<String, String>) -> Result<Self> {
        let mut out = Out::create(path)?;
        if let Some(src) = embed_from {
            out.copy_from(src)?;
        }
        out.metadata(meta)?;
        Ok(out)
    }

    fn finish(mut self) -> Result<()> {
        self.w.finish().map_err(self.err())?;
        Ok(())
    }
}

/// A matrix as a `foxglove.RawImage` 32FC1: width = n reference, height = m query (row = query).
pub fn matrix_image(m: &Matrix, t: u64) -> Vec<u8> {
    let mut data = Vec::with_capacity(m.data.len() * 4);
    for v in &m.data {
        data.extend_from_slice(&v.to_le_bytes());
    }
    let msg = foxglove::messages::RawImage {
        timestamp: Some(foxglove::messages::Timestamp::new((t / 1_000_000_000) as u32, (t % 1_000_000_000) as u32)),
        frame_id: "semseq".into(),
        width: m.n_ref as u32,
        height: m.n_query as u32,
        encoding: "32FC1".into(),
        step: (m.n_ref * 4) as u32,
        data: data.into(),
    };
    let mut buf = Vec::new();
    msg.encode(&mut buf).expect("encoding into a Vec cannot fail");
    buf
}

/// The query-side output: matches, difference rows and matrices, at the query log times.
pub fn write_query(
    path: &Path,
    embed_from: Option<&Path>,
    query_times: &[u64],
    reference_times: &[u64],
    run: &RunResult,
    meta: &BTreeMap<String, String>,
) -> Result<()> {
    let mut out = Out::start(path, embed_from, meta)?;
    let mut match_ch = Vec::new();
    for r in &run.methods {
        match_ch.push(out.json_channel(&format!("/semseq/{}/match", r.method.name()), schemas::PLACE_MATCH)?);
    }
    let diff_row = out.json_channel("/semseq/difference_row", schemas::DIFFERENCE_ROW)?;
    let mut enh_row = Vec::new();
    for r in &run.methods {
        enh_row.push(out.json_channel(&format!("/semseq/{}/enhanced_row", r.method.name()), schemas::DIFFERENCE_ROW)?);
    }
    let diff_mat = out.raw_image_channel("/semseq/difference_matrix")?;
    let mut enh_mat = Vec::new();
    for r in &run.methods {
        enh_mat.push(out.raw_image_channel(&format!("/semseq/{}/enhanced_matrix", r.method.name()))?);
    }
    let t0 = query_times.first().copied().unwrap_or(0);
    out.write(diff_mat, t0, &matrix_image(&run.difference, t0))?;
    for (ch, r) in enh_mat.iter().zip(&run.methods) {
        out.write(*ch, t0, &matrix_image(&r.enhanced, t0))?;
    }
    for (q, &t) in query_times.iter().enumerate() {
        let timestamp = Time::from_nanos(t);
        for (ch, r) in match_ch.iter().zip(&run.methods) {
            let m = &r.matches[q];
            out.json(
                *ch,
                t,
                &PlaceMatchMsg {
                    timestamp,
                    query_index: q,
                    reference_index: m.reference_index,
                    reference_timestamp: m
                        .reference_index
                        .and_then(|i| reference_times.get(i))
                        .map(|&t| Time::from_nanos(t)),
                    score: m.score,
                    accepted: m.accepted,
                },
            )?;
        }
        out.json(diff_row, t, &DifferenceRowMsg { timestamp, query_index: q, values: run.difference.column(q) })?;
        for (ch, r) in enh_row.iter().zip(&run.methods) {
            out.json(*ch, t, &DifferenceRowMsg { timestamp, query_index: q, values: r.enhanced.column(q) })?;
        }
    }
    out.finish()
}

/// The reference-side output: segment labels and boundaries, at the reference log times.
pub fn write_reference(
    path: &Path,
    embed_from: Option<&Path>,
    reference_times: &[u64],
    segmentation: Option<&SegmentationResult>,
    meta: &BTreeMap<String, String>,
) -> Result<()> {
    let mut out = Out::start(path, embed_from, meta)?;
    if let Some(seg) = segmentation {
        let label_ch = out.json_channel("/semseq/segment", schemas::SEGMENT_LABEL)?;
        let bound_ch = out.json_channel("/semseq/segment_boundary", schemas::SEGMENT_BOUNDARY)?;
        for (k, s) in seg.segments.iter().enumerate() {
            let t = reference_times[s.start];
            out.json(
                bound_ch,
                t,
                &SegmentBoundaryMsg {
                    timestamp: Time::from_nanos(t),
                    segment_id: s.id,
                    label: s.label,
                    previous_label: k.checked_sub(1).map(|p| seg.segments[p].label),
                    segment_start: s.start,
                    segment_end: s.end,
                    end_timestamp: Time::from_nanos(reference_times[s.end]),
                },
            )?;
            for (i, &t) in reference_times.iter().enumerate().take(s.end + 1).skip(s.start) {
                out.json(
                    label_ch,
                    t,
                    &SegmentLabelMsg {
                        timestamp: Time::from_nanos(t),
                        reference_index: i,
                        label: s.label,
                        segment_id: s.id,
                        segment_start: s.start,
                        segment_end: s.end,
                        posterior: seg.posterior[i],
                    },
                )?;
            }
        }
    }
    out.finish()
}
