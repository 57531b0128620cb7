//! MCAP output: the derived channels, as sidecars (default) or added to full copies of the
//! inputs (`--embed`).
//!
//! Writing is deterministic: a fixed `library` string, channels registered in a fixed order,
//! fixed compression settings (`--compression`; zstd is level 1 with a fixed two workers: its
//! multi-threaded output depends on its job size, not on thread timing, and equals the
//! one-worker output), a fixed chunk size, messages written from one thread in order, no
//! wall-clock time, host name or absolute path.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::Encode;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::format::{self, schemas, PlaceCandidate, PlaceCandidates, PlaceMatch, SegmentBoundary, SegmentLabel, Time};
use crate::output::rows::RowShape;
use crate::pipeline::{PipelineResult, SegmentationResult};
use crate::types::{Candidate, Matrix};

/// How the chunks of an output file are compressed (`--compression`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    /// zstd level 1 with two workers: the matrix rows (32-bit floats, nearly all of a query
    /// sidecar) shrink by about 15%, the JSON messages by 5-10x.
    Zstd,
    /// lz4 (one thread): JSON shrinks less, the rows by about 10%.
    Lz4,
    /// No compression: the fastest write.
    None,
}

impl ChunkCompression {
    /// `--compression auto`: none for sidecars, whose bulk is float rows that zstd shrinks by
    /// only ~15% for about a sixth of a run's CPU time (docs/outputs.md, Compression); zstd with `--embed`,
    /// whose copies of the inputs (images) may compress well.
    pub fn auto(embed: bool) -> Self {
        if embed {
            ChunkCompression::Zstd
        } else {
            ChunkCompression::None
        }
    }

    /// Its name on the command line (`zstd`, `lz4`, `none`).
    pub fn name(self) -> &'static str {
        match self {
            ChunkCompression::Zstd => "zstd",
            ChunkCompression::Lz4 => "lz4",
            ChunkCompression::None => "none",
        }
    }

    /// From its name.
    pub fn parse(s: &str) -> Option<ChunkCompression> {
        [ChunkCompression::Zstd, ChunkCompression::Lz4, ChunkCompression::None].into_iter().find(|c| c.name() == s)
    }

    fn mcap(self) -> Option<mcap::Compression> {
        match self {
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
            ChunkCompression::None => None,
        }
    }
}

/// A deterministic MCAP writer that knows semseq's channels.
struct Out {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    sequence: BTreeMap<u16, u32>,
}

impl Out {
    fn create(path: &Path, compression: ChunkCompression) -> Result<Self> {
        let file = File::create(path).map_err(|source| Error::Write { path: path.to_path_buf(), source })?;
        let w = mcap::WriteOptions::new()
            .library(format::LIBRARY)
            .compression(compression.mcap())
            .compression_level(1)
            .compression_threads(2)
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
        self.protobuf_channel(topic, &schema.name, &schema.data)
    }

    fn compressed_image_channel(&mut self, topic: &str) -> Result<u16> {
        let schema = foxglove::messages::CompressedImage::get_schema().expect("foxglove types carry their schema");
        self.protobuf_channel(topic, &schema.name, &schema.data)
    }

    fn protobuf_channel(&mut self, topic: &str, name: &str, descriptor: &[u8]) -> Result<u16> {
        let path = self.path.clone();
        let e = |source| Error::McapWrite { path: path.clone(), source };
        let sid = self.w.add_schema(name, "protobuf", descriptor).map_err(e)?;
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
        let md = mcap::records::Metadata { name: format::RUN_METADATA.into(), metadata: meta.clone() };
        self.w.write_metadata(&md).map_err(self.err())
    }

