//! The schemas of semseq's derived channels: JSON Schema documents (schema encoding
//! `jsonschema`) for the small per-frame messages, and one protobuf message,
//! `semseq.DifferenceRow`, for the matrix rows (n floats per query frame, written as packed
//! binary rather than JSON text: see docs/outputs.md).
//!
//! In the JSON messages timestamps are `{sec, nsec}` objects (JavaScript viewers lose precision
//! on u64 nanoseconds), and non-finite numbers are written as `null`. The schema names are in
//! [`super::names`], the message structs in [`super::messages`].

use super::names::*;

/// Schema name and JSON Schema text of every derived message type.
pub const PLACE_MATCH: (&str, &str) = (
    PLACE_MATCH_SCHEMA,
    r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "semseq.PlaceMatch",
  "description": "The place match of one query frame (SeqSLAM sequence search).",
  "type": "object",
  "$defs": {"time": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}, "required": ["sec", "nsec"]}},
  "properties": {
    "timestamp": {"$ref": "#/$defs/time", "description": "Log time of the query frame."},
    "query_index": {"type": "integer", "minimum": 0, "description": "0-based index of the query frame."},
    "reference_index": {"type": ["integer", "null"], "minimum": 0, "description": "0-based index of the matched reference frame; null where no match is defined (the first and last ds/2 queries)."},
    "reference_timestamp": {"oneOf": [{"$ref": "#/$defs/time"}, {"type": "null"}], "description": "Log time of the matched reference frame."},
    "score": {"type": ["number", "null"], "description": "Uniqueness ratio: best sequence score over the second best outside the exclusion window; lower is more distinctive."},
    "accepted": {"type": "boolean", "description": "score <= threshold."}
  },
  "required": ["timestamp", "query_index", "reference_index", "reference_timestamp", "score", "accepted"]
}"##,
);

/// `semseq.PlaceCandidates`, the best sequence candidates of one query frame.
pub const PLACE_CANDIDATES: (&str, &str) = (
    PLACE_CANDIDATES_SCHEMA,
    r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "semseq.PlaceCandidates",
  "description": "The best sequence candidates of one query frame, distinct places best first: each start of the sequence search lies outside the uniqueness windows of the better ones.",
  "type": "object",
  "$defs": {"time": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}, "required": ["sec", "nsec"]}},
  "properties": {
    "timestamp": {"$ref": "#/$defs/time", "description": "Log time of the query frame."},
    "query_index": {"type": "integer", "minimum": 0, "description": "0-based index of the query frame."},
    "candidates": {
      "type": "array",
      "description": "At most search.candidates entries, best first; the first is the match whenever the match has a reference index; empty where it has none.",
      "items": {
        "type": "object",
        "properties": {
          "reference_index": {"type": "integer", "minimum": 0, "description": "0-based reference index the candidate reports (as the match's reference_index)."},
          "reference_timestamp": {"oneOf": [{"$ref": "#/$defs/time"}, {"type": "null"}], "description": "Log time of that reference frame."},
          "score": {"type": ["number", "null"], "description": "Sequence score: the smallest sum of enhanced differences over the velocities (lower is better); null when not finite."}
        },
        "required": ["reference_index", "reference_timestamp", "score"]
      }
    }
  },
  "required": ["timestamp", "query_index", "candidates"]
}"##,
);

/// `semseq.DifferenceRow`, a protobuf message type semseq defines (with
/// [`descriptor_descriptor`]): one query frame's row of the raw or contrast-enhanced difference
/// matrix, as packed 32-bit floats (written once per query, at its log time). Its `.proto` source, which this describes:
///
/// ```proto
/// syntax = "proto3";
/// package semseq;
/// import "google/protobuf/timestamp.proto";
/// // One query frame's row of the (raw or contrast-enhanced) difference matrix.
/// message DifferenceRow {
///   google.protobuf.Timestamp timestamp = 1;  // log time of the query frame
///   uint64 query_index = 2;                   // 0-based query index
///   repeated float values = 3;                // values[r] for reference frame r (packed; NaN kept)
/// }
/// ```
///
/// The schema data of `semseq.DifferenceRow`: a serialised `google.protobuf.FileDescriptorSet`
/// holding the `google/protobuf/timestamp.proto` it imports and `semseq/DifferenceRow.proto`,
/// as MCAP's protobuf profile asks (what Foxglove, Python `mcap-protobuf-support` and Rerun's
/// MCAP importer decode with). The Timestamp file is the one the foxglove schemas carry (as
/// protoc writes it, options and JSON names included), not a lookalike: readers that gather
/// the files of every schema of a recording into one pool refuse two different files of the
/// same name.
pub fn difference_row_descriptor() -> Vec<u8> {
    use prost_types::field_descriptor_proto::{Label, Type};
    message_descriptor_set(
        "DifferenceRow",
        vec![
            field("timestamp", "timestamp", 1, Label::Optional, Type::Message, Some(".google.protobuf.Timestamp")),
            field("query_index", "queryIndex", 2, Label::Optional, Type::Uint64, None),
            field("values", "values", 3, Label::Repeated, Type::Float, None),
        ],
    )
}

/// `semseq.Descriptor`, one frame's descriptor (`semseq descriptors`, `--descriptor DESC.mcap`),
/// written once per frame at its log time. Its `.proto` source:
///
/// ```proto
/// syntax = "proto3";
/// package semseq;
/// import "google/protobuf/timestamp.proto";
/// // One frame's descriptor: D float32 values.
/// message Descriptor {
///   google.protobuf.Timestamp timestamp = 1;  // header stamp of the frame
///   repeated float values = 2;                // the D values (packed)
/// }
/// ```
///
/// Its schema data is a `FileDescriptorSet` as for [`difference_row_descriptor`].
pub fn descriptor_descriptor() -> Vec<u8> {
    use prost_types::field_descriptor_proto::{Label, Type};
    message_descriptor_set(
        "Descriptor",
        vec![
            field("timestamp", "timestamp", 1, Label::Optional, Type::Message, Some(".google.protobuf.Timestamp")),
            field("values", "values", 2, Label::Repeated, Type::Float, None),
        ],
    )
}

