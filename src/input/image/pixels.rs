//! Payload bytes -> pixels: compressed images (JPEG, PNG, WebP) and raw pixel buffers to grey
//! (what SeqSLAM reads) or to colour (what image models read), within a pixel budget.
//! Which bytes a message carries is [`super::wire`]'s job.
//!
//! # Compressed images
//!
//! JPEG, PNG and WebP, recognised by their magic bytes whatever the `format` string says (ROS
//! publishers write things like `"bgr8; jpeg compressed bgr8"`). Colour becomes grey with
//! MATLAB's `rgb2gray` weights ([`rgb_to_grey`]). Above [`DEFAULT_MAX_FRAME_PIXELS`] (or the
//! budget given) a frame is refused from its header, before its pixels are allocated
//! ([`over_budget`]).
//!
//! # Raw encodings
//!
//! The names of `sensor_msgs/image_encodings.hpp` and of the `foxglove.RawImage` documentation.
//! Rows may be padded (`step` larger than `width` x bytes per pixel; `step` 0 means unpadded).
//!
//! - `mono8`, `8UC1`: as they are. `nv12`, `nv21`, `nv24`: the Y plane (the first `height`
//!   rows of `step` bytes), as it is; the chroma plane is not read.
//! - `rgb8`, `rgba8`, `bgr8`, `bgra8` and the 16-bit `rgb16`, `rgba16`, `bgr16`, `bgra16`:
//!   MATLAB `rgb2gray` weights; alpha is ignored. `8UC3` is `bgr8`, as the `foxglove.RawImage`
//!   documentation defines it and as OpenCV (`cv_bridge`) stores 3-channel images.
//! - 16-bit samples (`mono16`, `16UC1`, the 16-bit colour and Bayer encodings): the high byte,
//!   `v >> 8`, i.e. the full 16-bit range mapped linearly onto 8 bits, truncating. Byte order:
//!   `is_bigendian` of ROS messages (the `big_endian` argument of [`decode_raw_endian`]);
//!   `foxglove.RawImage` has no such field and is little endian (its documentation).
//!   Conversions happen on these 8-bit samples.
//! - `32FC1`: the values are intensities in [0, 1] (0 black, 1 white, as `foxglove.RawImage`
//!   documents it) when the largest finite value of the frame is at most 1: grey =
//!   `round(255 * clamp(v, 0, 1))`. Otherwise (e.g. depth in metres) each frame is stretched
//!   from its smallest to its largest finite value: grey = `round(255 * (v - min) / (max - min))`
//!   (all 0 when max = min). NaN and infinite values (no depth return) become 0. Byte order as
//!   for 16-bit samples.
//! - `uyvy` / `yuv422` (`U Y0 V Y1`) and `yuyv` / `yuv422_yuy2` (`Y0 U Y1 V`): grey = Y as
//!   stored; chroma is dropped and studio-range Y (16..235) is not expanded (SeqSLAM's patch
//!   normalisation is insensitive to such an affine change).
//! - `bayer_rggb8`, `bayer_bggr8`, `bayer_gbrg8`, `bayer_grbg8` and their `16` versions: the four
//!   letters are the filter colours of each 2x2 cell, row by row from the top-left pixel. Each
//!   cell becomes one grey value, `rgb2gray(R, (G1 + G2 + 1) / 2, B)`, given to its four pixels:
//!   a half-resolution demosaic, exact on scenes constant over each cell, and enough for SeqSLAM,
//!   which shrinks frames to 64x32. Width and height must be even.
//!
//! Any other encoding is an error that names it and lists these.

use crate::preprocess::rgb_to_grey;
use crate::types::GreyImage;

/// Default of `ReadOptions::max_frame_pixels` (the pixel budget): the largest frame (width x
/// height) semseq decodes. A PNG of a few kilobytes can declare 20000 x 20000 pixels (400 MB
/// grey); frames above the budget are refused from their header, before anything is allocated
/// for their pixels.
pub const DEFAULT_MAX_FRAME_PIXELS: u64 = 50_000_000;

/// The error for a frame of `width x height` above the pixel budget `max_pixels`, if it is.
pub fn over_budget(width: u64, height: u64, max_pixels: u64) -> Option<String> {
    let pixels = width.saturating_mul(height);
    (pixels > max_pixels).then(|| {
        let budget = crate::setting::Setting::MaxFramePixels;
        crate::msg![
            format!("frame declares {width}x{height} = {pixels} pixels, more than "),
            budget,
            format!(" {max_pixels} (refused before decoding; raise "),
            budget,
            " if such frames are real)"
        ]
        .worded()
    })
}

