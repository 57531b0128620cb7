//! `--matched-images`: frames as small JPEGs in `foxglove.CompressedImage` messages, so that a
//! viewer of the query sidecar alone (Foxglove, Lichtblick, any MCAP reader) shows the query
//! frame, the reference frame it matched and the score side by side (docs/foxglove.md).
//!
//! A thumbnail is the frame as the recording holds it, decoded to colour
//! ([`crate::input::image::decode_colour`]: the whole frame, before any `--source-crop` or
//! `--crop`, which only shape what SeqSLAM compares), resized with Pillow's bilinear filter
//! ([`crate::model::resize::resize_rgb_bilinear`]) to [`thumbnail_size`] and JPEG-encoded by the
//! `image` crate at [`ThumbnailOptions::quality`]. Each frame is decoded, resized and encoded on
//! its own (in parallel, one full-size frame per worker at a time), once, and only the JPEG is
//! kept: no set of full-size frames is held. The encoder is sequential and deterministic, so the
//! bytes do not depend on the thread count.

use std::collections::BTreeMap;
use std::path::Path;

use foxglove::Encode;

use crate::error::{Error, Result};
use crate::input::image::{decode_colour, ImageSchema};
use crate::input::RawMessage;

/// Default [`ThumbnailOptions::max_side`]: two thumbnails side by side in half a laptop screen,
/// sharp enough to tell places apart (a 160x120 Corridor frame, kept at its size, is about 6 KB
/// at the default quality; docs/foxglove.md has the figures and what long runs add).
pub const DEFAULT_MAX_SIDE: usize = 320;

/// Default [`ThumbnailOptions::quality`]: 85. Measured on the fixtures and Corridor
/// (docs/foxglove.md): a mean error of at most 2.5 levels of 255 against the resized source, where
/// the libjpeg and Pillow default of 75 gives 3.3 for 23% fewer bytes and 95 gives 0.75 for 68% more.
pub const DEFAULT_QUALITY: u8 = 85;

/// How frames are made into thumbnails (`--matched-image-max-side`, `--matched-image-quality`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThumbnailOptions {
    /// Largest width or height of a thumbnail in pixels (at least 1); smaller frames keep their size.
    pub max_side: usize,
    /// JPEG quality, 1..=100.
    pub quality: u8,
}

impl Default for ThumbnailOptions {
    fn default() -> Self {
        ThumbnailOptions { max_side: DEFAULT_MAX_SIDE, quality: DEFAULT_QUALITY }
    }
}

impl ThumbnailOptions {
    /// As the run metadata records it: `max_side=320,quality=85`.
    pub fn describe(&self) -> String {
        format!("max_side={},quality={}", self.max_side, self.quality)
    }
}

/// The size of the thumbnail of a `w x h` frame: unchanged when both sides are at most
/// `max_side`, else scaled so the longer side is exactly `max_side` and the shorter one is
/// `round(short * max_side / long)` (halves rounded up), at least 1. Never enlarged.
pub fn thumbnail_size(w: usize, h: usize, max_side: usize) -> (usize, usize) {
    let max_side = max_side.max(1);
    let long = w.max(h);
    if long <= max_side {
        return (w, h);
    }
    let scale = |side: usize| ((side * max_side + long / 2) / long).max(1);
    (scale(w), scale(h))
}

/// Interleaved RGB (`w * h * 3` bytes) resized to [`thumbnail_size`] and JPEG-encoded.
pub fn jpeg_thumbnail(rgb: &[u8], w: usize, h: usize, opts: ThumbnailOptions) -> std::result::Result<Vec<u8>, String> {
    let (tw, th) = thumbnail_size(w, h, opts.max_side);
    let small = crate::model::resize::resize_rgb_bilinear(rgb, w, h, tw, th);
    let mut jpeg = Vec::new();
    let (tw32, th32) = (u32::try_from(tw).map_err(|e| e.to_string())?, u32::try_from(th).map_err(|e| e.to_string())?);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, opts.quality.clamp(1, 100))
        .encode(&small, tw32, th32, image::ExtendedColorType::Rgb8)
        .map_err(|e| format!("cannot encode its {tw}x{th} thumbnail as JPEG: {e}"))?;
    Ok(jpeg)
}