/// A protobuf field of a message semseq defines.
fn field(
    name: &str,
    json: &str,
    number: i32,
    label: prost_types::field_descriptor_proto::Label,
    ty: prost_types::field_descriptor_proto::Type,
    type_name: Option<&str>,
) -> prost_types::FieldDescriptorProto {
    prost_types::FieldDescriptorProto {
        name: Some(name.into()),
        number: Some(number),
        label: Some(label as i32),
        r#type: Some(ty as i32),
        type_name: type_name.map(str::to_string),
        json_name: Some(json.into()),
        ..Default::default()
    }
}

/// The serialised `FileDescriptorSet` of the message `semseq.NAME` with these fields (in
/// `semseq/NAME.proto`, importing the well-known Timestamp file).
fn message_descriptor_set(name: &str, fields: Vec<prost_types::FieldDescriptorProto>) -> Vec<u8> {
    use prost::Message;
    use prost_types::{DescriptorProto, FileDescriptorProto, FileDescriptorSet};
    let timestamp = {
        use foxglove::Encode;
        let schema = foxglove::messages::RawImage::get_schema().expect("foxglove types carry their schema");
        let set = FileDescriptorSet::decode(schema.data.as_ref()).expect("foxglove's descriptor set decodes");
        set.file.into_iter().find(|f| f.name() == TIMESTAMP_PROTO).expect("foxglove.RawImage imports timestamp.proto")
    };
    let file = FileDescriptorProto {
        name: Some(format!("semseq/{name}.proto")),
        package: Some("semseq".into()),
        dependency: vec![TIMESTAMP_PROTO.into()],
        message_type: vec![DescriptorProto { name: Some(name.into()), field: fields, ..Default::default() }],
        syntax: Some("proto3".into()),
        ..Default::default()
    };
    FileDescriptorSet { file: vec![timestamp, file] }.encode_to_vec()
}

/// The JSON schema (name, text) of [`super::SegmentLabel`].
pub const SEGMENT_LABEL: (&str, &str) = (
    SEGMENT_LABEL_SCHEMA,
    r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "semseq.SegmentLabel",
  "description": "The HMM place category of one reference frame and the segment that holds it.",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "required": ["sec", "nsec"]},
    "reference_index": {"type": "integer", "minimum": 0},
    "label": {"type": "integer", "minimum": 0, "description": "Posterior-argmax HMM state."},
    "segment_id": {"type": "integer", "minimum": 0, "description": "Running number of the segment along the traversal."},
    "segment_start": {"type": "integer", "minimum": 0, "description": "First reference index of the segment (inclusive)."},
    "segment_end": {"type": "integer", "minimum": 0, "description": "Last reference index of the segment (inclusive)."},
    "posterior": {"type": "number", "minimum": 0, "maximum": 1, "description": "Posterior probability of the label."}
  },
  "required": ["timestamp", "reference_index", "label", "segment_id", "segment_start", "segment_end", "posterior"]
}"##,
);

/// The JSON schema (name, text) of [`super::SegmentBoundary`].
pub const SEGMENT_BOUNDARY: (&str, &str) = (
    SEGMENT_BOUNDARY_SCHEMA,
    r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "semseq.SegmentBoundary",
  "description": "The start of a segment of the reference traversal (one message per segment, at its first frame).",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "required": ["sec", "nsec"]},
    "segment_id": {"type": "integer", "minimum": 0},
    "label": {"type": "integer", "minimum": 0},
    "previous_label": {"type": ["integer", "null"], "description": "Label of the segment before; null for the first."},
    "segment_start": {"type": "integer", "minimum": 0},
    "segment_end": {"type": "integer", "minimum": 0},
    "end_timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "description": "Log time of the segment's last frame."}
  },
  "required": ["timestamp", "segment_id", "label", "previous_label", "segment_start", "segment_end", "end_timestamp"]
}"##,
);

/// `semseq.SceneAttributes`, the attribute channels of recordings (`semseq attributes`, imports).
pub const SCENE_ATTRIBUTES: (&str, &str) = (
    SCENE_ATTRIBUTES_SCHEMA,
    r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "semseq.SceneAttributes",
  "description": "Scene-attribute probabilities of one image (e.g. the 102 SUN attributes from a places365 CNN). Channel metadata 'labels' may hold a JSON array of the attribute names.",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "required": ["sec", "nsec"]},
    "probabilities": {"type": "array", "items": {"type": "number", "minimum": 0, "maximum": 1}}
  },
  "required": ["timestamp", "probabilities"]
}"##,
);

/// `semseq.GroundTruth`: the correct reference frames of one query frame.
pub const GROUND_TRUTH: (&str, &str) = (
    GROUND_TRUTH_SCHEMA,
    r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "semseq.GroundTruth",
  "description": "The reference frames that are a correct match for one query frame (0-based indices of the frames of the two recordings), logged at the query image's log time.",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}, "required": ["sec", "nsec"]},
    "query_index": {"type": "integer", "minimum": 0, "description": "0-based index of the query frame in this recording."},
    "reference_index": {"type": "array", "items": {"type": "integer", "minimum": 0}, "description": "0-based indices of the correct reference frames."}
  },
  "required": ["timestamp", "query_index", "reference_index"]
}"##,
);
