//! Gaussian HMM with diagonal covariances, fitted by Baum-Welch: the place-categorisation model of
//! the paper's Section III-B (Garg et al., IROS 2017).
//!
//! This module owns the statistics of segmentation: log emissions, the log-space forward-backward
//! pass, the EM (Baum-Welch) M-step, a deterministic seeded initialisation (k-means++), restarts
//! and BIC. Each reference frame `t` is an observation `x_t` (D scene-attribute probabilities); its
//! label is the argmax of its posterior `gamma_t(i) = p(z_t = i | x_1..x_T)` (paper Eq. 7).
//! Turning labels into segments is [`super::segments_from_labels`].
//!
//! Where the formulas come from:
//! - E-step: Rabiner's forward-backward in log space, as hmmlearn 0.3.3 (`implementation="log"`);
//!   every recursion step subtracts its maximum before exponentiating (a logsumexp that returns
//!   `-inf` when every term is `-inf`). The log emission
//!   `-1/2 [D ln 2pi + sum_d ln var_d + sum_d (x_d - mu_d)^2 / var_d]` is never exponentiated
//!   (linear-space densities, as in Murphy's `mhmm_em`, underflow in 102-D). Expected transition
//!   counts use `xi_t(i,j) = gamma_t(i) a_ij b_j(x_t+1) beta_t+1(j) / sum_k (same)` (Murphy,
//!   *Machine Learning: a Probabilistic Perspective*, Sec. 17.4.3).
//! - M-step, [`VarianceRule::Hmmlearn`] (default): hmmlearn `GaussianHMM._do_mstep`, diag:
//!   `mu = sum g x / sum g`, `var = (covars_prior + sum g (x - mu)^2) / max(sum g, 1e-5)`;
//!   start = `gamma_1`; transitions = expected counts, row-normalised.
//!   [`VarianceRule::Murphy`]: Murphy's HMM toolbox (`mixgauss_Mstep`, which the paper used):
//!   `var = sum g (x - mu)^2 / sum g + cov_prior`.
//! - Robustness (in neither reference; docs/hmm-segmentation.md): a variance floor; a state with
//!   total weight < 1e-10 keeps its previous parameters (hmmlearn turns it into NaN); a transition
//!   row without expected counts keeps its previous row; NaN stops with an error; an M-step that
//!   loses log-likelihood beyond rounding is undone.
//! - Initialisation: k-means++ (Arthur & Vassilvitskii 2007) + Lloyd with scikit-learn's stopping
//!   rule, as hmmlearn's k-means means; variances = per-dimension sample variance (n-1) + 1e-3
//!   (hmmlearn's `min_covar`); uniform start; sticky transitions.
//!
//! Everything is single-threaded and seeded: results are bit-identical run to run.

use crate::rng::SplitMix64;
use serde::{Deserialize, Serialize};

/// `ln(2 pi)`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;
/// hmmlearn's `min_covar`: added to the data variance at initialisation only.
const INIT_MIN_COVAR: f64 = 1e-3;
/// hmmlearn's floor on the denominator of the diag variance update.
const MIN_VAR_DENOM: f64 = 1e-5;
/// A state with less total posterior weight keeps its previous parameters.
const DEAD_STATE_WEIGHT: f64 = 1e-10;
/// Relative drop in log-likelihood still counted as rounding.
const ROUNDING_SLACK: f64 = 1e-9;
/// scikit-learn KMeans: `max_iter` and `tol` (centre shift relative to the mean data variance).
const MAX_LLOYD: usize = 300;
const LLOYD_TOL: f64 = 1e-4;

/// How the M-step turns weighted squared deviations into variances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VarianceRule {
    /// hmmlearn 0.3.3 diag: `(covars_prior + sum g (x-mu)^2) / max(sum g, 1e-5)`.
    #[default]
    Hmmlearn,
    /// Murphy's `mixgauss_Mstep`: `sum g (x-mu)^2 / sum g + covars_prior`.
    Murphy,
}

/// Settings of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HmmParams {
    /// Number of hidden states N (the paper chose N by hand). Default 4, the crate's default.
    pub n_states: usize,
    /// Maximum number of EM iterations (M-steps). Default 100, as the hmmlearn reference fits.
    pub max_iter: usize,
    /// Stop when the gain in log p(X) is below `max(tol, tol_rel * |L|)`. Default 1e-3
    /// (docs/hmm-segmentation.md; hmmlearn's default is 1e-2). Set `tol` and `tol_rel` to
    /// `f64::NEG_INFINITY` to run exactly `max_iter` iterations (hmmlearn's `tol=-inf`).
    pub tol: f64,
    /// Relative part of the stopping rule (see `tol`). Default 1e-8 (docs/hmm-segmentation.md).
    pub tol_rel: f64,
    /// Fits from different seeds in [`fit`]; the best final log p(X) wins. Default 3
    /// (docs/hmm-segmentation.md: "a few restarts of the whole fit").
    pub restarts: usize,
    /// k-means++ runs per fit; the lowest within-cluster error wins. Default 5: half of
    /// scikit-learn's classic `n_init=10`, which keeps the init cheap at T = 40000 (with the 3
    /// restarts that is 15 k-means runs).
    pub kmeans_restarts: usize,
    /// Seed of the deterministic generator (splitmix64). Default 0.
    pub seed: u64,
    /// Variance prior: hmmlearn's `covars_prior`, Murphy's `cov_prior`. Default 0.01 (both).
    pub covars_prior: f64,
    /// Lower bound on every variance after an M-step. Default 1e-6 (docs/hmm-segmentation.md).
    pub var_floor: f64,
    /// Initial self-transition probability; the rest of a row is split evenly. Default 0.9
    /// (docs/hmm-segmentation.md, measured on the fixtures).
    pub self_transition_init: f64,
    /// Variance update. Default [`VarianceRule::Hmmlearn`] (the fixtures' reference).
    pub variance_rule: VarianceRule,
}

