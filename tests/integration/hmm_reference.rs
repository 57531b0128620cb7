//! Cross-checks `semseq::segment::hmm` against the hmmlearn 0.3.3 / Murphy-style fixtures in
//! `../shared/reference/hmm` (made by its `reference_experiment.py`). Run with `--nocapture` to
//! see the achieved tolerances.

use crate::common;

use semseq::segment::hmm::*;
use serde_json::Value;
use std::path::PathBuf;

/// The fixture folder, or `None` (with a notice) when it is absent outside CI.
fn fixtures() -> Option<PathBuf> {
    common::shared("reference/hmm")
}

/// Row-major T x D data from a headerless CSV: (values, T, D).
fn read_csv(dir: &std::path::Path, name: &str) -> (Vec<f64>, usize, usize) {
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect();
    let d = rows[0].len();
    assert!(rows.iter().all(|r| r.len() == d));
    (rows.concat(), rows.len(), d)
}

fn json(dir: &std::path::Path, name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join(name)).unwrap()).unwrap()
}

/// Nested JSON arrays flattened row-major; `null` becomes NaN.
fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        Value::Null => vec![f64::NAN],
        other => vec![other.as_f64().unwrap()],
    }
}

fn labels(v: &Value) -> Vec<usize> {
    flat(v).iter().map(|&l| l as usize).collect()
}

/// A model from a fixture's {startprob, transmat, means, covars_diag}.
fn model(p: &Value) -> GaussianHmm {
    let start = flat(&p["startprob"]);
    let n = start.len();
    let means = flat(&p["means"]);
    GaussianHmm {
        n_states: n,
        n_dims: means.len() / n,
        start,
        trans: flat(&p["transmat"]),
        means,
        vars: flat(&p["covars_diag"]),
    }
}

fn max_abs(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(f64::MIN_POSITIVE)).fold(0.0, f64::max)
}

/// First frame of every new run of labels (the fixtures' `boundaries`).
fn boundaries(labels: &[usize]) -> Vec<usize> {
    (1..labels.len()).filter(|&t| labels[t] != labels[t - 1]).collect()
}

/// hmmlearn's A config: exactly `n` iterations (tol = -inf), covars_prior 0.01.
fn exact_iters(n: usize) -> HmmParams {
    HmmParams { max_iter: n, tol: f64::NEG_INFINITY, tol_rel: f64::NEG_INFINITY, ..HmmParams::default() }
}

#[test]
fn a_fixed_init_estep_matches_hmmlearn() {
    let Some(dir) = fixtures() else { return };
    let (x, t, _) = read_csv(&dir, "data.csv");
    let m = model(&json(&dir, "A_fixed_init/init_params.json"));
    let e = json(&dir, "A_fixed_init/estep_at_init.json");
    let (ll, post) = forward_backward(&m, &x, t);
    let want = e["loglik"].as_f64().unwrap();
    assert_eq!(want, 20164.49075482297);
    let rel = (ll - want).abs() / want.abs();
    let want_b = flat(&e["log_emission_first5"]);
    let b = log_emissions(&m, &x, t);
    let b_err = max_abs(&b[..want_b.len()], &want_b);
    let p_err = max_abs(&post, &flat(&e["posteriors"]));
    println!("A e-step: loglik {ll} rel err {rel:.2e}; log-emission abs {b_err:.2e}; posteriors abs {p_err:.2e}");
    assert!(rel < 1e-9);
    assert!(b_err < 1e-9);
    assert!(p_err < 1e-6);
}

