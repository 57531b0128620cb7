//! Bilinear resizing of 8-bit RGB frames exactly as Pillow's `Image.resize(size, BILINEAR)`
//! computes it, which is what torchvision's `transforms.Resize((H, W))` does to the PIL images
//! that places365's demo feeds its networks (`run_placesCNN_unified.py`: `trn.Resize((224,224))`).
//!
//! Pillow's resampling (its `Resample.c`) is separable and antialiased: each output pixel is a
//! weighted sum of the input pixels under a triangle filter whose support grows with the
//! downscaling factor; the weights are rounded to fixed point, the horizontal pass is stored as
//! 8-bit samples, then the vertical pass runs over those. The rounding of both passes matters for
//! bit-exact results, so this follows it step by step (our own code, written from that
//! description); `tests/integration/attribute_models.rs` checks it against Pillow bit for bit.

/// Fixed-point precision of the 8-bit weights: 32 - 8 - 2 bits (Pillow `PRECISION_BITS`).
const PRECISION_BITS: u32 = 32 - 8 - 2;

/// The triangle (bilinear) filter, support 1.
fn triangle(x: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 {
        1.0 - x
    } else {
        0.0
    }
}

/// For every output position along one axis: the first input index and the fixed-point weights
/// of the input samples from there on.
fn coefficients(in_size: usize, out_size: usize) -> Vec<(usize, Vec<i64>)> {
    let scale = in_size as f64 / out_size as f64;
    let filter_scale = scale.max(1.0);
    let support = filter_scale; // the triangle's support (1) times the filter scale
    let inv = 1.0 / filter_scale;
    (0..out_size)
        .map(|xx| {
            let center = (xx as f64 + 0.5) * scale;
            // C's (int) truncates toward zero; then clamp to the image.
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
            let weights: Vec<f64> = (xmin..xmax).map(|x| triangle((x as f64 - center + 0.5) * inv)).collect();
            let total: f64 = weights.iter().sum();
            let unit = (1u64 << PRECISION_BITS) as f64;
            let fixed = weights
                .iter()
                .map(|&w| {
                    let k = if total != 0.0 { w / total } else { w };
                    // Round half away from zero, as Pillow's normalize_coeffs_8bpc.
                    if k < 0.0 {
                        (-0.5 + k * unit) as i64
                    } else {
                        (0.5 + k * unit) as i64
                    }
                })
                .collect();
            (xmin, fixed)
        })
        .collect()
}

/// Pillow's `clip8`: the fixed-point sum back to a sample, saturating.
fn clip8(acc: i64) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

/// One resampling pass of interleaved 3-channel rows along x.
fn horizontal(src: &[u8], w: usize, h: usize, out_w: usize) -> Vec<u8> {
    let coeffs = coefficients(w, out_w);
    let mut out = vec![0u8; out_w * h * 3];
    for y in 0..h {
        let row = &src[y * w * 3..(y + 1) * w * 3];
        for (xx, (xmin, k)) in coeffs.iter().enumerate() {
            for c in 0..3 {
                let mut acc: i64 = 1 << (PRECISION_BITS - 1);
                for (j, &kj) in k.iter().enumerate() {
                    acc += row[(xmin + j) * 3 + c] as i64 * kj;
                }
                out[(y * out_w + xx) * 3 + c] = clip8(acc);
            }
        }
    }
    out
}

/// One resampling pass of interleaved 3-channel rows along y.
fn vertical(src: &[u8], w: usize, h: usize, out_h: usize) -> Vec<u8> {
    let coeffs = coefficients(h, out_h);
    let mut out = vec![0u8; w * out_h * 3];
    for (yy, (ymin, k)) in coeffs.iter().enumerate() {
        for x in 0..w * 3 {
            let mut acc: i64 = 1 << (PRECISION_BITS - 1);
            for (j, &kj) in k.iter().enumerate() {
                acc += src[(ymin + j) * w * 3 + x] as i64 * kj;
            }
            out[yy * w * 3 + x] = clip8(acc);
        }
    }
    out
}

/// Resize interleaved RGB (`w * h * 3` bytes) to `out_w x out_h` like Pillow's bilinear resize:
/// the horizontal pass first (when the width changes), then the vertical pass (when the height
/// changes); a frame already at the target size is returned unchanged.
pub fn resize_rgb_bilinear(src: &[u8], w: usize, h: usize, out_w: usize, out_h: usize) -> Vec<u8> {
    assert_eq!(src.len(), w * h * 3, "RGB buffer of {w}x{h}");
    let across = if out_w != w { horizontal(src, w, h, out_w) } else { src.to_vec() };
    if out_h != h {
        vertical(&across, out_w, h, out_h)
    } else {
        across
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_size_is_a_copy_and_a_flat_frame_stays_flat() {
        let src: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
        assert_eq!(resize_rgb_bilinear(&src, 4, 3, 4, 3), src);
        let flat = vec![200u8; 50 * 30 * 3];
        assert!(resize_rgb_bilinear(&flat, 50, 30, 7, 13).iter().all(|&v| v == 200));
        assert!(resize_rgb_bilinear(&flat, 50, 30, 224, 224).iter().all(|&v| v == 200));
    }

    #[test]
    fn weights_sum_to_one_in_fixed_point_and_cover_the_support() {
        for (i, o) in [(640, 224), (224, 640), (100, 99), (3, 1), (1, 5)] {
            for (xmin, k) in coefficients(i, o) {
                let s: i64 = k.iter().sum();
                assert!((s - (1 << PRECISION_BITS)).abs() <= k.len() as i64, "{i}->{o}: {s}");
                assert!(xmin + k.len() <= i);
            }
        }
    }

    #[test]
    fn halving_averages_neighbours() {
        // 4 -> 2 along x: each output is the mean of a pair with triangle weights over 4 inputs
        // (support 2): (1/8, 3/8, 3/8, 1/8) centred, clipped at the edges.
        let row: Vec<u8> = [0u8, 100, 200, 40].iter().flat_map(|&v| [v, v, v]).collect();
        let out = resize_rgb_bilinear(&row, 4, 1, 2, 1);
        // left: inputs 0..3 weights (3/8, 3/8, 1/8)/(7/8) -> (0*3 + 100*3 + 200) / 7 = 71.4
        assert_eq!(out[0], 71);
        // right: inputs 1..4 weights (1/8, 3/8, 3/8)/(7/8) -> (100 + 600 + 120) / 7 = 117.1
        assert_eq!(out[3], 117);
    }
}
