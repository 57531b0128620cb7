//! Stage 2: the difference matrix D (OpenSeqSLAM `doDifferenceMatrix.m`).
//!
//! `D(i, j) = sum_p |Q_j(p) - R_i(p)| / s` over the patch-normalised 8-bit images, with s the
//! number of reference images (OpenSeqSLAM 2013) or of pixels (OpenSeqSLAM2), see
//! [`DifferenceScale`]. The sum of absolute differences is exact in integers; the division is
//! done in single precision as MATLAB does on its `single` data.

use rayon::prelude::*;

use crate::params::DifferenceScale;
use crate::types::Matrix;

/// Sum of absolute differences, the plain way: the twin the fast kernel is tested against.
pub fn sad_naive(a: &[u8], b: &[u8]) -> u32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as i32 - y as i32).unsigned_abs()).sum()
}

/// Sum of absolute differences in blocks of 32 bytes with 16-bit lanes, a shape the compiler
/// vectorises (`psadbw`-like) without target-specific code. Exact: a block adds at most
/// 32 * 255 < 2^16 per lane sum.
pub fn sad(a: &[u8], b: &[u8]) -> u32 {
    assert_eq!(a.len(), b.len());
    const BLOCK: usize = 32;
    let mut total = 0u32;
    let mut ca = a.chunks_exact(BLOCK);
    let mut cb = b.chunks_exact(BLOCK);
    for (x, y) in (&mut ca).zip(&mut cb) {
        let mut lanes = [0u16; BLOCK];
        for k in 0..BLOCK {
            lanes[k] = x[k].abs_diff(y[k]) as u16;
        }
        total += lanes.iter().map(|&v| v as u32).sum::<u32>();
    }
    total + sad_naive(ca.remainder(), cb.remainder())
}

fn divisor(scale: DifferenceScale, n_ref: usize, pixels: usize) -> f32 {
    match scale {
        DifferenceScale::ReferenceCount => n_ref as f32,
        DifferenceScale::PixelCount => pixels as f32,
    }
}

/// D over all pairs, in parallel over query frames. `reference[i]` and `query[j]` are the
/// patch-normalised images, all of one length.
pub fn difference_matrix(reference: &[Vec<u8>], query: &[Vec<u8>], scale: DifferenceScale) -> Matrix {
    let n = reference.len();
    let pixels = reference.first().map_or(0, |r| r.len());
    let div = divisor(scale, n, pixels);
    let mut m = Matrix::zeros(n, query.len());
    if n == 0 {
        return m;
    }
    m.data.par_chunks_mut(n).zip(query.par_iter()).for_each(|(col, q)| {
        for (d, r) in col.iter_mut().zip(reference) {
            *d = sad(q, r) as f32 / div;
        }
    });
    m
}

/// The naive twin of [`difference_matrix`]: one thread, [`sad_naive`].
pub fn difference_matrix_naive(reference: &[Vec<u8>], query: &[Vec<u8>], scale: DifferenceScale) -> Matrix {
    let n = reference.len();
    let pixels = reference.first().map_or(0, |r| r.len());
    let div = divisor(scale, n, pixels);
    let mut m = Matrix::zeros(n, query.len());
    for (j, q) in query.iter().enumerate() {
        for (i, r) in reference.iter().enumerate() {
            m.data[j * n + i] = sad_naive(q, r) as f32 / div;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> u8 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 56) as u8
    }

    #[test]
    fn fast_sad_equals_naive() {
        let mut s = 7;
        for len in [0, 1, 31, 32, 33, 100, 2048] {
            let a: Vec<u8> = (0..len).map(|_| lcg(&mut s)).collect();
            let b: Vec<u8> = (0..len).map(|_| lcg(&mut s)).collect();
            assert_eq!(sad(&a, &b), sad_naive(&a, &b), "len {len}");
        }
        let a = vec![255u8; 2048];
        let b = vec![0u8; 2048];
        assert_eq!(sad(&a, &b), 255 * 2048);
    }

    #[test]
    fn matrix_equals_naive_and_self_match_is_diagonal() {
        let mut s = 11;
        let frames: Vec<Vec<u8>> = (0..9).map(|_| (0..64).map(|_| lcg(&mut s)).collect()).collect();
        for scale in [DifferenceScale::ReferenceCount, DifferenceScale::PixelCount] {
            let fast = difference_matrix(&frames, &frames, scale);
            assert_eq!(fast, difference_matrix_naive(&frames, &frames, scale));
            for q in 0..9 {
                let col = fast.column(q);
                assert_eq!(col[q], 0.0);
                assert!(col.iter().enumerate().all(|(r, &v)| r == q || v > 0.0));
            }
        }
    }
}