    /// Copy a whole recording: schemas and channels with their ids (all of them, also those
    /// without messages), every message, metadata and attachments.
    fn copy_from(&mut self, src: &Path) -> Result<()> {
        use crate::input::recording::Part;
        let path = self.path.clone();
        let e = |source| Error::McapWrite { path: path.clone(), source };
        crate::input::recording::for_each_part(src, |part| match part {
            Part::Schema(sc) => self.w.add_schema_with_id(sc.id, &sc.name, &sc.encoding, &sc.data).map(drop).map_err(e),
            Part::Channel(ch) => {
                let sid = ch.schema.as_ref().map_or(0, |s| s.id);
                self.w
                    .add_channel_with_id(ch.id, sid, &ch.topic, &ch.message_encoding, &ch.metadata)
                    .map(drop)
                    .map_err(e)
            }
            Part::Message(msg) => self.w.write(&msg).map_err(e),
            Part::Metadata(md) => self.w.write_metadata(&md).map_err(e),
            Part::Attachment(a) => self.w.attach(&a).map_err(e),
        })
    }

    /// A new output: a copy of `embed_from` when embedding, then the run metadata.
    fn start(
        path: &Path,
        embed_from: Option<&Path>,
        compression: ChunkCompression,
        meta: &BTreeMap<String, String>,
    ) -> Result<Self> {
        let mut out = Out::create(path, compression)?;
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
///
/// Encoded in one buffer of the final size: the fields without `data` and `frame_id` as
/// foxglove encodes them, then `data` (tag 6) written straight from the matrix, then `frame_id`
/// (tag 7) — the tag order prost writes, so the bytes equal `RawImage::encode` (tested) without
/// a second copy of the matrix in memory.
pub fn matrix_image(m: &Matrix, t: u64) -> Vec<u8> {
    let bytes = m.data.len() * 4;
    let mut head = foxglove::messages::RawImage {
        timestamp: Some(foxglove::messages::Timestamp::new((t / 1_000_000_000) as u32, (t % 1_000_000_000) as u32)),
        frame_id: String::new(),
        width: m.n_ref as u32,
        height: m.n_query as u32,
        encoding: "32FC1".into(),
        step: (m.n_ref * 4) as u32,
        data: Vec::new().into(),
    };
    let mut buf = Vec::with_capacity(head.encoded_len().unwrap_or(64) + bytes + 32);
    head.encode(&mut buf).expect("encoding into a Vec cannot fail");
    if bytes > 0 {
        buf.push((6 << 3) | 2);
        varint(&mut buf, bytes as u64);
        floats_le(&mut buf, &m.data);
    }
    head = foxglove::messages::RawImage { frame_id: "semseq".into(), ..Default::default() };
    head.encode(&mut buf).expect("encoding into a Vec cannot fail");
    buf
}

/// A protobuf varint.
fn varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push((v as u8) | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

/// Floats as little-endian bytes (a plain copy on little-endian machines).
fn floats_le(buf: &mut Vec<u8>, values: &[f32]) {
    #[cfg(target_endian = "little")]
    {
        // SAFETY: any f32 is 4 plain bytes, and u8 has no alignment requirement.
        let bytes = unsafe { std::slice::from_raw_parts(values.as_ptr() as *const u8, values.len() * 4) };
        buf.extend_from_slice(bytes);
    }
    #[cfg(not(target_endian = "little"))]
    for v in values {
        buf.extend_from_slice(&v.to_le_bytes());
    }
}

/// One `semseq.DifferenceRow` (see [`schemas::difference_row_descriptor`]) encoded by hand in one buffer
/// of the final size, in the field order and with the proto3 defaults left out as prost writes
/// them, so the bytes equal `DifferenceRowProto::encode_to_vec` (tested): `timestamp` (tag 1,
/// a `google.protobuf.Timestamp` with `seconds` tag 1 and `nanos` tag 2), `query_index`
/// (tag 2), `values` (tag 3, packed floats).
pub fn difference_row_message(t: u64, q: usize, values: &[f32]) -> Vec<u8> {
    let (sec, nsec) = (t / 1_000_000_000, t % 1_000_000_000);
    let mut ts = Vec::with_capacity(12);
    if sec != 0 {
        ts.push(1 << 3);
        varint(&mut ts, sec);
    }
    if nsec != 0 {
        ts.push(2 << 3);
        varint(&mut ts, nsec);
    }
    let mut buf = Vec::with_capacity(ts.len() + values.len() * 4 + 24);
    buf.push((1 << 3) | 2);
    varint(&mut buf, ts.len() as u64);
    buf.extend_from_slice(&ts);
    if q != 0 {
        buf.push(2 << 3);
        varint(&mut buf, q as u64);
    }
    if !values.is_empty() {
        buf.push((3 << 3) | 2);
        varint(&mut buf, values.len() as u64 * 4);
        floats_le(&mut buf, values);
    }
    buf
}

/// The messages of one query frame, serialised, in the order they are written: the match
/// of each method, the candidates of each method (when kept), the difference row, the enhanced
/// row of each method and, with `--matched-images`, the query's thumbnail and the matched
/// reference frame's of each method.
pub struct QueryMessages {
    /// The query frame's MCAP log time, the log time of every message.
    pub log_time: u64,
    /// The `semseq.Match` of each method, in the order of the methods.
    pub matches: Vec<Vec<u8>>,
    /// The `semseq.PlaceCandidates` of each method, in the order of `matches` (empty when no
    /// candidates are kept, `search.candidates` = 0).
    pub candidates: Vec<Vec<u8>>,
    /// The frame's row of the difference matrix D (`None` with `--difference-rows none`).
    pub difference_row: Option<Vec<u8>>,
    /// The frame's row of each method's enhanced matrix (paper Eq. 11 for `semantic`), in the
    /// order of `matches` (none with `--difference-rows none`).
    pub enhanced_rows: Vec<Vec<u8>>,
    /// With `--matched-images`: the query frame's `foxglove.CompressedImage`.
    pub query_image: Option<Vec<u8>>,
    /// With `--matched-images`: per method (in the order of `matches`) the matched reference
    /// frame's `foxglove.CompressedImage`, `None` where the match is undefined (no message).
    pub matched_images: Vec<Option<Vec<u8>>>,
}

/// The thumbnails of one query frame ([`crate::output::thumbnail`]): its own JPEG and, per
/// method, the JPEG of the reference frame it matched (accepted or not; `None` where the match
/// is undefined).
#[derive(Debug, Clone, Copy)]
pub struct QueryImages<'a> {
    /// The query frame's thumbnail.
    pub query: &'a [u8],
    /// Per method, the matched reference frame's thumbnail.
    pub matched: &'a [Option<&'a [u8]>],
}

/// `frame_id` of the query thumbnails (`/semseq/query_image`). Not a coordinate frame: semseq has
/// no poses; it names the traversal the image comes from.
pub const QUERY_FRAME_ID: &str = "query";
/// `frame_id` of the matched reference thumbnails (`/semseq/<method>/matched_image`).
pub const REFERENCE_FRAME_ID: &str = "reference";

/// Serialise the messages of query `q` (log time `t`): its matches (one per method), its
/// candidates (one list per method, or none when `candidates` is `None`), its difference row and
/// its enhanced rows (one per method, in the order of `matches`), as written (full or pooled,
/// [`crate::output::rows`]; none when `difference_row` is `None`).
#[allow(clippy::too_many_arguments)]
pub fn query_messages(
    q: usize,
    t: u64,
    reference_times: &[u64],
    matches: &[&crate::types::Match],
    candidates: Option<&[&[Candidate]]>,
    difference_row: Option<&[f32]>,
    enhanced_rows: &[&[f32]],
    images: Option<QueryImages>,
) -> QueryMessages {
    let timestamp = Time::from_nanos(t);
    fn json<T: Serialize>(msg: &T) -> Vec<u8> {
        serde_json::to_vec(msg).expect("derived messages always serialise")
    }
    QueryMessages {
        log_time: t,
        matches: matches
            .iter()
            .map(|m| {
                json(&PlaceMatch {
                    timestamp,
                    query_index: q,
                    reference_index: m.reference_index,
                    reference_timestamp: m
                        .reference_index
                        .and_then(|i| reference_times.get(i))
                        .map(|&t| Time::from_nanos(t)),
                    score: m.score,
                    accepted: m.accepted,
                })
            })
            .collect(),
        candidates: candidates
            .unwrap_or_default()
            .iter()
            .map(|list| {
                json(&PlaceCandidates {
                    timestamp,
                    query_index: q,
                    candidates: list
                        .iter()
                        .map(|c| PlaceCandidate {
                            reference_index: c.reference_index,
                            reference_timestamp: reference_times.get(c.reference_index).map(|&t| Time::from_nanos(t)),
                            score: Some(c.score).filter(|s| s.is_finite()),
                        })
                        .collect(),
                })
            })
            .collect(),
        difference_row: difference_row.map(|row| difference_row_message(t, q, row)),
        enhanced_rows: match difference_row {
            Some(_) => enhanced_rows.iter().map(|row| difference_row_message(t, q, row)).collect(),
            None => Vec::new(),
        },
        query_image: images.map(|i| crate::output::thumbnail::compressed_image_message(t, QUERY_FRAME_ID, i.query)),
        matched_images: images.map_or(Vec::new(), |i| {
            i.matched
                .iter()
                .map(|m| m.map(|jpeg| crate::output::thumbnail::compressed_image_message(t, REFERENCE_FRAME_ID, jpeg)))
                .collect()
        }),
    }
}

/// The query-side sidecar, written in order: channels, then (unless streaming) the matrices,
/// then the messages of every query frame.
pub struct QueryWriter {
    out: Out,
    match_ch: Vec<u16>,
    cand_ch: Vec<u16>,
    diff_row: Option<u16>,
    enh_row: Vec<u16>,
    diff_mat: Option<u16>,
    enh_mat: Vec<u16>,
    query_img: Option<u16>,
    matched_img: Vec<u16>,
}

impl QueryWriter {
    /// Registers the channels of `methods`; the candidate channels only `with_candidates`, the
    /// row channels only `with_rows`, the matrix channels only `with_matrices`, the thumbnail channels (`/semseq/query_image`,
    /// `/semseq/<method>/matched_image`) only `with_images`, after all the others (so that a run
    /// without them writes what it always did).
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        path: &Path,
        embed_from: Option<&Path>,
        methods: &[crate::types::Method],
        with_candidates: bool,
        with_rows: bool,
        with_matrices: bool,
        with_images: bool,
        compression: ChunkCompression,
        meta: &BTreeMap<String, String>,
    ) -> Result<Self> {
        let mut out = Out::start(path, embed_from, compression, meta)?;
        let mut match_ch = Vec::new();
        for m in methods {
            match_ch.push(out.json_channel(&format::match_topic(m.name()), schemas::PLACE_MATCH)?);
        }
        let mut cand_ch = Vec::new();
        if with_candidates {
            for m in methods {
                cand_ch.push(out.json_channel(&format::candidates_topic(m.name()), schemas::PLACE_CANDIDATES)?);
            }
        }
        let row_schema = schemas::difference_row_descriptor();
        let (mut diff_row, mut enh_row) = (None, Vec::new());
        if with_rows {
            diff_row =
                Some(out.protobuf_channel(format::DIFFERENCE_ROW_TOPIC, format::DIFFERENCE_ROW_SCHEMA, &row_schema)?);
            for m in methods {
                let topic = format::enhanced_row_topic(m.name());
                enh_row.push(out.protobuf_channel(&topic, format::DIFFERENCE_ROW_SCHEMA, &row_schema)?);
            }
        }
        let (mut diff_mat, mut enh_mat) = (None, Vec::new());
        if with_matrices {
            diff_mat = Some(out.raw_image_channel(format::DIFFERENCE_MATRIX_TOPIC)?);
            for m in methods {
                enh_mat.push(out.raw_image_channel(&format::enhanced_matrix_topic(m.name()))?);
            }
        }
        let (mut query_img, mut matched_img) = (None, Vec::new());
        if with_images {
            query_img = Some(out.compressed_image_channel(format::QUERY_IMAGE_TOPIC)?);
            for m in methods {
                matched_img.push(out.compressed_image_channel(&format::matched_image_topic(m.name()))?);
            }
        }
        Ok(QueryWriter { out, match_ch, cand_ch, diff_row, enh_row, diff_mat, enh_mat, query_img, matched_img })
    }