// ---------------------------------------------------------------------------------------------
// Compressed data

/// A compressed frame to grey: at reduced DCT scale when `jpeg_min_size` is `Some((w, h))`
/// and [`decode_jpeg_scaled_within`] can (a JPEG larger than w x h), else at full size
/// ([`decode_compressed_within`]).
pub fn compressed_grey(
    bytes: &[u8],
    jpeg_min_size: Option<(usize, usize)>,
    max_pixels: u64,
) -> Result<GreyImage, String> {
    let scaled = jpeg_min_size.and_then(|(w, h)| decode_jpeg_scaled_within(bytes, w, h, max_pixels));
    match scaled {
        Some(img) => Ok(img),
        None => decode_compressed_within(bytes, max_pixels),
    }
}

/// The codec of compressed bytes, from their magic bytes: `jpeg`, `png`, `webp` (another format
/// the `image` crate knows by its name in lower case, else `unknown`).
pub fn codec_name(bytes: &[u8]) -> String {
    match image::guess_format(bytes) {
        Ok(image::ImageFormat::Jpeg) => "jpeg".to_string(),
        Ok(image::ImageFormat::Png) => "png".to_string(),
        Ok(image::ImageFormat::WebP) => "webp".to_string(),
        Ok(other) => format!("{other:?}").to_lowercase(),
        Err(_) => "unknown".to_string(),
    }
}

/// A compressed frame to colour through the `image` crate's RGB conversion (alpha dropped,
/// grey replicated): `(width, height, rgb)`, within the budget as [`decode_compressed_within`].
pub fn compressed_rgb(bytes: &[u8], max_pixels: u64) -> Result<(usize, usize, Vec<u8>), String> {
    let img = load_compressed(bytes, max_pixels)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((w, h, img.into_rgb8().into_raw()))
}

/// A JPEG decoded at reduced scale by the inverse DCT of fewer coefficients (the `jpeg-decoder`
/// crate's `scale`, which picks the smallest of 1/8, 1/4, 1/2 and 1 of the coded size that is at
/// least `min_w` x `min_h`), then grey as [`decode_compressed`] makes it. `None` (the caller
/// decodes at full size, with its error messages) when the bytes are not a baseline or
/// progressive 8-bit grey or RGB JPEG, when no reduction is possible, or when the decoder fails.
///
/// A reduced IDCT is a box-like low-pass filter, so the grey values after the resize to
/// `min_w` x `min_h` differ slightly from full decode + Lanczos resize: an opt-in, never in the
/// `openseqslam` preset's reproduction.
pub fn decode_jpeg_scaled(bytes: &[u8], min_w: usize, min_h: usize) -> Option<GreyImage> {
    decode_jpeg_scaled_within(bytes, min_w, min_h, DEFAULT_MAX_FRAME_PIXELS)
}

/// [`decode_jpeg_scaled`] of a JPEG whose coded size is at most `max_pixels` (`None` above it:
/// the full decode then refuses the frame with the budget's message).
pub fn decode_jpeg_scaled_within(bytes: &[u8], min_w: usize, min_h: usize, max_pixels: u64) -> Option<GreyImage> {
    if image::guess_format(bytes).ok()? != image::ImageFormat::Jpeg {
        return None;
    }
    let (min_w, min_h) = (u16::try_from(min_w).ok()?, u16::try_from(min_h).ok()?);
    // The decoder is a third-party parser: a panic on damaged bytes falls back to the full
    // decode (which then reports the frame as bad) instead of ending the process.
    std::panic::catch_unwind(|| {
        let mut d = jpeg_decoder::Decoder::new(bytes);
        d.read_info().ok()?;
        let full = d.info()?;
        if over_budget(full.width.into(), full.height.into(), max_pixels).is_some() {
            return None;
        }
        let (w, h) = d.scale(min_w, min_h).ok()?;
        if (w, h) == (full.width, full.height) {
            return None; // no reduction: the full decode gives the same image
        }
        let px = d.decode().ok()?;
        let (w, h) = (w as usize, h as usize);
        let pixels = match d.info()?.pixel_format {
            jpeg_decoder::PixelFormat::L8 if px.len() == w * h => px,
            jpeg_decoder::PixelFormat::RGB24 if px.len() == 3 * w * h => {
                px.chunks_exact(3).map(|p| rgb_to_grey(p[0], p[1], p[2])).collect()
            }
            _ => return None,
        };
        Some(GreyImage::new(w, h, pixels))
    })
    .ok()
    .flatten()
}

