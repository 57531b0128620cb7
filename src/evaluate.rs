//! Ground truth and precision / recall / F1 of a run.
//!
//! A match is correct when its reference index lies within `tolerance` frames of a true
//! reference index (the paper: +-5). Recall is counted over all queries that have ground truth
//! (OpenSeqSLAM2 `calcPR.m`, VPR-Bench), and also as TP / (TP + FN) with FN = rejected but
//! correct (`oravus/DeltaDescriptors` `getPR`); the precision-recall curve, max F1, its area and
//! the recall at 100% precision sweep the acceptance threshold over every distinct uniqueness
//! ratio (accepted: score <= threshold).

use serde::Serialize;

use crate::types::{Candidate, Match};

/// The K of `semseq eval`'s Recall@K (`eval.json` `recall_at_k`).
pub const RECALL_KS: [usize; 4] = [1, 5, 10, 20];

/// Recall@K for several K, in the order asked; serialised as a JSON object keyed by K in that
/// order (`{"1": .., "5": .., "10": .., "20": ..}`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecallAtK(pub Vec<(usize, f64)>);

impl RecallAtK {
    /// Recall@`k`, if it was computed.
    pub fn get(&self, k: usize) -> Option<f64> {
        self.0.iter().find(|(kk, _)| *kk == k).map(|&(_, r)| r)
    }
}

impl Serialize for RecallAtK {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (k, r) in &self.0 {
            map.serialize_entry(&k.to_string(), r)?;
        }
        map.end()
    }
}

/// Recall@K of a run's candidates: for each K of `ks`, the fraction of the queries that have
/// ground truth whose first K candidates hold a correct one (within `tolerance`, as
/// [`GroundTruth::is_correct`] for the matches). `candidates[q]` are query q's, best first
/// ([`crate::search::Searched::candidates`]).
///
/// The standard place-recognition definition (Arandjelovic et al., NetVLAD, CVPR 2016, Sec. 5:
/// "the query is deemed correctly localized if at least one of the top N retrieved database
/// images is within" the tolerance; VPR-Bench, Zaffar et al., IJCV 2021, RecallRate@N): no
/// acceptance threshold, so rejected matches count as they are, and a query with no candidate
/// (no defined match) counts as a miss. Queries without ground truth are left out. A query with
/// fewer than K candidates (no further place lies outside the windows of the better ones) is
/// judged on those it has. `ks` beyond `kept` (the run's `search.candidates`) are left out: the
/// run did not keep enough to say.
pub fn recall_at_k(
    candidates: &[Vec<Candidate>],
    truth: &GroundTruth,
    tolerance: usize,
    ks: &[usize],
    kept: usize,
) -> RecallAtK {
    let with_truth: Vec<usize> = (0..candidates.len()).filter(|&q| !truth.truth(q).is_empty()).collect();
    // Per query with ground truth, the rank (0-based) of its first correct candidate.
    let first_correct: Vec<Option<usize>> = with_truth
        .iter()
        .map(|&q| candidates[q].iter().position(|c| truth.is_correct(q, c.reference_index, tolerance)))
        .collect();
    RecallAtK(
        ks.iter()
            .filter(|&&k| k <= kept)
            .map(|&k| {
                let hits = first_correct.iter().filter(|r| r.is_some_and(|r| r < k)).count();
                (k, ratio(hits, with_truth.len()))
            })
            .collect(),
    )
}

/// Per query index, the reference indices that count as correct (empty: no ground truth).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GroundTruth {
    /// `correct[q]`: the 0-based reference indices that are a correct match for query `q` (empty:
    /// no ground truth); a match may be off them by the evaluation's tolerance
    /// ([`GroundTruth::is_correct`]).
    pub correct: Vec<Vec<usize>>,
}

impl GroundTruth {
    /// Frame-aligned traversals: query `q` is reference `q` (for `q < n_reference`).
    pub fn identity(n_query: usize, n_reference: usize) -> Self {
        GroundTruth { correct: (0..n_query).map(|q| if q < n_reference { vec![q] } else { Vec::new() }).collect() }
    }