    /// The difference matrix and the enhanced matrix of every method, at log time `t0`.
    pub fn matrices(&mut self, t0: u64, difference: &Matrix, enhanced: &[&Matrix]) -> Result<()> {
        if let Some(ch) = self.diff_mat {
            self.out.write(ch, t0, &matrix_image(difference, t0))?;
        }
        for (ch, m) in self.enh_mat.clone().into_iter().zip(enhanced) {
            self.out.write(ch, t0, &matrix_image(m, t0))?;
        }
        Ok(())
    }

    /// The messages of one query frame.
    pub fn query(&mut self, msgs: &QueryMessages) -> Result<()> {
        let t = msgs.log_time;
        for (k, m) in msgs.matches.iter().enumerate() {
            self.out.write(self.match_ch[k], t, m)?;
        }
        for (k, m) in msgs.candidates.iter().enumerate() {
            self.out.write(self.cand_ch[k], t, m)?;
        }
        if let (Some(ch), Some(m)) = (self.diff_row, &msgs.difference_row) {
            self.out.write(ch, t, m)?;
        }
        for (k, m) in msgs.enhanced_rows.iter().enumerate() {
            self.out.write(self.enh_row[k], t, m)?;
        }
        if let (Some(ch), Some(m)) = (self.query_img, &msgs.query_image) {
            self.out.write(ch, t, m)?;
        }
        for (k, m) in msgs.matched_images.iter().enumerate() {
            if let (Some(&ch), Some(m)) = (self.matched_img.get(k), m) {
                self.out.write(ch, t, m)?;
            }
        }
        Ok(())
    }

