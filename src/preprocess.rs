//! Stage 1: from a decoded frame to the patch-normalised image SeqSLAM compares.
//!
//! OpenSeqSLAM `doPreprocessing.m`: `rgb2gray` -> `imresize(img, [32 64], 'lanczos3')` -> crop
//! -> `patchNormalize.m`. The result is 8-bit, as OpenSeqSLAM stores it (`uint8`), so the sum
//! of absolute differences of the next stage is exact integer arithmetic.

use image::{imageops, GrayImage};

use crate::params::{NormMode, PreprocessParams};
use crate::types::GreyImage;

/// MATLAB `rgb2gray` weights (the first row of the inverse NTSC transform, as in MATLAB's
/// `rgb2gray.m` and Octave's image package).
const RGB2GRAY: [f64; 3] = [0.298_936_021_293_775, 0.587_043_074_451_121, 0.114_020_904_255_103];

/// The products `RGB2GRAY[c] * v` for every 8-bit value v, computed at compile time with the
/// same f64 multiplication as [`rgb_to_grey_naive`] (const evaluation follows IEEE 754).
const GREY_TERMS: [[f64; 256]; 3] = {
    let mut t = [[0.0; 256]; 3];
    let mut c = 0;
    while c < 3 {
        let mut v = 0;
        while v < 256 {
            t[c][v] = RGB2GRAY[c] * v as f64;
            v += 1;
        }
        c += 1;
    }
    t
};

/// Grey value of one RGB pixel, rounded half away from zero like MATLAB's cast to uint8.
///
/// Bit for bit [`rgb_to_grey_naive`] (tested on all 2^24 colours): the same three products,
/// looked up, added in the same order `(r + g) + b`, and the rounding done without a libm call:
/// the sum is in [0, 256), so truncation and a comparison of the (exact) fraction with 0.5 is
/// `round`.
#[inline]
pub fn rgb_to_grey(r: u8, g: u8, b: u8) -> u8 {
    let v = GREY_TERMS[0][r as usize] + GREY_TERMS[1][g as usize] + GREY_TERMS[2][b as usize];
    let t = v as u32;
    (t + (v - t as f64 >= 0.5) as u32).min(255) as u8
}

/// [`rgb_to_grey`] written as the formula: the naive twin.
pub fn rgb_to_grey_naive(r: u8, g: u8, b: u8) -> u8 {
    let v = RGB2GRAY[0] * r as f64 + RGB2GRAY[1] * g as f64 + RGB2GRAY[2] * b as f64;
    v.round().clamp(0.0, 255.0) as u8
}

/// `matlab_u8(offset + z.round())` for a finite z: MATLAB's `round` (half away from zero) and
/// saturating cast to uint8, without a libm call or a branch on the value. Clamping z to
/// +-1024 first changes nothing after the saturation and keeps `z as i32` (truncation) exact;
/// the fraction `z - trunc(z)` is exact too.
#[inline(always)]
fn round_to_u8(offset: i32, z: f64) -> u8 {
    let z = z.clamp(-1024.0, 1024.0);
    let t = z as i32;
    let f = z - t as f64;
    (offset + t + (f >= 0.5) as i32 - (f <= -0.5) as i32).clamp(0, 255) as u8
}

/// Resize with Lanczos3 to `width` x `height` (no resampling when the size already matches,
/// as OpenSeqSLAM's Nordland demo runs with `DO_RESIZE = 0` on 64x32 images), then crop.
pub fn resize_and_crop(img: &GreyImage, params: &PreprocessParams) -> GreyImage {
    resize_and_crop_owned(img.clone(), params)
}

/// [`resize_and_crop`] of an image the caller no longer needs: its pixels are resized, or,
/// at the target size and without a crop, returned as they are.
pub fn resize_and_crop_owned(img: GreyImage, params: &PreprocessParams) -> GreyImage {
    let resized = if needs_resize(&img, params) { resize(img.pixels, img.width, img.height, params) } else { img };
    match params.crop {
        None => resized,
        Some(rect) => crop(&resized, rect),
    }
}

fn needs_resize(img: &GreyImage, params: &PreprocessParams) -> bool {
    img.width != params.width || img.height != params.height
}

