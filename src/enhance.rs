//! Stage 3: contrast enhancement of each query column over the reference axis.
//!
//! OpenSeqSLAM `doContrastEnhancement.m`: for reference row i the window is rows
//! `max(1, i - R/2) ..= min(n, i + R/2)` (up to R + 1 rows, truncated at the ends, not
//! shifted), and `DD(i, j) = (D(i, j) - mean(D(a:b, j))) / std(D(a:b, j))` with the N-1 standard
//! deviation. Then `DD = DD - min(DD(:))`, one global shift that the uniqueness ratio of the
//! search depends on. Garg et al. 2017, Eq. 10-11, replace the window by the HMM segment
//! `[start(i), end(i)]` that holds row i ([`Window::Segments`]).
//!
//! Degenerate windows: a window whose values are all equal (runs of identical frames, e.g. the
//! black tunnel frames of Nordland) and a one-frame segment have no standard deviation; they give
//! [`ZeroVariance::Nan`] (OpenSeqSLAM's 0/0) or [`ZeroVariance::Zero`] (the frame is exactly
//! average). In [`Arithmetic::Single`] (MATLAB's `single`) a window of equal values is decided
//! by the arithmetic instead, as OpenSeqSLAM's is: its rounded mean often differs from the values,
//! and then the z-score is about +-sqrt((k-1)/k); only an exact 0/0 is degenerate (`single_z`).
//! The global minimum ignores NaN, like MATLAB's `min`.
//!
//! Arithmetic ([`Arithmetic`]): OpenSeqSLAM's D is `single`, so MATLAB/Octave compute each
//! window's mean and standard deviation in single precision; where the standard deviation is tiny
//! next to the mean (flat columns) that changes z by up to 1e-3. The `openseqslam` preset
//! reproduces this ([`Arithmetic::Single`]); the `paper` preset computes in f64
//! ([`Arithmetic::Double`]).
//!
//! [`enhance`] is O(n m) for [`Arithmetic::Double`] whatever the window (prefix sums per column,
//! centred on the column mean so that the f64 sums do not cancel), and for segments in either
//! arithmetic (one mean and deviation per segment and column); a fixed window in single precision
//! is O(n m R), like OpenSeqSLAM, because only OpenSeqSLAM's own sequential single-precision sums
//! reproduce its results; they run eight rows at a time with the same operations per row, so they
//! stay bit-identical. [`enhance_naive`] is the direct two-pass twin.
//!
//! [`enhance`] is [`z_scores`] then [`apply_shift`]. The search sums the z-scores before the
//! shift and subtracts it from the sums afterwards ([`crate::search::Unshifted::shifted`]), so
//! that the streaming mode and sharded runs, which know the global minimum only at the end,
//! need a single pass over D.

use rayon::prelude::*;

use crate::params::{Arithmetic, ZeroVariance};
use crate::segment::segment_of_frame;
use crate::types::{Matrix, Segment};

/// The normalisation window of each reference row.
#[derive(Debug, Clone, Copy)]
pub enum Window<'a> {
    /// OpenSeqSLAM's fixed window R (`vanilla`).
    Fixed(usize),
    /// The segment that holds the row (`semantic`, paper Eq. 11). Must cover `0..n`.
    Segments(&'a [Segment]),
}

/// Inclusive window bounds of every reference row.
pub fn window_bounds(window: Window, n: usize) -> Vec<(usize, usize)> {
    match window {
        Window::Fixed(r) => {
            let half = r / 2;
            (0..n).map(|i| (i.saturating_sub(half), (i + half).min(n.saturating_sub(1)))).collect()
        }
        Window::Segments(segs) => {
            let of = segment_of_frame(segs, n);
            (0..n).map(|i| (segs[of[i]].start, segs[of[i]].end)).collect()
        }
    }
}

fn degenerate(zero: ZeroVariance) -> f64 {
    match zero {
        ZeroVariance::Nan => f64::NAN,
        ZeroVariance::Zero => 0.0,
    }
}

/// Scratch space of [`column_z`], reused across columns.
#[derive(Default)]
struct Prefix {
    s1: Vec<f64>,
    s2: Vec<f64>,
    changes: Vec<u32>,
}