#[test]
fn a_fixed_init_em_matches_hmmlearn() {
    let Some(dir) = fixtures() else { return };
    let (x, t, _) = read_csv(&dir, "data.csv");
    let init = model(&json(&dir, "A_fixed_init/init_params.json"));
    let r = json(&dir, "A_fixed_init/result.json");
    let want_hist = flat(&r["loglik_history"]);
    let f = fit_from(&init, &x, t, &exact_iters(want_hist.len())).unwrap();
    assert_eq!(f.iterations, 25);
    assert!(!f.converged);
    let h_err = max_rel(&f.history, &want_hist);
    let ll_err = (f.log_likelihood - r["final_loglik"].as_f64().unwrap()).abs() / f.log_likelihood;
    let want = model(&r["final_params"]);
    let s_err = max_abs(&f.model.start, &want.start);
    let a_err = max_abs(&f.model.trans, &want.trans);
    let m_err = max_abs(&f.model.means, &want.means);
    let v_err = max_rel(&f.model.vars, &want.vars);
    let p_err = max_abs(&f.posteriors, &flat(&r["posteriors"]));
    println!(
        "A EM x25: history rel {h_err:.2e}, final loglik rel {ll_err:.2e}, start abs {s_err:.2e}, \
         trans abs {a_err:.2e}, means abs {m_err:.2e}, vars rel {v_err:.2e}, posteriors abs {p_err:.2e}"
    );
    assert!(h_err < 1e-10 && ll_err < 1e-10);
    assert!(s_err < 1e-9 && a_err < 1e-9 && m_err < 1e-9 && v_err < 1e-7);
    assert!(p_err < 1e-6);
    assert_eq!(f.labels, labels(&r["labels_map"]));
    assert_eq!(boundaries(&f.labels), vec![110, 180, 250]);
    assert_eq!(labels(&r["boundaries_map"]), vec![110, 180, 250]);
    // BIC with hmmlearn's parameter count, against hmmlearn's own bic of the same optimum (B).
    let b = json(&dir, "B_hmmlearn_default.json");
    let (ours, theirs) = (bic(&f, t), b["bic"].as_f64().unwrap());
    println!("BIC {ours} vs hmmlearn {theirs}");
    assert!((ours - theirs).abs() < 1e-9 * theirs.abs());
}

/// Viterbi under hmmlearn's fitted model (A_fixed_init): the same path as hmmlearn's
/// `decode(algorithm="viterbi")` and the same log probability.
#[test]
fn viterbi_matches_hmmlearn() {
    let Some(dir) = fixtures() else { return };
    let (x, t, _) = read_csv(&dir, "data.csv");
    let r = json(&dir, "A_fixed_init/result.json");
    let (path, lp) = viterbi(&model(&r["final_params"]), &x, t);
    let want = r["viterbi_logprob"].as_f64().unwrap();
    println!("Viterbi: log p(X, Z) {lp} vs hmmlearn {want}");
    assert_eq!(path, labels(&r["labels_viterbi"]));
    assert_eq!(boundaries(&path), labels(&r["boundaries_viterbi"]));
    assert!((lp - want).abs() < 1e-9 * want.abs(), "{lp} vs {want}");
}

/// Viterbi against the posterior argmax on the hmmlearn data, with the true N and with a spare
/// state (data_hard N=4 flickers over 76 boundaries): measured, they agree on every frame (a
/// regression golden, docs/pipeline.md), and Viterbi keeps the true boundaries.
#[test]
fn viterbi_against_posterior_argmax() {
    let Some(dir) = fixtures() else { return };
    for (name, n) in [("data.csv", 3), ("data_hard.csv", 4), ("data_ar.csv", 4)] {
        let (x, t, _) = read_csv(&dir, name);
        let f = fit(&x, t, x.len() / t, &HmmParams { n_states: n, ..HmmParams::default() }).unwrap();
        let (path, _) = viterbi(&f.model, &x, t);
        let differ = path.iter().zip(&f.labels).filter(|(a, b)| a != b).count();
        let (bv, bp) = (boundaries(&path), boundaries(&f.labels));
        println!(
            "{name} N={n}: Viterbi and posterior argmax differ on {differ} of {t} frames; {} vs {} boundaries",
            bv.len(),
            bp.len()
        );
        assert!([110, 180, 250].iter().all(|b| bv.contains(b)), "{name}: Viterbi lost a true boundary: {bv:?}");
        assert_eq!(differ, 0, "{name}: Viterbi and the posterior argmax parted");
    }
}