/// Lanczos3 resize of a `width` x `height` image to the target size.
fn resize(pixels: Vec<u8>, width: usize, height: usize, params: &PreprocessParams) -> GreyImage {
    let src = GrayImage::from_raw(width as u32, height as u32, pixels)
        .expect("GreyImage invariant: pixels.len() == width * height");
    let dst = imageops::resize(&src, params.width as u32, params.height as u32, imageops::FilterType::Lanczos3);
    GreyImage::new(params.width, params.height, dst.into_raw())
}

/// The inclusive rectangle `[x0, y0, x1, y1]` of a decoded frame, before the resize: the crop
/// `semseq import --crop` records and the paper applies to its raw video (its Section IV-A crops
/// the frames before downsampling). Why not, when it does not fit the frame.
pub fn crop_source(img: GreyImage, rect: [usize; 4]) -> std::result::Result<GreyImage, String> {
    let [x0, y0, x1, y1] = rect;
    if x1 < x0 || y1 < y0 || x1 >= img.width || y1 >= img.height {
        return Err(format!(
            "the source crop {x0},{y0},{x1},{y1} does not fit the {}x{} frame (inclusive corners, x1 < width, y1 < height)",
            img.width, img.height
        ));
    }
    Ok(crop(&img, rect))
}

/// The inclusive rectangle `[x0, y0, x1, y1]` of an image.
fn crop(img: &GreyImage, [x0, y0, x1, y1]: [usize; 4]) -> GreyImage {
    let (w, h) = (x1 - x0 + 1, y1 - y0 + 1);
    let mut px = Vec::with_capacity(w * h);
    for y in y0..=y1 {
        px.extend_from_slice(&img.pixels[y * img.width + x0..=y * img.width + x1]);
    }
    GreyImage::new(w, h, px)
}

/// OpenSeqSLAM `patchNormalize.m`. The image is tiled from the top-left corner into full
/// `side x side` patches (`ii = 1:s:H+1`); leftover rows and columns at the right and bottom keep
/// their grey values. Each patch becomes, in mode 1,
/// `127 + round((p - mean(p)) / std(p))` (std with N-1, MATLAB `round` = half away from zero,
/// stored as uint8 with saturation). A zero-variance patch gives 0/0 = NaN, which MATLAB's
/// uint8 cast turns into 0: the whole patch becomes 0. Mode 0 maps min..max to 0..255
/// (`max == min` -> NaN -> 0 likewise).
///
/// Equal to [`patch_normalise_naive`], without its allocation per patch and libm `round` per
/// pixel: the same f64 expressions in the same order, the mean and variance summed row by row
/// over the patch as there, then MATLAB's `round` and uint8 cast as an inline truncation and a
/// comparison of the exact fraction with 0.5. A patch whose values would all be NaN (zero
/// variance, or max == min) is written as 0 directly.
pub fn patch_normalise(img: &GreyImage, side: usize, mode: NormMode) -> Vec<u8> {
    let (w, h) = (img.width, img.height);
    let mut out = img.pixels.clone();
    let n = (side * side) as f64;
    for py in 0..h / side {
        for px in 0..w / side {
            // The patch's rows: pixels[row..row + side] for each row start, top to bottom.
            let rows = (0..side).map(|dy| (py * side + dy) * w + px * side);
            match mode {
                NormMode::ZScore => {
                    // `Sum` in the naive twin starts from -0.0; the first term is >= +0.0, so
                    // starting from 0.0 gives the same sums.
                    let mut sum = 0.0;
                    for row in rows.clone() {
                        for &v in &img.pixels[row..row + side] {
                            sum += v as f64;
                        }
                    }
                    let mean = sum / n;
                    let mut sq = 0.0;
                    for row in rows.clone() {
                        for &v in &img.pixels[row..row + side] {
                            sq += (v as f64 - mean) * (v as f64 - mean);
                        }
                    }
                    let std = (sq / (n - 1.0)).sqrt();
                    for row in rows {
                        let (src, dst) = (&img.pixels[row..row + side], &mut out[row..row + side]);
                        if std > 0.0 {
                            for (o, &v) in dst.iter_mut().zip(src) {
                                *o = round_to_u8(127, (v as f64 - mean) / std);
                            }
                        } else {
                            // std 0: every pixel is the mean, 0/0; std NaN (one pixel): NaN.
                            dst.fill(0);
                        }
                    }
                }
                NormMode::MinMax => {
                    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                    for row in rows.clone() {
                        for &v in &img.pixels[row..row + side] {
                            lo = lo.min(v as f64);
                            hi = hi.max(v as f64);
                        }
                    }
                    let f = 255.0 / (hi - lo);
                    for row in rows {
                        let (src, dst) = (&img.pixels[row..row + side], &mut out[row..row + side]);
                        if hi > lo {
                            for (o, &v) in dst.iter_mut().zip(src) {
                                *o = round_to_u8(0, f * (v as f64 - lo));
                            }
                        } else {
                            // max == min: inf * 0 = NaN for every pixel.
                            dst.fill(0);
                        }
                    }
                }
            }
        }
    }
    out
}