    /// Write the summary and footer: the sidecar is complete once this returns.
    pub fn finish(self) -> Result<()> {
        self.out.finish()
    }
}

/// The thumbnails a query sidecar's image channels are written from (`--matched-images`): both
/// traversals' JPEGs, made beforehand for every frame a message will show.
pub struct ImageSource<'a> {
    /// The query frames' thumbnails.
    pub query: &'a crate::output::thumbnail::Thumbnails,
    /// The reference frames' thumbnails (those the matches name).
    pub reference: &'a crate::output::thumbnail::Thumbnails,
}

impl ImageSource<'_> {
    /// Query `q`'s thumbnail and, per match, the matched reference frame's.
    ///
    /// Panics when the query's was not made: the caller ensures every frame of the queries it
    /// writes, and every reference frame they match. A match whose reference index lies past the
    /// reference's last frame (OpenSeqSLAM's `start + ds/2` can) has no thumbnail: no message.
    pub fn of(&self, q: usize, matches: &[&crate::types::Match]) -> (&[u8], Vec<Option<&[u8]>>) {
        let query = self.query.get(q).expect("query thumbnails are made before they are written");
        let matched = matches.iter().map(|m| m.reference_index.and_then(|r| self.reference.get(r))).collect();
        (query, matched)
    }
}

