//! Choosing the number of HMM states N (`--states auto`) and the scores the candidates are
//! compared by.
//!
//! The paper chose N by hand and names cross-validation (its ref. 22) and the infinite HMM as
//! ways to choose it (Garg et al. 2017, Section III-B). Three scores are computed here:
//!
//! - BIC `-2 L + p ln T` ([`super::hmm::bic`]; Schwarz 1978);
//! - ICL-BIC `BIC + 2 sum_t H(gamma_t)`, the BIC plus twice the entropy of the posteriors
//!   (Biernacki, Celeux & Govaert 2000, Eq. 13 with soft assignments);
//! - the held-out log-likelihood on blocks of consecutive frames ([`heldout_log_likelihood`]):
//!   K-fold cross-validation where fold k holds every K-th block of `block` consecutive frames
//!   (blocked cross-validation for dependent data; Burman, Chow & Nolan 1994, Racine 2000). The
//!   model is fitted on the other folds' frames in order, and each held-out block is scored with
//!   the forward algorithm from a uniform start.
//!
//! BIC and ICL count frames as independent; on temporally correlated frames (video) they keep
//! improving with N (`../shared/docs/hmm-segmentation.md`). A held-out block longer than the
//! correlation time is not predicted by states that only fit the drift of the training frames,
//! so the held-out likelihood stops growing where the states stop describing places.
//! `tools/segment_selection.rs` measures the three on the fixtures and synthetic drives.

use super::hmm::{self, HmmError, HmmFit, HmmParams};
use super::segments_from_labels;

/// How `--states auto` scores a candidate N.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Criterion {
    /// Lowest BIC.
    Bic,
    /// Lowest ICL-BIC.
    Icl,
    /// Highest held-out log-likelihood, `folds` folds of blocks of `block` frames (`None`:
    /// contiguous folds, `ceil(T / folds)` frames each).
    HeldOut {
        /// K, the folds.
        folds: usize,
        /// Frames per block; `None`: contiguous folds.
        block: Option<usize>,
    },
}

/// The criterion of `--states auto`: 5 folds of interleaved 20-frame blocks, the best of the
/// candidates measured by `tools/segment_selection.rs` (docs/pipeline.md, "Choosing N"). Contiguous folds
/// hold out whole places and under-pick; BIC and ICL over-pick on correlated noise.
pub const DEFAULT_CRITERION: Criterion = Criterion::HeldOut { folds: DEFAULT_FOLDS, block: Some(DEFAULT_BLOCK) };
/// Folds of the default criterion.
pub const DEFAULT_FOLDS: usize = 5;
/// Block length (frames) of the default criterion.
pub const DEFAULT_BLOCK: usize = 20;

impl Criterion {
    /// The criterion's name in the run metadata and `tools/segment_selection.rs`, e.g.
    /// `heldout-5-fold-blocks-20`.
    pub fn name(self) -> String {
        match self {
            Criterion::Bic => "bic".into(),
            Criterion::Icl => "icl".into(),
            Criterion::HeldOut { folds, block: None } => format!("heldout-{folds}-fold"),
            Criterion::HeldOut { folds, block: Some(b) } => format!("heldout-{folds}-fold-blocks-{b}"),
        }
    }
}

/// One N tried by `--states auto`.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// N, the states of this fit.
    pub n_states: usize,
    /// Log-likelihood of the fit on all frames.
    pub log_likelihood: f64,
    /// BIC of the fit, `-2 L + p ln T` ([`hmm::bic`]); lower is better.
    pub bic: f64,
    /// ICL-BIC of the fit, BIC plus twice the posterior entropy ([`icl`]); lower is better.
    pub icl: f64,
    /// Held-out log-likelihood (only with [`Criterion::HeldOut`]).
    pub heldout: Option<f64>,
    /// Number of runs of the posterior-argmax labels (before any merging).
    pub runs: usize,
    /// The shortest of those runs.
    pub shortest_run: usize,
}

impl Candidate {
    /// The score to minimise under `criterion`.
    fn cost(&self, criterion: Criterion) -> f64 {
        match criterion {
            Criterion::Bic => self.bic,
            Criterion::Icl => self.icl,
            Criterion::HeldOut { .. } => -self.heldout.unwrap_or(f64::NEG_INFINITY),
        }
    }
}

/// ICL-BIC: `BIC + 2 sum_t sum_i -gamma_t(i) ln gamma_t(i)` (Biernacki et al. 2000).
pub fn icl(fit: &HmmFit, t: usize) -> f64 {
    let entropy: f64 = fit.posteriors.iter().filter(|&&g| g > 0.0).map(|&g| -g * g.ln()).sum();
    hmm::bic(fit, t) + 2.0 * entropy
}

/// Fold of frame `i`: blocks of `block` frames dealt round-robin to `folds` folds.
fn fold_of(i: usize, block: usize, folds: usize) -> usize {
    (i / block) % folds
}