/// [`patch_normalise`] the plain way, one patch buffer and `Vec` at a time: the naive twin.
pub fn patch_normalise_naive(img: &GreyImage, side: usize, mode: NormMode) -> Vec<u8> {
    let (w, h) = (img.width, img.height);
    let mut out = img.pixels.clone();
    let n = (side * side) as f64;
    let mut patch = vec![0f64; side * side];
    for py in 0..h / side {
        for px in 0..w / side {
            for dy in 0..side {
                let row = (py * side + dy) * w + px * side;
                for dx in 0..side {
                    patch[dy * side + dx] = img.pixels[row + dx] as f64;
                }
            }
            let values: Vec<u8> = match mode {
                NormMode::ZScore => {
                    let mean = patch.iter().sum::<f64>() / n;
                    let var = patch.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0);
                    let std = var.sqrt();
                    patch.iter().map(|v| matlab_u8(127.0 + ((v - mean) / std).round())).collect()
                }
                NormMode::MinMax => {
                    let lo = patch.iter().cloned().fold(f64::INFINITY, f64::min);
                    let hi = patch.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    let f = 255.0 / (hi - lo);
                    patch.iter().map(|v| matlab_u8((f * (v - lo)).round())).collect()
                }
            };
            for dy in 0..side {
                let row = (py * side + dy) * w + px * side;
                out[row..row + side].copy_from_slice(&values[dy * side..(dy + 1) * side]);
            }
        }
    }
    out
}

/// MATLAB's conversion of a double to uint8: round (already done), saturate, NaN -> 0.
fn matlab_u8(v: f64) -> u8 {
    if v.is_nan() {
        0
    } else {
        v.clamp(0.0, 255.0) as u8
    }
}

/// The whole stage for one frame: resize/crop then patch normalisation.
pub fn preprocess(img: &GreyImage, params: &PreprocessParams) -> (GreyImage, Vec<u8>) {
    preprocess_owned(img.clone(), params)
}