#[test]
fn c_murphy_style_is_reproduced() {
    let Some(dir) = fixtures() else { return };
    let (x, t, _) = read_csv(&dir, "data.csv");
    let init = model(&json(&dir, "A_fixed_init/init_params.json"));
    let c = json(&dir, "C_murphy_style.json");
    // mhmm_em: max_iter 10, relative threshold 1e-4, cov_prior 0.01 added after the M-step.
    let p = HmmParams {
        max_iter: 10,
        tol: f64::NEG_INFINITY,
        tol_rel: 1e-4,
        variance_rule: VarianceRule::Murphy,
        ..HmmParams::default()
    };
    let f = fit_from(&init, &x, t, &p).unwrap();
    let want_hist = flat(&c["loglik_history"]);
    assert_eq!(f.iterations, want_hist.len());
    assert!(f.converged);
    let h_err = max_rel(&f.history, &want_hist);
    let ll_err = (f.log_likelihood - 30623.552607945636).abs() / f.log_likelihood;
    let want = model(&c["final_params"]);
    let m_err = max_abs(&f.model.means, &want.means);
    let v_err = max_rel(&f.model.vars, &want.vars);
    let a_err = max_abs(&f.model.trans, &want.trans);
    println!(
        "C Murphy x{}: history rel {h_err:.2e}, final loglik rel {ll_err:.2e}, means abs {m_err:.2e}, \
         vars rel {v_err:.2e}, trans abs {a_err:.2e}",
        f.iterations
    );
    assert!(h_err < 1e-10 && ll_err < 1e-10);
    assert!(m_err < 1e-9 && v_err < 1e-9 && a_err < 1e-9);
    assert_eq!(f.labels, labels(&c["labels_map"]));
    assert_eq!(boundaries(&f.labels), vec![110, 180, 250]);
}

#[test]
fn h_dead_state_stays_finite() {
    let Some(dir) = fixtures() else { return };
    let (x, t, _) = read_csv(&dir, "data.csv");
    let h = json(&dir, "H_dead_state.json");
    let init = model(&h["init"]);
    assert!(h["hmmlearn_means_have_nan"].as_bool().unwrap());
    let f = fit_from(&init, &x, t, &HmmParams::default()).unwrap();
    let first = h["hmmlearn_loglik_history"][0].as_f64().unwrap();
    let first_err = (f.history[0] - first).abs() / first.abs();
    println!(
        "H: {} iterations, converged {}, loglik {} (hmmlearn: {first} then NaN; first rel err {first_err:.2e}), boundaries {:?}",
        f.iterations,
        f.converged,
        f.log_likelihood,
        boundaries(&f.labels)
    );
    assert!(first_err < 1e-9);
    assert!(f.log_likelihood.is_finite());
    let m = &f.model;
    assert!([&m.start, &m.trans, &m.means, &m.vars].iter().all(|v| v.iter().all(|p| p.is_finite())));
    for w in f.history.windows(2) {
        assert!(w[1] >= w[0] - 1e-9 * w[0].abs(), "{w:?}");
    }
    assert!(f.log_likelihood >= *f.history.last().unwrap() - 1e-9 * f.log_likelihood.abs());
    // The unreachable state keeps its initial mean; the three live ones find the regimes.
    assert_eq!(&m.means[3 * m.n_dims..], &init.means[3 * m.n_dims..]);
    assert!(f.labels.iter().all(|&l| l < 3));
    assert_eq!(boundaries(&f.labels), vec![110, 180, 250]);
}

fn fit_file(dir: &std::path::Path, name: &str, n: usize) -> (HmmFit, usize) {
    let (x, t, d) = read_csv(dir, name);
    let p = HmmParams { n_states: n, ..HmmParams::default() };
    let f = fit(&x, t, d, &p).unwrap();
    let again = fit(&x, t, d, &p).unwrap();
    assert_eq!(f, again, "fit must be deterministic");
    let b = boundaries(&f.labels);
    let used = (0..n).filter(|s| f.labels.contains(s)).count();
    println!(
        "{name} N={n}: loglik {:.6}, {} iterations, {used} states used, {} segments, boundaries {:?}",
        f.log_likelihood,
        f.iterations,
        b.len() + 1,
        &b[..b.len().min(12)]
    );
    (f, t)
}