/// Held-out log-likelihood of `params.n_states` states: for each fold, fit on the frames of the
/// other folds (kept in order, as one sequence) and add the forward log-likelihood of each
/// maximal run of the fold's frames under that model with a uniform start distribution.
/// `block = None`: contiguous folds of `ceil(t / folds)` frames. A fold without training frames
/// (all of a traversal of at most `block` frames) is skipped, so such a traversal scores 0 for
/// every N and [`choose`] takes N = 1.
pub fn heldout_log_likelihood(
    x: &[f64],
    t: usize,
    d: usize,
    params: &HmmParams,
    folds: usize,
    block: Option<usize>,
) -> Result<f64, HmmError> {
    let folds = folds.max(2);
    let block = block.unwrap_or(t.div_ceil(folds)).max(1);
    let mut total = 0.0;
    for k in 0..folds {
        let train: Vec<f64> = (0..t)
            .filter(|&i| fold_of(i, block, folds) != k)
            .flat_map(|i| x[i * d..(i + 1) * d].iter().copied())
            .collect();
        let tt = train.len() / d;
        if tt == t || tt == 0 {
            continue; // an empty fold, or nothing to train on (t <= block: every N scores 0, N = 1 wins)
        }
        let mut model = hmm::fit(&train, tt, d, params)?.model;
        let n = model.n_states;
        model.start = vec![1.0 / n as f64; n];
        let mut i = 0;
        while i < t {
            if fold_of(i, block, folds) != k {
                i += 1;
                continue;
            }
            let start = i;
            while i < t && fold_of(i, block, folds) == k {
                i += 1;
            }
            let (ll, _) = hmm::forward_backward(&model, &x[start * d..i * d], i - start);
            if !ll.is_finite() {
                return Err(HmmError::NonFinite {
                    what: format!("held-out log-likelihood ({ll})"),
                    frame: Some(start),
                });
            }
            total += ll;
        }
    }
    Ok(total)
}

/// Fits N = 1..=`max_states` on all frames (each with the usual restarts), scores each by
/// `criterion`, and returns the best fit (the smallest N on ties), every candidate in order, and
/// the index of the chosen one. Stops at the first N whose fit fails for lack of frames (N = 1
/// must fit).
pub fn choose(
    x: &[f64],
    t: usize,
    d: usize,
    params: &HmmParams,
    max_states: usize,
    criterion: Criterion,
) -> Result<(HmmFit, Vec<Candidate>, usize), HmmError> {
    let mut fits = Vec::new();
    let mut table: Vec<Candidate> = Vec::new();
    for n in 1..=max_states.max(1) {
        let p = HmmParams { n_states: n, ..params.clone() };
        let scored = hmm::fit(x, t, d, &p).and_then(|fit| {
            let heldout = match criterion {
                Criterion::HeldOut { folds, block } => Some(heldout_log_likelihood(x, t, d, &p, folds, block)?),
                _ => None,
            };
            Ok((fit, heldout))
        });
        let (fit, heldout) = match scored {
            Ok(f) => f,
            Err(e) if n == 1 => return Err(e),
            Err(e) => {
                log::info!("choosing N: stopping at N = {n}: {e}");
                break;
            }
        };
        let runs = segments_from_labels(&fit.labels);
        table.push(Candidate {
            n_states: n,
            log_likelihood: fit.log_likelihood,
            bic: hmm::bic(&fit, t),
            icl: icl(&fit, t),
            heldout,
            runs: runs.len(),
            shortest_run: runs.iter().map(|s| s.len()).min().unwrap_or(0),
        });
        fits.push(fit);
    }
    let best = (0..table.len())
        .min_by(|&a, &b| table[a].cost(criterion).total_cmp(&table[b].cost(criterion)).then(a.cmp(&b)))
        .unwrap_or(0);
    Ok((fits.swap_remove(best), table, best))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_traversal_shorter_than_a_block_gets_one_state() {
        let x: Vec<f64> = (0..15).map(|i| if i < 8 { 0.1 } else { 0.9 } + 0.01 * (i % 3) as f64).collect();
        let p = HmmParams::default();
        assert_eq!(heldout_log_likelihood(&x, 15, 1, &p, 5, Some(20)), Ok(0.0));
        let (fit, table, best) = choose(&x, 15, 1, &p, 3, DEFAULT_CRITERION).unwrap();
        assert_eq!((fit.model.n_states, best, table.len()), (1, 0, 3));
    }

    #[test]
    fn folds_deal_blocks_round_robin() {
        let f: Vec<usize> = (0..10).map(|i| fold_of(i, 2, 3)).collect();
        assert_eq!(f, vec![0, 0, 1, 1, 2, 2, 0, 0, 1, 1]);
    }
}
