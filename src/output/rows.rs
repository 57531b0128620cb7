//! The difference and enhanced rows a query sidecar holds (`--difference-rows`): every value
//! (`full`), pooled for display (`pooled`, the default) or none.
//!
//! A row of a 30 000-frame reference is 120 KB; a run of 30 000 queries writes one D row and one
//! enhanced row per method for every query, 3.6 GB each. Pooled rows keep at most
//! [`POOLED_MAX`] values: value j is the smallest of the factor f consecutive values `j f ..
//! (j + 1) f` (NaN ignored; NaN when all are), so the valley of the best match stays visible.
//! A reference of at most [`POOLED_MAX`] frames is not pooled (f = 1: the full rows, byte for
//! byte). Matches, candidates and segments are never pooled.
//!
//! The smallest value commutes with OpenSeqSLAM's shift of the enhanced matrix
//! ([`crate::enhance::shifted`] rounds a monotone function of its input): pooling the z-scores
//! and then shifting gives the bits of pooling the shifted values, which lets the streaming
//! mode and sharded runs pool before the shift is known.

use std::borrow::Cow;

/// The largest number of values of a pooled row.
pub const POOLED_MAX: usize = 2048;

/// What `--difference-rows` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RowsMode {
    /// Every value of every row.
    Full,
    /// At most [`POOLED_MAX`] values per row (the default).
    #[default]
    Pooled,
    /// No row channels.
    None,
}

impl RowsMode {
    /// The name on the command line and in the run metadata.
    pub fn name(self) -> &'static str {
        match self {
            RowsMode::Full => "full",
            RowsMode::Pooled => "pooled",
            RowsMode::None => "none",
        }
    }

    /// From its name.
    pub fn parse(s: &str) -> Option<RowsMode> {
        [RowsMode::Full, RowsMode::Pooled, RowsMode::None].into_iter().find(|m| m.name() == s)
    }
}

/// The rows as written for a reference of n frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowShape {
    /// Every value.
    Full,
    /// The smallest of every `factor` consecutive values (factor > 1).
    Pooled {
        /// Values per pooled value.
        factor: usize,
    },
    /// No rows.
    None,
}

impl RowShape {
    /// The shape `mode` gives rows of `n` values.
    pub fn new(mode: RowsMode, n: usize) -> RowShape {
        match mode {
            RowsMode::Full => RowShape::Full,
            RowsMode::None => RowShape::None,
            RowsMode::Pooled => match n.div_ceil(POOLED_MAX) {
                0 | 1 => RowShape::Full,
                factor => RowShape::Pooled { factor },
            },
        }
    }

    /// From the run metadata (`difference_rows`, `difference_row_pool`; neither: full rows).
    pub fn from_metadata(meta: &std::collections::BTreeMap<String, String>) -> Option<RowShape> {
        match meta.get("difference_rows").map(String::as_str) {
            None | Some("full") => Some(RowShape::Full),
            Some("none") => Some(RowShape::None),
            Some("pooled") => {
                let factor = meta.get("difference_row_pool")?.parse().ok().filter(|&f: &usize| f > 1)?;
                Some(RowShape::Pooled { factor })
            }
            Some(_) => None,
        }
    }

    /// The run metadata that names the shape: nothing for full rows (as runs always wrote
    /// them), `difference_rows` (and `difference_row_pool`) otherwise.
    pub fn metadata(self) -> Vec<(String, String)> {
        match self {
            RowShape::Full => Vec::new(),
            RowShape::None => vec![("difference_rows".into(), "none".into())],
            RowShape::Pooled { factor } => {
                vec![("difference_rows".into(), "pooled".into()), ("difference_row_pool".into(), factor.to_string())]
            }
        }
    }

    /// Whether rows are written at all.
    pub fn written(self) -> bool {
        self != RowShape::None
    }

    /// How the shape reads in messages: `full rows`, `rows pooled by 15`, `no rows`.
    pub fn describe(self) -> String {
        match self {
            RowShape::Full => "full rows".into(),
            RowShape::Pooled { factor } => format!("rows pooled by {factor} (smallest of {factor} values)"),
            RowShape::None => "no rows".into(),
        }
    }

    /// The values written for a row of `n` values (0 when none are).
    pub fn len(self, n: usize) -> usize {
        match self {
            RowShape::Full => n,
            RowShape::Pooled { factor } => n.div_ceil(factor),
            RowShape::None => 0,
        }
    }

    /// `row` as written: itself, pooled, or empty.
    pub fn apply(self, row: &[f32]) -> Cow<'_, [f32]> {
        match self {
            RowShape::Full => Cow::Borrowed(row),
            RowShape::Pooled { factor } => Cow::Owned(min_pool(row, factor)),
            RowShape::None => Cow::Borrowed(&[]),
        }
    }
}