/// What [`write_query`] writes besides the rows and matches.
#[derive(Clone, Copy)]
pub struct QueryOptions<'a> {
    /// The whole matrices as `32FC1` images too (`--matrix-images`).
    pub matrix_images: bool,
    /// The query and matched reference thumbnails (`--matched-images`).
    pub images: Option<&'a ImageSource<'a>>,
    /// How the sidecar's chunks are compressed (`--compression`).
    pub compression: ChunkCompression,
    /// The candidate channels (`search.candidates` > 0).
    pub candidates: bool,
    /// The rows as written (`--difference-rows`, [`RowShape::new`] for the reference length).
    pub rows: RowShape,
}

/// Queries serialised per parallel batch while the previous batch is compressed and written.
pub const BATCH: usize = 128;

/// The query-side output: matches and difference rows at the query log times, and with
/// `matrix_images` the whole matrices as images (at the first query's log time, before the rows).
pub fn write_query(
    path: &Path,
    embed_from: Option<&Path>,
    query_times: &[u64],
    reference_times: &[u64],
    run: &PipelineResult,
    opts: QueryOptions,
    meta: &BTreeMap<String, String>,
) -> Result<()> {
    use rayon::prelude::*;
    let methods: Vec<_> = run.methods.iter().map(|r| r.method).collect();
    let mut w = QueryWriter::start(
        path,
        embed_from,
        &methods,
        opts.candidates,
        opts.rows.written(),
        opts.matrix_images,
        opts.images.is_some(),
        opts.compression,
        meta,
    )?;
    let t0 = query_times.first().copied().unwrap_or(0);
    let enhanced: Vec<&Matrix> = run.methods.iter().map(|r| &r.enhanced).collect();
    w.matrices(t0, &run.difference, &enhanced)?;
    let serialise = |q: usize| {
        let matches: Vec<_> = run.methods.iter().map(|r| &r.matches[q]).collect();
        let candidates: Vec<&[Candidate]> = run.methods.iter().map(|r| r.candidates[q].as_slice()).collect();
        let candidates = opts.candidates.then_some(candidates.as_slice());
        let difference = opts.rows.apply(run.difference.column(q));
        let rows: Vec<_> = run.methods.iter().map(|r| opts.rows.apply(r.enhanced.column(q))).collect();
        let rows: Vec<&[f32]> = rows.iter().map(|r| r.as_ref()).collect();
        let thumbs = opts.images.map(|i| i.of(q, &matches));
        let images = thumbs.as_ref().map(|(query, matched)| QueryImages { query, matched });
        query_messages(
            q,
            query_times[q],
            reference_times,
            &matches,
            candidates,
            opts.rows.written().then_some(difference.as_ref()),
            &rows,
            images,
        )
    };
    w.write_batches(query_times.len(), |range| Ok(range.into_par_iter().map(serialise).collect()))?;
    w.finish()
}

