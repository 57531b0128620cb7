//! Ground truth and precision / recall / F1 of a run.
//!
//! A match is correct when its reference index lies within `tolerance` frames of a true
//! reference index (the paper: +-5). Recall is counted over all queries that have ground truth
//! (OpenSeqSLAM2 `calcPR.m`, VPR-Bench); max F1 sweeps the acceptance threshold over every
//! distinct uniqueness ratio.

use std::path::Path;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::types::Match;

/// Per query index, the reference indices that count as correct (empty: no ground truth).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GroundTruth {
    pub correct: Vec<Vec<usize>>,
}

impl GroundTruth {
    /// Parse `query_index,reference_index` rows, or `query_index,r1 r2 r3` (a space-separated
    /// list in the second column). A first line that does not start with a number is a header.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let err = |line: usize, reason: String| Error::GroundTruth {
            path: path.to_path_buf(),
            reason: format!("line {line}: {reason}"),
        };
        let mut correct: Vec<Vec<usize>> = Vec::new();
        for (k, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut fields = line.split([',', ';', '\t']);
            let first = fields.next().unwrap_or("").trim();
            let Ok(q) = first.parse::<usize>() else {
                if k == 0 {
                    continue; // header
                }
                return Err(err(k + 1, format!("query index {first:?} is not a non-negative integer")));
            };
            let rest: Vec<&str> = fields.collect();
            let refs: Vec<usize> = rest
                .iter()
                .flat_map(|f| f.split_whitespace())
                .map(|s| {
                    s.parse::<usize>()
                        .map_err(|_| err(k + 1, format!("reference index {s:?} is not a non-negative integer")))
                })
                .collect::<Result<_>>()?;
            if refs.is_empty() {
                return Err(err(k + 1, "expected query_index,reference_index".into()));
            }
            if correct.len() <= q {
                correct.resize(q + 1, Vec::new());
            }
            correct[q].extend(refs);
        }
        if correct.iter().all(|c| c.is_empty()) {
            return Err(Error::GroundTruth { path: path.to_path_buf(), reason: "no rows".into() });
        }
        Ok(GroundTruth { correct })
    }

    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    fn truth(&self, q: usize) -> &[usize] {
        self.correct.get(q).map_or(&[], |v| v.as_slice())
    }

    /// Whether reference `r` is a correct match for query `q` within `tolerance` frames.
    pub fn is_correct(&self, q: usize, r: usize, tolerance: usize) -> bool {
        self.truth(q).iter().any(|&t| t.abs_diff(r) <= tolerance)
    }
}

/// Precision, recall and F1 of one method.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Evaluation {
    pub tolerance: usize,
    /// Queries that have ground truth (the recall denominator).
    pub queries_with_truth: usize,
    /// At the run's threshold:
    pub threshold: f64,
    pub accepted: usize,
    pub true_positives: usize,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    /// Best F1 over all thresholds, and the threshold that gives it.
    pub max_f1: f64,
    pub max_f1_threshold: Option<f64>,
}

fn f1(p: f64, r: f64) -> f64 {
    if p + r > 0.0 {
        2.0 * p * r / (p + r)
    } else {
        0.0
    }
}

pub fn evaluate(matches: &[Match], truth: &GroundTruth, tolerance: usize, threshold: f64) -> Evaluation {
    let with_truth = (0..matches.len()).filter(|&q| !truth.truth(q).is_empty()).count();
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
    let denom = with_truth.max(1) as f64;
    let at = |thr: f64| {
        let acc: Vec<_> = scored.iter().filter(|(s, _)| *s <= thr).collect();
        let tp = acc.iter().filter(|(_, c)| *c).count();
        (acc.len(), tp)
    };
    let (accepted, tp) = at(threshold);
    let precision = if accepted > 0 { tp as f64 / accepted as f64 } else { 0.0 };
    let recall = tp as f64 / denom;
    let (mut best, mut best_thr) = (0.0, None);
    let (mut acc, mut tps) = (0usize, 0usize);
    let mut i = 0;
    while i < scored.len() {
        let s = scored[i].0;
        while i < scored.len() && scored[i].0 == s {
            acc += 1;
            tps += scored[i].1 as usize;
            i += 1;
        }
        let f = f1(tps as f64 / acc as f64, tps as f64 / denom);
        if f > best {
            best = f;
            best_thr = Some(s);
        }
    }
    Evaluation {
        tolerance,
        queries_with_truth: with_truth,
        threshold,
        accepted,
        true_positives: tp,
        precision,
        recall,
        f1: f1(precision, recall),
        max_f1: best,
        max_f1_threshold: best_thr,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(q: usize, r: Option<usize>, s: Option<f64>, thr: f64) -> Match {
        Match { query_index: q, reference_index: r, score: s, accepted: s.is_some_and(|s| s <= thr) }
    }

    #[test]
    fn parses_both_forms() {
        let p = Path::new("gt.csv");
        let a = GroundTruth::parse("query_index,reference_index\n0,3\n2,5\n", p).unwrap();
        assert_eq!(a.correct, vec![vec![3], vec![], vec![5]]);
        let b = GroundTruth::parse("0,1 2 3\n1,4\n", p).unwrap();
        assert_eq!(b.correct, vec![vec![1, 2, 3], vec![4]]);
        assert!(GroundTruth::parse("0,x\n", p).is_err());
        assert!(GroundTruth::parse("", p).is_err());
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
}