    /// The ground truth of the frames semseq kept, from ground truth that indexes the recorded
    /// frames: kept query `q` takes the row of recorded frame `query_recorded[q]`, and recorded
    /// reference indices become kept ones (those of dropped frames are removed). The identity
    /// when nothing was dropped.
    pub fn remap(&self, query_recorded: &[usize], reference_recorded: &[usize]) -> GroundTruth {
        let new_ref: std::collections::HashMap<usize, usize> =
            reference_recorded.iter().enumerate().map(|(new, &old)| (old, new)).collect();
        self.remap_with(query_recorded, |r| new_ref.get(&r).copied())
    }

    /// [`GroundTruth::remap`] with the reference side as a function: recorded index -> kept index
    /// (`None`: dropped).
    pub fn remap_with(&self, query_recorded: &[usize], reference: impl Fn(usize) -> Option<usize>) -> GroundTruth {
        let correct = query_recorded
            .iter()
            .map(|&old_q| self.truth(old_q).iter().filter_map(|&r| reference(r)).collect())
            .collect();
        GroundTruth { correct }
    }

    fn truth(&self, q: usize) -> &[usize] {
        self.correct.get(q).map_or(&[], |v| v.as_slice())
    }

    /// Whether reference `r` is a correct match for query `q` within `tolerance` frames.
    pub fn is_correct(&self, q: usize, r: usize, tolerance: usize) -> bool {
        self.truth(q).iter().any(|&t| t.abs_diff(r) <= tolerance)
    }
}

/// One point of the precision-recall curve: everything accepted at `threshold` (score <= it).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct PrPoint {
    /// The acceptance threshold on the uniqueness ratio (OpenSeqSLAM `doFindMatches.m`'s
    /// `min_value / min2`; lower is better).
    pub threshold: f64,
    /// Queries with ground truth and a defined match whose score is at most `threshold`.
    pub accepted: usize,
    /// Accepted matches within the tolerance of a true reference index (TP).
    pub true_positives: usize,
    /// TP / accepted (`calcPR.m`'s P = correct / selected; 0 when nothing is accepted).
    pub precision: f64,
    /// TP over all queries with ground truth (OpenSeqSLAM2, VPR-Bench).
    pub recall: f64,
    /// TP / (TP + FN), FN = rejected but correct (`oravus/DeltaDescriptors` `getPR`).
    pub recall_lab: f64,
}

/// Precision, recall and F1 of one method.
///
/// Two recall definitions are kept side by side: `recall` counts over every query that has
/// ground truth (OpenSeqSLAM2 `calcPR.m`, VPR-Bench); `recall_lab` is TP / (TP + FN) with FN =
/// the correct matches the threshold rejected (`oravus/DeltaDescriptors` `getPR`), so queries
/// without a defined match and wrong matches do not count against it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Evaluation {
    /// Frames a matched reference index may be off a true one and still count as correct (the
    /// paper: 5).
    pub tolerance: usize,
    /// Queries that have ground truth (the recall denominator).
    pub queries_with_truth: usize,
    /// Queries with ground truth and a defined match that is correct: TP + FN of `recall_lab`.
    pub correct_matches: usize,
    /// The run's acceptance threshold (`search.threshold`); the fields down to `f1_lab` are
    /// measured at it.
    pub threshold: f64,
    /// Matches accepted at `threshold` (score <= it), among queries with ground truth.
    pub accepted: usize,
    /// Accepted matches that are correct (TP).
    pub true_positives: usize,
    /// TP / accepted.
    pub precision: f64,
    /// TP / `queries_with_truth` (OpenSeqSLAM2 `calcPR.m`, VPR-Bench).
    pub recall: f64,
    /// 2PR / (P + R) of `precision` and `recall` (OpenSeqSLAM2 `f1score.m`; 0 when both are 0).
    pub f1: f64,
    /// TP / `correct_matches` (`oravus/DeltaDescriptors` `getPR`).
    pub recall_lab: f64,
    /// F1 of `precision` and `recall_lab`.
    pub f1_lab: f64,
    /// Best F1 over all thresholds of the curve (with `recall`).
    pub max_f1: f64,
    /// The threshold of `max_f1`, the lowest on ties (`None` when no threshold gives F1 > 0).
    pub max_f1_threshold: Option<f64>,
    /// Best F1 with `recall_lab` over all thresholds of the curve.
    pub max_f1_lab: f64,
    /// The threshold of `max_f1_lab` (`None` when no threshold gives F1 > 0).
    pub max_f1_lab_threshold: Option<f64>,
    /// Area under the precision-recall curve (trapezoids, from (0, P of the first point)).
    pub auc: f64,
    /// The same area with `recall_lab`.
    pub auc_lab: f64,
    /// The highest recall among thresholds with precision exactly 1 (0 if there is none).
    pub recall_at_full_precision: f64,
    /// The highest `recall_lab` among thresholds with precision exactly 1 (0 if there is none).
    pub recall_lab_at_full_precision: f64,
    /// Recall@K of the candidates ([`recall_at_k`]; `None`, left out of the report, when the
    /// run kept no candidates). Set by the caller: [`evaluate`] sees only the matches.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recall_at_k: Option<RecallAtK>,
    /// One point per distinct score, ascending threshold (empty in the sweep report).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub curve: Vec<PrPoint>,
}

