//! Stage 2 of the paper (Section III-B): segmentation of the reference traversal.
//!
//! A Gaussian HMM is fitted with Baum-Welch over the reference frames' scene-attribute vectors
//! ([`hmm`]); every frame is labelled by its posterior argmax (paper Eq. 7), and maximal runs of
//! one label are the segments that replace OpenSeqSLAM's fixed window R (paper Eq. 11).

pub mod hmm;

use crate::types::Segment;

/// Maximal runs of equal labels, in order (`labels` must not be empty for a non-empty result).
pub fn segments_from_labels(labels: &[usize]) -> Vec<Segment> {
    let mut out: Vec<Segment> = Vec::new();
    for (i, &label) in labels.iter().enumerate() {
        match out.last_mut() {
            Some(s) if s.label == label => s.end = i,
            _ => out.push(Segment { id: out.len(), label, start: i, end: i }),
        }
    }
    out
}

/// For every reference frame, the index (into `segments`) of the segment that holds it.
pub fn segment_of_frame(segments: &[Segment], n: usize) -> Vec<usize> {
    let mut out = vec![0; n];
    for (k, s) in segments.iter().enumerate() {
        for slot in &mut out[s.start..=s.end] {
            *slot = k;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_become_segments() {
        let s = segments_from_labels(&[2, 2, 0, 0, 0, 2, 1]);
        let spans: Vec<_> = s.iter().map(|s| (s.label, s.start, s.end)).collect();
        assert_eq!(spans, vec![(2, 0, 1), (0, 2, 4), (2, 5, 5), (1, 6, 6)]);
        assert_eq!(segment_of_frame(&s, 7), vec![0, 0, 1, 1, 1, 2, 3]);
        assert!(segments_from_labels(&[]).is_empty());
    }
}
