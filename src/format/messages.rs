//! One serde struct per message semseq writes or reads back. Writers serialise them with
//! `serde_json` (fields in declaration order, non-finite numbers as `null`); readers
//! deserialise them (unknown fields are ignored).

use std::borrow::Cow;

use serde::{Deserialize, Deserializer, Serialize};

/// `{sec, nsec}`, the time of every JSON message (JavaScript viewers lose precision on u64
/// nanoseconds). Read leniently: `nsec` may exceed a second (it is carried into `sec`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(from = "WireTime")]
pub struct Time {
    /// Whole seconds.
    pub sec: u64,
    /// Nanoseconds within the second (below 10^9).
    pub nsec: u32,
}

/// [`Time`] as it may arrive: any `nsec`.
#[derive(Deserialize)]
struct WireTime {
    sec: u64,
    nsec: u64,
}

impl From<WireTime> for Time {
    fn from(w: WireTime) -> Self {
        Time { sec: w.sec.saturating_add(w.nsec / 1_000_000_000), nsec: (w.nsec % 1_000_000_000) as u32 }
    }
}

impl Time {
    /// The time of `t` nanoseconds.
    pub fn from_nanos(t: u64) -> Self {
        Time { sec: t / 1_000_000_000, nsec: (t % 1_000_000_000) as u32 }
    }

    /// Nanoseconds, saturating at `u64::MAX` (past the year 2554).
    pub fn nanos(&self) -> u64 {
        self.sec.saturating_mul(1_000_000_000).saturating_add(u64::from(self.nsec))
    }

    /// Nanoseconds, `None` past the year 2554 (u64 nanoseconds) rather than an overflow: the
    /// header stamp of an image message.
    pub fn checked_nanos(&self) -> Option<u64> {
        self.sec.checked_mul(1_000_000_000)?.checked_add(u64::from(self.nsec))
    }
}

/// `semseq.PlaceMatch` (`/semseq/<method>/match`): the match of one query frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaceMatch {
    /// Log time of the query frame.
    pub timestamp: Time,
    /// 0-based index of the query frame.
    pub query_index: usize,
    /// The matched reference frame ([`crate::types::Match::reference_index`]); `null` where the search is undefined.
    pub reference_index: Option<usize>,
    /// Log time of the matched reference frame.
    pub reference_timestamp: Option<Time>,
    /// Uniqueness ratio best / second best (lower = more distinctive; [`crate::types::Match::score`]).
    pub score: Option<f64>,
    /// Whether the score passed `search.threshold`.
    pub accepted: bool,
}

/// `semseq.PlaceCandidates` (`/semseq/<method>/candidates`): the best sequence candidates of one
/// query frame, distinct places best first ([`crate::search::Searched::candidates`]); written
/// at the query frame's log time, after its match.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaceCandidates {
    /// Log time of the query frame.
    pub timestamp: Time,
    /// 0-based index of the query frame.
    pub query_index: usize,
    /// At most `search.candidates`, best first; the first is the match (its reference index)
    /// whenever the match has one; empty where it has none.
    pub candidates: Vec<PlaceCandidate>,
}

/// One entry of [`PlaceCandidates`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaceCandidate {
    /// The candidate's reference frame ([`crate::types::Candidate::reference_index`]).
    pub reference_index: usize,
    /// Log time of that reference frame (`null` past the last one, as OpenSeqSLAM's index may be).
    pub reference_timestamp: Option<Time>,
    /// The sequence score ([`crate::types::Candidate::score`], lower is better; `null` when not
    /// finite).
    pub score: Option<f64>,
}

/// `semseq.SegmentLabel` (`/semseq/segment`): the place category of one reference frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentLabel {
    /// Log time of the reference frame.
    pub timestamp: Time,
    /// 0-based index of the reference frame.
    pub reference_index: usize,
    /// Its place category: the decoded HMM state (posterior argmax, or Viterbi with
    /// `segment.decoding`) after the merge of short runs (paper Section III-B).
    pub label: usize,
    /// Running number of the segment that holds it.
    pub segment_id: usize,
    /// First reference index of the segment (inclusive).
    pub segment_start: usize,
    /// Last reference index of the segment (inclusive).
    pub segment_end: usize,
    /// `null` when not finite.
    pub posterior: Option<f64>,
}

