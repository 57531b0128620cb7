//! Stage 2 on learned descriptors (`--descriptor`): the difference matrix D from one vector per
//! frame (NetVLAD, CosPlace, MixVPR ... or any ONNX image model), instead of SeqSLAM's sums of
//! absolute differences over patch-normalised pixels ([`crate::difference`]). The rest of the
//! pipeline is unchanged: contrast enhancement over the fixed window or the segment (paper
//! Eq. 11), the sequence search, the outputs.
//!
//! - cosine (the default): `D[r][q] = 1 - <r, q> / (|r| |q|)`, the descriptors L2-normalised
//!   first (in f64, stored as f32), clamped at 0 below (rounding can give -1e-7 for a pair of
//!   equal vectors);
//! - l2: `D[r][q] = |r - q| = sqrt(|r|^2 + |q|^2 - 2 <r, q>)`, clamped at 0 under the root.
//!
//! The products `<r, q>` are one matrix product ([`gemm::dot_block`]); a block of queries gives
//! bit-identical values to the whole matrix, so the streaming mode works on descriptors too.

pub mod gemm;

use serde::Serialize;

use crate::types::Matrix;

/// How two descriptors are compared (the setting `descriptors.distance`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Distance {
    /// `1 - cos`, on L2-normalised descriptors (what VPR networks are trained for).
    #[default]
    Cosine,
    /// The Euclidean distance of the descriptors as they are.
    L2,
}

impl Distance {
    /// As on the command line and in the run metadata: `cosine` or `l2`.
    pub fn name(self) -> &'static str {
        match self {
            Distance::Cosine => "cosine",
            Distance::L2 => "l2",
        }
    }
}

impl std::str::FromStr for Distance {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cosine" => Ok(Distance::Cosine),
            "l2" => Ok(Distance::L2),
            _ => Err(format!("{s:?}: expected cosine or l2")),
        }
    }
}

/// One descriptor per kept frame of a traversal.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptors {
    /// D, the length of every vector.
    pub dims: usize,
    /// frames x D, row-major.
    pub values: Vec<f32>,
    /// Where they came from, as in the run metadata: `model:NAME.onnx`, `file:NAME.mcap` or
    /// `npy:NAME.npy`.
    pub source: String,
    /// The model that made them, when known (file name, sha256).
    pub model: Option<(String, String)>,
}

impl Descriptors {
    /// The number of frames.
    pub fn frames(&self) -> usize {
        self.values.len().checked_div(self.dims).unwrap_or(0)
    }
}

/// The largest squared norm of a descriptor: products of two such vectors stay finite in f32
/// (whose largest value is 3.4e38).
pub const MAX_SQUARED_NORM: f64 = 1e36;

/// The checks every descriptor passes before D: at least one value, all finite, a squared norm
/// of at most [`MAX_SQUARED_NORM`], and (for the cosine) not all zero. An error names the frame (its index among `values`' rows).
pub fn check_vectors(values: &[f32], dims: usize, distance: Distance) -> Result<(), (usize, String)> {
    if dims == 0 {
        return Err((0, "descriptors of 0 values".into()));
    }
    for (k, v) in values.chunks_exact(dims).enumerate() {
        if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err((k, format!("value {i} is {x}, not a finite number")));
        }
        let squared: f64 = v.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
        if squared > MAX_SQUARED_NORM {
            return Err((k, format!("its squared norm {squared:e} is too large for float32 products (at most 1e36)")));
        }
        if distance == Distance::Cosine && v.iter().all(|&x| x == 0.0) {
            let hint = crate::msg![" (", crate::setting::Setting::DescriptorDistance, " l2 compares them as they are)"];
            return Err((
                k,
                format!("all {dims} values are zero: its cosine with any descriptor is undefined{}", hint.worded()),
            ));
        }
    }
    Ok(())
}

/// One side's descriptors as the kernel reads them: L2-normalised rows for the cosine, the
/// rows as they are and their squared norms for l2.
#[derive(Debug, Clone)]
pub struct Prepared {
    dims: usize,
    rows: Vec<f32>,
    squared_norms: Vec<f64>,
}