impl Default for HmmParams {
    fn default() -> Self {
        HmmParams {
            n_states: 4,
            max_iter: 100,
            tol: 1e-3,
            tol_rel: 1e-8,
            restarts: 3,
            kmeans_restarts: 5,
            seed: 0,
            covars_prior: 0.01,
            var_floor: 1e-6,
            self_transition_init: 0.9,
            variance_rule: VarianceRule::Hmmlearn,
        }
    }
}

/// A Gaussian HMM with diagonal covariances; matrices are row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaussianHmm {
    /// N, the hidden states (the paper's place categories).
    pub n_states: usize,
    /// D, the attributes per frame (102 for the SUN attributes of the paper).
    pub n_dims: usize,
    /// Initial state distribution, N.
    pub start: Vec<f64>,
    /// Transitions, N x N: `trans[i * N + j] = p(z_t+1 = j | z_t = i)`.
    pub trans: Vec<f64>,
    /// State means, N x D.
    pub means: Vec<f64>,
    /// State variances (covariance diagonals), N x D.
    pub vars: Vec<f64>,
}

/// The result of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HmmFit {
    /// The fitted model: the best of the restarts by final log-likelihood.
    pub model: GaussianHmm,
    /// log p(X) under `model`.
    pub log_likelihood: f64,
    /// log p(X) before each M-step (hmmlearn's `monitor_.history`); never decreases beyond rounding.
    pub history: Vec<f64>,
    /// M-steps run (`history.len()`).
    pub iterations: usize,
    /// Stopped by the gain rule (or an undone M-step), not by `max_iter`.
    pub converged: bool,
    /// Posteriors gamma, T x N, under `model`.
    pub posteriors: Vec<f64>,
    /// Posterior argmax per frame (paper Eq. 7); the lowest state wins ties.
    pub labels: Vec<usize>,
}

/// Why a fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HmmError {
    /// The observations are empty: no reference frame, or attribute vectors of no value. Give a
    /// reference with attributes.
    #[error("no observations (zero frames or zero dimensions)")]
    Empty,
    /// N = 0 was asked for: give at least one state (`segment.n_states`).
    #[error("the HMM needs at least one state")]
    ZeroStates,
    /// Fewer frames T than states N: lower N or use a longer reference traversal.
    #[error("{frames} frames are too few for {states} states")]
    TooFewFrames {
        /// T, the reference frames.
        frames: usize,
        /// N, the states asked for.
        states: usize,
    },
    /// An array of the wrong length, e.g. observations that are not T x D values; a caller's bug
    /// rather than the user's.
    #[error("{what}: expected {expected} values, got {got}")]
    Shape {
        /// Which array.
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        got: usize,
    },
    /// A NaN or infinite observation, parameter or log-likelihood: check the attribute vectors
    /// (the frame is named when it is an observation).
    #[error("non-finite {what}{}", frame.map(|t| format!(" at frame {t}")).unwrap_or_default())]
    NonFinite {
        /// What is not finite, e.g. "observation" or "log-likelihood (-inf)".
        what: String,
        /// The frame of a non-finite observation.
        frame: Option<usize>,
    },
    /// A given model that is not a valid HMM ([`GaussianHmm::validate`]): probabilities outside
    /// [0, 1] or not summing to 1, non-finite means, variances that are not positive.
    #[error("invalid HMM: {0}")]
    InvalidModel(String),
    /// [`HmmParams`] out of range (a prior, floor or tolerance that is negative or NaN, a
    /// self-transition outside [0, 1]).
    #[error("invalid HMM parameters: {0}")]
    InvalidParams(String),
}

