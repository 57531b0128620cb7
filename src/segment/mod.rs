//! Stage 2 of the paper (Section III-B): segmentation of the reference traversal.
//!
//! A Gaussian HMM is fitted with Baum-Welch over the reference frames' scene-attribute vectors
//! ([`hmm`]); every frame is labelled by its posterior argmax (paper Eq. 7; or the Viterbi path,
//! `segment.decoding`), and maximal runs of
//! one label are the segments that replace OpenSeqSLAM's fixed window R (paper Eq. 11).

pub mod file;
pub mod hmm;
pub mod select;
pub mod synthetic;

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

/// Merges runs shorter than `min_len` frames into a neighbouring run, until every run is at
/// least `min_len` long or only one run is left; returns the new labels.
///
/// The rule, one run at a time: take the shortest run shorter than `min_len` (the earliest on
/// ties). A run at the start or the end has one neighbour and joins it. Otherwise it joins the
/// neighbour with more posterior mass over the short run's frames: the neighbour whose label l
/// has the larger `sum_t gamma_t(l)` over t in the run (`posteriors` is T x `n_states`,
/// row-major); on a tie, the earlier (left) neighbour. Its frames take that label, so it fuses
/// with the neighbour (and with the run beyond, when that has the same label). `min_len <= 1`
/// changes nothing.
pub fn merge_short_runs(labels: &[usize], posteriors: &[f64], n_states: usize, min_len: usize) -> Vec<usize> {
    merge_runs(labels, posteriors, n_states, FlickerRule { min_len, uncertain_len: 0, min_confidence: 0.0 })
}

/// Which runs [`merge_runs`] treats as flicker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlickerRule {
    /// Runs shorter than this are always merged.
    pub min_len: usize,
    /// Runs shorter than this are merged too when the mean posterior of their own label over
    /// their frames is below `min_confidence`.
    pub uncertain_len: usize,
    /// The mean posterior of its own label below which a run shorter than `uncertain_len` is
    /// merged.
    pub min_confidence: f64,
}

/// [`merge_short_runs`] with a [`FlickerRule`]: the same merging order and direction, applied to
/// every run that the rule calls flicker (short, or short-ish and uncertain), shortest first.
pub fn merge_runs(labels: &[usize], posteriors: &[f64], n_states: usize, rule: FlickerRule) -> Vec<usize> {
    let mut labels = labels.to_vec();
    let confidence =
        |s: &Segment| (s.start..=s.end).map(|t| posteriors[t * n_states + s.label]).sum::<f64>() / s.len() as f64;
    let flicker =
        |s: &Segment| s.len() < rule.min_len || (s.len() < rule.uncertain_len && confidence(s) < rule.min_confidence);
    loop {
        let segs = segments_from_labels(&labels);
        if segs.len() <= 1 {
            return labels;
        }
        let Some(k) = (0..segs.len()).filter(|&k| flicker(&segs[k])).min_by_key(|&k| (segs[k].len(), k)) else {
            return labels;
        };
        let run = &segs[k];
        let mass = |l: usize| (run.start..=run.end).map(|t| posteriors[t * n_states + l]).sum::<f64>();
        let into = match (k.checked_sub(1).map(|j| &segs[j]), segs.get(k + 1)) {
            (Some(prev), Some(next)) => {
                if mass(prev.label) >= mass(next.label) {
                    prev.label
                } else {
                    next.label
                }
            }
            (Some(prev), None) => prev.label,
            (None, Some(next)) => next.label,
            (None, None) => unreachable!("more than one run"),
        };
        labels[run.start..=run.end].iter_mut().for_each(|l| *l = into);
    }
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

    /// Posteriors T x 3 where every frame puts `p` on its own label and the rest evenly.
    fn post(rows: &[[f64; 3]]) -> Vec<f64> {
        rows.concat()
    }

    #[test]
    fn short_runs_at_the_start_and_the_end_join_their_only_neighbour() {
        let labels = [1, 1, 0, 0, 0, 0, 0, 2];
        let p = post(&[[0.0, 1.0, 0.0]; 8]);
        assert_eq!(merge_short_runs(&labels, &p, 3, 3), vec![0; 8]);
        // Nothing shorter than the minimum: unchanged; min_len 0 or 1: unchanged.
        assert_eq!(merge_short_runs(&labels, &p, 3, 1), labels.to_vec());
        assert_eq!(merge_short_runs(&labels, &p, 3, 0), labels.to_vec());
        // A single run stays, however short.
        assert_eq!(merge_short_runs(&[2, 2], &p[..6], 3, 10), vec![2, 2]);
        assert!(merge_short_runs(&[], &[], 3, 5).is_empty());
    }

    #[test]
    fn a_short_run_joins_the_neighbour_with_more_posterior_mass() {
        // Run of label 2 at frames 3..=4 between label 0 (left) and label 1 (right).
        let labels = [0, 0, 0, 2, 2, 1, 1, 1];
        let mut rows = [[0.8, 0.1, 0.1]; 8];
        rows[5..].fill([0.1, 0.8, 0.1]);
        rows[3] = [0.2, 0.3, 0.5];
        rows[4] = [0.2, 0.25, 0.55]; // mass over the run: label 0 0.4, label 1 0.55 -> right
        assert_eq!(merge_short_runs(&labels, &post(&rows), 3, 3), vec![0, 0, 0, 1, 1, 1, 1, 1]);
        rows[4] = [0.35, 0.1, 0.55]; // label 0 0.55, label 1 0.4 -> left
        assert_eq!(
            merge_short_runs(&labels, &post(&rows), 3, 3),
            vec![0; 5].into_iter().chain([1; 3]).collect::<Vec<_>>()
        );
        // A tie goes to the left neighbour.
        rows[3] = [0.25, 0.25, 0.5];
        rows[4] = [0.25, 0.25, 0.5];
        assert_eq!(merge_short_runs(&labels, &post(&rows), 3, 3), vec![0, 0, 0, 0, 0, 1, 1, 1]);
    }

    #[test]
    fn the_shortest_run_goes_first_and_fused_runs_count_as_one() {
        // 0 0 0 0 | 1 | 0 0 | 2 2 2 2: the 1-frame run joins 0 (left and right are both 0), then
        // the fused 0-run is 7 long and nothing is short.
        let labels = [0, 0, 0, 0, 1, 0, 0, 2, 2, 2, 2];
        let p = post(&[[1.0 / 3.0; 3]; 11]);
        assert_eq!(merge_short_runs(&labels, &p, 3, 3), vec![0, 0, 0, 0, 0, 0, 0, 2, 2, 2, 2]);
        // Every run short: they fold into one another until all are long enough.
        let labels = [0, 1, 2, 0, 1, 2];
        let out = merge_short_runs(&labels, &post(&[[1.0 / 3.0; 3]; 6]), 3, 3);
        assert!(segments_from_labels(&out).iter().all(|s| s.len() >= 3), "{out:?}");
    }
}
