//! File names, topics, schema names and metadata keys.

/// The header `library` string of every file semseq writes (fixed: no version drift in bytes).
pub const LIBRARY: &str = "semseq";

// --- Files inside OUT_DIR (and beside it) ---------------------------------------------------

/// The query-side sidecar of a run.
pub const QUERY_SIDECAR: &str = "query.semseq.mcap";
/// The reference-side sidecar of a run.
pub const REFERENCE_SIDECAR: &str = "reference.semseq.mcap";
/// The Rerun recording of a run.
pub const RRD_FILE: &str = "semseq.rrd";
/// The list of the files semseq wrote into a directory.
pub const MARKER: &str = ".semseq-outputs.json";
/// `semseq eval`'s report and plots.
pub const EVAL_JSON: &str = "eval.json";
/// `semseq eval`'s precision-recall plot (recall over all queries with ground truth).
pub const PR_PNG: &str = "pr.png";
/// `semseq eval`'s precision-recall plot against the lab's recall TP / (TP + FN).
pub const PR_LAB_PNG: &str = "pr_lab.png";
/// `semseq eval`'s Recall@K against K (beside the PR plots; only for a run with candidates).
pub const RECALL_AT_K_PNG: &str = "recall_at_k.png";
/// `semseq sweep`'s report and plot.
pub const SWEEP_JSON: &str = "sweep.json";
/// `semseq sweep`'s plot (Fig. 6 of the paper).
pub const SWEEP_PNG: &str = "sweep.png";

// --- Metadata records and keys --------------------------------------------------------------

/// Name of the run metadata record (in both sidecars).
pub const RUN_METADATA: &str = "semseq.run";
/// Name of the metadata record describing an import.
pub const IMPORT_METADATA: &str = "semseq.import";
/// Image-channel metadata key holding the crop `semseq import --crop` recorded (`x0,y0,x1,y1`,
/// inclusive source pixels), which `semseq run` applies to each decoded frame before the resize.
pub const CROP_METADATA: &str = "semseq.crop";
/// Image-channel metadata key holding the `--every N` of `semseq import VIDEO.mp4` (a decimal
/// N >= 1): a video's access units cannot be dropped without re-encoding (inter frames depend on
/// earlier ones), so all are stored and `semseq run` keeps every N-th decoded frame (on top of
/// its own `--every M`: every (N x M)-th).
pub const EVERY_METADATA: &str = "semseq.every";

/// Keys of the run metadata record that semseq reads back.
pub mod run_keys {
    /// The semseq that made the run.
    pub const SEMSEQ_VERSION: &str = "semseq_version";
    /// The methods, comma-separated, in the run's order.
    pub const METHODS: &str = "methods";
    /// The parameters as JSON.
    pub const PARAMETERS: &str = "parameters";
    /// Frames of the reference traversal used.
    pub const REFERENCE_FRAMES: &str = "reference_frames";
    /// Frames of the query traversal used.
    pub const QUERY_FRAMES: &str = "query_frames";

    /// `reference_skipped_frames` / `query_skipped_frames`: `[[recorded index, log time ns], ...]`.
    pub fn skipped_frames(side: &str) -> String {
        format!("{side}_skipped_frames")
    }
}

/// Channel metadata key holding the attribute names (a JSON array).
pub const LABELS_METADATA: &str = "labels";

// --- Topics -----------------------------------------------------------------------------------

/// Every derived topic starts with this.
pub const TOPIC_PREFIX: &str = "/semseq/";
/// The rows of the difference matrix D (`semseq.DifferenceRow`, one per query frame).
pub const DIFFERENCE_ROW_TOPIC: &str = "/semseq/difference_row";
/// The difference matrix D as one image (`--matrix-images`).
pub const DIFFERENCE_MATRIX_TOPIC: &str = "/semseq/difference_matrix";
/// The place category of every reference frame (`semseq.SegmentLabel`).
pub const SEGMENT_TOPIC: &str = "/semseq/segment";
/// The start of every segment (`semseq.SegmentBoundary`).
pub const SEGMENT_BOUNDARY_TOPIC: &str = "/semseq/segment_boundary";
/// The ground-truth channel `semseq import --ground-truth` writes.
pub const GROUND_TRUTH_TOPIC: &str = "/semseq/ground_truth";
/// The other topic a ground-truth channel is looked for on (when no channel has its schema).
pub const PLAIN_GROUND_TRUTH_TOPIC: &str = "/ground_truth";
/// The attribute channel of the recordings semseq writes (`TraversalWriter`).
pub const SCENE_ATTRIBUTES_TOPIC: &str = "/scene_attributes";

