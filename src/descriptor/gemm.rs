//! The kernel of the descriptor distance matrix: the products `<q, r>` of every query
//! descriptor with every reference descriptor, a matrix product `Q R^T`, with its naive twin.
//!
//! The fast kernel runs `matrixmultiply`'s `sgemm` (blocked and packed, AVX2/FMA chosen at run
//! time) on fixed tiles of [`TILE_QUERIES`] x [`TILE_REFERENCES`] products, the tiles in parallel
//! (rayon), each on one thread. A product's value does not depend on the tiling, the block of
//! queries asked for or the thread count: `sgemm` sums each one over `k` in blocks whose size
//! depends on D alone (tested: `blocks_and_tiles_do_not_change_a_value`).

use rayon::prelude::*;

/// Query rows per tile of the fast kernel.
pub const TILE_QUERIES: usize = 128;
/// Reference rows per tile of the fast kernel.
pub const TILE_REFERENCES: usize = 512;

/// The output pointer, shared by the tiles (each writes its own disjoint rectangle).
#[derive(Clone, Copy)]
struct Out(*mut f32);
// SAFETY: the tiles write disjoint elements of one allocation that outlives them.
unsafe impl Send for Out {}
unsafe impl Sync for Out {}

impl Out {
    /// The element `k` of the output (a method, so that closures capture the whole `Out`).
    fn at(self, k: usize) -> *mut f32 {
        // SAFETY (of the callers): `k` is within the output.
        self.0.wrapping_add(k)
    }
}

/// `out[(q - q0) * n + r] = <query[q], reference[r]>` for the queries `q0 .. q0 + count`:
/// `reference` is n x `dims` and `query` m x `dims`, both row-major.
pub fn dot_block(reference: &[f32], query: &[f32], dims: usize, q0: usize, count: usize) -> Vec<f32> {
    assert!(dims > 0 && reference.len().is_multiple_of(dims) && query.len().is_multiple_of(dims));
    let n = reference.len() / dims;
    assert!((q0 + count) * dims <= query.len(), "queries {q0}..{} of {}", q0 + count, query.len() / dims);
    let mut out = vec![0f32; count * n];
    if n == 0 || count == 0 {
        return out;
    }
    let tiles: Vec<(usize, usize)> =
        (0..count).step_by(TILE_QUERIES).flat_map(|a| (0..n).step_by(TILE_REFERENCES).map(move |b| (a, b))).collect();
    let dst = Out(out.as_mut_ptr());
    tiles.par_iter().for_each(|&(a, b)| {
        let (rows, cols) = (TILE_QUERIES.min(count - a), TILE_REFERENCES.min(n - b));
        let d = dims as isize;
        // SAFETY: A is rows x dims at query row q0 + a (row stride dims), B is dims x cols with
        // B[k][j] = reference[b + j][k] (row stride 1, column stride dims), C is the rows x cols
        // rectangle of `out` at (a, b) (row stride n); all within their slices (checked above),
        // and no two tiles share an element of C.
        unsafe {
            matrixmultiply::sgemm(
                rows,
                dims,
                cols,
                1.0,
                query.as_ptr().add((q0 + a) * dims),
                d,
                1,
                reference.as_ptr().add(b * dims),
                1,
                d,
                0.0,
                dst.at(a * n + b),
                n as isize,
                1,
            );
        }
    });
    out
}

/// The naive twin of [`dot_block`]: every product summed in f64 in index order (what the tests
/// check the fast kernel against).
pub fn dot_block_naive(reference: &[f32], query: &[f32], dims: usize, q0: usize, count: usize) -> Vec<f64> {
    let n = reference.len() / dims;
    let mut out = Vec::with_capacity(count * n);
    for q in q0..q0 + count {
        let qv = &query[q * dims..(q + 1) * dims];
        for r in 0..n {
            let rv = &reference[r * dims..(r + 1) * dims];
            out.push(qv.iter().zip(rv).map(|(&x, &y)| f64::from(x) * f64::from(y)).sum());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random(len: usize, seed: u64) -> Vec<f32> {
        let mut rng = crate::rng::SplitMix64::new(seed);
        (0..len).map(|_| rng.next_f64() as f32 * 2.0 - 1.0).collect()
    }

    #[test]
    fn the_fast_kernel_equals_its_naive_twin() {
        // Sizes that are not multiples of the tiles or of the kernel's blocks.
        for &(n, m, d) in &[(1, 1, 1), (7, 5, 3), (600, 130, 300), (513, 129, 1031)] {
            let (r, q) = (random(n * d, 1), random(m * d, 2));
            let fast = dot_block(&r, &q, d, 0, m);
            let naive = dot_block_naive(&r, &q, d, 0, m);
            // Each product is a sum of d terms of magnitude <= 1: f32 rounding grows with
            // sqrt(d) at most d * eps; the bound relative to the sum of |terms|.
            for (k, (&f, &g)) in fast.iter().zip(&naive).enumerate() {
                let (qi, ri) = (k / n, k % n);
                let scale: f64 = (0..d).map(|i| f64::from((q[qi * d + i] * r[ri * d + i]).abs())).sum();
                assert!((f64::from(f) - g).abs() <= 1e-6 * scale.max(1e-30), "n {n} m {m} d {d}: {f} vs {g}");
            }
        }
    }

    #[test]
    fn blocks_and_tiles_do_not_change_a_value() {
        let (n, m, d) = (700, 300, 77);
        let (r, q) = (random(n * d, 3), random(m * d, 4));
        let whole = dot_block(&r, &q, d, 0, m);
        for &(q0, count) in &[(0, 1), (5, 17), (129, 171), (299, 1)] {
            let part = dot_block(&r, &q, d, q0, count);
            assert_eq!(part, whole[q0 * n..(q0 + count) * n], "block {q0}+{count}");
        }
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        assert_eq!(one.install(|| dot_block(&r, &q, d, 0, m)), whole);
    }
}