/// JPEG, PNG or WebP bytes, the codec read from the bytes, decoded by the `image` crate: the
/// declared size is checked against `max_pixels` from the header first, and the decoder runs
/// with `image::Limits` from it (width and height at most `max_pixels`, allocations at most
/// `max_pixels` x 8 bytes, the widest pixel: 16-bit RGBA).
fn load_compressed(bytes: &[u8], max_pixels: u64) -> Result<image::DynamicImage, String> {
    let format =
        image::guess_format(bytes).map_err(|_| "compressed data is not a JPEG, PNG or WebP image".to_string())?;
    let reader = || image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    // A header that cannot be read fails in the decode below, with the decoder's message.
    if let Ok((w, h)) = reader().into_dimensions() {
        if let Some(e) = over_budget(w.into(), h.into(), max_pixels) {
            return Err(e);
        }
    }
    let side = u32::try_from(max_pixels).unwrap_or(u32::MAX);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(side);
    limits.max_image_height = Some(side);
    limits.max_alloc = Some(max_pixels.saturating_mul(8));
    let mut r = reader();
    r.limits(limits);
    r.decode().map_err(|e| format!("cannot decode {format:?} data: {e}"))
}

/// JPEG, PNG or WebP bytes to grey (MATLAB `rgb2gray` weights for colour images), frames up to
/// [`DEFAULT_MAX_FRAME_PIXELS`].
pub fn decode_compressed(bytes: &[u8]) -> Result<GreyImage, String> {
    decode_compressed_within(bytes, DEFAULT_MAX_FRAME_PIXELS)
}

/// [`decode_compressed`] with the pixel budget `max_pixels` (`ReadOptions::max_frame_pixels`).
pub fn decode_compressed_within(bytes: &[u8], max_pixels: u64) -> Result<GreyImage, String> {
    let img = load_compressed(bytes, max_pixels)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    // 8-bit RGB and RGBA straight from the decoded samples, without the copy `to_rgb8` makes:
    // it copies RGB and drops the alpha of RGBA (a plain channel cast in image 0.25). The other
    // layouts (16-bit, grey + alpha, ...) go through its conversions as before.
    let pixels = match img {
        image::DynamicImage::ImageLuma8(g) => g.into_raw(),
        image::DynamicImage::ImageRgb8(c) => {
            c.as_raw().chunks_exact(3).map(|p| rgb_to_grey(p[0], p[1], p[2])).collect()
        }
        image::DynamicImage::ImageRgba8(c) => {
            c.as_raw().chunks_exact(4).map(|p| rgb_to_grey(p[0], p[1], p[2])).collect()
        }
        other => other.to_rgb8().pixels().map(|p| rgb_to_grey(p[0], p[1], p[2])).collect(),
    };
    Ok(GreyImage::new(w, h, pixels))
}

// ---------------------------------------------------------------------------------------------
// Raw pixel buffers

/// Filter colour of one Bayer cell position.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cfa {
    R,
    G,
    B,
}

/// How the (8-bit) samples of a row become grey pixels.
#[derive(Clone, Copy)]
enum Pixels {
    /// `channels` interleaved samples per pixel, reduced to one grey value by `grey`.
    Packed { channels: usize, grey: fn(&[u8]) -> u8 },
    /// One 32-bit float per pixel (see the module documentation).
    Float32,
    /// One sample per pixel in a Bayer mosaic; the colours of a 2x2 cell, row by row.
    Bayer([Cfa; 4]),
}

/// Bytes per sample (1, 2 or 4) and what the samples mean.
#[derive(Clone, Copy)]
struct Layout {
    sample_bytes: usize,
    pixels: Pixels,
}

impl Layout {
    fn bytes_per_pixel(self) -> usize {
        match self.pixels {
            Pixels::Packed { channels, .. } => channels * self.sample_bytes,
            Pixels::Float32 | Pixels::Bayer(_) => self.sample_bytes,
        }
    }
}

fn first(p: &[u8]) -> u8 {
    p[0]
}
fn second(p: &[u8]) -> u8 {
    p[1]
}
fn rgb(p: &[u8]) -> u8 {
    rgb_to_grey(p[0], p[1], p[2])
}
fn bgr(p: &[u8]) -> u8 {
    rgb_to_grey(p[2], p[1], p[0])
}