/// The descriptor channel `semseq descriptors` writes (`semseq.Descriptor`).
pub const DESCRIPTOR_TOPIC: &str = "/semseq/descriptor";

/// The query frame itself, downscaled to JPEG (`foxglove.CompressedImage`, `--matched-images`),
/// so that the query sidecar alone shows query | match | score.
pub const QUERY_IMAGE_TOPIC: &str = "/semseq/query_image";

/// `/semseq/<method>/matched_image`: the reference frame a query matched, downscaled to JPEG
/// (`foxglove.CompressedImage`, `--matched-images`), at the query frame's log time.
pub fn matched_image_topic(method: &str) -> String {
    format!("/semseq/{method}/matched_image")
}

/// `/semseq/<method>/match`.
pub fn match_topic(method: &str) -> String {
    format!("/semseq/{method}/match")
}

/// `/semseq/<method>/candidates`.
pub fn candidates_topic(method: &str) -> String {
    format!("/semseq/{method}/candidates")
}

/// `/semseq/<method>/enhanced_row`.
pub fn enhanced_row_topic(method: &str) -> String {
    format!("/semseq/{method}/enhanced_row")
}

/// `/semseq/<method>/enhanced_matrix`.
pub fn enhanced_matrix_topic(method: &str) -> String {
    format!("/semseq/{method}/enhanced_matrix")
}

/// The method of a `/semseq/<method>/match` topic.
pub fn method_of_match_topic(topic: &str) -> Option<&str> {
    topic.strip_prefix(TOPIC_PREFIX)?.strip_suffix("/match")
}

// --- Schema names -----------------------------------------------------------------------------

/// Schema of the match messages ([`super::PlaceMatch`]).
pub const PLACE_MATCH_SCHEMA: &str = "semseq.PlaceMatch";
/// Schema of the candidate messages ([`super::PlaceCandidates`]).
pub const PLACE_CANDIDATES_SCHEMA: &str = "semseq.PlaceCandidates";
/// Schema of the segment label messages ([`super::SegmentLabel`]).
pub const SEGMENT_LABEL_SCHEMA: &str = "semseq.SegmentLabel";
/// Schema of the segment boundary messages ([`super::SegmentBoundary`]).
pub const SEGMENT_BOUNDARY_SCHEMA: &str = "semseq.SegmentBoundary";
/// The one protobuf message semseq defines (see [`super::schemas::difference_row_descriptor`]).
pub const DIFFERENCE_ROW_SCHEMA: &str = "semseq.DifferenceRow";
/// Schema of the scene-attribute messages ([`super::SceneAttributes`]).
pub const SCENE_ATTRIBUTES_SCHEMA: &str = "semseq.SceneAttributes";
/// Schema of the per-frame descriptor messages (protobuf, [`super::DescriptorProto`]).
pub const DESCRIPTOR_SCHEMA: &str = "semseq.Descriptor";
/// Schema of the ground-truth messages ([`super::GroundTruthMessage`]).
pub const GROUND_TRUTH_SCHEMA: &str = "semseq.GroundTruth";
/// The well-known Timestamp file's name, as imports spell it.
pub const TIMESTAMP_PROTO: &str = "google/protobuf/timestamp.proto";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_method_topics_round_trip() {
        assert_eq!(match_topic("vanilla"), "/semseq/vanilla/match");
        assert_eq!(method_of_match_topic(&match_topic("semantic")), Some("semantic"));
        assert_eq!(method_of_match_topic(DIFFERENCE_ROW_TOPIC), None);
        assert_eq!(candidates_topic("semantic"), "/semseq/semantic/candidates");
        assert_eq!(method_of_match_topic(&candidates_topic("semantic")), None);
        assert_eq!(enhanced_row_topic("vanilla"), "/semseq/vanilla/enhanced_row");
        assert_eq!(enhanced_matrix_topic("vanilla"), "/semseq/vanilla/enhanced_matrix");
        assert_eq!(matched_image_topic("semantic"), "/semseq/semantic/matched_image");
        assert_eq!(method_of_match_topic(&matched_image_topic("vanilla")), None);
        assert!([
            DIFFERENCE_ROW_TOPIC,
            DIFFERENCE_MATRIX_TOPIC,
            SEGMENT_TOPIC,
            SEGMENT_BOUNDARY_TOPIC,
            GROUND_TRUTH_TOPIC,
            QUERY_IMAGE_TOPIC
        ]
        .iter()
        .all(|t| t.starts_with(TOPIC_PREFIX)));
    }
}