/// One `foxglove.CompressedImage` (protobuf, as foxglove's own `Encode` writes it): `timestamp`
/// = `t` (ns), `frame_id`, `data` = the JPEG, `format` = `jpeg`
/// (<https://docs.foxglove.dev/docs/visualization/message-schemas/compressed-image>).
pub fn compressed_image_message(t: u64, frame_id: &str, jpeg: &[u8]) -> Vec<u8> {
    let msg = foxglove::messages::CompressedImage {
        timestamp: Some(foxglove::messages::Timestamp::new((t / 1_000_000_000) as u32, (t % 1_000_000_000) as u32)),
        frame_id: frame_id.into(),
        data: jpeg.to_vec().into(),
        format: "jpeg".into(),
    };
    let mut buf = Vec::with_capacity(jpeg.len() + 32);
    msg.encode(&mut buf).expect("encoding into a Vec cannot fail");
    buf
}

/// Where thumbnails are made from: one traversal's kept frames as recorded.
#[derive(Clone, Copy)]
pub struct FrameSource<'a> {
    /// The recording, for error messages.
    pub path: &'a Path,
    /// The image channel's topic, for error messages.
    pub topic: &'a str,
    /// How its messages are decoded.
    pub schema: ImageSchema,
    /// Every message of the traversal's image channel, in log-time order
    /// ([`crate::input::traversal::reread_frames`]).
    pub messages: &'a [RawMessage],
    /// The message of each kept frame, in frame order.
    pub frames: &'a [usize],
    /// The largest frame decoded (`--max-frame-pixels`).
    pub max_frame_pixels: u64,
}

/// The thumbnails of one traversal's frames, made on demand and kept as JPEG bytes only.
pub struct Thumbnails {
    opts: ThumbnailOptions,
    jpegs: BTreeMap<usize, Vec<u8>>,
}

impl Thumbnails {
    /// No thumbnail made yet.
    pub fn new(opts: ThumbnailOptions) -> Self {
        Thumbnails { opts, jpegs: BTreeMap::new() }
    }

    /// Make the thumbnails of `frames` (indices into `source.frames`) not made yet, in parallel
    /// (a video: decoded in order on one thread, up to the last one needed). A frame that does not
    /// decode fails with [`Error::BadFrame`] naming the file and the frame.
    pub fn ensure(&mut self, source: &FrameSource, frames: impl IntoIterator<Item = usize>) -> Result<()> {
        use rayon::prelude::*;
        let mut todo: Vec<usize> = frames.into_iter().filter(|k| !self.jpegs.contains_key(k)).collect();
        todo.sort_unstable();
        todo.dedup();
        let opts = self.opts;
        let bad = |k: usize, reason: String| Error::BadFrame {
            path: source.path.to_path_buf(),
            topic: source.topic.to_string(),
            index: k,
            log_time: source.messages[source.frames[k]].log_time,
            reason,
        };
        if source.schema.is_video() {
            let made = video_thumbnails(source, &todo, opts, &bad)?;
            self.jpegs.extend(made);
            return Ok(());
        }
        let made: Vec<(usize, Vec<u8>)> = todo
            .par_iter()
            .map(|&k| {
                let m = &source.messages[source.frames[k]];
                decode_colour(source.schema, &m.data, source.max_frame_pixels)
                    .and_then(|c| jpeg_thumbnail(&c.rgb, c.width, c.height, opts))
                    .map(|jpeg| (k, jpeg))
                    .map_err(|reason| bad(k, reason))
            })
            .collect::<Result<_>>()?;
        self.jpegs.extend(made);
        Ok(())
    }

    /// The JPEG of frame `k`, once [`Self::ensure`]d.
    pub fn get(&self, k: usize) -> Option<&[u8]> {
        self.jpegs.get(&k).map(Vec::as_slice)
    }

    /// Thumbnails made so far.
    pub fn len(&self) -> usize {
        self.jpegs.len()
    }

    /// Whether none is made yet.
    pub fn is_empty(&self) -> bool {
        self.jpegs.is_empty()
    }
}