/// The library's merge of short runs (`segment::merge_short_runs`: the shortest run shorter
/// than `min_len` first, earliest on ties, into the neighbour whose state has more posterior mass
/// over it, the left one on ties), which reference_experiment.py's `min_length_merge` also is.
fn min_length_merge(labels: &[usize], post: &[f64], n: usize, min_len: usize) -> Vec<usize> {
    semseq::segment::merge_short_runs(labels, post, n, min_len)
}

/// What a merge of runs shorter than 10 must give whatever the fit: runs of at least 10 frames,
/// and only boundaries the fit had (a coarsening).
fn assert_merged(name: &str, unmerged: &[usize], merged: &[usize]) {
    let b = boundaries(merged);
    assert!(b.iter().all(|x| boundaries(unmerged).contains(x)), "{name}: the merge made a new boundary");
    let mut start = 0;
    for &e in b.iter().chain([merged.len()].iter()) {
        assert!(e - start >= 10, "{name}: a run of {} frames survived the merge ({b:?})", e - start);
        start = e;
    }
}

/// hmmlearn's result in E_flicker_remedies.json for `data` (`hard`, `ar`), N and `method`:
/// (number of segments, the first 12 boundaries).
fn flicker_row(dir: &std::path::Path, data: &str, n: usize, method: &str) -> (usize, Vec<usize>) {
    let e = json(dir, "E_flicker_remedies.json");
    let row = e["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["data"] == data && r["N"] == n && r["method"] == method)
        .unwrap_or_else(|| panic!("no row {data} N={n} {method}"));
    (row["n_segments"].as_u64().unwrap() as usize, labels(&row["boundaries_first12"]))
}

#[test]
fn deterministic_fit_finds_the_true_boundaries() {
    let Some(dir) = fixtures() else { return };
    let truth = labels(&json(&dir, "truth.json")["true_boundaries"]);
    assert_eq!(truth, vec![110, 180, 250]);
    // N=3 (the true number of regimes): hmmlearn's optimum and the true segmentation.
    let (f, t) = fit_file(&dir, "data.csv", 3);
    assert_eq!(boundaries(&f.labels), truth);
    assert!(f.converged);
    let want = 37431.68083615077;
    assert!((f.log_likelihood - want).abs() < 1e-9 * want, "N=3 optimum");
    assert!(bic(&f, t).is_finite());
    // N=4: the spare state splits regime A (frames [0,110) and [250,300)) and flickers there, at
    // a higher log-likelihood than the clean 3-state solution (hmmlearn's best of 5 seeds does the
    // same, D_model_selection.json: log p(X) 37605.9, 99 segments). So N=4 does NOT give the true
    // boundaries alone; what holds: regimes B and C each keep one state of their own, all true
    // boundaries are detected, and BIC prefers N=3.
    let (f4, _) = fit_file(&dir, "data.csv", 4);
    assert!(f4.log_likelihood > want);
    let b = boundaries(&f4.labels);
    assert!(truth.iter().all(|x| b.contains(x)), "{b:?}");
    let (lb, lc) = (f4.labels[110], f4.labels[180]);
    for (s, &l) in f4.labels.iter().enumerate() {
        assert_eq!(l == lb, (110..180).contains(&s), "frame {s}");
        assert_eq!(l == lc, (180..250).contains(&s), "frame {s}");
    }
    let merged_labels = min_length_merge(&f4.labels, &f4.posteriors, 4, 10);
    assert_merged("data.csv N=4", &f4.labels, &merged_labels);
    let merged = boundaries(&merged_labels);
    println!("data.csv N=4 + min_len=10 merge: {merged:?}");
    assert!(truth.iter().all(|x| merged.contains(x)), "{merged:?}");
    // Regression golden (this fit, measured): three spare boundaries in regime A remain.
    assert_eq!(merged, vec![17, 69, 96, 110, 180, 250]);
    println!("data.csv BIC: N=3 {:.1}, N=4 {:.1}", bic(&f, t), bic(&f4, t));
    assert!(bic(&f, t) < bic(&f4, t));
}

#[test]
fn deterministic_fit_on_hard_and_ar_data() {
    let Some(dir) = fixtures() else { return };
    let truth = vec![110, 180, 250];
    for (name, data) in [("data_hard.csv", "hard"), ("data_ar.csv", "ar")] {
        // N=3 (the true number of regimes) recovers the segmentation exactly, as hmmlearn does
        // (E_flicker_remedies.json), with and without the merge.
        let (f3, t) = fit_file(&dir, name, 3);
        let (segments, hmmlearn) = flicker_row(&dir, data, 3, "plain MAP");
        assert_eq!((boundaries(&f3.labels), boundaries(&f3.labels).len() + 1), (hmmlearn, segments), "{name} N=3");
        assert_eq!(boundaries(&f3.labels), truth, "{name} N=3");
        let (_, hmmlearn) = flicker_row(&dir, data, 3, "plain MAP + min_len=10 merge");
        assert_eq!(boundaries(&min_length_merge(&f3.labels, &f3.posteriors, 3, 10)), hmmlearn, "{name} N=3 merged");
        let (f, _) = fit_file(&dir, name, 4);
        println!("{name} BIC: N=3 {:.1}, N=4 {:.1}", bic(&f3, t), bic(&f, t));
        assert!(f.log_likelihood.is_finite());
        for w in f.history.windows(2) {
            assert!(w[1] >= w[0] - 1e-9 * w[0].abs());
        }
        // With a spare state the true boundaries are still among the detected ones.
        let b = boundaries(&f.labels);
        assert!(truth.iter().all(|x| b.contains(x)), "{name} N=4: {b:?}");
        let merged_labels = min_length_merge(&f.labels, &f.posteriors, 4, 10);
        assert_merged(name, &f.labels, &merged_labels);
        let merged = boundaries(&merged_labels);
        println!("{name} N=4 + min_len=10 merge: {merged:?}");
        assert!(truth.iter().all(|x| merged.contains(x)), "{name} N=4 merged: {merged:?}");
        let (hmm_segments, hmmlearn) = flicker_row(&dir, data, 4, "plain MAP");
        let (_, hmmlearn_merged) = flicker_row(&dir, data, 4, "plain MAP + min_len=10 merge");
        if name == "data_hard.csv" {
            // Flicker (tens of short runs, as hmmlearn's 56), and BIC rightly prefers the true N=3.
            assert!(b.len() > 10 && hmm_segments > 10, "{b:?}");
            assert!(bic(&f3, t) < bic(&f, t));
            // hmmlearn's fit merges to the true boundaries alone; ours (another optimum, log p
            // 8434.9) keeps three spare ones in regime A and one in the last regime: a regression
            // golden, measured.
            assert_eq!(hmmlearn_merged, truth);
            assert_eq!(merged, vec![13, 25, 42, 110, 180, 250, 273]);
        } else {
            // AR(1) frames: one spare boundary near the end (hmmlearn: 287, ours 289), which the
            // merge keeps (its runs are long); BIC overestimates N (D2 fixture).
            assert_eq!(hmmlearn, vec![110, 180, 250, 287]);
            assert_eq!(hmmlearn_merged, hmmlearn);
            assert_eq!(b[..3], truth[..]);
            assert_eq!(b.len(), 4, "{b:?}");
            assert!(b[3].abs_diff(287) <= 3, "spare boundary {} far from hmmlearn's 287", b[3]);
            assert_eq!(merged, b, "no run of the AR fit is shorter than 10");
            assert!(bic(&f, t) < bic(&f3, t));
        }
    }
}
