//! Stage 5: the sequence search (OpenSeqSLAM `doFindMatches.m`).
//!
//! For a query frame N (1-based in OpenSeqSLAM, 0-based here) the search looks at the `ds + 1`
//! query columns `N - ds/2 ..= N + ds/2` (centred, so the first and last `ds/2` queries have no
//! match), after rounding ds up to even (`ds = ds + mod(ds, 2)`). The velocities are the MATLAB
//! colon `vmin*ds : 1 : vmax*ds` divided by ds, and a trajectory that starts at reference row s
//! passes row `s + floor(t * v)` at step t = 0..ds. A row of infinite cost is appended below the
//! last reference frame, so trajectories running off the end cost infinity (`[DD; inf(1, m)]`).
//! `score(s) = min_v sum_t DD'(min(s + floor(t v), n), x(t))` for s = 0..=n; NaN sums are ignored
//! by the minimum, as MATLAB's `min` does. The match is the best start; the uniqueness ratio is
//! the best score over the best score outside the rows `best - Rwindow/2 ..= best + Rwindow/2`;
//! lower is more distinctive, and a match is accepted when the ratio is at most the threshold.

use rayon::prelude::*;

use crate::params::{ReportedIndex, SearchParams};
use crate::types::{Match, Matrix};

/// The sequence length OpenSeqSLAM actually uses: ds rounded up to even.
pub fn effective_ds(ds: usize) -> usize {
    ds + ds % 2
}

/// The velocities `(vmin*ds : vmax*ds) / ds` (MATLAB colon with step 1, including its
/// tolerance on the end point).
pub fn velocities(params: &SearchParams) -> Vec<f64> {
    let ds = effective_ds(params.ds) as f64;
    let (a, b) = (params.vmin * ds, params.vmax * ds);
    // MATLAB's colon counts floor((b - a) / step + tol) + 1 elements, tol a few eps of the range.
    let count = ((b - a) + 4.0 * f64::EPSILON * a.abs().max(b.abs())).floor() as usize + 1;
    (0..count).map(|k| (a + k as f64) / ds).collect()
}

/// Row offsets `floor(t * v)` for t = 0..=ds, one row of `ds + 1` per velocity.
pub fn trajectory_offsets(params: &SearchParams) -> Vec<Vec<usize>> {
    let ds = effective_ds(params.ds);
    velocities(params).iter().map(|&v| (0..=ds).map(|t| (t as f64 * v).floor() as usize).collect()).collect()
}

/// The best of a slice, MATLAB style: NaN ignored, first index on ties; `None` if all NaN.
fn argmin(values: impl Iterator<Item = (usize, f64)>) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in values {
        if v.is_nan() {
            continue;
        }
        if best.is_none_or(|(_, b)| v < b) {
            best = Some((i, v));
        }
    }
    best
}

/// Per-thread scratch of [`search`]: allocated once per worker, never per query.
#[derive(Default)]
struct Scratch {
    scores: Vec<f64>,
    best_v: Vec<usize>,
    sum: Vec<f64>,
}

/// Scores of every start row for query `q`: `scores[s]` and the velocity that gave it.
///
/// Vectorised over the start row s: for each velocity the `ds + 1` terms are added to all
/// starts at once, column by column (contiguous in the query-major matrix), in the order
/// t = 0..=ds of the naive sum, so every f64 sum is bit-identical to [`search_naive`]'s.
fn start_scores(dd: &Matrix, col0: usize, q: usize, offsets: &[Vec<usize>], b: &mut Scratch) {
    let n = dd.n_ref;
    let ds = offsets[0].len() - 1;
    let first = q - ds / 2 - col0;
    b.scores.clear();
    b.scores.resize(n + 1, f64::NAN);
    b.best_v.clear();
    b.best_v.resize(n + 1, 0);
    b.sum.resize(n + 1, 0.0);
    for (k, off) in offsets.iter().enumerate() {
        b.sum.fill(0.0);
        for (t, &o) in off.iter().enumerate() {
            let col = dd.column(first + t);
            // Starts s with s + o < n read D'(s + o); the others hit OpenSeqSLAM's row of inf.
            let inside = n.saturating_sub(o);
            for (acc, &v) in b.sum[..inside].iter_mut().zip(&col[o.min(n)..]) {
                *acc += v as f64;
            }
            for acc in &mut b.sum[inside..] {
                *acc += f64::INFINITY;
            }
        }
        for ((best, arg), &sum) in b.scores.iter_mut().zip(b.best_v.iter_mut()).zip(&b.sum) {
            if !sum.is_nan() && (best.is_nan() || sum < *best) {
                *best = sum;
                *arg = k;
            }
        }
    }
}