impl GaussianHmm {
    /// Checks shapes and ranges: probability vectors (entries in [0, 1], sums within 1e-6 of 1),
    /// finite means, finite positive variances.
    pub fn validate(&self) -> Result<(), HmmError> {
        let (n, d) = (self.n_states, self.n_dims);
        if n == 0 {
            return Err(HmmError::ZeroStates);
        }
        if d == 0 {
            return Err(HmmError::Empty);
        }
        let shapes = [("start", &self.start, n), ("trans", &self.trans, n * n)];
        let shapes = shapes.into_iter().chain([("means", &self.means, n * d), ("vars", &self.vars, n * d)]);
        for (what, v, expected) in shapes {
            let got = v.len();
            if got != expected {
                return Err(HmmError::Shape { what, expected, got });
            }
        }
        let prob = |p: &[f64]| p.iter().all(|v| (0.0..=1.0).contains(v)) && (p.iter().sum::<f64>() - 1.0).abs() < 1e-6;
        let problem = if !prob(&self.start) {
            "start is not a probability vector"
        } else if !self.trans.chunks(n).all(prob) {
            "a transition row is not a probability vector"
        } else if !self.means.iter().all(|m| m.is_finite()) {
            "non-finite mean"
        } else if !self.vars.iter().all(|&v| v.is_finite() && v > 0.0) {
            "variances must be finite and > 0"
        } else {
            return Ok(());
        };
        Err(HmmError::InvalidModel(problem.into()))
    }
}