const fn packed(sample_bytes: usize, channels: usize, grey: fn(&[u8]) -> u8) -> Layout {
    Layout { sample_bytes, pixels: Pixels::Packed { channels, grey } }
}

const fn bayer(sample_bytes: usize, cells: [Cfa; 4]) -> Layout {
    Layout { sample_bytes, pixels: Pixels::Bayer(cells) }
}

/// Every raw encoding semseq reads.
const RAW_ENCODINGS: &[(&str, Layout)] = {
    use Cfa::{B, G, R};
    &[
        ("mono8", packed(1, 1, first)),
        ("8UC1", packed(1, 1, first)),
        ("mono16", packed(2, 1, first)),
        ("16UC1", packed(2, 1, first)),
        ("rgb8", packed(1, 3, rgb)),
        ("rgba8", packed(1, 4, rgb)),
        ("bgr8", packed(1, 3, bgr)),
        ("8UC3", packed(1, 3, bgr)),
        ("bgra8", packed(1, 4, bgr)),
        ("rgb16", packed(2, 3, rgb)),
        ("rgba16", packed(2, 4, rgb)),
        ("bgr16", packed(2, 3, bgr)),
        ("bgra16", packed(2, 4, bgr)),
        ("32FC1", Layout { sample_bytes: 4, pixels: Pixels::Float32 }),
        ("uyvy", packed(1, 2, second)),
        ("yuv422", packed(1, 2, second)),
        ("yuyv", packed(1, 2, first)),
        ("yuv422_yuy2", packed(1, 2, first)),
        ("nv12", packed(1, 1, first)),
        ("nv21", packed(1, 1, first)),
        ("nv24", packed(1, 1, first)),
        ("bayer_rggb8", bayer(1, [R, G, G, B])),
        ("bayer_bggr8", bayer(1, [B, G, G, R])),
        ("bayer_gbrg8", bayer(1, [G, B, R, G])),
        ("bayer_grbg8", bayer(1, [G, R, B, G])),
        ("bayer_rggb16", bayer(2, [R, G, G, B])),
        ("bayer_bggr16", bayer(2, [B, G, G, R])),
        ("bayer_gbrg16", bayer(2, [G, B, R, G])),
        ("bayer_grbg16", bayer(2, [G, R, B, G])),
    ]
};

/// The names of the raw encodings [`decode_raw`] reads.
pub fn raw_encodings() -> impl Iterator<Item = &'static str> {
    RAW_ENCODINGS.iter().map(|(name, _)| *name)
}

/// A little-endian raw pixel buffer (rows of `step` bytes, possibly padded) to grey: the
/// `foxglove.RawImage` case. See [`decode_raw_endian`].
pub fn decode_raw(width: usize, height: usize, encoding: &str, step: usize, data: &[u8]) -> Result<GreyImage, String> {
    decode_raw_endian(width, height, encoding, false, step, data)
}

/// The layout of a raw `encoding` and the row geometry of a `width x height` buffer with rows of
/// `step` bytes (0: unpadded), checked against the message: `(layout, step, bytes per row)`.
fn raw_geometry(
    width: usize,
    height: usize,
    encoding: &str,
    step: usize,
    data: &[u8],
) -> Result<(Layout, usize, usize), String> {
    let layout = RAW_ENCODINGS.iter().find(|(name, _)| *name == encoding).map(|e| e.1).ok_or_else(|| {
        format!(
            "raw encoding {encoding:?} is not supported (supported: {})",
            raw_encodings().collect::<Vec<_>>().join(", ")
        )
    })?;
    if width == 0 || height == 0 {
        return Err(format!("raw image has size {width}x{height}"));
    }
    let bpp = layout.bytes_per_pixel();
    let too_large = || format!("raw image {width}x{height} {encoding} is too large");
    let row = width.checked_mul(bpp).ok_or_else(too_large)?;
    let step = if step == 0 { row } else { step };
    if step < row {
        return Err(format!("step {step} is smaller than width {width} x {bpp} bytes ({encoding})"));
    }
    let need = step.checked_mul(height - 1).and_then(|n| n.checked_add(row)).ok_or_else(too_large)?;
    if data.len() < need {
        return Err(format!("raw image {width}x{height} {encoding} needs {need} bytes, message has {}", data.len()));
    }
    Ok((layout, step, row))
}