impl QueryWriter {
    /// The messages of queries `0..count`, made a batch of [`BATCH`] queries at a time by
    /// `batch` (called in order on a producer thread, which may serialise in parallel) while
    /// this thread writes and compresses the batch before. The bytes and their order are those
    /// of a sequential write, whatever the thread count.
    pub fn write_batches(
        &mut self,
        count: usize,
        mut batch: impl FnMut(std::ops::Range<usize>) -> Result<Vec<QueryMessages>> + Send,
    ) -> Result<()> {
        std::thread::scope(|scope| {
            let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Vec<QueryMessages>>>(1);
            scope.spawn(move || {
                for start in (0..count).step_by(BATCH) {
                    let made = batch(start..(start + BATCH).min(count));
                    let failed = made.is_err();
                    if tx.send(made).is_err() || failed {
                        return; // the writer failed and stopped listening, or the batch failed
                    }
                }
            });
            for made in rx {
                for msgs in &made? {
                    self.query(msgs)?;
                }
            }
            Ok::<(), Error>(())
        })
    }
}

/// What [`write_query_streamed`] writes besides the rows.
#[derive(Clone, Copy)]
pub struct StreamedQuery<'a> {
    /// The input recording to copy in (`--embed`), if any.
    pub embed_from: Option<&'a Path>,
    /// How the chunks are compressed.
    pub compression: ChunkCompression,
    /// The run metadata.
    pub meta: &'a BTreeMap<String, String>,
    /// The matches and candidates (after the shift) and each method's shift.
    pub result: &'a PipelineResult,
    /// Every reference frame's log time.
    pub reference_times: &'a [u64],
    /// Every query frame's log time.
    pub query_times: &'a [u64],
    /// The candidate channels (`search.candidates` > 0).
    pub candidates: bool,
    /// The rows as written.
    pub rows: RowShape,
    /// The thumbnails of `--matched-images`.
    pub images: Option<&'a ImageSource<'a>>,
}