impl Evaluation {
    /// The same without the curve (for compact reports).
    pub fn without_curve(&self) -> Self {
        Evaluation { curve: Vec::new(), ..self.clone() }
    }
}

fn f1(p: f64, r: f64) -> f64 {
    if p + r > 0.0 {
        2.0 * p * r / (p + r)
    } else {
        0.0
    }
}

fn ratio(a: usize, b: usize) -> f64 {
    if b > 0 {
        a as f64 / b as f64
    } else {
        0.0
    }
}

/// Trapezoidal area under precision(recall), starting at recall 0 with the first point's precision.
fn auc(points: &[(f64, f64)]) -> f64 {
    let Some(&(_, p0)) = points.first() else { return 0.0 };
    let (mut area, mut prev) = (0.0, (0.0, p0));
    for &(r, p) in points {
        area += (r - prev.0) * (p + prev.1) / 2.0;
        prev = (r, p);
    }
    area
}

/// Precision, recall and F1 of `matches` against `truth`: at `threshold`, and over the curve
/// that sweeps the threshold over every distinct score of a query with ground truth and a
/// defined match (queries without either count only in the `recall` denominator).
pub fn evaluate(matches: &[Match], truth: &GroundTruth, tolerance: usize, threshold: f64) -> Evaluation {
    let with_truth = matches.iter().filter(|m| !truth.truth(m.query_index).is_empty()).count();
    // (score, correct) of every query that has ground truth and a defined match.
    let mut scored: Vec<(f64, bool)> = matches
        .iter()
        .filter(|m| !truth.truth(m.query_index).is_empty())
        .filter_map(|m| {
            let s = m.score?;
            let r = m.reference_index?;
            Some((s, truth.is_correct(m.query_index, r, tolerance)))
        })
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let correct = scored.iter().filter(|(_, c)| *c).count();
    let point = |thr: f64, accepted: usize, tp: usize| PrPoint {
        threshold: thr,
        accepted,
        true_positives: tp,
        precision: ratio(tp, accepted),
        recall: ratio(tp, with_truth),
        recall_lab: ratio(tp, correct),
    };
    let acc = scored.iter().filter(|(s, _)| *s <= threshold).count();
    let tp = scored.iter().filter(|(s, c)| *s <= threshold && *c).count();
    let at = point(threshold, acc, tp);

    let mut curve = Vec::new();
    let (mut acc, mut tps, mut i) = (0usize, 0usize, 0usize);
    while i < scored.len() {
        let s = scored[i].0;
        while i < scored.len() && scored[i].0 == s {
            acc += 1;
            tps += scored[i].1 as usize;
            i += 1;
        }
        curve.push(point(s, acc, tps));
    }
    let best = |recall: fn(&PrPoint) -> f64| {
        let mut b = (0.0, None);
        for p in &curve {
            let f = f1(p.precision, recall(p));
            if f > b.0 {
                b = (f, Some(p.threshold));
            }
        }
        b
    };
    let (max_f1, max_f1_threshold) = best(|p| p.recall);
    let (max_f1_lab, max_f1_lab_threshold) = best(|p| p.recall_lab);
    let area = |recall: fn(&PrPoint) -> f64| auc(&curve.iter().map(|p| (recall(p), p.precision)).collect::<Vec<_>>());
    let at_full =
        |recall: fn(&PrPoint) -> f64| curve.iter().filter(|p| p.precision == 1.0).map(recall).fold(0.0, f64::max);
    Evaluation {
        tolerance,
        queries_with_truth: with_truth,
        correct_matches: correct,
        threshold,
        accepted: at.accepted,
        true_positives: at.true_positives,
        precision: at.precision,
        recall: at.recall,
        f1: f1(at.precision, at.recall),
        recall_lab: at.recall_lab,
        f1_lab: f1(at.precision, at.recall_lab),
        max_f1,
        max_f1_threshold,
        max_f1_lab,
        max_f1_lab_threshold,
        auc: area(|p| p.recall),
        auc_lab: area(|p| p.recall_lab),
        recall_at_full_precision: at_full(|p| p.recall),
        recall_lab_at_full_precision: at_full(|p| p.recall_lab),
        recall_at_k: None,
        curve,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remap_follows_dropped_frames() {
        // Recorded query 1 and reference 2 were dropped.
        let gt = GroundTruth { correct: vec![vec![0], vec![1], vec![2], vec![3, 4]] };
        let kept = gt.remap(&[0, 2, 3], &[0, 1, 3, 4]);
        assert_eq!(kept.correct, vec![vec![0], vec![], vec![2, 3]]);
        assert_eq!(gt.remap(&[0, 1, 2, 3], &[0, 1, 2, 3, 4]).correct, gt.correct);
    }

    fn m(q: usize, r: Option<usize>, s: Option<f64>, thr: f64) -> Match {
        Match { query_index: q, reference_index: r, score: s, accepted: s.is_some_and(|s| s <= thr) }
    }

    #[test]
    fn precision_recall_and_max_f1_by_hand() {
        let gt = GroundTruth { correct: (0..4).map(|q| vec![q * 10]).collect() };
        let ms = vec![
            m(0, Some(0), Some(0.5), 0.9),   // correct
            m(1, Some(30), Some(0.6), 0.9),  // wrong
            m(2, Some(22), Some(0.95), 0.9), // correct within 5, rejected at 0.9
            m(3, None, None, 0.9),
        ];
        let e = evaluate(&ms, &gt, 5, 0.9);
        assert_eq!((e.queries_with_truth, e.accepted, e.true_positives), (4, 2, 1));
        assert_eq!(e.precision, 0.5);
        assert_eq!(e.recall, 0.25);
        // thresholds: 0.5 -> P 1, R .25, F .4; 0.6 -> .5/.25 -> .333; 0.95 -> 2/3, .5 -> .571
        assert!((e.max_f1 - 4.0 / 7.0).abs() < 1e-12);
        assert_eq!(e.max_f1_threshold, Some(0.95));
    }

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    #[test]
    fn ties_and_queries_without_truth_by_hand() {
        // q0 correct 0.5, q1 wrong 0.5 (a tie), q2 correct 0.7, q3 has no ground truth (perfect
        // score, wrong): it must not count anywhere.
        let gt = GroundTruth { correct: vec![vec![0], vec![10], vec![20], vec![]] };
        let ms = vec![
            m(0, Some(0), Some(0.5), 0.9),
            m(1, Some(40), Some(0.5), 0.9),
            m(2, Some(21), Some(0.7), 0.9),
            m(3, Some(99), Some(0.1), 0.9),
        ];
        let e = evaluate(&ms, &gt, 5, 0.9);
        assert_eq!((e.queries_with_truth, e.correct_matches), (3, 2));
        // The tie is one point: 0.5 -> 2 accepted, 1 TP.
        let pts: Vec<_> = e.curve.iter().map(|p| (p.threshold, p.accepted, p.true_positives)).collect();
        assert_eq!(pts, vec![(0.5, 2, 1), (0.7, 3, 2)]);
        close(e.curve[0].recall, 1.0 / 3.0);
        close(e.curve[0].recall_lab, 0.5);
        // overall: 0.5 -> F1(.5, 1/3) = .4; 0.7 -> F1(2/3, 2/3) = 2/3
        close(e.max_f1, 2.0 / 3.0);
        assert_eq!(e.max_f1_threshold, Some(0.7));
        // lab: 0.5 -> F1(.5, .5) = .5; 0.7 -> F1(2/3, 1) = .8
        close(e.max_f1_lab, 0.8);
        // AUC from (0, .5): 1/3 * .5 + 1/3 * (.5 + 2/3) / 2 = 13/36; lab: .5 * .5 + .5 * (7/6) / 2 = 13/24
        close(e.auc, 13.0 / 36.0);
        close(e.auc_lab, 13.0 / 24.0);
        // never precision 1
        assert_eq!((e.recall_at_full_precision, e.recall_lab_at_full_precision), (0.0, 0.0));
        // all accepted at 0.9: the last point
        assert_eq!((e.accepted, e.true_positives), (3, 2));
        close(e.precision, 2.0 / 3.0);
        close(e.recall, 2.0 / 3.0);
        close(e.recall_lab, 1.0);
        close(e.f1_lab, 0.8);
    }

    #[test]
    fn no_accepted_match() {
        let gt = GroundTruth { correct: vec![vec![0], vec![10]] };
        let ms = vec![m(0, Some(0), Some(0.5), 0.1), m(1, Some(10), Some(0.6), 0.1)];
        let e = evaluate(&ms, &gt, 5, 0.1);
        assert_eq!((e.accepted, e.true_positives), (0, 0));
        assert_eq!((e.precision, e.recall, e.f1, e.recall_lab, e.f1_lab), (0.0, 0.0, 0.0, 0.0, 0.0));
        assert_eq!(e.max_f1, 1.0);
        assert_eq!(e.max_f1_threshold, Some(0.6));
        // nothing defined at all: empty curve, zeros
        let none = evaluate(&[m(0, None, None, 0.9)], &gt, 5, 0.9);
        assert!(none.curve.is_empty());
        assert_eq!((none.max_f1, none.auc, none.recall_at_full_precision), (0.0, 0.0, 0.0));
        assert_eq!(none.max_f1_threshold, None);
    }

    #[test]
    fn auc_and_recall_at_full_precision_by_hand() {
        // 5 queries with truth: .2 correct, .3 correct, .4 wrong, .5 correct, one without a match.
        let gt = GroundTruth { correct: (0..5).map(|q| vec![q * 100]).collect() };
        let ms = vec![
            m(0, Some(0), Some(0.2), 0.9),
            m(1, Some(100), Some(0.3), 0.9),
            m(2, Some(250), Some(0.4), 0.9),
            m(3, Some(300), Some(0.5), 0.9),
            m(4, None, None, 0.9),
        ];
        let e = evaluate(&ms, &gt, 5, 0.9);
        // points (R, P): (.2, 1) (.4, 1) (.4, 2/3) (.6, 3/4); lab R: 1/3, 2/3, 2/3, 1
        close(e.recall_at_full_precision, 0.4);
        close(e.recall_lab_at_full_precision, 2.0 / 3.0);
        // .2 + .2 + 0 + .2 * (2/3 + 3/4) / 2 = 13/24; lab 1/3 + 1/3 + 1/3 * (17/12) / 2 = 65/72
        close(e.auc, 13.0 / 24.0);
        close(e.auc_lab, 65.0 / 72.0);
        // all accepted: P 3/4, R .6 -> F1 2/3; lab R 1 -> 6/7
        close(e.f1, 2.0 / 3.0);
        close(e.f1_lab, 6.0 / 7.0);
        close(e.max_f1, 2.0 / 3.0);
        // lab max F1: .2 -> F1(1, 1/3) = .5, .3 -> .8, .5 -> 6/7
        close(e.max_f1_lab, 6.0 / 7.0);
    }

    fn cands(refs: &[usize]) -> Vec<Candidate> {
        refs.iter().enumerate().map(|(k, &r)| Candidate { reference_index: r, score: k as f64 }).collect()
    }

    #[test]
    fn recall_at_k_by_hand() {
        // Truth q -> 10 q; tolerance 2. q0: right at rank 0; q1: right at rank 2 (off by 2);
        // q2: right only at rank 5; q3: no candidate (no defined match); q4: no ground truth (a
        // right-looking candidate that must not count); q5: two candidates, both wrong (fewer
        // than every K: judged on those two).
        let gt = GroundTruth { correct: vec![vec![0], vec![10], vec![20], vec![30], vec![], vec![50]] };
        let c = vec![
            cands(&[1, 90, 70]),
            cands(&[90, 70, 12, 40]),
            cands(&[90, 70, 60, 80, 99, 20]),
            Vec::new(),
            cands(&[0]),
            cands(&[80, 53]),
        ];
        let r = recall_at_k(&c, &gt, 2, &RECALL_KS, 20);
        // 5 queries with truth; hits at K = 1: q0; K = 5: q0, q1; K = 10, 20: q0, q1, q2.
        assert_eq!(r, RecallAtK(vec![(1, 0.2), (5, 0.4), (10, 0.6), (20, 0.6)]));
        assert_eq!(r.get(5), Some(0.4));
        assert_eq!(
            serde_json::to_string(&r).unwrap(),
            r#"{"1":0.2,"5":0.4,"10":0.6,"20":0.6}"#,
            "keys in K order, not as strings sort"
        );
        // A run that kept 5 candidates cannot tell R@10 or R@20.
        let r5 = recall_at_k(&c, &gt, 2, &RECALL_KS, 5);
        assert_eq!(r5, RecallAtK(vec![(1, 0.2), (5, 0.4)]));
        assert_eq!(r5.get(10), None);
        // The tolerance is the evaluation's: at 1, q1's rank-2 candidate (12) is wrong.
        assert_eq!(recall_at_k(&c, &gt, 1, &[5], 20), RecallAtK(vec![(5, 0.2)]));
        // No query with ground truth: 0, as the other recalls.
        let none = GroundTruth { correct: vec![Vec::new(); 6] };
        assert_eq!(recall_at_k(&c, &none, 2, &[1], 20), RecallAtK(vec![(1, 0.0)]));
    }

    #[test]
    fn recall_at_1_is_the_fraction_of_correct_matches_whatever_the_threshold() {
        // R@1 counts the first candidate (the match) correct or not, accepted or not.
        let gt = GroundTruth { correct: (0..4).map(|q| vec![q * 10]).collect() };
        let ms = [
            m(0, Some(0), Some(0.5), 0.1),
            m(1, Some(10), Some(0.99), 0.1),
            m(2, Some(50), Some(0.2), 0.1),
            m(3, None, None, 0.1),
        ];
        let c: Vec<Vec<Candidate>> = ms.iter().map(|m| cands(m.reference_index.as_slice())).collect();
        let e = evaluate(&ms, &gt, 5, 0.1);
        assert_eq!((e.accepted, e.correct_matches, e.queries_with_truth), (0, 2, 4));
        assert_eq!(recall_at_k(&c, &gt, 5, &[1], 1), RecallAtK(vec![(1, 0.5)]));
    }
}