/// The smallest of every `factor` consecutive values of `row` (NaN ignored; NaN when all are;
/// the first of equal values), the last group shorter when `factor` does not divide the length.
///
/// Exactly [`min_pool_naive`], faster: a group of at least 8 values is covered by 8-value
/// windows (the last one overlapping the one before: a minimum does not mind a value seen
/// twice), folded lane by lane with `v < m` from +inf (`minps`; NaN and +inf never enter), then
/// across the lanes, instead of one chain of dependent comparisons per group. A nonzero finite
/// minimum has the bits of the first value equal to it, which the naive fold returns; a group
/// whose minimum comes out as a zero (the sign of its first zero matters), +inf or none (every
/// value inf or NaN) is folded the naive way.
pub fn min_pool(row: &[f32], factor: usize) -> Vec<f32> {
    const L: usize = 8;
    let lower = |a: f32, v: f32| if v < a { v } else { a };
    row.chunks(factor.max(1))
        .map(|c| {
            let low = if c.len() >= L {
                let mut m = [f32::INFINITY; L];
                let mut at = 0;
                loop {
                    let x: &[f32; L] = c[at..at + L].try_into().expect("a window of L values");
                    for l in 0..L {
                        m[l] = lower(m[l], x[l]);
                    }
                    if at + L == c.len() {
                        break;
                    }
                    at = (at + L).min(c.len() - L);
                }
                m.into_iter().fold(f32::INFINITY, lower)
            } else {
                c.iter().copied().fold(f32::INFINITY, lower)
            };
            if low != 0.0 && low < f32::INFINITY {
                low
            } else {
                min_of(c)
            }
        })
        .collect()
}

/// The naive twin of [`min_pool`]: one fold per group.
pub fn min_pool_naive(row: &[f32], factor: usize) -> Vec<f32> {
    row.chunks(factor.max(1)).map(min_of).collect()
}

/// The first smallest non-NaN value of `values`; NaN when all are (or when there are none).
fn min_of(values: &[f32]) -> f32 {
    values.iter().copied().fold(f32::NAN, |a, v| if a.is_nan() || v < a { v } else { a })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pooling_keeps_the_smallest_and_ignores_nan() {
        let row = [3.0, 1.0, f32::NAN, 2.0, f32::NAN, f32::NAN, 5.0];
        let p = min_pool(&row, 2);
        assert_eq!(p.len(), 4);
        assert_eq!((p[0], p[1]), (1.0, 2.0));
        assert!(p[2].is_nan());
        assert_eq!(p[3], 5.0);
    }

    /// [`min_pool`] against [`min_pool_naive`], bit for bit, on rows with NaN runs, inf of both
    /// signs and zeros of both signs, for factors below, at and above the 8 lanes and lengths
    /// that leave a short last group.
    #[test]
    fn fast_pooling_equals_the_naive_fold() {
        let mut s = 11u64;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            s >> 33
        };
        let special = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 0.0, -0.0, 1.5, -1.5];
        let mut rows: Vec<Vec<f32>> = vec![Vec::new(), vec![f32::NAN; 40], vec![f32::INFINITY; 40], vec![-0.0; 40]];
        for _ in 0..40 {
            let len = (next() % 300) as usize + 1;
            let nan_run = (next() % 3 == 0).then(|| (next() % len as u64) as usize);
            rows.push(
                (0..len)
                    .map(|i| match (nan_run.is_some_and(|r| i >= r && i < r + 20), next() % 6) {
                        (true, _) => f32::NAN,
                        (_, 0) => special[(next() % 7) as usize],
                        (_, 1) => ((next() % 5) as f32 - 2.0) * 0.5,
                        _ => (next() % 10_000) as f32 / 997.0 - 5.0,
                    })
                    .collect(),
            );
        }
        let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
        for (r, row) in rows.iter().enumerate() {
            for factor in [0, 1, 2, 3, 7, 8, 9, 15, 16, 17, 24, 33, 250] {
                assert_eq!(bits(min_pool(row, factor)), bits(min_pool_naive(row, factor)), "row {r}, factor {factor}");
            }
        }
    }

    #[test]
    fn shapes_by_length() {
        assert_eq!(RowShape::new(RowsMode::Pooled, 2048), RowShape::Full);
        assert_eq!(RowShape::new(RowsMode::Pooled, 2049), RowShape::Pooled { factor: 2 });
        assert_eq!(RowShape::new(RowsMode::Pooled, 30_000), RowShape::Pooled { factor: 15 });
        assert_eq!(RowShape::new(RowsMode::Pooled, 30_000).len(30_000), 2000);
        assert_eq!(RowShape::new(RowsMode::Full, 30_000), RowShape::Full);
        for shape in [RowShape::Full, RowShape::None, RowShape::Pooled { factor: 7 }] {
            let meta = shape.metadata().into_iter().collect();
            assert_eq!(RowShape::from_metadata(&meta), Some(shape));
        }
    }

    /// Pooling commutes with the shift of the enhanced matrix, bit for bit: the streaming mode
    /// pools z-scores and shifts afterwards, a whole-matrix run shifts and then pools.
    #[test]
    fn pooling_commutes_with_the_shift() {
        let mut s = 7u64;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 33) as f32 / (1u64 << 31) as f32 - 0.5) * 8.0
        };
        let mut row: Vec<f32> = (0..5000).map(|_| next()).collect();
        row[17] = f32::NAN;
        row[100..110].fill(f32::NAN);
        for shift in [0.0, -0.0, -3.999_999_8, 1.25, -2.5e-8] {
            let shifted: Vec<f32> = row.iter().map(|&z| crate::enhance::shifted(z, shift)).collect();
            let a: Vec<u32> = min_pool(&shifted, 3).iter().map(|v| v.to_bits()).collect();
            let b: Vec<u32> = min_pool(&row, 3).iter().map(|&z| crate::enhance::shifted(z, shift).to_bits()).collect();
            assert_eq!(a, b, "shift {shift}");
        }
    }
}
