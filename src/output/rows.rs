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
pub fn min_pool(row: &[f32], factor: usize) -> Vec<f32> {
    row.chunks(factor.max(1))
        .map(|c| c.iter().copied().fold(f32::NAN, |a, v| if a.is_nan() || v < a { v } else { a }))
        .collect()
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