/// A raw pixel buffer (rows of `step` bytes, possibly padded; `step` 0: unpadded) to grey;
/// `big_endian` applies to 16- and 32-bit samples. The rules are in the module documentation.
pub fn decode_raw_endian(
    width: usize,
    height: usize,
    encoding: &str,
    big_endian: bool,
    step: usize,
    data: &[u8],
) -> Result<GreyImage, String> {
    let (layout, step, row) = raw_geometry(width, height, encoding, step, data)?;
    // From here on width * height <= data.len(), so allocations are bounded by the message.
    let rows = (0..height).map(|y| &data[y * step..y * step + row]);
    // Index of the high byte of a 16-bit sample.
    let high = usize::from(!big_endian);
    let mut samples = Vec::new();
    let to_8bit = |r: &[u8], samples: &mut Vec<u8>| {
        samples.clear();
        match layout.sample_bytes {
            2 => samples.extend(r.chunks_exact(2).map(|s| s[high])),
            _ => samples.extend_from_slice(r),
        }
    };
    let pixels = match layout.pixels {
        Pixels::Packed { channels, grey } => {
            let mut pixels = Vec::with_capacity(width * height);
            for r in rows {
                to_8bit(r, &mut samples);
                pixels.extend(samples.chunks_exact(channels).map(grey));
            }
            pixels
        }
        Pixels::Float32 => float_to_grey(rows, big_endian),
        Pixels::Bayer(cells) => {
            if !width.is_multiple_of(2) || !height.is_multiple_of(2) {
                return Err(format!("{encoding} image must have an even width and height, not {width}x{height}"));
            }
            let mut plane = Vec::with_capacity(width * height);
            for r in rows {
                to_8bit(r, &mut samples);
                plane.extend_from_slice(&samples);
            }
            demosaic_grey(width, height, &plane, cells)
        }
    };
    Ok(GreyImage::new(width, height, pixels))
}

/// A raw pixel buffer to interleaved RGB (`width * height * 3` bytes): `rgb*`/`bgr*` encodings
/// (8- or 16-bit, the high byte) keep their colour, alpha dropped; every other encoding is its
/// grey ([`decode_raw_endian`]) in all three channels.
pub fn raw_rgb(
    width: usize,
    height: usize,
    encoding: &str,
    big_endian: bool,
    step: usize,
    data: &[u8],
) -> Result<Vec<u8>, String> {
    // Colour encodings keep their colour; the order of their first three samples.
    let bgr = match encoding {
        "rgb8" | "rgb16" | "rgba8" | "rgba16" => false,
        "bgr8" | "8UC3" | "bgr16" | "bgra8" | "bgra16" => true,
        _ => {
            let grey = decode_raw_endian(width, height, encoding, big_endian, step, data)?;
            return Ok(grey.pixels.iter().flat_map(|&g| [g, g, g]).collect());
        }
    };
    let (layout, step, row) = raw_geometry(width, height, encoding, step, data)?;
    let sample = layout.sample_bytes;
    let high = if sample == 2 { usize::from(!big_endian) } else { 0 };
    let mut rgb = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        for px in data[y * step..y * step + row].chunks_exact(layout.bytes_per_pixel()) {
            let c = |k: usize| px[k * sample + high];
            if bgr {
                rgb.extend([c(2), c(1), c(0)]);
            } else {
                rgb.extend([c(0), c(1), c(2)]);
            }
        }
    }
    Ok(rgb)
}

/// `32FC1` rows to grey: [0, 1] intensities, or the frame's finite min..max (module doc).
fn float_to_grey<'a>(rows: impl Iterator<Item = &'a [u8]>, big_endian: bool) -> Vec<u8> {
    let values: Vec<f32> = rows
        .flat_map(|r| r.chunks_exact(4))
        .map(|b| {
            let b = [b[0], b[1], b[2], b[3]];
            if big_endian {
                f32::from_be_bytes(b)
            } else {
                f32::from_le_bytes(b)
            }
        })
        .collect();
    let finite = values.iter().filter(|v| v.is_finite()).map(|&v| f64::from(v));
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let grey = |v: f32| -> u8 {
        let v = f64::from(v);
        if !v.is_finite() {
            0
        } else if hi <= 1.0 {
            (255.0 * v.clamp(0.0, 1.0)).round() as u8
        } else if hi > lo {
            (255.0 * (v - lo) / (hi - lo)).round().clamp(0.0, 255.0) as u8
        } else {
            0
        }
    };
    values.into_iter().map(grey).collect()
}