fn match_from_scores(
    q: usize,
    scores: &[f64],
    best_v: &[usize],
    offsets: &[Vec<usize>],
    n: usize,
    params: &SearchParams,
) -> Match {
    let none = Match { query_index: q, reference_index: None, score: None, accepted: false };
    let Some((s, min)) = argmin(scores.iter().cloned().enumerate()) else {
        return none;
    };
    let lo = s.saturating_sub(params.exclusion_radius);
    let hi = (s + params.exclusion_radius).min(scores.len() - 1);
    let outside = scores.iter().cloned().enumerate().filter(|&(i, _)| i < lo || i > hi);
    let ratio = argmin(outside).map(|(_, min2)| min / min2).filter(|r| !r.is_nan());
    let ds = offsets[0].len() - 1;
    let reference_index = match params.reported_index {
        ReportedIndex::OpenSeqSlam => Some(s + ds / 2),
        ReportedIndex::TrajectoryCentre => Some(s + offsets[best_v[s]][ds / 2]).filter(|&r| r < n),
    };
    Match { query_index: q, reference_index, score: ratio, accepted: ratio.is_some_and(|r| r <= params.threshold) }
}

/// The query frames that have a full sequence around them.
fn searchable(m: usize, ds: usize) -> std::ops::Range<usize> {
    let h = ds / 2;
    if m < ds + 1 {
        0..0
    } else {
        h..m - h
    }
}

/// Matches of every query frame, in parallel over queries with per-thread buffers (no allocation
/// per query); the result does not depend on the number of threads.
pub fn search(dd: &Matrix, params: &SearchParams) -> Vec<Match> {
    search_columns(dd, 0, dd.n_query, 0..dd.n_query, params)
}

/// Matches of the queries `queries` of a matrix of `m` query columns of which `dd` holds the
/// columns `col0 .. col0 + dd.n_query` (the streaming mode's window); `dd` must hold every
/// column the searchable ones among `queries` read (`q - ds/2 ..= q + ds/2`). Exactly what
/// [`search`] gives for those queries on the whole matrix.
pub fn search_columns(
    dd: &Matrix,
    col0: usize,
    m: usize,
    queries: std::ops::Range<usize>,
    params: &SearchParams,
) -> Vec<Match> {
    let offsets = trajectory_offsets(params);
    let ds = effective_ds(params.ds);
    let n = dd.n_ref;
    let range = searchable(m, ds);
    queries
        .into_par_iter()
        .map_init(Scratch::default, |b, q| {
            if !range.contains(&q) || n == 0 {
                return Match { query_index: q, reference_index: None, score: None, accepted: false };
            }
            start_scores(dd, col0, q, &offsets, b);
            match_from_scores(q, &b.scores, &b.best_v, &offsets, n, params)
        })
        .collect()
}

