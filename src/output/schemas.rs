//! The JSON Schema documents of semseq's derived channels (schema encoding `jsonschema`).
//!
//! Timestamps are `{sec, nsec}` objects (JavaScript viewers lose precision on u64 nanoseconds);
//! non-finite numbers are written as `null`.

/// Schema name and JSON Schema text of every derived message type.
pub const PLACE_MATCH: (&str, &str) = (
    "semseq.PlaceMatch",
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

pub const DIFFERENCE_ROW: (&str, &str) = (
    "semseq.DifferenceRow",
    r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "semseq.DifferenceRow",
  "description": "One query frame's column of the (raw or contrast-enhanced) difference matrix, over all reference frames.",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "required": ["sec", "nsec"]},
    "query_index": {"type": "integer", "minimum": 0},
    "values": {"type": "array", "items": {"type": ["number", "null"]}, "description": "values[r] for reference frame r; null where not finite (a zero-variance window with the openseqslam preset)."}
  },
  "required": ["timestamp", "query_index", "values"]
}"##,
);

pub const SEGMENT_LABEL: (&str, &str) = (
    "semseq.SegmentLabel",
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

pub const SEGMENT_BOUNDARY: (&str, &str) = (
    "semseq.SegmentBoundary",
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