/// `sum_k w_k (a_k - b_k)^2`, with four accumulators so that it vectorises.
fn weighted_sq(a: &[f64], b: &[f64], w: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb, cw) = (a.chunks_exact(4), b.chunks_exact(4), w.chunks_exact(4));
    let tail = ca.remainder().iter().zip(cb.remainder()).zip(cw.remainder());
    let tail: f64 = tail.map(|((a, b), w)| (a - b) * (a - b) * w).sum();
    for ((a, b), w) in ca.zip(cb).zip(cw) {
        for k in 0..4 {
            acc[k] += (a[k] - b[k]) * (a[k] - b[k]) * w[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Log emission densities `ln N(x_t; mu_i, diag var_i)`, T x N.
///
/// # Panics
/// If `x.len() != t * model.n_dims` or the model's buffers have the wrong length
/// ([`GaussianHmm::validate`] checks them; [`fit_from`] returns errors instead).
pub fn log_emissions(model: &GaussianHmm, x: &[f64], t: usize) -> Vec<f64> {
    let mut out = vec![0.0; t * model.n_states];
    fill_log_emissions(model, x, t, &mut out);
    out
}

fn fill_log_emissions(model: &GaussianHmm, x: &[f64], t: usize, out: &mut [f64]) {
    let (n, d) = (model.n_states, model.n_dims);
    assert_eq!(x.len(), t * d, "log_emissions: x must hold t * n_dims values");
    let inv: Vec<f64> = model.vars.iter().map(|v| 1.0 / v).collect();
    let c: Vec<f64> =
        (model.vars.chunks(d)).map(|v| -0.5 * (d as f64 * LN_2PI + v.iter().map(|v| v.ln()).sum::<f64>())).collect();
    for (xt, row) in x.chunks(d).zip(out.chunks_mut(n)) {
        for (i, o) in row.iter_mut().enumerate() {
            let r = i * d..(i + 1) * d;
            *o = c[i] - 0.5 * weighted_sq(xt, &model.means[r.clone()], &inv[r]);
        }
    }
}

/// `(max, exp(v - max))` into `out`; `max` is `-inf` (and `out` zeros) when every term is `-inf`.
fn shifted_exp(v: &[f64], out: &mut [f64]) -> f64 {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let shift = if m == f64::NEG_INFINITY { 0.0 } else { m };
    out.iter_mut().zip(v).for_each(|(o, a)| *o = (a - shift).exp());
    m
}

/// `ln sum exp(v)`, `-inf` when every term is `-inf`.
fn logsumexp(v: &[f64], scratch: &mut [f64]) -> f64 {
    let m = shifted_exp(v, scratch);
    m + scratch.iter().sum::<f64>().ln()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

/// Buffers of one E-step (T x N: log emissions, alpha, beta, posteriors; N x N: expected
/// transition counts `xi`, transposed transitions `at`; N: scratch), allocated once per fit.
struct Work {
    logb: Vec<f64>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    post: Vec<f64>,
    xi: Vec<f64>,
    at: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
}

impl Work {
    fn new(t: usize, n: usize) -> Self {
        let (tn, nn, n1) = (vec![0.0; t * n], vec![0.0; n * n], vec![0.0; n]);
        let (logb, alpha, beta, post) = (tn.clone(), tn.clone(), tn.clone(), tn);
        let (xi, at, p, q) = (nn.clone(), nn, n1.clone(), n1);
        Work { logb, alpha, beta, post, xi, at, p, q }
    }

    /// Forward-backward in log space; fills posteriors and expected transition counts and
    /// returns log p(X). If log p(X) is `-inf` the posteriors are NaN.
    fn e_step(&mut self, model: &GaussianHmm, x: &[f64], t: usize) -> f64 {
        let (n, a) = (model.n_states, &model.trans);
        fill_log_emissions(model, x, t, &mut self.logb);
        for (k, v) in self.at.iter_mut().enumerate() {
            *v = a[(k % n) * n + k / n];
        }
        let at = &self.at;
        let (logb, alpha, beta, p) = (&self.logb, &mut self.alpha, &mut self.beta, &mut self.p);
        for ((o, s), b) in alpha.iter_mut().zip(&model.start).zip(logb) {
            *o = s.ln() + b;
        }
        // alpha_t(j) = m + ln sum_i exp(alpha_t-1(i) - m) a_ij + ln b_j(x_t)
        for s in 1..t {
            let (prev, cur) = alpha[(s - 1) * n..(s + 1) * n].split_at_mut(n);
            let m = shifted_exp(prev, p);
            for (j, c) in cur.iter_mut().enumerate() {
                *c = m + dot(p, &at[j * n..(j + 1) * n]).ln() + logb[s * n + j];
            }
        }
        let ll = logsumexp(&alpha[(t - 1) * n..], p);
        // beta_t(i) = m + ln sum_j a_ij exp(ln b_j(x_t+1) + beta_t+1(j) - m)
        beta[(t - 1) * n..].fill(0.0);
        for s in (0..t - 1).rev() {
            let (cur, next) = beta[s * n..(s + 2) * n].split_at_mut(n);
            for (j, v) in self.q.iter_mut().enumerate() {
                *v = logb[(s + 1) * n + j] + next[j];
            }
            let m = shifted_exp(&self.q, p);
            for (i, c) in cur.iter_mut().enumerate() {
                *c = m + dot(&a[i * n..(i + 1) * n], p).ln();
            }
        }
        self.xi.fill(0.0);
        if ll == f64::NEG_INFINITY || ll.is_nan() {
            self.post.fill(f64::NAN);
            return ll;
        }
        for (s, row) in self.post.chunks_mut(n).enumerate() {
            for ((o, a), b) in row.iter_mut().zip(&alpha[s * n..]).zip(&beta[s * n..]) {
                *o = a + b;
            }
            shifted_exp(row, p);
            let z: f64 = p.iter().sum();
            row.iter_mut().zip(p.iter()).for_each(|(o, e)| *o = e / z);
        }
        // xi_t(i, j) = gamma_t(i) a_ij q_j / sum_k a_ik q_k, q_j = exp(ln b_j + beta_t+1(j) - m)
        for s in 0..t - 1 {
            for (j, v) in self.q.iter_mut().enumerate() {
                *v = logb[(s + 1) * n + j] + beta[(s + 1) * n + j];
            }
            shifted_exp(&self.q, p);
            for i in (0..n).filter(|&i| self.post[s * n + i] > 0.0) {
                let row = &a[i * n..(i + 1) * n];
                let g = self.post[s * n + i] / dot(row, p);
                let xi = self.xi[i * n..(i + 1) * n].iter_mut().zip(row).zip(p.iter());
                xi.for_each(|((x, a), p)| *x += g * a * p);
            }
        }
        ll
    }

    /// Re-estimates `model` from the posteriors and transition counts of the last E-step.
    fn m_step(&self, model: &mut GaussianHmm, x: &[f64], prm: &HmmParams) -> Result<(), HmmError> {
        let (n, d) = (model.n_states, model.n_dims);
        let (mut w, mut sum, mut sq) = (vec![0.0; n], vec![0.0; n * d], vec![0.0; n * d]);
        for (g, xt) in self.post.chunks(n).zip(x.chunks(d)) {
            for i in (0..n).filter(|&i| g[i] != 0.0) {
                w[i] += g[i];
                let acc = sum[i * d..(i + 1) * d].iter_mut().zip(xt);
                acc.for_each(|(s, v)| *s += g[i] * v);
            }
        }
        let live: Vec<usize> = (0..n).filter(|&i| w[i] >= DEAD_STATE_WEIGHT).collect();
        for &i in &live {
            let mu = model.means[i * d..(i + 1) * d].iter_mut().zip(&sum[i * d..]);
            mu.for_each(|(m, s)| *m = s / w[i]);
        }
        for (g, xt) in self.post.chunks(n).zip(x.chunks(d)) {
            for &i in live.iter().filter(|&&i| g[i] != 0.0) {
                let acc = sq[i * d..(i + 1) * d].iter_mut().zip(xt);
                let mu = &model.means[i * d..(i + 1) * d];
                acc.zip(mu).for_each(|((s, v), m)| *s += g[i] * (v - m) * (v - m));
            }
        }
        for &i in &live {
            for (v, s) in model.vars[i * d..(i + 1) * d].iter_mut().zip(&sq[i * d..]) {
                let raw = match prm.variance_rule {
                    VarianceRule::Hmmlearn => (prm.covars_prior + s) / w[i].max(MIN_VAR_DENOM),
                    VarianceRule::Murphy => s / w[i] + prm.covars_prior,
                };
                *v = raw.max(prm.var_floor);
            }
        }
        let rows = std::iter::once((&mut model.start[..], &self.post[..n]))
            .chain(model.trans.chunks_mut(n).zip(self.xi.chunks(n)));
        for (row, counts) in rows {
            let total: f64 = counts.iter().sum();
            if total > 0.0 {
                row.iter_mut().zip(counts).for_each(|(p, c)| *p = c / total);
            }
        }
        let all = [&model.start, &model.trans, &model.means, &model.vars];
        if all.iter().any(|v| v.iter().any(|p| !p.is_finite())) {
            let what = "parameter after the M-step".into();
            return Err(HmmError::NonFinite { what, frame: None });
        }
        Ok(())
    }
}

/// Validates the data (shape, finiteness, `t >= n`) and the settings.
fn check(x: &[f64], t: usize, d: usize, n: usize, p: &HmmParams) -> Result<(), HmmError> {
    if n == 0 {
        return Err(HmmError::ZeroStates);
    }
    if t == 0 || d == 0 {
        return Err(HmmError::Empty);
    }
    if x.len() != t * d {
        let (what, expected, got) = ("observations (t * d)", t * d, x.len());
        return Err(HmmError::Shape { what, expected, got });
    }
    if t < n {
        return Err(HmmError::TooFewFrames { frames: t, states: n });
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        let what = "observation".into();
        return Err(HmmError::NonFinite { what, frame: Some(i / d) });
    }
    let problem = if !(p.covars_prior.is_finite() && p.covars_prior >= 0.0) {
        "covars_prior must be finite and >= 0"
    } else if !(p.var_floor.is_finite() && p.var_floor >= 0.0) {
        "var_floor must be finite and >= 0"
    } else if !(0.0..=1.0).contains(&p.self_transition_init) {
        "self_transition_init must be in [0, 1]"
    } else if p.tol.is_nan() || p.tol_rel.is_nan() {
        "tol and tol_rel must not be NaN"
    } else {
        return Ok(());
    };
    Err(HmmError::InvalidParams(problem.into()))
}

fn finite(ll: f64) -> Result<f64, HmmError> {
    let what = || format!("log-likelihood ({ll})");
    let err = || HmmError::NonFinite { what: what(), frame: None };
    ll.is_finite().then_some(ll).ok_or_else(err)
}

/// Forward-backward in log space: `(log p(X), posteriors T x N)`. If no state path has positive
/// probability, log p(X) is `-inf` and the posteriors are NaN.
///
/// # Panics
/// On wrong buffer lengths, as [`log_emissions`].
pub fn forward_backward(model: &GaussianHmm, x: &[f64], t: usize) -> (f64, Vec<f64>) {
    if t == 0 {
        return (0.0, Vec::new());
    }
    let mut w = Work::new(t, model.n_states);
    let ll = w.e_step(model, x, t);
    (ll, w.post)
}

/// The most likely hidden state sequence under `model` (Viterbi, in log space): the paper's
/// "most likely hidden state sequence", and hmmlearn's `decode(algorithm="viterbi")`. Returns
/// the path and its log probability `ln p(X, Z)`; ties go to the lower state. T = 0 gives an
/// empty path and 0.
///
/// # Panics
/// On wrong buffer lengths, as [`log_emissions`].
pub fn viterbi(model: &GaussianHmm, x: &[f64], t: usize) -> (Vec<usize>, f64) {
    let n = model.n_states;
    if t == 0 || n == 0 {
        return (Vec::new(), 0.0);
    }
    let e = log_emissions(model, x, t);
    let ln_trans: Vec<f64> = model.trans.iter().map(|p| p.ln()).collect();
    // delta[i]: the best log probability of a path ending in state i at the current frame;
    // back[s * n + j]: the state before j on that path at frame s.
    let mut delta: Vec<f64> = (0..n).map(|i| model.start[i].ln() + e[i]).collect();
    let mut back = vec![0usize; t * n];
    let mut next = vec![0f64; n];
    for s in 1..t {
        for j in 0..n {
            let (mut best, mut arg) = (f64::NEG_INFINITY, 0);
            for i in 0..n {
                let v = delta[i] + ln_trans[i * n + j];
                if v > best {
                    (best, arg) = (v, i);
                }
            }
            next[j] = best + e[s * n + j];
            back[s * n + j] = arg;
        }
        std::mem::swap(&mut delta, &mut next);
    }
    let last = (0..n).fold(0, |b, i| if delta[i] > delta[b] { i } else { b });
    let mut path = vec![last; t];
    for s in (1..t).rev() {
        path[s - 1] = back[s * n + path[s]];
    }
    (path, delta[last])
}

/// One Baum-Welch iteration: E-step under `model`, then the M-step in place. Returns log p(X)
/// under the model *before* the update (hmmlearn's convention).
pub fn em_step(model: &mut GaussianHmm, x: &[f64], t: usize, params: &HmmParams) -> Result<f64, HmmError> {
    model.validate()?;
    check(x, t, model.n_dims, model.n_states, params)?;
    let mut w = Work::new(t, model.n_states);
    let ll = finite(w.e_step(model, x, t))?;
    w.m_step(model, x, params)?;
    Ok(ll)
}

/// Baum-Welch from `init` until the gain in log p(X) falls below `max(tol, tol_rel |L|)` or
/// `max_iter` M-steps have run. An M-step that loses more than rounding (1e-9 |L|) is undone and
/// the fit stops there.
pub fn fit_from(init: &GaussianHmm, x: &[f64], t: usize, params: &HmmParams) -> Result<HmmFit, HmmError> {
    init.validate()?;
    check(x, t, init.n_dims, init.n_states, params)?;
    let n = init.n_states;
    let (mut model, mut prev) = (init.clone(), init.clone());
    let mut w = Work::new(t, n);
    let mut ll = finite(w.e_step(&model, x, t))?;
    let mut history: Vec<f64> = Vec::new();
    let mut converged = false;
    while history.len() < params.max_iter {
        prev.clone_from(&model);
        w.m_step(&mut model, x, params)?;
        let small_gain = history.last().is_some_and(|&last| ll - last < params.tol.max(params.tol_rel * ll.abs()));
        history.push(ll);
        let next = finite(w.e_step(&model, x, t))?;
        if next < ll - ROUNDING_SLACK * ll.abs().max(1.0) {
            model.clone_from(&prev);
            ll = finite(w.e_step(&model, x, t))?;
            converged = true;
            break;
        }
        ll = next;
        if small_gain {
            converged = true;
            break;
        }
    }
    let labels = (w.post.chunks(n)).map(|g| (0..n).fold(0, |b, i| if g[i] > g[b] { i } else { b })).collect();
    Ok(HmmFit { model, log_likelihood: ll, iterations: history.len(), history, converged, posteriors: w.post, labels })
}

/// Fits `params.n_states` states to `t` frames of `d` dimensions (`x` row-major, T x D):
/// `params.restarts` fits from the deterministic initialisation with different seeds; the best
/// final log p(X) wins (the earliest restart on ties). Fails only if every restart fails.
pub fn fit(x: &[f64], t: usize, d: usize, params: &HmmParams) -> Result<HmmFit, HmmError> {
    check(x, t, d, params.n_states, params)?;
    let mut seeds = SplitMix64::new(params.seed);
    let (mut best, mut first_err): (Option<HmmFit>, _) = (None, None);
    for _ in 0..params.restarts.max(1) {
        let init = initial_model(x, t, d, params, &mut SplitMix64::new(seeds.next_u64()));
        match fit_from(&init, x, t, params) {
            Ok(f) if best.as_ref().is_none_or(|b| f.log_likelihood > b.log_likelihood) => best = Some(f),
            Ok(_) => {}
            Err(e) => _ = first_err.get_or_insert(e),
        }
    }
    best.ok_or_else(|| first_err.unwrap_or(HmmError::Empty))
}

/// Bayesian information criterion `-2 L + p ln T`, with hmmlearn's count of the free parameters
/// of a diagonal HMM: `p = (N-1) + N(N-1) + N D + N D`.
pub fn bic(fit: &HmmFit, t: usize) -> f64 {
    let (n, d) = (fit.model.n_states as f64, fit.model.n_dims as f64);
    let p = (n - 1.0) + n * (n - 1.0) + 2.0 * n * d;
    -2.0 * fit.log_likelihood + p * (t as f64).ln()
}

/// The deterministic initialisation: k-means++ means, data variance + 1e-3, uniform start,
/// sticky transitions.
fn initial_model(x: &[f64], t: usize, d: usize, p: &HmmParams, rng: &mut SplitMix64) -> GaussianHmm {
    let n = p.n_states;
    let (mut mean, mut var) = (vec![0.0; d], vec![0.0; d]);
    for xt in x.chunks(d) {
        mean.iter_mut().zip(xt).for_each(|(m, v)| *m += v);
    }
    mean.iter_mut().for_each(|m| *m /= t as f64);
    for xt in x.chunks(d) {
        let dev = var.iter_mut().zip(xt).zip(&mean);
        dev.for_each(|((s, v), m)| *s += (v - m) * (v - m));
    }
    var.iter_mut().for_each(|s| *s /= (t.max(2) - 1) as f64);
    let tol = LLOYD_TOL * var.iter().sum::<f64>() / d as f64;
    let means = kmeans(x, d, n, p.kmeans_restarts.max(1), tol, rng);
    let var: Vec<f64> = var.iter().map(|v| (v + INIT_MIN_COVAR).max(p.var_floor)).collect();
    let stay = if n > 1 { p.self_transition_init } else { 1.0 };
    let off = (1.0 - stay) / (n.max(2) - 1) as f64;
    let trans = (0..n * n).map(|k| if k / n == k % n { stay } else { off });
    GaussianHmm {
        n_states: n,
        n_dims: d,
        start: vec![1.0 / n as f64; n],
        trans: trans.collect(),
        means,
        vars: var.repeat(n),
    }
}

/// Best of `runs` k-means++ + Lloyd runs (lowest within-cluster squared error, earliest on ties);
/// returns k x d centres.
fn kmeans(x: &[f64], d: usize, k: usize, runs: usize, tol: f64, rng: &mut SplitMix64) -> Vec<f64> {
    let ones = vec![1.0; k * d]; // unit weights, long enough for a whole set of centres
    let mut best: Option<(f64, Vec<f64>)> = None;
    for _ in 0..runs {
        let mut c = kmeans_pp(x, d, k, &ones, rng);
        let err = lloyd(x, d, &mut c, tol, &ones);
        if best.as_ref().is_none_or(|(e, _)| err < *e) {
            best = Some((err, c));
        }
    }
    best.map(|(_, c)| c).unwrap_or_default()
}

/// k-means++ seeding: the first centre uniformly, each next one with probability proportional
/// to the squared distance to the nearest chosen centre.
fn kmeans_pp(x: &[f64], d: usize, k: usize, ones: &[f64], rng: &mut SplitMix64) -> Vec<f64> {
    let t = x.len() / d;
    let mut centres = Vec::with_capacity(k * d);
    let mut dist = vec![f64::INFINITY; t];
    for c in 0..k {
        let total: f64 = dist.iter().sum();
        let pick = if c > 0 && total > 0.0 {
            let (u, mut acc) = (rng.next_f64() * total, 0.0);
            let last = dist.iter().rposition(|&v| v > 0.0).unwrap_or(0);
            let hit = dist.iter().position(|&v| {
                acc += v;
                v > 0.0 && u < acc
            });
            hit.unwrap_or(last)
        } else {
            rng.below(t)
        };
        let c = &x[pick * d..(pick + 1) * d];
        for (dv, p) in dist.iter_mut().zip(x.chunks(d)) {
            *dv = dv.min(weighted_sq(p, c, ones));
        }
        centres.extend_from_slice(c);
    }
    centres
}

/// Lloyd iterations until no assignment changes or the centres move less than `tol` in total
/// squared distance (scikit-learn's rule); an empty cluster moves to the point farthest from its
/// centre. Returns the within-cluster squared error of the final assignment.
fn lloyd(x: &[f64], d: usize, centres: &mut [f64], tol: f64, ones: &[f64]) -> f64 {
    let (t, k) = (x.len() / d, centres.len() / d);
    let (mut assign, mut dist) = (vec![usize::MAX; t], vec![0.0; t]);
    let (mut iter, mut small_shift) = (0, false);
    loop {
        let (mut changed, mut err) = (false, 0.0);
        for (p, xp) in x.chunks(d).enumerate() {
            let (mut bi, mut bd) = (0, f64::INFINITY);
            for (c, cv) in centres.chunks(d).enumerate() {
                let dd = weighted_sq(xp, cv, ones);
                if dd < bd {
                    (bi, bd) = (c, dd);
                }
            }
            changed |= assign[p] != bi;
            (assign[p], dist[p]) = (bi, bd);
            err += bd;
        }
        if !changed || small_shift || iter == MAX_LLOYD {
            return err;
        }
        iter += 1;
        let old = centres.to_vec();
        let mut count = vec![0usize; k];
        centres.fill(0.0);
        for (xp, &a) in x.chunks(d).zip(&assign) {
            count[a] += 1;
            let c = centres[a * d..(a + 1) * d].iter_mut().zip(xp);
            c.for_each(|(c, v)| *c += v);
        }
        for (c, &cnt) in count.iter().enumerate() {
            let row = &mut centres[c * d..(c + 1) * d];
            if cnt > 0 {
                row.iter_mut().for_each(|v| *v /= cnt as f64);
            } else {
                let far = (0..t).fold(0, |b, p| if dist[p] > dist[b] { p } else { b });
                dist[far] = 0.0;
                row.copy_from_slice(&x[far * d..(far + 1) * d]);
            }
        }
        small_shift = weighted_sq(&old, centres, ones) <= tol;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// T x D frames: 0.2 + noise before `switch`, 0.8 + noise after (noise uniform in +-0.1).
    fn two_regimes(t: usize, d: usize, switch: usize) -> Vec<f64> {
        let mut rng = SplitMix64::new(7);
        let base = |k: usize| if k / d < switch { 0.2 } else { 0.8 };
        (0..t * d).map(|k| base(k) + 0.2 * (rng.next_f64() - 0.5)).collect()
    }

    fn params(n: usize) -> HmmParams {
        HmmParams { n_states: n, ..HmmParams::default() }
    }

    #[test]
    fn logsumexp_handles_infinities() {
        let (ninf, mut s) = (f64::NEG_INFINITY, [0.0; 2]);
        assert_eq!(logsumexp(&[ninf, ninf], &mut s), ninf);
        assert_eq!(logsumexp(&[0.0, ninf], &mut s), 0.0);
        assert!((logsumexp(&[1e3, 1e3], &mut s) - (1e3 + 2f64.ln())).abs() < 1e-12);
    }

    #[test]
    fn two_regimes_are_recovered() {
        let (t, d) = (200, 5);
        let f = fit(&two_regimes(t, d, 120), t, d, &params(2)).unwrap();
        let first = f.labels[0];
        assert!((0..t).all(|s| (f.labels[s] == first) == (s < 120)));
        assert!(f.history.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()));
        assert!(f.converged);
        let m = &f.model.means[first * d..(first + 1) * d];
        assert!(m.iter().all(|v| (v - 0.2).abs() < 0.03), "{m:?}");
    }

    #[test]
    fn one_state_is_the_sample_gaussian() {
        let (t, d) = (50, 3);
        let x = two_regimes(t, d, 25);
        let f = fit(&x, t, d, &params(1)).unwrap();
        assert_eq!((&f.model.trans[..], &f.model.start[..]), (&[1.0][..], &[1.0][..]));
        assert!(f.labels.iter().all(|&l| l == 0));
        for j in 0..d {
            let mean = (0..t).map(|s| x[s * d + j]).sum::<f64>() / t as f64;
            let ss: f64 = (0..t).map(|s| (x[s * d + j] - mean).powi(2)).sum();
            assert!((f.model.means[j] - mean).abs() < 1e-12);
            assert!((f.model.vars[j] - (0.01 + ss) / t as f64).abs() < 1e-12);
        }
        let direct: f64 = log_emissions(&f.model, &x, t).iter().sum();
        assert!((f.log_likelihood - direct).abs() < 1e-9 * direct.abs());
    }

    #[test]
    fn errors() {
        let x = two_regimes(3, 2, 1);
        let too_few = HmmError::TooFewFrames { frames: 3, states: 4 };
        assert_eq!(fit(&x, 3, 2, &params(4)), Err(too_few));
        assert_eq!(fit(&x, 3, 2, &params(0)), Err(HmmError::ZeroStates));
        assert_eq!(fit(&[], 0, 2, &params(1)), Err(HmmError::Empty));
        assert!(matches!(fit(&x, 2, 2, &params(1)), Err(HmmError::Shape { .. })));
        let mut y = x.clone();
        y[3] = f64::NAN;
        let e = fit(&y, 3, 2, &params(1)).unwrap_err();
        assert_eq!(e.to_string(), "non-finite observation at frame 1");
        let bad = HmmParams { covars_prior: -1.0, ..params(1) };
        assert!(matches!(fit(&x, 3, 2, &bad), Err(HmmError::InvalidParams(_))));
    }

    #[test]
    fn dead_state_keeps_its_parameters() {
        let (t, d) = (100, 4);
        let x = two_regimes(t, d, 50);
        let mut m = GaussianHmm {
            n_states: 3,
            n_dims: d,
            start: vec![0.5, 0.5, 0.0],
            trans: vec![0.9, 0.1, 0.0, 0.1, 0.9, 0.0, 0.0, 0.0, 1.0],
            means: [vec![0.2; d], vec![0.8; d], vec![50.0; d]].concat(),
            vars: vec![0.01; 3 * d],
        };
        assert!(em_step(&mut m, &x, t, &params(3)).unwrap().is_finite());
        assert_eq!((&m.means[2 * d..], &m.trans[6..]), (&[50.0; 4][..], &[0.0, 0.0, 1.0][..]));
        let f = fit_from(&m, &x, t, &params(3)).unwrap();
        assert!(f.log_likelihood.is_finite() && f.model.means.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn identical_frames_stay_finite() {
        let f = fit(&[0.5; 40], 20, 2, &params(3)).unwrap();
        assert!(f.log_likelihood.is_finite() && f.labels.iter().all(|&l| l == 0));
    }

    #[test]
    fn deterministic() {
        let (t, d) = (150, 6);
        let x = two_regimes(t, d, 40);
        let (a, b) = (fit(&x, t, d, &params(3)), fit(&x, t, d, &params(3)));
        assert_eq!(a.unwrap(), b.unwrap()); // no NaN inside, so == is bitwise here
    }

    /// Viterbi against every path of a small model (3 states, 6 frames: 729 paths).
    #[test]
    fn viterbi_finds_the_most_likely_path() {
        let model = GaussianHmm {
            n_states: 3,
            n_dims: 1,
            start: vec![0.5, 0.3, 0.2],
            trans: vec![0.8, 0.1, 0.1, 0.2, 0.6, 0.2, 0.3, 0.3, 0.4],
            means: vec![0.0, 1.0, 2.0],
            vars: vec![0.5, 0.4, 0.9],
        };
        let x = [0.1, 0.9, 1.2, 2.2, 0.4, 1.9];
        let e = log_emissions(&model, &x, 6);
        let mut best = (f64::NEG_INFINITY, vec![]);
        for code in 0..3usize.pow(6) {
            let path: Vec<usize> = (0..6).map(|s| code / 3usize.pow(s) % 3).collect();
            let mut lp = model.start[path[0]].ln() + e[path[0]];
            for s in 1..6 {
                lp += model.trans[path[s - 1] * 3 + path[s]].ln() + e[s * 3 + path[s]];
            }
            if lp > best.0 {
                best = (lp, path);
            }
        }
        let (path, lp) = viterbi(&model, &x, 6);
        assert_eq!(path, best.1);
        assert!((lp - best.0).abs() < 1e-12, "{lp} vs {}", best.0);
        assert_eq!(viterbi(&model, &[], 0), (vec![], 0.0));
    }
}