/// `semseq.SegmentBoundary` (`/semseq/segment_boundary`): the start of one segment.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SegmentBoundary {
    /// Log time of the segment's first frame.
    pub timestamp: Time,
    /// Running number of the segment.
    pub segment_id: usize,
    /// The segment's place category (HMM state).
    pub label: usize,
    /// The category of the segment before (`null` for the first).
    pub previous_label: Option<usize>,
    /// First reference index of the segment (inclusive).
    pub segment_start: usize,
    /// Last reference index of the segment (inclusive).
    pub segment_end: usize,
    /// Log time of the segment's last frame.
    pub end_timestamp: Time,
}

/// `semseq.SceneAttributes`: the scene-attribute vector of one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneAttributes<'a> {
    /// The header time of the image (written always; may be absent in what others write).
    pub timestamp: Option<Time>,
    /// Read leniently: a value that is not a number becomes NaN (for the reader to refuse).
    #[serde(deserialize_with = "numbers_or_nan")]
    pub probabilities: Cow<'a, [f64]>,
}

fn numbers_or_nan<'de, 'a, D: Deserializer<'de>>(d: D) -> Result<Cow<'a, [f64]>, D::Error> {
    let values = Vec::<serde_json::Value>::deserialize(d)?;
    Ok(Cow::Owned(values.iter().map(|v| v.as_f64().unwrap_or(f64::NAN)).collect()))
}

/// `semseq.GroundTruth` (`/semseq/ground_truth`): the correct reference frames of one query
/// frame, logged at its image's log time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthMessage {
    /// Written always; not needed to read (and ignored when it is not a time).
    #[serde(default, deserialize_with = "any_time")]
    pub timestamp: Option<Time>,
    /// 0-based index of the query frame.
    pub query_index: usize,
    /// The correct reference frame or frames.
    pub reference_index: Refs,
}

/// The `reference_index` of a [`GroundTruthMessage`]: one index, or a list (what semseq writes).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Refs {
    /// A single reference index.
    One(usize),
    /// Several reference indices (what semseq writes).
    Many(Vec<usize>),
}

impl Refs {
    /// The reference indices as a list.
    pub fn into_vec(self) -> Vec<usize> {
        match self {
            Refs::One(r) => vec![r],
            Refs::Many(rs) => rs,
        }
    }
}

fn any_time<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Time>, D::Error> {
    let v = serde_json::Value::deserialize(d)?;
    Ok(Time::deserialize(v).ok())
}

/// A difference-matrix row as semseq 0.1 wrote it (JSON, non-finite values as `null`); since
/// 0.2 the rows are the protobuf [`DifferenceRowProto`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LegacyDifferenceRow {
    /// 0-based index of the query frame (the row).
    pub query_index: usize,
    /// The row of the difference matrix D, one value per reference frame.
    pub values: Vec<Option<f32>>,
}

/// The `semseq.DifferenceRow` message (see [`super::schemas::difference_row_descriptor`]), for
/// decoding (and as the twin the hand-written encoder in `output/sidecar.rs` is tested against).
#[derive(Clone, PartialEq, prost::Message)]
pub struct DifferenceRowProto {
    /// Log time of the query frame.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<prost_types::Timestamp>,
    /// 0-based index of the query frame (the row).
    #[prost(uint64, tag = "2")]
    pub query_index: u64,
    /// The row of the difference matrix D, one value per reference frame (NaN where undefined).
    #[prost(float, repeated, tag = "3")]
    pub values: Vec<f32>,
}

/// The `semseq.Descriptor` message (see [`super::schemas::descriptor_descriptor`]): one
/// frame's descriptor, as `semseq descriptors` writes it and `--descriptor DESC.mcap` reads it.
#[derive(Clone, PartialEq, prost::Message)]
pub struct DescriptorProto {
    /// The frame's header stamp (its log time when it has none).
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<prost_types::Timestamp>,
    /// The D values (packed float32).
    #[prost(float, repeated, tag = "2")]
    pub values: Vec<f32>,
}