/// The thumbnails of the kept frames `todo` (sorted) of a video stream, each made into a JPEG as
/// the stream is decoded ([`crate::input::video::for_each_colour_frame`]); a kept frame without a
/// picture is an error (the traversal decoded it).
fn video_thumbnails(
    source: &FrameSource,
    todo: &[usize],
    opts: ThumbnailOptions,
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<Vec<(usize, Vec<u8>)>> {
    let wanted: Vec<usize> = todo.iter().map(|&k| source.frames[k]).collect();
    // The kept frame of message i (`wanted` is sorted as `todo` is).
    let frame = |i: usize| todo[wanted.partition_point(|&w| w < i).min(todo.len() - 1)];
    let mut made = Vec::with_capacity(todo.len());
    crate::input::video::for_each_colour_frame(
        source.schema,
        source.messages,
        &wanted,
        source.max_frame_pixels,
        |i, rgb, w, h| {
            made.push((frame(i), jpeg_thumbnail(&rgb, w, h, opts)?));
            Ok(true)
        },
    )
    .map_err(|(i, reason)| bad(frame(i), reason))?;
    if let Some(j) = (0..todo.len()).find(|&j| made.get(j).is_none_or(|m| m.0 != todo[j])) {
        return Err(bad(todo[j], "gave no picture when read again (the recording changed?)".into()));
    }
    Ok(made)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_longer_side_becomes_max_side_and_small_frames_keep_their_size() {
        assert_eq!(thumbnail_size(128, 64, 320), (128, 64));
        assert_eq!(thumbnail_size(320, 200, 320), (320, 200));
        assert_eq!(thumbnail_size(128, 64, 48), (48, 24));
        assert_eq!(thumbnail_size(640, 480, 320), (320, 240));
        assert_eq!(thumbnail_size(480, 640, 320), (240, 320));
        // 100 * 7 / 300 = 2.33 -> 2; 150 * 7 / 300 = 3.5 -> 4 (halves up).
        assert_eq!(thumbnail_size(300, 100, 7), (7, 2));
        assert_eq!(thumbnail_size(300, 150, 7), (7, 4));
        assert_eq!(thumbnail_size(1000, 1, 10), (10, 1));
        assert_eq!(thumbnail_size(5, 5, 0), (1, 1));
    }

    #[test]
    fn a_thumbnail_decodes_to_its_size_and_close_to_its_pixels() {
        let (w, h) = (40, 20);
        let rgb: Vec<u8> = (0..w * h * 3).map(|k| ((k / 3 % w) * 6) as u8).collect();
        let opts = ThumbnailOptions { max_side: 20, quality: 90 };
        let jpeg = jpeg_thumbnail(&rgb, w, h, opts).unwrap();
        let back = image::load_from_memory(&jpeg).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), (20, 10));
        let want = crate::model::resize::resize_rgb_bilinear(&rgb, w, h, 20, 10);
        let mae: f64 = back.as_raw().iter().zip(&want).map(|(&a, &b)| (a as f64 - b as f64).abs()).sum::<f64>()
            / want.len() as f64;
        assert!(mae < 3.0, "mean error {mae}");
        assert_eq!(jpeg_thumbnail(&rgb, w, h, opts).unwrap(), jpeg, "deterministic");
    }

    #[test]
    fn thumbnails_are_made_once_and_a_bad_frame_is_named() {
        let (w, h) = (8usize, 4usize);
        let rgb: Vec<u8> = (0..w * h * 3).map(|k| (k * 7 % 256) as u8).collect();
        let png = {
            let mut buf = std::io::Cursor::new(Vec::new());
            image::RgbImage::from_raw(w as u32, h as u32, rgb.clone())
                .unwrap()
                .write_to(&mut buf, image::ImageFormat::Png)
                .unwrap();
            buf.into_inner()
        };
        let frame =
            |t: u64, bytes: &[u8]| RawMessage { channel: 1, log_time: t, data: compressed_image_message(t, "", bytes) };
        // Four messages, the traversal's three frames the last three.
        let messages = [frame(5, &png), frame(10, &png), frame(20, b"not an image"), frame(30, &png)];
        let source = FrameSource {
            path: Path::new("rec.mcap"),
            topic: "/camera",
            schema: ImageSchema::FoxgloveCompressedProtobuf,
            messages: &messages,
            frames: &[1, 2, 3],
            max_frame_pixels: 1 << 20,
        };
        let opts = ThumbnailOptions { max_side: 4, quality: 85 };
        let mut t = Thumbnails::new(opts);
        t.ensure(&source, [2, 0, 2]).unwrap();
        assert_eq!((t.len(), t.get(1)), (2, None));
        assert_eq!(t.get(0), Some(jpeg_thumbnail(&rgb, w, h, opts).unwrap().as_slice()));
        match t.ensure(&source, [0, 1]) {
            Err(Error::BadFrame { index: 1, log_time: 20, topic, .. }) => assert_eq!(topic, "/camera"),
            other => panic!("{:?}", other.err()),
        }
    }

    #[test]
    fn compressed_image_message_decodes_back() {
        use foxglove::Decode;
        let bytes = compressed_image_message(1_700_000_123_456_789_012, "query", b"\xff\xd8jpeg");
        let m = foxglove::messages::CompressedImage::decode(bytes.as_slice()).unwrap();
        let ts = m.timestamp.unwrap();
        assert_eq!((ts.sec(), ts.nsec()), (1_700_000_123, 456_789_012));
        assert_eq!((m.frame_id.as_str(), m.format.as_str(), m.data.as_ref()), ("query", "jpeg", &b"\xff\xd8jpeg"[..]));
    }
}