/// [`preprocess`] of a frame the caller no longer needs (no copy at the target size).
pub fn preprocess_owned(img: GreyImage, params: &PreprocessParams) -> (GreyImage, Vec<u8>) {
    let small = resize_and_crop_owned(img, params);
    let normalised = patch_normalise(&small, params.patch_size, params.norm_mode);
    (small, normalised)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_weights_match_matlab() {
        assert_eq!(rgb_to_grey(255, 255, 255), 255);
        assert_eq!(rgb_to_grey(0, 0, 0), 0);
        // 0.298936*255 = 76.2287 -> 76; MATLAB rgb2gray(uint8([255 0 0])) = 76.
        assert_eq!(rgb_to_grey(255, 0, 0), 76);
        assert_eq!(rgb_to_grey(0, 255, 0), 150);
        assert_eq!(rgb_to_grey(0, 0, 255), 29);
        for v in 0..=255u8 {
            assert_eq!(rgb_to_grey(v, v, v), v);
        }
    }

    #[test]
    fn round_to_u8_is_round_and_the_uint8_cast() {
        let mut values = vec![0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 0.49999999999999994, -0.49999999999999994];
        values.extend([127.5, -127.5, -126.5, 128.5, 254.5, 255.5, -1023.5, 1024.5, 5e-324, -5e-324, 1e300, -1e300]);
        values.extend([f64::MAX, f64::MIN, 2f64.powi(31), -(2f64.powi(31)), 2f64.powi(53), -(2f64.powi(63))]);
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..200_000 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            // finite random bit patterns (any exponent), and values around the halves in range
            let r = f64::from_bits(x);
            values.push(if r.is_finite() { r } else { 1.0 });
            values.push((x >> 40) as f64 / 8192.0 - 1024.0);
        }
        for z in values {
            for offset in [0, 127] {
                assert_eq!(round_to_u8(offset, z), matlab_u8(offset as f64 + z.round()), "{offset} + {z:e}");
            }
        }
    }

    #[test]
    fn patch_normalisation_by_hand() {
        // One 2x2 patch [0 2; 4 6] in a 3x3 image: mean 3, std sqrt(20/3) = 2.582;
        // z = -1.16, -0.39, 0.39, 1.16 -> round -1, 0, 0, 1 -> 126 127 127 128. The third row
        // and column are leftovers and keep their values.
        let img = GreyImage::new(3, 3, vec![0, 2, 9, 4, 6, 9, 9, 9, 9]);
        let out = patch_normalise(&img, 2, NormMode::ZScore);
        assert_eq!(out, vec![126, 127, 9, 127, 128, 9, 9, 9, 9]);
    }

    #[test]
    fn zero_variance_patch_becomes_zero() {
        let img = GreyImage::new(4, 2, vec![5, 5, 1, 3, 5, 5, 3, 1]);
        let out = patch_normalise(&img, 2, NormMode::ZScore);
        assert_eq!(&out[0..2], &[0, 0]);
        assert_eq!(&out[4..6], &[0, 0]);
        let mm = patch_normalise(&img, 2, NormMode::MinMax);
        assert_eq!(mm, vec![0, 0, 0, 255, 0, 0, 255, 0]);
    }

    #[test]
    fn no_resampling_at_target_size_and_crop() {
        let params = PreprocessParams {
            width: 4,
            height: 2,
            crop: Some([1, 0, 2, 1]),
            patch_size: 2,
            norm_mode: NormMode::ZScore,
        };
        let img = GreyImage::new(4, 2, (0..8).collect());
        let small = resize_and_crop(&img, &params);
        assert_eq!(small, GreyImage::new(2, 2, vec![1, 2, 5, 6]));
        let big = GreyImage::new(8, 4, vec![100; 32]);
        let r = resize_and_crop(&big, &PreprocessParams { crop: None, ..params });
        assert_eq!((r.width, r.height), (4, 2));
        assert!(r.pixels.iter().all(|&p| p == 100));
    }

    #[test]
    fn borrowed_and_owned_resize_and_crop_agree() {
        let textured = |w: usize, h: usize| GreyImage::new(w, h, (0..w * h).map(|i| (i * 37 % 251) as u8).collect());
        for crop in [None, Some([1, 0, 2, 1]), Some([0, 0, 3, 1])] {
            let params = PreprocessParams { width: 4, height: 2, crop, patch_size: 2, norm_mode: NormMode::ZScore };
            for img in [textured(4, 2), textured(8, 4), textured(5, 3)] {
                let borrowed = resize_and_crop(&img, &params);
                assert_eq!(
                    borrowed,
                    resize_and_crop_owned(img.clone(), &params),
                    "{crop:?} {}x{}",
                    img.width,
                    img.height
                );
                // resize (or not), then crop, the plain way
                let resized = if (img.width, img.height) == (4, 2) {
                    img.clone()
                } else {
                    let src = GrayImage::from_raw(img.width as u32, img.height as u32, img.pixels.clone()).unwrap();
                    let dst = imageops::resize(&src, 4, 2, imageops::FilterType::Lanczos3);
                    GreyImage::new(4, 2, dst.into_raw())
                };
                let want = match crop {
                    None => resized,
                    Some([x0, y0, x1, y1]) => {
                        let px = (y0..=y1).flat_map(|y| resized.pixels[y * 4 + x0..=y * 4 + x1].to_vec()).collect();
                        GreyImage::new(x1 - x0 + 1, y1 - y0 + 1, px)
                    }
                };
                assert_eq!(borrowed, want, "{crop:?} {}x{}", img.width, img.height);
                assert_eq!(preprocess(&img, &params), preprocess_owned(img.clone(), &params));
            }
        }
    }
}