/// The query sidecar of a streamed run or of merged shards, the bytes [`write_query`] writes for
/// the same run: matches and candidates from `q.result`, each query's rows from `records` (the
/// next `count` queries' rows as written, before the shift: the difference row, then one
/// z-score row per method; [`crate::output::spill`]), the z-scores shifted by each method's
/// shift ([`crate::enhance::shifted`]).
pub fn write_query_streamed(
    path: &Path,
    q: StreamedQuery,
    mut records: impl FnMut(usize) -> Result<Vec<Vec<Vec<f32>>>> + Send,
) -> Result<()> {
    use rayon::prelude::*;
    let result = q.result;
    let methods: Vec<_> = result.methods.iter().map(|r| r.method).collect();
    let mut w = QueryWriter::start(
        path,
        q.embed_from,
        &methods,
        q.candidates,
        q.rows.written(),
        false,
        q.images.is_some(),
        q.compression,
        q.meta,
    )?;
    w.write_batches(q.query_times.len(), |range| {
        let rows = if q.rows.written() { records(range.len())? } else { Vec::new() };
        if q.rows.written() && rows.len() != range.len() {
            return Err(Error::InvalidParameter(format!(
                "rows of {} queries for {} queries (a part of the run is cut off)",
                rows.len(),
                range.len()
            )));
        }
        let first = range.start;
        Ok(range
            .into_par_iter()
            .map(|k| {
                let i = k - first;
                let matches: Vec<_> = result.methods.iter().map(|r| &r.matches[k]).collect();
                let candidates: Vec<&[Candidate]> = result.methods.iter().map(|r| r.candidates[k].as_slice()).collect();
                let enhanced: Vec<Vec<f32>> = match rows.get(i) {
                    Some(rec) => rec[1..]
                        .iter()
                        .zip(&result.methods)
                        .map(|(z, r)| z.iter().map(|&v| crate::enhance::shifted(v, r.shift)).collect())
                        .collect(),
                    None => Vec::new(),
                };
                let enhanced: Vec<&[f32]> = enhanced.iter().map(Vec::as_slice).collect();
                let thumbs = q.images.map(|i| i.of(k, &matches));
                let images = thumbs.as_ref().map(|(query, matched)| QueryImages { query, matched });
                query_messages(
                    k,
                    q.query_times[k],
                    q.reference_times,
                    &matches,
                    q.candidates.then_some(candidates.as_slice()),
                    rows.get(i).map(|rec| rec[0].as_slice()),
                    &enhanced,
                    images,
                )
            })
            .collect())
    })?;
    w.finish()
}

