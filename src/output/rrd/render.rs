//! Matrices and camera frames as grey pixels for the recording: block-averaged down to the side
//! limit ([`super::MAX_MATRIX_SIDE`] by default) and stretched to 0..=255 (see [`Stretch`]).

use crate::types::{GreyImage, Matrix};

/// Percentiles of the finite values mapped to black and white in the matrix images.
const STRETCH: (f64, f64) = (0.01, 0.99);

/// A matrix as a downsampled grey image.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct MatrixImage {
    /// Pixels a row (reference axis).
    pub(super) width: usize,
    /// Rows (query axis).
    pub(super) height: usize,
    /// Row-major grey levels.
    pub(super) pixels: Vec<u8>,
    /// Reference frames per pixel column.
    pub(super) step_ref: usize,
    /// Query frames per pixel row.
    pub(super) step_query: usize,
}

impl MatrixImage {
    /// Pixel x of the left edge of reference column `r`.
    pub(super) fn x(&self, r: usize) -> f32 {
        r as f32 / self.step_ref as f32
    }

    /// Pixel y of the centre of query row `q`.
    pub(super) fn y(&self, q: usize) -> f32 {
        (q as f32 + 0.5) / self.step_query as f32
    }
}

/// Value at fraction `p` of the sorted finite values (nearest rank).
fn percentile(sorted: &[f32], p: f64) -> f32 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// How a matrix's values become grey levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Stretch {
    /// One range for the whole matrix: its [`STRETCH`] percentiles (the enhanced matrices).
    Global,
    /// Each query row by rank: black = the row's smallest finite value, white = its largest, ties
    /// share a level. For the raw D, whose rows differ in level (day against night) and whose few
    /// very different frames (a dark room) would take most of any linear range, so that a linear
    /// stretch hides the match in each row.
    RowRank,
}

/// Grey level of every value of `row` by its rank among the finite values (ties: the lowest
/// rank); non-finite values -> 0.
fn rank_grey(row: &[f32], out: &mut Vec<u8>) {
    let mut sorted: Vec<f32> = row.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    let last = sorted.len().saturating_sub(1).max(1) as f64;
    out.extend(row.iter().map(|&v| {
        if !v.is_finite() {
            return 0;
        }
        let rank = sorted.partition_point(|&s| s < v);
        (rank as f64 / last * 255.0).round().clamp(0.0, 255.0) as u8
    }));
}

/// The [`STRETCH`] percentile range of the finite values (None: no finite value; the full range
/// when the percentiles coincide).
fn stretch_range(values: &[f32]) -> Option<(f32, f32)> {
    let mut sorted: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f32::total_cmp);
    let (lo, hi) = (percentile(&sorted, STRETCH.0), percentile(&sorted, STRETCH.1));
    // A matrix dominated by one value: fall back to the full range.
    Some(if hi > lo { (lo, hi) } else { (sorted[0], sorted[sorted.len() - 1]) })
}

/// Values in `lo..=hi` to 0..=255, clamped; non-finite values and an empty range give 0.
fn to_grey(values: &[f32], range: Option<(f32, f32)>, out: &mut Vec<u8>) {
    let (lo, hi) = range.unwrap_or((0.0, 0.0));
    let span = f64::from(hi) - f64::from(lo);
    out.extend(values.iter().map(|&v| {
        if v.is_finite() && span > 0.0 {
            ((f64::from(v) - f64::from(lo)) / span * 255.0).round().clamp(0.0, 255.0) as u8
        } else {
            0
        }
    }));
}

/// Block-average `m` (finite values only; blocks without any become NaN) so that neither side
/// exceeds `max_side`, then map the finite values to 0..=255 as [`Stretch`] says (non-finite -> 0;
/// a constant matrix -> 0). Row = query, column = reference.
pub(super) fn matrix_image(m: &Matrix, max_side: usize, stretch: Stretch) -> MatrixImage {
    let max_side = max_side.max(1);
    let step_ref = m.n_ref.div_ceil(max_side).max(1);
    let step_query = m.n_query.div_ceil(max_side).max(1);
    let width = m.n_ref.div_ceil(step_ref);
    let height = m.n_query.div_ceil(step_query);
    let mut values = vec![f32::NAN; width * height];
    if step_ref == 1 && step_query == 1 {
        values.copy_from_slice(&m.data);
    } else {
        let mut sum = vec![0.0f64; width];
        let mut count = vec![0u32; width];
        for (y, out_row) in values.chunks_mut(width.max(1)).enumerate() {
            sum.fill(0.0);
            count.fill(0);
            let q_end = ((y + 1) * step_query).min(m.n_query);
            for q in y * step_query..q_end {
                for (r, &v) in m.column(q).iter().enumerate() {
                    if v.is_finite() {
                        sum[r / step_ref] += f64::from(v);
                        count[r / step_ref] += 1;
                    }
                }
            }
            for ((o, &s), &c) in out_row.iter_mut().zip(&sum).zip(&count) {
                if c > 0 {
                    *o = (s / f64::from(c)) as f32;
                }
            }
        }
    }
    let mut pixels = Vec::with_capacity(values.len());
    match stretch {
        Stretch::Global => to_grey(&values, stretch_range(&values), &mut pixels),
        Stretch::RowRank => {
            for row in values.chunks(width.max(1)) {
                rank_grey(row, &mut pixels);
            }
        }
    }
    MatrixImage { width, height, pixels, step_ref, step_query }
}