/// A Bayer mosaic (even width and height) to grey, one value per 2x2 cell (module doc).
fn demosaic_grey(width: usize, height: usize, plane: &[u8], cells: [Cfa; 4]) -> Vec<u8> {
    let mut out = vec![0u8; width * height];
    for y in (0..height).step_by(2) {
        for x in (0..width).step_by(2) {
            let at = [y * width + x, y * width + x + 1, (y + 1) * width + x, (y + 1) * width + x + 1];
            let (mut r, mut g, mut b) = (0u16, 0u16, 0u16);
            for (colour, &i) in cells.iter().zip(&at) {
                let s = u16::from(plane[i]);
                match colour {
                    Cfa::R => r = s,
                    Cfa::G => g += s,
                    Cfa::B => b = s,
                }
            }
            let v = rgb_to_grey(r as u8, g.div_ceil(2) as u8, b as u8);
            for i in at {
                out[i] = v;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_encodings_and_padding() {
        let rgb = [255u8, 0, 0, 0, 255, 0];
        assert_eq!(decode_raw(2, 1, "rgb8", 0, &rgb).unwrap().pixels, vec![76, 150]);
        let bgr = [0u8, 0, 255, 0, 255, 0];
        assert_eq!(decode_raw(2, 1, "bgr8", 6, &bgr).unwrap().pixels, vec![76, 150]);
        assert_eq!(decode_raw(2, 1, "8UC3", 6, &bgr).unwrap().pixels, vec![76, 150]);
        // two rows of 2 mono8 pixels, padded to step 4
        let padded = [1u8, 2, 99, 99, 3, 4];
        assert_eq!(decode_raw(2, 2, "mono8", 4, &padded).unwrap().pixels, vec![1, 2, 3, 4]);
        assert!(decode_raw(2, 2, "mono8", 4, &padded[..5]).is_err());
        assert!(decode_raw(2, 2, "mono8", 1, &padded).unwrap_err().contains("step 1"));
        let e = decode_raw(2, 1, "yuv422_weird", 0, &rgb).unwrap_err();
        assert!(e.contains("\"yuv422_weird\"") && e.contains("bayer_grbg16"), "{e}");
        assert!(decode_raw(0, 1, "mono8", 0, &rgb).is_err());
    }

    #[test]
    fn sixteen_bit_takes_the_high_byte_in_either_byte_order() {
        let le = [0x34u8, 0x12, 0xff, 0xab];
        assert_eq!(decode_raw(2, 1, "mono16", 0, &le).unwrap().pixels, vec![0x12, 0xab]);
        assert_eq!(decode_raw_endian(2, 1, "16UC1", true, 0, &le).unwrap().pixels, vec![0x34, 0xff]);
        // rgb16 red = 0xff00 -> rgb2gray(255, 0, 0)
        let rgb16 = [0x00u8, 0xff, 0, 0, 0, 0];
        assert_eq!(decode_raw(1, 1, "rgb16", 0, &rgb16).unwrap().pixels, vec![76]);
    }

    #[test]
    fn float_rule() {
        let f = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        // [0, 1] intensities; negative values clamp to 0; NaN gives 0
        let unit = f(&[0.0, 0.5, 1.0, -0.25, f32::NAN]);
        assert_eq!(decode_raw(5, 1, "32FC1", 0, &unit).unwrap().pixels, vec![0, 128, 255, 0, 0]);
        // depth in metres: min..max of the frame, ignoring infinity
        let depth = f(&[2.0, 3.0, 4.0, f32::INFINITY]);
        assert_eq!(decode_raw(4, 1, "32FC1", 0, &depth).unwrap().pixels, vec![0, 128, 255, 0]);
        assert_eq!(decode_raw(2, 1, "32FC1", 0, &f(&[5.0, 5.0])).unwrap().pixels, vec![0, 0]);
        let be: Vec<u8> = [0.5f32, 1.0].iter().flat_map(|x| x.to_be_bytes()).collect();
        assert_eq!(decode_raw_endian(2, 1, "32FC1", true, 0, &be).unwrap().pixels, vec![128, 255]);
    }

    #[test]
    fn yuv_and_nv12_keep_luma() {
        let uyvy = [9u8, 10, 9, 20, 9, 30, 9, 40];
        assert_eq!(decode_raw(4, 1, "uyvy", 0, &uyvy).unwrap().pixels, vec![10, 20, 30, 40]);
        let yuyv = [10u8, 9, 20, 9];
        assert_eq!(decode_raw(2, 1, "yuv422_yuy2", 0, &yuyv).unwrap().pixels, vec![10, 20]);
        // 2x2 Y plane then one UV pair
        let nv12 = [1u8, 2, 3, 4, 128, 128];
        assert_eq!(decode_raw(2, 2, "nv12", 0, &nv12).unwrap().pixels, vec![1, 2, 3, 4]);
    }

    #[test]
    fn bayer_cells() {
        // one cell R=200, G=100 and 50 (mean 75), B=10
        let expect = rgb_to_grey(200, 75, 10);
        for (enc, cell) in [
            ("bayer_rggb8", [200u8, 100, 50, 10]),
            ("bayer_bggr8", [10, 100, 50, 200]),
            ("bayer_gbrg8", [100, 10, 200, 50]),
            ("bayer_grbg8", [100, 200, 10, 50]),
        ] {
            assert_eq!(decode_raw(2, 2, enc, 0, &cell).unwrap().pixels, vec![expect; 4], "{enc}");
        }
        assert!(decode_raw(3, 2, "bayer_rggb8", 0, &[0; 6]).unwrap_err().contains("even"));
        let wide: Vec<u8> = [200u8, 100, 50, 10].iter().flat_map(|&v| [0, v]).collect();
        assert_eq!(decode_raw(2, 2, "bayer_rggb16", 0, &wide).unwrap().pixels, vec![expect; 4]);
    }

    #[test]
    fn huge_dimensions_are_errors() {
        assert!(decode_raw(usize::MAX, 2, "rgb8", 0, &[0; 8]).is_err());
        assert!(decode_raw(4, usize::MAX, "mono8", 4, &[0; 8]).is_err());
    }

    #[test]
    fn jpeg_scaled_decode_picks_the_smallest_scale_above_the_target() {
        let (w, h) = (640u32, 480u32);
        let img =
            image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x / 3) as u8, (y / 2) as u8, ((x + y) / 5) as u8]));
        let mut jpeg = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut jpeg), image::ImageFormat::Jpeg).unwrap();
        let full = decode_compressed(&jpeg).unwrap();
        assert_eq!((full.width, full.height), (640, 480));
        // 1/8 of 640x480 is 80x60 >= 64x32; 1/4 is the smallest above 100x100.
        let eighth = decode_jpeg_scaled(&jpeg, 64, 32).unwrap();
        assert_eq!((eighth.width, eighth.height), (80, 60));
        assert_eq!((decode_jpeg_scaled(&jpeg, 100, 100).map(|g| (g.width, g.height))), Some((160, 120)));
        // No reduction possible: the full decode is used.
        assert!(decode_jpeg_scaled(&jpeg, 600, 400).is_none());
        // The reduced image is the block average of the full one, within JPEG's rounding.
        let mean = |g: &GreyImage| g.pixels.iter().map(|&p| p as f64).sum::<f64>() / g.pixels.len() as f64;
        assert!((mean(&eighth) - mean(&full)).abs() < 1.5, "{} vs {}", mean(&eighth), mean(&full));
        let block = |x: usize, y: usize| {
            let mut sum = 0.0;
            for dy in 0..8 {
                for dx in 0..8 {
                    sum += full.pixels[(y * 8 + dy) * 640 + x * 8 + dx] as f64;
                }
            }
            sum / 64.0
        };
        for (x, y) in [(3, 3), (40, 20), (70, 50)] {
            let got = eighth.pixels[y * 80 + x] as f64;
            assert!((got - block(x, y)).abs() < 6.0, "block ({x}, {y}): {got} vs {}", block(x, y));
        }
        // Not a JPEG, or damaged: None, and the caller's full decode reports the error.
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        assert!(decode_jpeg_scaled(&png, 64, 32).is_none());
        assert!(decode_jpeg_scaled(&jpeg[..200], 64, 32).is_none());
    }

    #[test]
    fn compressed_png_round_trip() {
        let img = image::GrayImage::from_raw(3, 2, vec![0, 10, 20, 30, 40, 50]).unwrap();
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        assert_eq!(decode_compressed(&png).unwrap().pixels, vec![0, 10, 20, 30, 40, 50]);
        assert!(decode_compressed(b"not an image").is_err());
    }
}