/// The reference-side output: segment labels and boundaries, at the reference log times.
pub fn write_reference(
    path: &Path,
    embed_from: Option<&Path>,
    reference_times: &[u64],
    segmentation: Option<&SegmentationResult>,
    compression: ChunkCompression,
    meta: &BTreeMap<String, String>,
) -> Result<()> {
    let mut out = Out::start(path, embed_from, compression, meta)?;
    if let Some(seg) = segmentation {
        let label_ch = out.json_channel(format::SEGMENT_TOPIC, schemas::SEGMENT_LABEL)?;
        let bound_ch = out.json_channel(format::SEGMENT_BOUNDARY_TOPIC, schemas::SEGMENT_BOUNDARY)?;
        for (k, s) in seg.segments.iter().enumerate() {
            let t = reference_times[s.start];
            out.json(
                bound_ch,
                t,
                &SegmentBoundary {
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
                    &SegmentLabel {
                        timestamp: Time::from_nanos(t),
                        reference_index: i,
                        label: s.label,
                        segment_id: s.id,
                        segment_start: s.start,
                        segment_end: s.end,
                        posterior: Some(seg.posterior[i]),
                    },
                )?;
            }
        }
    }
    out.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_image_bytes_equal_foxglove_encoding() {
        for (n, m) in [(0, 0), (1, 1), (3, 2), (40, 50)] {
            let data: Vec<f32> = (0..n * m).map(|k| k as f32 * 0.37 - 3.0).collect();
            let mat = Matrix { n_ref: n, n_query: m, data };
            let t = 1_700_000_123_456_789_012;
            let mut bytes = Vec::new();
            for v in &mat.data {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
            let msg = foxglove::messages::RawImage {
                timestamp: Some(foxglove::messages::Timestamp::new(
                    (t / 1_000_000_000) as u32,
                    (t % 1_000_000_000) as u32,
                )),
                frame_id: "semseq".into(),
                width: n as u32,
                height: m as u32,
                encoding: "32FC1".into(),
                step: (n * 4) as u32,
                data: bytes.into(),
            };
            let mut want = Vec::new();
            msg.encode(&mut want).unwrap();
            assert_eq!(matrix_image(&mat, t), want, "{n} x {m}");
        }
    }

    #[test]
    fn difference_row_bytes_equal_prost_encoding_and_decode_back() {
        use prost::Message;
        let times = [0, 1, 999_999_999, 1_000_000_000, 1_700_000_123_456_789_012, 5_000_000_000];
        for (k, &t) in times.iter().enumerate() {
            for (q, n) in [(0, 0), (0, 1), (1, 3), (300, 127), (k * 100_000, 33)] {
                let mut values: Vec<f32> = (0..n).map(|i| i as f32 * 0.37 - 3.0).collect();
                if n > 2 {
                    values[1] = f32::NAN;
                    values[2] = f32::NEG_INFINITY;
                }
                let proto = format::DifferenceRowProto {
                    timestamp: Some(prost_types::Timestamp {
                        seconds: (t / 1_000_000_000) as i64,
                        nanos: (t % 1_000_000_000) as i32,
                    }),
                    query_index: q as u64,
                    values: values.clone(),
                };
                let bytes = difference_row_message(t, q, &values);
                assert_eq!(bytes, proto.encode_to_vec(), "t {t}, q {q}, n {n}");
                let back = format::DifferenceRowProto::decode(bytes.as_slice()).unwrap();
                assert_eq!(back.query_index, q as u64);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&back.values), bits(&values));
            }
        }
    }

    #[test]
    fn difference_row_descriptor_describes_the_message() {
        use prost::Message;
        let set = prost_types::FileDescriptorSet::decode(schemas::difference_row_descriptor().as_slice()).unwrap();
        let names: Vec<_> = set.file.iter().map(|f| f.name()).collect();
        assert_eq!(names, ["google/protobuf/timestamp.proto", "semseq/DifferenceRow.proto"]);
        let row = &set.file[1];
        assert_eq!((row.package(), row.message_type[0].name()), ("semseq", "DifferenceRow"));
        assert_eq!(format!("{}.{}", row.package(), row.message_type[0].name()), format::DIFFERENCE_ROW_SCHEMA);
        assert_eq!(
            (row.syntax(), row.dependency.as_slice()),
            ("proto3", [format::TIMESTAMP_PROTO.to_string()].as_slice())
        );
        use prost_types::field_descriptor_proto::{Label, Type};
        let fields: Vec<_> = row.message_type[0]
            .field
            .iter()
            .map(|f| (f.name(), f.number(), f.label(), f.r#type(), f.type_name()))
            .collect();
        assert_eq!(
            fields,
            [
                ("timestamp", 1, Label::Optional, Type::Message, ".google.protobuf.Timestamp"),
                ("query_index", 2, Label::Optional, Type::Uint64, ""),
                ("values", 3, Label::Repeated, Type::Float, ""),
            ]
        );
        // The Timestamp file is foxglove's, byte for byte: a recording with both schemas (e.g.
        // --matrix-images, or --embed of foxglove inputs) has one definition of that file.
        let fox = foxglove::messages::RawImage::get_schema().unwrap();
        let fox = prost_types::FileDescriptorSet::decode(fox.data.as_ref()).unwrap();
        let fox_ts = fox.file.iter().find(|f| f.name() == format::TIMESTAMP_PROTO).unwrap();
        assert_eq!(&set.file[0], fox_ts);
        let ts = &set.file[0].message_type[0];
        assert_eq!((set.file[0].package(), ts.name(), ts.field.len()), ("google.protobuf", "Timestamp", 2));
    }
}