impl Prepared {
    /// `d` prepared for `distance` (checked by [`check_vectors`] before).
    pub fn new(d: &Descriptors, distance: Distance) -> Self {
        let norms: Vec<f64> =
            d.values.chunks_exact(d.dims).map(|v| v.iter().map(|&x| f64::from(x) * f64::from(x)).sum()).collect();
        let rows = match distance {
            Distance::Cosine => d
                .values
                .chunks_exact(d.dims)
                .zip(&norms)
                .flat_map(|(v, &s)| {
                    let norm = s.sqrt();
                    v.iter().map(move |&x| (f64::from(x) / norm) as f32)
                })
                .collect(),
            Distance::L2 => d.values.clone(),
        };
        Prepared { dims: d.dims, rows, squared_norms: norms }
    }

    /// The number of frames.
    pub fn frames(&self) -> usize {
        self.rows.len() / self.dims
    }
}

/// With l2, a pair whose expanded squared distance `|r|^2 + |q|^2 - 2 <r, q>` is below this
/// fraction of `|r|^2 + |q|^2` has it summed directly, `sum (r_i - q_i)^2` in f64: for such
/// near-equal pairs the expansion loses most of its digits to cancellation.
pub const L2_DIRECT_BELOW: f64 = 1e-2;

/// `sum (a_i - b_i)^2` in f64, in index order.
fn squared_distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2)).sum()
}

/// The columns `q0 .. q0 + count` of D (one per query, n reference values each).
pub fn distance_block(reference: &Prepared, query: &Prepared, distance: Distance, q0: usize, count: usize) -> Matrix {
    assert_eq!(reference.dims, query.dims, "descriptor lengths differ");
    let n = reference.frames();
    let dots = gemm::dot_block(&reference.rows, &query.rows, reference.dims, q0, count);
    let data = match distance {
        Distance::Cosine => dots.into_iter().map(|p| (1.0 - p).max(0.0)).collect(),
        Distance::L2 => {
            let d = reference.dims;
            let (r, q) = (&reference.rows, &query.rows);
            dots.chunks_exact(n.max(1))
                .zip(q0..q0 + count)
                .flat_map(|(row, qi)| {
                    let qn = query.squared_norms[qi];
                    row.iter().zip(&reference.squared_norms).enumerate().map(move |(ri, (&p, &rn))| {
                        let expanded = rn + qn - 2.0 * f64::from(p);
                        // Near-equal pairs: the expansion cancels (the f32 product's rounding is
                        // of the order of |r| |q| 1e-7), so the distance is summed directly.
                        let squared = if expanded < L2_DIRECT_BELOW * (rn + qn) {
                            squared_distance(&r[ri * d..(ri + 1) * d], &q[qi * d..(qi + 1) * d])
                        } else {
                            expanded
                        };
                        squared.max(0.0).sqrt() as f32
                    })
                })
                .collect()
        }
    };
    Matrix { n_ref: n, n_query: count, data }
}

/// The whole difference matrix D of two traversals' descriptors (of one length D).
pub fn distance_matrix(reference: &Descriptors, query: &Descriptors, distance: Distance) -> Matrix {
    let (r, q) = (Prepared::new(reference, distance), Prepared::new(query, distance));
    distance_block(&r, &q, distance, 0, q.frames())
}