/// `foxglove.CompressedImage` in its JSON form (`data` base64), as semseq's recording writer
/// writes it and as the image reader (`input::image::wire`) reads it, from any writer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JsonCompressedImage<'a> {
    /// The header stamp: written always; `None` when another writer leaves it out.
    pub timestamp: Option<Time>,
    /// Written as `camera`; not read (semseq has no use for it, whatever it holds).
    #[serde(skip_deserializing)]
    pub frame_id: Cow<'a, str>,
    /// The JPEG, PNG or WebP bytes, base64.
    pub data: String,
    /// The codec's name; not read (the codec is read from the bytes, whatever this says).
    #[serde(skip_deserializing)]
    pub format: Cow<'a, str>,
}

/// `foxglove.RawImage` in its JSON form (`data` base64), as semseq's recording writer writes it
/// and as the image reader (`input::image::wire`) reads it, from any writer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JsonRawImage<'a> {
    /// The header stamp: written always; `None` when another writer leaves it out.
    pub timestamp: Option<Time>,
    /// Written as `camera`; not read (semseq has no use for it, whatever it holds).
    #[serde(skip_deserializing)]
    pub frame_id: Cow<'a, str>,
    /// Width in pixels (a `uint32` in the schema, read as wide as it comes: the pixel budget
    /// refuses what is too large).
    pub width: usize,
    /// Height in pixels (read as `width`).
    pub height: usize,
    /// The raw encoding (`mono8`, ...).
    pub encoding: Cow<'a, str>,
    /// Bytes per row (0: unpadded).
    pub step: usize,
    /// The pixel rows, base64.
    pub data: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_reads_any_nsec_and_carries_it() {
        let t: Time = serde_json::from_str(r#"{"sec": 1, "nsec": 2500000000}"#).unwrap();
        assert_eq!(t, Time { sec: 3, nsec: 500_000_000 });
        assert_eq!(t.nanos(), 3_500_000_000);
        let t: Time = serde_json::from_str(&format!(r#"{{"sec": {}, "nsec": 5}}"#, u64::MAX)).unwrap();
        assert_eq!(t.nanos(), u64::MAX);
        assert_eq!(serde_json::to_string(&Time::from_nanos(1_000_000_007)).unwrap(), r#"{"sec":1,"nsec":7}"#);
    }

    #[test]
    fn messages_serialise_in_field_order_with_null_for_non_finite() {
        let m = PlaceMatch {
            timestamp: Time::from_nanos(5),
            query_index: 1,
            reference_index: None,
            reference_timestamp: None,
            score: Some(f64::NAN),
            accepted: false,
        };
        assert_eq!(
            serde_json::to_string(&m).unwrap(),
            r#"{"timestamp":{"sec":0,"nsec":5},"query_index":1,"reference_index":null,"reference_timestamp":null,"score":null,"accepted":false}"#
        );
        let back: PlaceMatch = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
        assert_eq!((back.query_index, back.score), (1, None));
        let a = SceneAttributes { timestamp: Some(Time::from_nanos(0)), probabilities: Cow::Borrowed(&[0.5, 1.0]) };
        assert_eq!(serde_json::to_string(&a).unwrap(), r#"{"timestamp":{"sec":0,"nsec":0},"probabilities":[0.5,1.0]}"#);
        let g = GroundTruthMessage {
            timestamp: Some(Time::from_nanos(0)),
            query_index: 2,
            reference_index: Refs::Many(vec![3]),
        };
        assert_eq!(
            serde_json::to_string(&g).unwrap(),
            r#"{"timestamp":{"sec":0,"nsec":0},"query_index":2,"reference_index":[3]}"#
        );
    }

    #[test]
    fn readers_are_lenient_where_other_writers_differ() {
        let a: SceneAttributes = serde_json::from_str(r#"{"probabilities": [0.5, null, "x"]}"#).unwrap();
        assert_eq!(a.timestamp, None);
        assert!(a.probabilities[0] == 0.5 && a.probabilities[1].is_nan() && a.probabilities[2].is_nan());
        let g: GroundTruthMessage =
            serde_json::from_str(r#"{"timestamp": 7, "query_index": 1, "reference_index": 4}"#).unwrap();
        assert_eq!((g.timestamp, g.reference_index.into_vec()), (None, vec![4]));
    }
}
