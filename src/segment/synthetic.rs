//! Synthetic scene-attribute drives with a known segmentation, for tests and for measuring
//! `--states auto` (`tools/segment_selection.rs`).
//!
//! A drive is a sequence of runs; every run is one of K place categories. Category k has a mean
//! vector `mu_k` with entries uniform in [0.1, 0.9]; frame t of a run of category k is
//! `clamp(mu_k + e_t, 0, 1)` with AR(1) noise `e_t = rho e_t-1 + sqrt(1 - rho^2) sigma z_t`
//! per dimension (`z_t` standard normal, stationary standard deviation `sigma`; `rho = 0` is
//! independent noise). The noise carries on across run boundaries, as camera drift would.
//! Everything is drawn from [`SplitMix64`]: the same spec gives the same drive everywhere.

use crate::rng::SplitMix64;

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveSpec {
    /// Number of place categories K.
    pub categories: usize,
    /// Attribute dimensions D.
    pub dims: usize,
    /// Run lengths in order; their categories are drawn (every category once in the first K
    /// runs, in random order, then at random, never the same as the previous run).
    pub run_lengths: Vec<usize>,
    /// Noise standard deviation.
    pub sigma: f64,
    /// AR(1) coefficient of the noise, in [0, 1).
    pub rho: f64,
    /// Seed of the [`SplitMix64`] the categories, means and noise are drawn from.
    pub seed: u64,
}

/// A generated drive.
#[derive(Debug, Clone, PartialEq)]
pub struct Drive {
    /// T x D, row-major, in [0, 1].
    pub values: Vec<f64>,
    /// D, the attributes per frame.
    pub dims: usize,
    /// True category of every frame.
    pub labels: Vec<usize>,
}

impl Drive {
    /// T, the frames of the drive.
    pub fn frames(&self) -> usize {
        self.labels.len()
    }
}

/// Run lengths uniform in `min..=max` (`runs` of them), with the second run set to `min` so
/// that every drive has a run of the shortest length inside it.
pub fn random_run_lengths(runs: usize, min: usize, max: usize, seed: u64) -> Vec<usize> {
    let mut rng = SplitMix64::new(seed ^ 0x5eed_1e57);
    let mut v: Vec<usize> = (0..runs).map(|_| min + rng.below(max + 1 - min)).collect();
    if runs > 2 {
        v[1] = min;
    }
    v
}

/// Generates the drive `spec` describes.
pub fn generate(spec: &DriveSpec) -> Drive {
    let (k, d) = (spec.categories.max(1), spec.dims);
    let mut rng = SplitMix64::new(spec.seed);
    let means: Vec<f64> = (0..k * d).map(|_| 0.1 + 0.8 * rng.next_f64()).collect();
    let mut order: Vec<usize> = (0..k).collect();
    for i in (1..k).rev() {
        order.swap(i, rng.below(i + 1));
    }
    let mut cats = Vec::with_capacity(spec.run_lengths.len());
    for r in 0..spec.run_lengths.len() {
        let c = if r < k {
            order[r]
        } else if k == 1 {
            0
        } else {
            let prev = cats[r - 1];
            let c = rng.below(k - 1);
            if c >= prev {
                c + 1
            } else {
                c
            }
        };
        cats.push(c);
    }
    let innovation = (1.0 - spec.rho * spec.rho).max(0.0).sqrt() * spec.sigma;
    let mut e: Vec<f64> = (0..d).map(|_| spec.sigma * rng.normal()).collect();
    let (mut values, mut labels) = (Vec::new(), Vec::new());
    for (&len, &c) in spec.run_lengths.iter().zip(&cats) {
        for _ in 0..len {
            for (j, ej) in e.iter_mut().enumerate() {
                *ej = spec.rho * *ej + innovation * rng.normal();
                values.push((means[c * d + j] + *ej).clamp(0.0, 1.0));
            }
            labels.push(c);
        }
    }
    Drive { values, dims: d, labels }
}

/// Adjusted Rand index of two labellings of the same frames (Hubert & Arabie 1985): 1 for the
/// same partition, about 0 for independent ones.
pub fn adjusted_rand_index(a: &[usize], b: &[usize]) -> f64 {
    assert_eq!(a.len(), b.len(), "adjusted_rand_index: lengths differ");
    let (na, nb) = (a.iter().max().map_or(0, |m| m + 1), b.iter().max().map_or(0, |m| m + 1));
    let mut table = vec![0f64; na * nb];
    for (&x, &y) in a.iter().zip(b) {
        table[x * nb + y] += 1.0;
    }
    let c2 = |v: f64| v * (v - 1.0) / 2.0;
    let sum_ij: f64 = table.iter().map(|&v| c2(v)).sum();
    let rows: f64 = table.chunks(nb).map(|r| c2(r.iter().sum())).sum();
    let cols: f64 = (0..nb).map(|j| c2((0..na).map(|i| table[i * nb + j]).sum())).sum();
    let expected = rows * cols / c2(a.len() as f64);
    let max = (rows + cols) / 2.0;
    if max == expected {
        return 1.0; // both partitions trivial (one cluster, or all singletons)
    }
    (sum_ij - expected) / (max - expected)
}

/// Starts of every run after the first (the segment boundaries) of a labelling.
pub fn boundaries(labels: &[usize]) -> Vec<usize> {
    (1..labels.len()).filter(|&t| labels[t] != labels[t - 1]).collect()
}

/// F1 of the found boundaries against the true ones, a found boundary matching an unmatched
/// true one within `tol` frames (greedy, in order). 1 when both are empty.
pub fn boundary_f1(found: &[usize], truth: &[usize], tol: usize) -> f64 {
    if found.is_empty() && truth.is_empty() {
        return 1.0;
    }
    let mut used = vec![false; truth.len()];
    let mut hits = 0usize;
    for &f in found {
        if let Some(j) = (0..truth.len()).find(|&j| !used[j] && f.abs_diff(truth[j]) <= tol) {
            used[j] = true;
            hits += 1;
        }
    }
    2.0 * hits as f64 / (found.len() + truth.len()) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drives_are_deterministic_and_in_range() {
        let spec = DriveSpec { categories: 3, dims: 5, run_lengths: vec![10, 5, 20], sigma: 0.1, rho: 0.9, seed: 4 };
        let (a, b) = (generate(&spec), generate(&spec));
        assert_eq!(a, b);
        assert_eq!(a.frames(), 35);
        assert!(a.values.iter().all(|v| (0.0..=1.0).contains(v)));
        assert_eq!(boundaries(&a.labels), vec![10, 15]);
    }

    #[test]
    fn ari_and_boundary_f1() {
        assert_eq!(adjusted_rand_index(&[0, 0, 1, 1], &[1, 1, 0, 0]), 1.0);
        assert!(adjusted_rand_index(&[0, 0, 1, 1], &[0, 1, 0, 1]) < 0.0);
        assert_eq!(boundary_f1(&[10, 31], &[11, 30], 2), 1.0);
        assert_eq!(boundary_f1(&[10], &[20], 2), 0.0);
        assert!((boundary_f1(&[10, 50], &[10], 2) - 2.0 / 3.0).abs() < 1e-12);
    }
}