/// The naive twin of [`distance_matrix`]: the definitions in f64 (query-major, as [`Matrix`]).
pub fn distance_matrix_naive(reference: &Descriptors, query: &Descriptors, distance: Distance) -> Vec<f64> {
    let d = reference.dims;
    let rows = |x: &Descriptors| -> Vec<Vec<f64>> {
        x.values.chunks_exact(d).map(|v| v.iter().map(|&x| f64::from(x)).collect()).collect()
    };
    let (r, q) = (rows(reference), rows(query));
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut out = Vec::with_capacity(r.len() * q.len());
    for qv in &q {
        for rv in &r {
            out.push(match distance {
                Distance::Cosine => {
                    let dot: f64 = qv.iter().zip(rv).map(|(a, b)| a * b).sum();
                    (1.0 - dot / (norm(qv) * norm(rv))).max(0.0)
                }
                Distance::L2 => qv.iter().zip(rv).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt(),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn descriptors(frames: usize, dims: usize, seed: u64) -> Descriptors {
        let mut rng = crate::rng::SplitMix64::new(seed);
        let values = (0..frames * dims).map(|_| rng.normal() as f32).collect();
        Descriptors { dims, values, source: "test".into(), model: None }
    }

    #[test]
    fn both_distances_equal_their_definitions() {
        for (n, m, d) in [(40, 30, 512), (9, 700, 64), (130, 3, 4096)] {
            let (r, q) = (descriptors(n, d, 1), descriptors(m, d, 2));
            for distance in [Distance::Cosine, Distance::L2] {
                let fast = distance_matrix(&r, &q, distance);
                let naive = distance_matrix_naive(&r, &q, distance);
                assert_eq!((fast.n_ref, fast.n_query), (n, m));
                for (k, (&f, &g)) in fast.data.iter().zip(&naive).enumerate() {
                    let rel = (f64::from(f) - g).abs() / g.abs().max(1e-12);
                    assert!(rel <= 1e-6, "{distance:?} n {n} m {m} d {d} at {k}: {f} vs {g} (relative {rel:e})");
                }
            }
        }
    }

    #[test]
    fn cosine_is_zero_on_the_same_direction_and_two_on_the_opposite() {
        let r = Descriptors { dims: 3, values: vec![1.0, 2.0, 2.0, -1.0, -2.0, -2.0], source: "r".into(), model: None };
        let q = Descriptors { dims: 3, values: vec![3.0, 6.0, 6.0], source: "q".into(), model: None };
        let d = distance_matrix(&r, &q, Distance::Cosine);
        assert_eq!(d.data[0], 0.0);
        assert!((d.data[1] - 2.0).abs() < 1e-6);
        let l2 = distance_matrix(&r, &q, Distance::L2);
        assert!((l2.data[0] - 6.0).abs() < 1e-5 && (l2.data[1] - 12.0).abs() < 1e-5, "{:?}", l2.data);
    }

    #[test]
    fn l2_of_equal_and_near_equal_vectors_is_exact() {
        let r = descriptors(50, 512, 5);
        // The same vectors, and each nudged by 1e-3 in one value (true distance 1e-3).
        let mut q = r.clone();
        for k in 0..25 {
            q.values[k * 512 + k] += 1e-3;
        }
        let fast = distance_matrix(&r, &q, Distance::L2);
        let naive = distance_matrix_naive(&r, &q, Distance::L2);
        for k in 0..50 {
            let (f, g) = (f64::from(fast.data[k * 50 + k]), naive[k * 50 + k]);
            if k >= 25 {
                assert_eq!(f, 0.0, "a vector against itself");
            } else {
                assert!((f - g).abs() <= 1e-6 * g, "near-equal {k}: {f} vs {g}");
            }
        }
        for (k, (&f, &g)) in fast.data.iter().zip(&naive).enumerate() {
            assert!((f64::from(f) - g).abs() <= 1e-6 * g.max(1e-3), "{k}: {f} vs {g}");
        }
    }

    #[test]
    fn blocks_give_the_columns_of_the_whole_matrix() {
        let (r, q) = (descriptors(300, 100, 3), descriptors(200, 100, 4));
        for distance in [Distance::Cosine, Distance::L2] {
            let whole = distance_matrix(&r, &q, distance);
            let (pr, pq) = (Prepared::new(&r, distance), Prepared::new(&q, distance));
            for (q0, count) in [(0, 7), (7, 150), (157, 43)] {
                let b = distance_block(&pr, &pq, distance, q0, count);
                assert_eq!(b.data, whole.data[q0 * 300..(q0 + count) * 300]);
            }
        }
    }

    #[test]
    fn undefined_vectors_are_named() {
        let e = check_vectors(&[1.0, 0.0, 0.0, 0.0], 2, Distance::Cosine).unwrap_err();
        assert_eq!(e.0, 1);
        assert!(e.1.contains("all 2 values are zero") && e.1.contains("descriptors.distance l2"), "{}", e.1);
        assert!(check_vectors(&[1.0, 0.0, 0.0, 0.0], 2, Distance::L2).is_ok());
        let e = check_vectors(&[1.0, f32::NAN], 2, Distance::L2).unwrap_err();
        assert!(e.1.contains("value 1 is NaN"), "{}", e.1);
        assert!(check_vectors(&[], 0, Distance::L2).is_err());
        let e = check_vectors(&[1e19, 1.0], 2, Distance::L2).unwrap_err();
        assert!(e.1.contains("too large for float32 products"), "{}", e.1);
    }
}