/// The naive twin of [`search`]: builds OpenSeqSLAM's `[DD; inf]` explicitly and evaluates
/// every trajectory literally, one query at a time.
pub fn search_naive(dd: &Matrix, params: &SearchParams) -> Vec<Match> {
    let ds = effective_ds(params.ds);
    let n = dd.n_ref;
    let vs = velocities(params);
    let offsets = trajectory_offsets(params);
    let padded = |r: usize, q: usize| if r >= n { f64::INFINITY } else { dd.get(r, q) as f64 };
    (0..dd.n_query)
        .map(|q| {
            if !searchable(dd.n_query, ds).contains(&q) || n == 0 {
                return Match { query_index: q, reference_index: None, score: None, accepted: false };
            }
            let mut scores = vec![f64::NAN; n + 1];
            let mut best_v = vec![0; n + 1];
            for s in 0..=n {
                let sums: Vec<f64> = vs
                    .iter()
                    .map(|&v| {
                        // From 0.0 as the fast search: `Sum` for f64 starts from -0.0, which gives
                        // -0.0 instead of 0.0 when every term is -0.0.
                        (0..=ds).fold(0.0, |acc, t| {
                            acc + padded((s + (t as f64 * v).floor() as usize).min(n), q - ds / 2 + t)
                        })
                    })
                    .collect();
                if let Some((k, v)) = argmin(sums.into_iter().enumerate()) {
                    scores[s] = v;
                    best_v[s] = k;
                }
            }
            match_from_scores(q, &scores, &best_v, &offsets, n, params)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{Params, Preset};

    #[test]
    fn velocity_sets_of_the_spec() {
        let mut p = Params::preset(Preset::Openseqslam).search;
        let v = velocities(&p);
        assert_eq!(v.len(), 5);
        for (a, b) in v.iter().zip([0.8, 0.9, 1.0, 1.1, 1.2]) {
            assert!((a - b).abs() < 1e-12);
        }
        p.ds = 15; // -> 16: 12.8 : 19.2 -> 7 values, 1.2 never reached
        let v = velocities(&p);
        let want = [0.8, 0.8625, 0.925, 0.9875, 1.05, 1.1125, 1.175];
        assert_eq!(v.len(), want.len());
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-12);
        }
        assert_eq!(effective_ds(15), 16);
        assert_eq!(
            trajectory_offsets(&Params::preset(Preset::Openseqslam).search)[0],
            vec![0, 0, 1, 2, 3, 4, 4, 5, 6, 7, 8]
        );
    }

    fn diagonal(n: usize) -> Matrix {
        let mut m = Matrix::zeros(n, n);
        for q in 0..n {
            for r in 0..n {
                m.data[q * n + r] = ((r as f32 - q as f32).abs()).min(20.0) + ((r * 7 + q * 3) % 5) as f32 * 0.01;
            }
        }
        m
    }

    #[test]
    fn fast_equals_naive_and_diagonal_is_found() {
        let dd = diagonal(60);
        for preset in [Preset::Openseqslam, Preset::Paper] {
            let p = Params::preset(preset).search;
            let fast = search(&dd, &p);
            assert_eq!(fast, search_naive(&dd, &p));
            let h = effective_ds(p.ds) / 2;
            for m in &fast[h..60 - h] {
                let r = m.reference_index.unwrap();
                match preset {
                    // OpenSeqSLAM reports start + ds/2: the diagonal start is q - ds/2.
                    Preset::Openseqslam => assert_eq!(r, m.query_index),
                    Preset::Paper => assert_eq!(r, m.query_index),
                }
                if m.query_index + h < 60 - p.exclusion_radius {
                    assert!(m.accepted, "{m:?}");
                }
            }
            assert!(fast[..h].iter().all(|m| m.reference_index.is_none() && !m.accepted));
        }
    }

    #[test]
    fn nan_sums_are_ignored_and_too_short_gives_none() {
        let mut dd = diagonal(40);
        for q in 0..40 {
            dd.data[q * 40 + 3] = f32::NAN;
        }
        let p = Params::preset(Preset::Openseqslam).search;
        assert_eq!(search(&dd, &p), search_naive(&dd, &p));
        let short = diagonal(8);
        assert!(search(&short, &p).iter().all(|m| m.reference_index.is_none()));
    }
}