impl Prefix {
    /// The column's mean `c` and the prefix sums of `col - c` and `(col - c)^2` (centred on the
    /// column mean so that the f64 sums do not cancel): `s1[k]`, `s2[k]` sum rows `0..k`.
    /// `changes[k]` counts the j in 1..=k with `col[j] != col[j - 1]`: the exact detection of
    /// constant windows.
    fn build(&mut self, col: &[f32]) -> f64 {
        let [c] = Prefix::build_group([self], [col]);
        c
    }

    /// [`Prefix::build`] of `K` columns of one length at once: every column gets the same f64
    /// operations in the same order as alone (so the same bits), interleaved so that the `K`
    /// dependency chains of the sums overlap instead of each addition waiting for the one before.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // the row index outside, the columns inside: the interleaving
    fn build_group<const K: usize>(mut ps: [&mut Prefix; K], cols: [&[f32]; K]) -> [f64; K] {
        let n = cols[0].len();
        assert!(cols.iter().all(|c| c.len() == n));
        // The column sums as `Iterator::sum` forms them: from -0.0, in order.
        let mut total = [-0.0f64; K];
        for k in 0..n {
            for j in 0..K {
                total[j] += cols[j][k] as f64;
            }
        }
        let c = total.map(|t| t / n.max(1) as f64);
        for p in ps.iter_mut() {
            p.s1.resize(n + 1, 0.0);
            p.s2.resize(n + 1, 0.0);
            p.changes.resize(n, 0);
        }
        let (mut s1, mut s2, mut ch) = ([0.0f64; K], [0.0f64; K], [0u32; K]);
        for k in 0..n {
            for j in 0..K {
                let v = cols[j][k];
                let x = v as f64 - c[j];
                s1[j] += x;
                s2[j] += x * x;
                ch[j] += u32::from(k > 0 && v != cols[j][k - 1]);
                ps[j].s1[k + 1] = s1[j];
                ps[j].s2[k + 1] = s2[j];
                ps[j].changes[k] = ch[j];
            }
        }
        c
    }
}

/// The N-1 variance of a window of `len` values whose centred sums are `sum` and `sq`, and the
/// z-score `(x - mean) / std` of `x` in it (meaningful only where the variance is > 0). No branch,
/// so that [`fixed_double_rows_body`] vectorises.
#[inline(always)]
fn window_z(x: f32, c: f64, sum: f64, sq: f64, len: f64) -> (f64, f64) {
    let var = ((sq - sum * sum / len) / (len - 1.0)).max(0.0);
    (var, (x as f64 - (c + sum / len)) / var.sqrt())
}

/// z-scores of one column in f64, stored rounded to f32:
/// `out[i] = (col[i] - mean(window)) / std(window)`. With a fixed window (`half = Some(R / 2)`)
/// the rows whose window is not truncated go through [`fixed_double_rows`], the others (and
/// every row of a segment window) one run of rows with the same window at a time. Either way
/// every row gets the operations of [`window_z`] on the same prefix sums, so the two paths give
/// the same bits (tested against the row-by-row twin).
fn column_z(
    col: &[f32],
    c: f64,
    bounds: &[(usize, usize)],
    half: Option<usize>,
    zero: ZeroVariance,
    p: &Prefix,
    out: &mut [f32],
) {
    let n = col.len();
    let interior = match half {
        Some(h) if h > 0 && n > 2 * h => h..n - h,
        _ => 0..0,
    };
    if !interior.is_empty() {
        fixed_double_rows(col, c, half.unwrap_or(0), interior.clone(), zero, p, out);
    }
    let mut i = 0;
    while i < n {
        if interior.contains(&i) {
            i = interior.end;
            continue;
        }
        let (a, b) = bounds[i];
        let mut end = i + 1;
        while end < n && bounds[end] == (a, b) && !interior.contains(&end) {
            end += 1;
        }
        let flat = b == a || p.changes[b] == p.changes[a];
        let (sum, sq, len) = (p.s1[b + 1] - p.s1[a], p.s2[b + 1] - p.s2[a], (b + 1 - a) as f64);
        for (o, &x) in out[i..end].iter_mut().zip(&col[i..end]) {
            let (var, z) = window_z(x, c, sum, sq, len);
            *o = if !flat && var > 0.0 { z } else { degenerate(zero) } as f32;
        }
        i = end;
    }
}

