//! A given segmentation of the reference from a file's bytes ([`parse_segments`]): an MCAP
//! file's `/semseq/segment_boundary` channel, or CSV text ([`crate::segment::file`] checks the
//! rows and makes the segments).

use super::{Recording, MCAP_MAGIC};
use crate::segment::file::{check, err, parse_segments_csv, SegmentsError};
use crate::types::Segment;

/// Parses a segmentation of `n` reference frames from a file's bytes: an MCAP file (by its
/// magic) or CSV text.
pub fn parse_segments(bytes: &[u8], n: usize) -> Result<Vec<Segment>, SegmentsError> {
    if bytes.starts_with(MCAP_MAGIC) {
        parse_segments_mcap(bytes, n)
    } else {
        let text = std::str::from_utf8(bytes).map_err(|e| err(None, format!("neither MCAP nor UTF-8 text: {e}")))?;
        parse_segments_csv(text, n)
    }
}

/// The `/semseq/segment_boundary` messages of an MCAP file, in the order they were written.
fn parse_segments_mcap(bytes: &[u8], n: usize) -> Result<Vec<Segment>, SegmentsError> {
    let name = std::path::Path::new("segments");
    let rec = Recording::from_bytes(name, bytes.to_vec()).map_err(|e| err(None, e.to_string()))?;
    let channels = rec.channels().map_err(|e| err(None, e.to_string()))?;
    let ids: Vec<u16> =
        channels.iter().filter(|(_, c)| c.topic == crate::format::SEGMENT_BOUNDARY_TOPIC).map(|(&id, _)| id).collect();
    if ids.is_empty() {
        let topics: Vec<String> = channels.values().map(|c| c.topic.clone()).collect();
        return Err(err(None, format!("no /semseq/segment_boundary channel (channels: {})", topics.join(", "))));
    }
    let (messages, _) = rec.messages(&ids).map_err(|e| err(None, e.to_string()))?;
    let mut rows = Vec::new();
    for (k, m) in messages.iter().enumerate() {
        let at = || Some(format!("boundary message {k}"));
        let b: crate::format::SegmentBoundary =
            serde_json::from_slice(&m.data).map_err(|e| err(at(), format!("not a segment boundary: {e}")))?;
        rows.push((at(), b.segment_start, b.segment_end, Some(b.label)));
    }
    check(rows, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_text_is_read_as_csv() {
        assert_eq!(parse_segments(b"0,9\n", 10).unwrap().len(), 1);
        assert!(parse_segments(b"\xff\xfe", 10).unwrap_err().reason.contains("neither MCAP nor UTF-8"));
    }
}