/// `img` block-averaged by the smallest integer factor that brings both sides to `max_side` or less.
pub(super) fn downsample(img: &GreyImage, max_side: usize) -> GreyImage {
    let step = img.width.max(img.height).div_ceil(max_side.max(1)).max(1);
    if step == 1 {
        return img.clone();
    }
    let (w, h) = (img.width.div_ceil(step), img.height.div_ceil(step));
    let mut sum = vec![0u32; w * h];
    let mut count = vec![0u32; w * h];
    for y in 0..img.height {
        for x in 0..img.width {
            let o = (y / step) * w + x / step;
            sum[o] += u32::from(img.pixels[y * img.width + x]);
            count[o] += 1;
        }
    }
    let pixels = sum.iter().zip(&count).map(|(&s, &c)| ((s + c / 2) / c.max(1)) as u8).collect();
    GreyImage { width: w, height: h, pixels }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::rrd::MAX_MATRIX_SIDE;

    fn matrix(n_ref: usize, n_query: usize, f: impl Fn(usize, usize) -> f32) -> Matrix {
        let mut m = Matrix::zeros(n_ref, n_query);
        for q in 0..n_query {
            for r in 0..n_ref {
                m.data[q * n_ref + r] = f(r, q);
            }
        }
        m
    }

    #[test]
    fn small_matrix_is_scaled_not_resampled() {
        let m = matrix(3, 2, |r, q| (q * 3 + r) as f32);
        let img = matrix_image(&m, MAX_MATRIX_SIDE, Stretch::Global);
        assert_eq!((img.width, img.height, img.step_ref, img.step_query), (3, 2, 1, 1));
        assert_eq!(img.pixels, vec![0, 51, 102, 153, 204, 255]);
    }

    #[test]
    fn non_finite_values_are_zero_and_ignored_in_the_range() {
        let m = matrix(4, 1, |r, _| [f32::NAN, 2.0, f32::INFINITY, 4.0][r]);
        let img = matrix_image(&m, MAX_MATRIX_SIDE, Stretch::Global);
        assert_eq!(img.pixels, vec![0, 0, 0, 255]);
        let constant = matrix(2, 2, |_, _| 7.0);
        assert_eq!(matrix_image(&constant, 8, Stretch::Global).pixels, vec![0; 4]);
    }

    #[test]
    fn large_matrix_is_block_averaged_over_finite_values() {
        // 5 reference x 3 query, max side 2 -> steps 3 and 2 -> 2 x 2 pixels.
        let m = matrix(5, 3, |r, q| if (r, q) == (0, 0) { f32::NAN } else { (r + 10 * q) as f32 });
        let img = matrix_image(&m, 2, Stretch::Global);
        assert_eq!((img.width, img.height, img.step_ref, img.step_query), (2, 2, 3, 2));
        // Block means: (1+2+10+11+12)/5 = 7.2, (3+4+13+14)/4 = 8.5, 21, 23.5.
        let expect = |v: f64| ((v - 7.2) / (23.5 - 7.2) * 255.0).round() as u8;
        assert_eq!(img.pixels, vec![expect(7.2), expect(8.5), expect(21.0), expect(23.5)]);
        let big = Matrix::zeros(MAX_MATRIX_SIDE * 2 + 1, 10);
        let img = matrix_image(&big, MAX_MATRIX_SIDE, Stretch::Global);
        assert!(img.width <= MAX_MATRIX_SIDE && img.height == 10);
    }

    #[test]
    fn row_rank_grades_each_query_row_on_its_own() {
        // Row 1 is row 0 plus 100 with an outlier: by rank it still spreads over 0..=255.
        let m = matrix(4, 2, |r, q| if (r, q) == (3, 1) { 1e6 } else { (r * 2 + q * 100) as f32 });
        let img = matrix_image(&m, MAX_MATRIX_SIDE, Stretch::RowRank);
        assert_eq!(img.pixels, vec![0, 85, 170, 255, 0, 85, 170, 255]);
        let ties = matrix(3, 1, |r, _| [1.0, 1.0, f32::NAN][r]);
        assert_eq!(matrix_image(&ties, MAX_MATRIX_SIDE, Stretch::RowRank).pixels, vec![0, 0, 0]);
    }

    #[test]
    fn outliers_do_not_wash_out_the_stretch() {
        // 200 values 0..=199 plus one huge outlier: the 99th percentile, not the outlier, is white.
        let m = matrix(201, 1, |r, _| if r == 200 { 1e6 } else { r as f32 });
        let img = matrix_image(&m, MAX_MATRIX_SIDE, Stretch::Global);
        assert_eq!(img.pixels[0], 0);
        assert_eq!(img.pixels[200], 255);
        assert!(img.pixels[100] > 120 && img.pixels[100] < 135, "{}", img.pixels[100]);
    }

    #[test]
    fn large_images_are_block_averaged() {
        let img = GreyImage::new(5, 3, (0..15).map(|i| i as u8 * 10).collect());
        assert_eq!(downsample(&img, 8), img);
        let small = downsample(&img, 3);
        assert_eq!((small.width, small.height), (3, 2));
        // Top-left block: 0, 10, 50, 60 -> 30.
        assert_eq!(small.pixels[0], 30);
        // Bottom-right block: the single pixel 140.
        assert_eq!(small.pixels[5], 140);
    }
}