/// The rows `rows` of a column whose fixed window `i - half ..= i + half` lies inside it
/// ([`column_z`]), written so that the compiler vectorises them (no branch, contiguous loads);
/// with AVX2 where the CPU has it (runtime detection: the f64 operations are the same in every
/// lane width, so the bits do not depend on it).
fn fixed_double_rows(
    col: &[f32],
    c: f64,
    half: usize,
    rows: std::ops::Range<usize>,
    zero: ZeroVariance,
    p: &Prefix,
    out: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 was detected on this CPU.
            unsafe { fixed_double_rows_avx2(col, c, half, rows, degenerate(zero), p, out) };
            return;
        }
    }
    fixed_double_rows_body(col, c, half, rows, degenerate(zero), p, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn fixed_double_rows_avx2(
    col: &[f32],
    c: f64,
    half: usize,
    rows: std::ops::Range<usize>,
    degenerate: f64,
    p: &Prefix,
    out: &mut [f32],
) {
    fixed_double_rows_body(col, c, half, rows, degenerate, p, out);
}

#[inline(always)]
fn fixed_double_rows_body(
    col: &[f32],
    c: f64,
    half: usize,
    rows: std::ops::Range<usize>,
    degenerate: f64,
    p: &Prefix,
    out: &mut [f32],
) {
    let (lo, hi, w) = (rows.start, rows.end, 2 * half + 1);
    let len = w as f64;
    // Row i reads s[i + half + 1] - s[i - half] and changes[i + half], changes[i - half].
    let (x, o) = (&col[lo..hi], &mut out[lo..hi]);
    let (s1a, s1b) = (&p.s1[lo - half..hi - half], &p.s1[lo + half + 1..hi + half + 1]);
    let (s2a, s2b) = (&p.s2[lo - half..hi - half], &p.s2[lo + half + 1..hi + half + 1]);
    let (cha, chb) = (&p.changes[lo - half..hi - half], &p.changes[lo + half..hi + half]);
    for k in 0..hi - lo {
        let (var, z) = window_z(x[k], c, s1b[k] - s1a[k], s2b[k] - s2a[k], len);
        o[k] = if var > 0.0 && cha[k] != chb[k] { z } else { degenerate } as f32;
    }
}

/// Mean and N-1 standard deviation of a window as MATLAB/Octave compute them on `single` data:
/// sequential single-precision sums.
fn single_stats(w: &[f32]) -> (f32, f32) {
    let k = w.len() as f32;
    let mean = w.iter().fold(0f32, |a, &v| a + v) / k;
    let var = w.iter().fold(0f32, |a, &v| a + (v - mean) * (v - mean)) / (k - 1.0);
    (mean, var.sqrt())
}

/// Rows of one column whose fixed window `i - half ..= i + half` lies inside the column,
/// eight rows at a time: lane l sums the window of row `i + l` in the same order, with the same
/// single-precision operations, as [`single_stats`], so the result is bit-identical to it; the
/// compiler vectorises the lanes.
fn fixed_single_rows(col: &[f32], half: usize, rows: std::ops::Range<usize>, zero: ZeroVariance, out: &mut [f32]) {
    const L: usize = 8;
    let w = 2 * half + 1;
    let k = w as f32;
    let mut i = rows.start;
    while i + L <= rows.end {
        let base = i - half;
        let mut sum = [0f32; L];
        for t in 0..w {
            let x = &col[base + t..base + t + L];
            for l in 0..L {
                sum[l] += x[l];
            }
        }
        let mut mean = [0f32; L];
        for l in 0..L {
            mean[l] = sum[l] / k;
        }
        let mut sq = [0f32; L];
        for t in 0..w {
            let x = &col[base + t..base + t + L];
            for l in 0..L {
                sq[l] += (x[l] - mean[l]) * (x[l] - mean[l]);
            }
        }
        for l in 0..L {
            let row = i + l;
            out[row] = single_z(col[row], mean[l], (sq[l] / (k - 1.0)).sqrt(), zero);
        }
        i += L;
    }
    for row in i..rows.end {
        let (mean, std) = single_stats(&col[row - half..=row + half]);
        out[row] = single_z(col[row], mean, std, zero);
    }
}

/// `(x - mean) / std` as MATLAB computes it on `single` data. A window of equal values is not
/// degenerate by itself: its single-precision mean may round away from the values, and then
/// its standard deviation is tiny but not 0 and the z-score is about +-sqrt((k-1)/k), as
/// OpenSeqSLAM gets where a drive stands still; only `0 / 0` (the mean rounds to the values)
/// is NaN, which [`ZeroVariance`] may replace.
fn single_z(x: f32, mean: f32, std: f32, zero: ZeroVariance) -> f32 {
    let z = (x - mean) / std;
    if z.is_nan() {
        degenerate(zero) as f32
    } else {
        z
    }
}

/// z-scores of one column in single precision (exact in f32); rows with the same window share
/// its statistics. With a fixed window (`half = Some(R / 2)`), the rows whose window is not
/// truncated go through [`fixed_single_rows`].
fn column_z_single(col: &[f32], bounds: &[(usize, usize)], half: Option<usize>, zero: ZeroVariance, out: &mut [f32]) {
    let n = col.len();
    let interior = match half {
        Some(h) if n > 2 * h => h..n - h,
        _ => 0..0,
    };
    if !interior.is_empty() {
        fixed_single_rows(col, half.unwrap_or(0), interior.clone(), zero, out);
    }
    // (window, its (mean, std) or None when degenerate), reused while consecutive rows share it.
    type Cached = ((usize, usize), Option<(f32, f32)>);
    let mut cached: Option<Cached> = None;
    for (i, &(a, b)) in bounds.iter().enumerate() {
        if interior.contains(&i) {
            continue;
        }
        let stats = match cached {
            Some((key, s)) if key == (a, b) => s,
            _ => {
                let w = &col[a..=b];
                // MATLAB's arithmetic decides a window of equal values ([`single_z`]).
                let s = if w.len() < 2 { None } else { Some(single_stats(w)) };
                cached = Some(((a, b), s));
                s
            }
        };
        out[i] = match stats {
            None => degenerate(zero) as f32,
            Some((mean, std)) => single_z(col[i], mean, std, zero),
        };
    }
}

/// [`nan_min`] of f32 values, widened: the same value (widening is exact and monotone), in
/// independent lanes so that the compiler vectorises it (`v < lane` never takes a NaN).
fn nan_min_f32(values: &[f32]) -> f64 {
    const L: usize = 16;
    let mut lanes = [f32::INFINITY; L];
    let chunks = values.chunks_exact(L);
    let tail = chunks.remainder();
    for c in chunks {
        for l in 0..L {
            lanes[l] = if c[l] < lanes[l] { c[l] } else { lanes[l] };
        }
    }
    nan_min(lanes.iter().chain(tail).map(|&v| v as f64))
}

/// The smallest non-NaN value (`f64::INFINITY` if none), like MATLAB's `min`.
fn nan_min(values: impl Iterator<Item = f64>) -> f64 {
    values.filter(|v| !v.is_nan()).fold(f64::INFINITY, f64::min)
}

/// The z-scores of every column of `d` (stage 3 before OpenSeqSLAM's global shift), in f32,
/// and their smallest value (NaN ignored; `f64::INFINITY` if none): `DD` and `min(DD(:))` of
/// `doContrastEnhancement.m`. Parallel over query columns; the result does not depend on the
/// number of threads (each column is computed alone, and the minimum is exact). O(n m) for
/// [`Arithmetic::Double`] and for segments; O(n m R) for a fixed window in single precision
/// (OpenSeqSLAM's own sums, vectorised over rows).
///
/// In [`Arithmetic::Single`] the z-scores are exact f32 (MATLAB's `single`); in
/// [`Arithmetic::Double`] they are computed in f64 and stored rounded to f32, the precision the
/// enhanced matrix has always been stored in. The global minimum of a matrix is the minimum of
/// its blocks' minima, exactly, so the streaming mode and the shards take it block by block.
pub fn z_scores(d: &Matrix, window: Window, zero: ZeroVariance, arithmetic: Arithmetic) -> (Matrix, f64) {
    let mut out = Matrix::zeros(d.n_ref, d.n_query);
    let min = z_scores_into(&d.data, d.n_ref, window, zero, arithmetic, &mut out.data);
    (out, min)
}

/// [`z_scores`] of the columns `d` (each `n` values, one after the other, as in
/// [`Matrix::data`]) into `out` (as long as `d`; every value written), returning the minimum:
/// the streaming mode reuses its buffers from block to block.
pub fn z_scores_into(
    d: &[f32],
    n: usize,
    window: Window,
    zero: ZeroVariance,
    arithmetic: Arithmetic,
    out: &mut [f32],
) -> f64 {
    assert_eq!(out.len(), d.len(), "z-scores: output of another size");
    if n == 0 {
        return f64::INFINITY;
    }
    let bounds = window_bounds(window, n);
    let half = match window {
        Window::Fixed(r) => Some(r / 2),
        Window::Segments(_) => None,
    };
    // Groups of GROUP columns, whose prefix sums are built together (`Prefix::build_group`).
    const GROUP: usize = 4;
    out.par_chunks_mut(GROUP * n)
        .enumerate()
        .map_init(
            || std::array::from_fn::<Prefix, GROUP, _>(|_| Prefix::default()),
            |ps, (g, dst)| {
                let cols: Vec<&[f32]> =
                    (g * GROUP..g * GROUP + dst.len() / n).map(|q| &d[q * n..(q + 1) * n]).collect();
                match arithmetic {
                    Arithmetic::Single => {
                        for (col, o) in cols.iter().zip(dst.chunks_mut(n)) {
                            column_z_single(col, &bounds, half, zero, o);
                        }
                    }
                    Arithmetic::Double => {
                        let c = match <[&[f32]; GROUP]>::try_from(cols.as_slice()) {
                            Ok(group) => Prefix::build_group(ps.each_mut(), group).to_vec(),
                            Err(_) => cols.iter().zip(ps.iter_mut()).map(|(col, p)| p.build(col)).collect(),
                        };
                        for (((col, o), p), c) in cols.iter().zip(dst.chunks_mut(n)).zip(ps.iter()).zip(c) {
                            column_z(col, c, &bounds, half, zero, p, o);
                        }
                    }
                }
                nan_min_f32(dst)
            },
        )
        .reduce(|| f64::INFINITY, f64::min)
}

/// OpenSeqSLAM's shift `min(DD(:))` from the minimum [`z_scores`] found: 0 where no z-score is
/// finite (the matrix is then left as it is).
pub fn shift_of(min: f64) -> f64 {
    if min.is_finite() {
        min
    } else {
        0.0
    }
}

/// One enhanced value from its z-score: `DD - min(DD(:))` rounded to f32 (exact before the
/// rounding for single-precision z-scores, as MATLAB's `single` subtraction).
#[inline]
pub fn shifted(z: f32, shift: f64) -> f32 {
    (z as f64 - shift) as f32
}

/// [`shifted`] on every value of `values`, in place, in parallel.
pub fn apply_shift(values: &mut [f32], shift: f64) {
    values.par_iter_mut().for_each(|v| *v = shifted(*v, shift));
}

/// Contrast-enhanced matrix: [`z_scores`], then OpenSeqSLAM's global shift ([`shift_of`],
/// [`apply_shift`]).
pub fn enhance(d: &Matrix, window: Window, zero: ZeroVariance, arithmetic: Arithmetic) -> Matrix {
    let (mut z, min) = z_scores(d, window, zero, arithmetic);
    apply_shift(&mut z.data, shift_of(min));
    z
}

/// The naive twin of [`enhance`]: the window's mean and standard deviation recomputed for every
/// row in two passes, as `doContrastEnhancement.m` reads.
pub fn enhance_naive(d: &Matrix, window: Window, zero: ZeroVariance, arithmetic: Arithmetic) -> Matrix {
    let n = d.n_ref;
    let bounds = window_bounds(window, n);
    let mut z = vec![0f64; n * d.n_query];
    for q in 0..d.n_query {
        let col = d.column(q);
        for (i, &(a, b)) in bounds.iter().enumerate() {
            let w: Vec<f64> = col[a..=b].iter().map(|&v| v as f64).collect();
            let k = w.len() as f64;
            let constant = w.iter().all(|&v| v == w[0]);
            z[q * n + i] = if w.len() < 2 || (constant && arithmetic == Arithmetic::Double) {
                degenerate(zero)
            } else if arithmetic == Arithmetic::Single {
                let ws: Vec<f32> = col[a..=b].to_vec();
                let mut sum = 0f32;
                for &v in &ws {
                    sum += v;
                }
                let mean = sum / ws.len() as f32;
                let mut sq = 0f32;
                for &v in &ws {
                    sq += (v - mean) * (v - mean);
                }
                let std = (sq / (ws.len() as f32 - 1.0)).sqrt();
                single_z(col[i], mean, std, zero) as f64
            } else {
                let mean = w.iter().sum::<f64>() / k;
                let std = (w.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (k - 1.0)).sqrt();
                (col[i] as f64 - mean) / std
            };
        }
    }
    // The z-scores are stored in f32 ([`z_scores`]); the minimum and the shift are taken on them.
    let z: Vec<f32> = z.iter().map(|&v| v as f32).collect();
    let min = z.iter().map(|&v| v as f64).filter(|v| !v.is_nan()).fold(f64::INFINITY, f64::min);
    let shift = if min.is_finite() { min } else { 0.0 };
    Matrix { n_ref: n, n_query: d.n_query, data: z.iter().map(|&v| (v as f64 - shift) as f32).collect() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_matrix(n: usize, m: usize, seed: u64) -> Matrix {
        let mut s = seed;
        let mut data = Vec::with_capacity(n * m);
        for _ in 0..n * m {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            data.push(((s >> 40) % 1000) as f32 / 7.0 + 100.0);
        }
        Matrix { n_ref: n, n_query: m, data }
    }

    fn assert_close(a: &Matrix, b: &Matrix) {
        assert_eq!((a.n_ref, a.n_query), (b.n_ref, b.n_query));
        for (x, y) in a.data.iter().zip(&b.data) {
            assert!((x.is_nan() && y.is_nan()) || (x - y).abs() <= 1e-5 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }

    /// The row-by-row computation the vectorised [`column_z`] replaced (prefix sums, then each
    /// row's window from its bounds): its bit-for-bit twin.
    fn column_z_rowwise(col: &[f32], bounds: &[(usize, usize)], zero: ZeroVariance) -> Vec<f32> {
        let mut p = Prefix::default();
        let c = p.build(col);
        let row = |i: usize, (a, b): (usize, usize)| {
            if b == a || p.changes[b] == p.changes[a] {
                return degenerate(zero);
            }
            let (sum, sq, len) = (p.s1[b + 1] - p.s1[a], p.s2[b + 1] - p.s2[a], (b + 1 - a) as f64);
            let var = ((sq - sum * sum / len) / (len - 1.0)).max(0.0);
            if var > 0.0 {
                (col[i] as f64 - (c + sum / len)) / var.sqrt()
            } else {
                degenerate(zero)
            }
        };
        bounds.iter().enumerate().map(|(i, &w)| row(i, w) as f32).collect()
    }

    /// Prefix sums built four columns at a time are those of the plain one-column loop, bit for
    /// bit (runs of equal values, a NaN, a negative zero), and the lane minimum is [`nan_min`]'s.
    #[test]
    fn grouped_prefix_sums_and_lane_minimum_equal_the_plain_ones() {
        let mut d = random_matrix(37, 4, 11);
        d.data[3] = f32::NAN;
        d.data[40..50].fill(2.0);
        d.data[80] = -0.0;
        d.data[2 * 37..3 * 37].fill(-0.0);
        let cols: [&[f32]; 4] = std::array::from_fn(|q| d.column(q));
        let mut group: [Prefix; 4] = Default::default();
        let c = Prefix::build_group(group.each_mut(), cols);
        for (q, col) in cols.iter().enumerate() {
            // The one-column loop the grouped build replaced, written out.
            let c_alone = col.iter().map(|&v| v as f64).sum::<f64>() / col.len() as f64;
            let (mut s1, mut s2, mut ch) = (vec![0.0f64], vec![0.0f64], Vec::new());
            for (k, &v) in col.iter().enumerate() {
                let x = v as f64 - c_alone;
                s1.push(s1[k] + x);
                s2.push(s2[k] + x * x);
                ch.push(ch.last().copied().unwrap_or(0) + u32::from(k > 0 && v != col[k - 1]));
            }
            assert_eq!(c[q].to_bits(), c_alone.to_bits(), "column {q}: mean");
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&group[q].s1), bits(&s1), "column {q}: s1");
            assert_eq!(bits(&group[q].s2), bits(&s2), "column {q}: s2");
            assert_eq!(group[q].changes, ch, "column {q}: changes");
            let mut alone = Prefix::default();
            assert_eq!(alone.build(col).to_bits(), c_alone.to_bits(), "column {q}: one-column build");
            assert_eq!(bits(&alone.s1), bits(&s1), "column {q}: one-column build");
        }
        for len in [0, 1, 15, 16, 17, 148] {
            let v = &d.data[..len];
            let want = nan_min(v.iter().map(|&x| x as f64));
            assert_eq!(nan_min_f32(v).to_bits(), want.to_bits(), "length {len}");
        }
        assert_eq!(nan_min_f32(&[f32::NAN; 20]), f64::INFINITY);
    }

    /// [`z_scores`] in double arithmetic equals the row-by-row twin bit for bit: fixed windows
    /// (even and odd R, R = 0, windows longer than the column) and segments, on columns with runs
    /// of equal values (constant windows) and a NaN.
    #[test]
    fn vectorised_double_rows_equal_the_rowwise_twin() {
        let mut d = random_matrix(203, 6, 7);
        for q in 0..6 {
            for i in 40..40 + 10 * q {
                d.data[q * 203 + i] = 3.5;
            }
        }
        d.data[5 * 203 + 150] = f32::NAN;
        let segs = crate::segment::segments_from_labels(
            &(0..203).map(|i| usize::from(i >= 17) + usize::from(i >= 18) + usize::from(i >= 120)).collect::<Vec<_>>(),
        );
        let windows = [0, 1, 2, 10, 11, 64, 500].map(Window::Fixed);
        for w in windows.iter().copied().chain([Window::Segments(&segs)]) {
            for zero in [ZeroVariance::Nan, ZeroVariance::Zero] {
                let (z, _) = z_scores(&d, w, zero, Arithmetic::Double);
                let bounds = window_bounds(w, 203);
                for q in 0..6 {
                    let want = column_z_rowwise(d.column(q), &bounds, zero);
                    let got = &z.data[q * 203..(q + 1) * 203];
                    for (i, (g, e)) in got.iter().zip(&want).enumerate() {
                        assert_eq!(g.to_bits(), e.to_bits(), "{w:?} {zero:?} column {q} row {i}: {g} vs {e}");
                    }
                }
            }
        }
    }

    #[test]
    fn window_bounds_follow_openseqslam() {
        // R = 10 -> rows i-5 ..= i+5, truncated.
        let b = window_bounds(Window::Fixed(10), 20);
        assert_eq!(b[0], (0, 5));
        assert_eq!(b[7], (2, 12));
        assert_eq!(b[19], (14, 19));
        let segs = crate::segment::segments_from_labels(&[0, 0, 1, 1, 1, 0]);
        let b = window_bounds(Window::Segments(&segs), 6);
        assert_eq!(b, vec![(0, 1), (0, 1), (2, 4), (2, 4), (2, 4), (5, 5)]);
    }

    /// Where a drive stands still, a window of equal values: OpenSeqSLAM (MATLAB `single`)
    /// gets NaN only where the mean rounds to the values, else a z-score of about
    /// +-sqrt((k-1)/k) (../shared/reference/openseqslam-stationary); `double` arithmetic
    /// treats every constant window as degenerate.
    #[test]
    fn equal_values_in_single_precision_follow_matlab() {
        for (x, nan) in [(1.0f32, true), (0.3f32, false)] {
            // 30 rows: rows 5..25 take the eight-lane path of the fixed window, the ends the other.
            let d = Matrix { n_ref: 30, n_query: 1, data: vec![x; 30] };
            for f in [enhance, enhance_naive] {
                let single = f(&d, Window::Fixed(10), ZeroVariance::Nan, Arithmetic::Single);
                let double = f(&d, Window::Fixed(10), ZeroVariance::Nan, Arithmetic::Double);
                assert!(double.data.iter().all(|v| v.is_nan()), "double: every window is constant");
                if nan {
                    assert!(single.data.iter().all(|v| v.is_nan()), "{x}: the mean is exact, 0 / 0");
                } else {
                    // Before the shift: +-sqrt((k-1) / k) for a window of k rows (k = 6 at the
                    // ends, 11 in the middle); the mean rounds the same way in every window here.
                    assert!(single.data.iter().all(|v| v.is_finite()), "{x}: finite z-scores {:?}", single.data);
                    let spread = (single.data[5] - single.data[0]).abs() as f64;
                    let want = (10.0f64 / 11.0).sqrt() - (5.0f64 / 6.0).sqrt();
                    assert!((spread - want).abs() < 1e-5, "{x}: {:?}", single.data);
                }
            }
        }
    }

    #[test]
    fn fast_equals_naive_on_random_inputs() {
        for (n, m, seed) in [(30, 7, 1), (5, 3, 2), (64, 16, 3)] {
            let mut d = random_matrix(n, m, seed);
            // A constant run: zero-variance windows.
            for r in 0..6 {
                d.data[r] = 50.0;
            }
            let labels: Vec<usize> = (0..n).map(|i| (i * 3 / n) % 2).collect();
            let mut segs = crate::segment::segments_from_labels(&labels);
            // and a one-frame segment at the end.
            if n > 2 {
                segs.last_mut().unwrap().end = n - 2;
                segs.push(Segment { id: segs.len(), label: 0, start: n - 1, end: n - 1 });
            }
            for window in [Window::Fixed(10), Window::Fixed(2), Window::Fixed(1000), Window::Segments(&segs)] {
                for zero in [ZeroVariance::Nan, ZeroVariance::Zero] {
                    assert_close(
                        &enhance(&d, window, zero, Arithmetic::Double),
                        &enhance_naive(&d, window, zero, Arithmetic::Double),
                    );
                    // Single precision: the fast path does the same operations in the same order.
                    assert_eq!(
                        enhance(&d, window, zero, Arithmetic::Single)
                            .data
                            .iter()
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>(),
                        enhance_naive(&d, window, zero, Arithmetic::Single)
                            .data
                            .iter()
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>()
                    );
                }
            }
        }
    }

    #[test]
    fn zero_variance_and_global_shift() {
        let d = Matrix { n_ref: 4, n_query: 2, data: vec![1.0, 1.0, 1.0, 1.0, 0.0, 2.0, 4.0, 6.0] };
        let nan = enhance(&d, Window::Fixed(1000), ZeroVariance::Nan, Arithmetic::Double);
        assert!(nan.column(0).iter().all(|v| v.is_nan()));
        let zero = enhance(&d, Window::Fixed(1000), ZeroVariance::Zero, Arithmetic::Double);
        // Column 1: z = (-1.162, -0.387, 0.387, 1.162); the global minimum -1.162 is shifted to 0.
        let z0 = 3.0 / (20.0f64 / 3.0).sqrt();
        assert!((zero.get(0, 0) as f64 - z0).abs() < 1e-6);
        assert_eq!(zero.get(0, 1), 0.0);
        assert!((zero.get(3, 1) as f64 - 2.0 * z0).abs() < 1e-6);
    }

    /// A one-frame semantic segment (paper Eq. 11 over a window of one row) has no variance: its
    /// row is the zero-variance value in every query column, 0 before the global shift
    /// (`--zero-variance zero`, paper preset) or NaN (`nan`, openseqslam preset). The NaN row
    /// does not poison the search: trajectories through it are skipped, and every query still
    /// gets a match within 2 frames of the diagonal.
    #[test]
    fn a_one_frame_segment_gives_a_neutral_or_nan_row() {
        let (n, m) = (40, 40);
        // Reference i vs query j: 0 on the diagonal, larger off it.
        let data = (0..m).flat_map(|j| (0..n).map(move |i| (i as f32 - j as f32).abs())).collect();
        let d = Matrix { n_ref: n, n_query: m, data };
        let segs = [
            Segment { id: 0, label: 0, start: 0, end: 19 },
            Segment { id: 1, label: 1, start: 20, end: 20 },
            Segment { id: 2, label: 0, start: 21, end: 39 },
        ];
        let zero = enhance(&d, Window::Segments(&segs), ZeroVariance::Zero, Arithmetic::Double);
        let shift = -(0..m).map(|q| zero.get(20, q)).fold(f32::NAN, f32::max);
        assert!((0..m).all(|q| zero.get(20, q) == -shift), "row 20 is one constant, z = 0 before the shift");
        assert!(zero.data.iter().all(|v| v.is_finite()));
        let nan = enhance(&d, Window::Segments(&segs), ZeroVariance::Nan, Arithmetic::Double);
        assert!((0..m).all(|q| nan.get(20, q).is_nan()));
        assert_eq!(nan.data.iter().filter(|v| v.is_nan()).count(), m, "only row 20 is NaN");
        let params = crate::params::Params::preset(crate::params::Preset::Paper).search;
        for dd in [&zero, &nan] {
            let matches = crate::search::search(dd, &params);
            let h = crate::search::effective_ds(params.ds) / 2;
            for x in &matches[h..m - h] {
                let r = x.reference_index.expect("a defined match");
                assert!(r.abs_diff(x.query_index) <= 2, "{x:?}");
            }
        }
    }
}
