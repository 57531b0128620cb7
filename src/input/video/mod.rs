//! Camera streams as video: `foxglove.CompressedVideo` access units decoded in order into grey
//! frames.
//!
//! Foxglove's schema (<https://docs.foxglove.dev/docs/sdk/schemas/compressed-video>) carries one
//! access unit per message: for H.264, the NAL units of one frame in Annex B form (start codes),
//! keyframes (IDR) with their parameter sets (SPS and PPS) in front, and no B-frames; for AV1,
//! one temporal unit of OBUs in the low-overhead format, key frames with their sequence header.
//! An access unit depends on the ones before it, so a stream is decoded in its message order,
//! from its first keyframe, by one [`VideoDecoder`]; the frames before the first keyframe cannot
//! be decoded and come out as [`Decoded::BeforeKeyframe`].
//!
//! H.264 is decoded by Cisco's OpenH264 ([`h264`]), AV1 by rav1d ([`av1`]): both build from
//! crates.io alone, nothing to install. A frame's luma plane is its grey image, expanded from
//! the video range 16..=235 that encoders write by default to 0..=255 (the range semseq's own
//! grey conversion of an RGB frame has). The other codecs of the schema (`h265`, `vp9`) are
//! named by [`Codec`] and refused: no maintained crate decodes them without a system library.
//!
//! The traversal reader (`input::traversal`) runs the decoder on a video channel's messages in
//! log-time order and preprocesses the frames it keeps.

pub mod av1;
pub mod h264;

pub use av1::{inspect_av1, Av1Decoder};
pub use h264::{inspect_h264, nal_units, H264Decoder};

use std::borrow::Cow;

use prost::Message as _;

use crate::types::GreyImage;

/// The codecs `foxglove.CompressedVideo` names in its `format` field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Codec {
    /// `h264`: H.264 / AVC, Annex B.
    H264,
    /// `h265`: H.265 / HEVC, Annex B.
    H265,
    /// `vp9`.
    Vp9,
    /// `av1`: AV1, low-overhead bitstream format.
    Av1,
}

impl Codec {
    /// From the schema's `format` field (`None`: not one of the four).
    pub fn parse(format: &str) -> Option<Codec> {
        Some(match format.trim().to_ascii_lowercase().as_str() {
            "h264" => Codec::H264,
            "h265" => Codec::H265,
            "vp9" => Codec::Vp9,
            "av1" => Codec::Av1,
            _ => return None,
        })
    }

    /// The name the schema uses.
    pub fn name(self) -> &'static str {
        match self {
            Codec::H264 => "h264",
            Codec::H265 => "h265",
            Codec::Vp9 => "vp9",
            Codec::Av1 => "av1",
        }
    }
}

/// One `foxglove.CompressedVideo` message.
#[derive(Debug, Clone, PartialEq)]
pub struct AccessUnit<'a> {
    /// The message's `timestamp` in ns (the frame's presentation time), if any.
    pub header_time: Option<u64>,
    /// The `format` field as written.
    pub format: String,
    /// The access unit's bytes.
    pub data: Cow<'a, [u8]>,
}

/// `foxglove.CompressedVideo`, protobuf.
pub fn compressed_video_protobuf(data: &[u8]) -> Result<AccessUnit<'static>, String> {
    let m = foxglove::messages::CompressedVideo::decode(data)
        .map_err(|e| format!("not a foxglove.CompressedVideo protobuf message: {e}"))?;
    Ok(AccessUnit {
        header_time: m.timestamp.map(|t| t.total_nanos()),
        format: m.format,
        data: Cow::Owned(m.data.to_vec()),
    })
}

/// `foxglove.CompressedVideo`, JSON (`data` base64).
pub fn compressed_video_json(data: &[u8]) -> Result<AccessUnit<'static>, String> {
    use base64::Engine as _;
    #[derive(serde::Deserialize)]
    struct Json {
        timestamp: Option<crate::format::messages::Time>,
        data: String,
        #[serde(default)]
        format: String,
    }
    let m: Json =
        serde_json::from_slice(data).map_err(|e| format!("not a foxglove.CompressedVideo JSON message: {e}"))?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(m.data.as_bytes())
        .map_err(|e| format!("foxglove.CompressedVideo: data is not base64: {e}"))?;
    Ok(AccessUnit {
        header_time: m.timestamp.and_then(|t| t.checked_nanos()),
        format: m.format,
        data: Cow::Owned(bytes),
    })
}

/// What [`VideoDecoder::decode`] made of one access unit.
#[derive(Debug, Clone, PartialEq)]
pub enum Decoded {
    /// The frame's luma plane as decoded (video range: [`grey_of_luma`] gives its grey image).
    Frame(GreyImage),
    /// Before the stream's first keyframe: nothing to decode it from.
    BeforeKeyframe,
    /// A message without a picture (parameter sets or SEI on their own): handed to the decoder,
    /// no frame.
    NoPicture,
}

/// Why [`VideoDecoder::decode`] gave no frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeError {
    /// The stream uses what semseq does not decode (B-frames, a resolution that changes): none
    /// of it can be read.
    Unsupported(String),
    /// This access unit cannot be decoded (a bitstream error, a first keyframe without parameter
    /// sets, no picture): decoding can resume at the next keyframe.
    Bad(String),
}

impl std::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DecodeError::Unsupported(s) | DecodeError::Bad(s) => f.write_str(s),
        }
    }
}

/// What [`VideoDecoder::decode_rgb`] made of one access unit (as [`Decoded`], any picture type).
#[derive(Debug, Clone, PartialEq)]
pub enum Picture<T> {
    /// The decoded frame.
    Frame(T),
    /// Before the stream's first keyframe.
    BeforeKeyframe,
    /// A message without a picture.
    NoPicture,
}

impl From<Picture<GreyImage>> for Decoded {
    /// A decoder's luma picture as what [`VideoDecoder::decode`] gives.
    fn from(p: Picture<GreyImage>) -> Decoded {
        match p {
            Picture::Frame(luma) => Decoded::Frame(luma),
            Picture::BeforeKeyframe => Decoded::BeforeKeyframe,
            Picture::NoPicture => Decoded::NoPicture,
        }
    }
}

/// A video stream's decoder, for the codecs semseq decodes.
pub enum VideoDecoder {
    /// H.264.
    H264(H264Decoder),
    /// AV1.
    Av1(Av1Decoder),
}

impl VideoDecoder {
    /// A decoder at the start of a stream of `codec`; an error naming the codec when semseq
    /// does not decode it.
    pub fn new(codec: Codec) -> Result<VideoDecoder, String> {
        match codec {
            Codec::H264 => H264Decoder::new().map(VideoDecoder::H264),
            Codec::Av1 => Av1Decoder::new().map(VideoDecoder::Av1),
            Codec::H265 | Codec::Vp9 => Err(format!("video codec {}: {UNDECODED}", codec.name())),
        }
    }

    /// The next access unit: its luma plane ([`grey_of`] gives its grey image).
    pub fn decode(&mut self, access_unit: &[u8]) -> Result<Decoded, DecodeError> {
        match self {
            VideoDecoder::H264(d) => d.decode(access_unit),
            VideoDecoder::Av1(d) => d.decode(access_unit),
        }
    }

    /// The next access unit in colour: interleaved 8-bit RGB, width, height. What a model sees.
    pub fn decode_rgb(&mut self, access_unit: &[u8]) -> Result<Picture<(Vec<u8>, usize, usize)>, DecodeError> {
        match self {
            VideoDecoder::H264(d) => d.decode_rgb(access_unit),
            VideoDecoder::Av1(d) => d.decode_rgb(access_unit),
        }
    }

    /// Whether the stream says full range (luma 0..=255): its luma is then its grey as it is.
    pub fn full_range(&self) -> bool {
        match self {
            VideoDecoder::H264(d) => d.full_range(),
            VideoDecoder::Av1(d) => d.full_range(),
        }
    }
}

/// The stream's frame size `first` (set by its first picture) against a picture's `size`:
/// refused when it changes (SeqSLAM compares frames of one size).
fn same_size(first: &mut Option<(usize, usize)>, size: (usize, usize)) -> Result<(), DecodeError> {
    match *first {
        Some(f) if f != size => Err(DecodeError::Unsupported(format!(
            "the resolution changes from {}x{} to {}x{} within the stream: SeqSLAM compares frames of one size",
            f.0, f.1, size.0, size.1
        ))),
        _ => {
            *first = Some(size);
            Ok(())
        }
    }
}

/// Why `h265` and `vp9` are refused.
pub const UNDECODED: &str =
    "semseq decodes h264 and av1 (no maintained Rust crate decodes h265 or vp9 without a system library)";

/// Whether `access_unit` of `codec` is a keyframe (an IDR access unit, an AV1 key frame):
/// headers read, nothing decoded. False for a unit that does not parse and for the codecs
/// semseq does not decode.
pub fn is_keyframe(codec: Codec, access_unit: &[u8]) -> bool {
    match codec {
        Codec::H264 => inspect_h264(access_unit).keyframe,
        Codec::Av1 => inspect_av1(access_unit).is_ok_and(|u| u.keyframe),
        Codec::H265 | Codec::Vp9 => false,
    }
}

/// The codec of a video stream: the `format` of its first message that can be read, with that
/// message's index (`Ok(None)`: no message can be read). An error (with the index) when that
/// codec is not one semseq decodes, or the format names none.
pub fn stream_codec<'a>(
    schema: crate::input::image::ImageSchema,
    messages: impl IntoIterator<Item = &'a [u8]>,
) -> Result<Option<(usize, Codec)>, (usize, String)> {
    let first = messages.into_iter().enumerate().find_map(|(i, m)| schema.access_unit(m)?.ok().map(|a| (i, a)));
    let Some((i, unit)) = first else { return Ok(None) };
    match Codec::parse(&unit.format) {
        Some(c @ (Codec::H264 | Codec::Av1)) => Ok(Some((i, c))),
        Some(other) => Err((i, format!("the video codec is {}: {UNDECODED}", other.name()))),
        None if unit.format.is_empty() => Err((i, "the video messages name no codec (an empty format field)".into())),
        None => Err((i, format!("the video format is {:?}, no codec semseq knows", unit.format))),
    }
}

/// A plane of a decoded picture and its row stride in bytes.
pub type Plane<'a> = (&'a [u8], usize);

/// A decoded 8-bit picture as its decoder hands it out: each plane with its row stride.
pub struct Planes<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The luma plane and its stride.
    pub y: Plane<'a>,
    /// The Cb and Cr planes with their strides, and the chroma subsampling as shifts (x, y):
    /// (1, 1) for 4:2:0. `None`: monochrome.
    pub chroma: Option<(Plane<'a>, Plane<'a>, (u32, u32))>,
}

impl Planes<'_> {
    /// The luma plane, rows without their stride padding.
    pub fn luma(&self) -> GreyImage {
        let (y, stride) = self.y;
        let mut pixels = Vec::with_capacity(self.width * self.height);
        for row in 0..self.height {
            pixels.extend_from_slice(&y[row * stride..row * stride + self.width]);
        }
        GreyImage { width: self.width, height: self.height, pixels }
    }
}

/// `planes` as interleaved RGB into `rgb` (width x height x 3), BT.601 (ITU-R BT.601-7, 2.5):
/// full range with the JFIF matrix, R = Y + 1.402 Cr, G = Y - 0.344136 Cb - 0.714136 Cr,
/// B = Y + 1.772 Cb (Cb, Cr less 128); video range the same after scaling Y from 16..=235 and
/// Cb, Cr from 16..=240 to full range. Each chroma sample serves the pixels its subsampling
/// gives it; a monochrome picture is grey.
pub fn rgb_bt601(planes: &Planes<'_>, full_range: bool, rgb: &mut [u8]) {
    let (y, sy) = planes.y;
    let (ys, cs) = if full_range { (1.0, 1.0) } else { (255.0 / 219.0, 255.0 / 224.0) };
    let y0 = if full_range { 0.0 } else { 16.0 };
    for row in 0..planes.height {
        for col in 0..planes.width {
            let luma = (f32::from(y[row * sy + col]) - y0) * ys;
            let (cb, cr) = match planes.chroma {
                Some(((u, su), (v, sv), (dx, dy))) => {
                    let (r, c) = (row >> dy, col >> dx);
                    ((f32::from(u[r * su + c]) - 128.0) * cs, (f32::from(v[r * sv + c]) - 128.0) * cs)
                }
                None => (0.0, 0.0),
            };
            let px = &mut rgb[(row * planes.width + col) * 3..][..3];
            px[0] = (luma + 1.402 * cr).round().clamp(0.0, 255.0) as u8;
            px[1] = (luma - 0.344_136 * cb - 0.714_136 * cr).round().clamp(0.0, 255.0) as u8;
            px[2] = (luma + 1.772 * cb).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// The grey image of a decoded luma plane: [`grey_of_luma`] for video range, the plane as it is
/// for full range ([`VideoDecoder::full_range`]).
pub fn grey_of(luma: GreyImage, full_range: bool) -> GreyImage {
    if full_range {
        luma
    } else {
        grey_of_luma(luma)
    }
}

/// Decode the video stream `messages` (every message of its channel, in log-time order, as
/// `schema`) in colour up to the last of the `wanted` message indices (sorted), as the traversal
/// reader decodes it: from the first keyframe, and after an access unit that cannot be decoded
/// (or a message that cannot be read) from the next keyframe. `on_frame(i, rgb, width, height)`
/// takes each wanted message that gives a picture, and stops the decoding by returning
/// `Ok(false)`; wanted messages without a picture (before the first keyframe, parameter sets
/// alone) are passed over. Errors name the message: `(index, reason)` for a wanted access unit
/// that cannot be decoded, a frame over `max_pixels`, what `on_frame` refuses, and what
/// [`DecodeError::Unsupported`] names. What models and thumbnails read a stream with.
pub fn for_each_colour_frame(
    schema: crate::input::image::ImageSchema,
    messages: &[crate::input::RawMessage],
    wanted: &[usize],
    max_pixels: u64,
    mut on_frame: impl FnMut(usize, Vec<u8>, usize, usize) -> Result<bool, String>,
) -> Result<(), (usize, String)> {
    let Some(&last) = wanted.last() else { return Ok(()) };
    let Some((_, codec)) = stream_codec(schema, messages.iter().map(|m| &m.data[..]))? else {
        return Err((wanted[0], "no message of the video stream can be read".into()));
    };
    let mut d = VideoDecoder::new(codec).map_err(|e| (wanted[0], e))?;
    let mut next = wanted.iter().peekable();
    for (i, m) in messages[..=last].iter().enumerate() {
        let want = next.next_if_eq(&&i).is_some();
        let unit = schema.access_unit(&m.data).expect("a video schema");
        match unit.map_err(DecodeError::Bad).and_then(|au| d.decode_rgb(&au.data)) {
            Ok(Picture::Frame((rgb, w, h))) => {
                if let Some(e) = crate::input::image::over_budget(w as u64, h as u64, max_pixels) {
                    return Err((i, e));
                }
                if want && !on_frame(i, rgb, w, h).map_err(|e| (i, e))? {
                    break;
                }
            }
            Ok(Picture::BeforeKeyframe | Picture::NoPicture) => {}
            Err(DecodeError::Bad(reason)) if !want => {
                log::debug!("access unit {i} does not decode ({reason}): from the next keyframe");
                d = VideoDecoder::new(codec).map_err(|e| (i, e))?;
            }
            Err(e) => return Err((i, e.to_string())),
        }
    }
    Ok(())
}

/// The size and codec of a video channel's first access unit (`schema` one of the video
/// schemas), decoded on its own: what `semseq info` shows. An error when it is not a keyframe
/// with its parameter sets, of a codec semseq decodes.
pub fn first_frame(schema: crate::input::image::ImageSchema, data: &[u8]) -> Result<(usize, usize, String), String> {
    let au = schema.access_unit(data).ok_or("not a video schema")??;
    let codec = match Codec::parse(&au.format) {
        Some(c @ (Codec::H264 | Codec::Av1)) => c,
        Some(c) => return Err(format!("video codec {}: {UNDECODED}", c.name())),
        None => return Err(format!("video format {:?}: semseq decodes h264 and av1", au.format)),
    };
    match VideoDecoder::new(codec)?.decode(&au.data).map_err(|e| e.to_string())? {
        Decoded::Frame(f) => Ok((f.width, f.height, codec.name().into())),
        Decoded::BeforeKeyframe | Decoded::NoPicture => Err(format!(
            "{}, the first access unit is no keyframe (semseq run skips the frames before the first one)",
            codec.name()
        )),
    }
}

/// The grey image of a decoded luma plane: the video range 16..=235 on 0..=255.
pub fn grey_of_luma(mut luma: GreyImage) -> GreyImage {
    for v in &mut luma.pixels {
        *v = full_range(*v);
    }
    luma
}

/// A luma value of the video range (16..=235, ITU-R BT.601) on 0..=255, rounded and clamped.
fn full_range(y: u8) -> u8 {
    let v = (i32::from(y) - 16) * 255;
    ((v + 219 / 2).div_euclid(219)).clamp(0, 255) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn video_range_expands_to_full_range() {
        assert_eq!(full_range(16), 0);
        assert_eq!(full_range(235), 255);
        assert_eq!(full_range(0), 0);
        assert_eq!(full_range(255), 255);
        assert_eq!(full_range(126), 128);
    }

    #[test]
    fn codecs_by_name() {
        for c in [Codec::H264, Codec::H265, Codec::Vp9, Codec::Av1] {
            assert_eq!(Codec::parse(c.name()), Some(c));
        }
        assert_eq!(Codec::parse("H264"), Some(Codec::H264));
        assert_eq!(Codec::parse("mjpeg"), None);
    }

    #[test]
    fn bt601_colours() {
        // 2x2 4:2:0: one chroma sample for all four pixels.
        let rgb = |y: u8, u: u8, v: u8, full: bool| {
            let (ys, us, vs) = ([y; 4], [u], [v]);
            let planes = Planes { width: 2, height: 2, y: (&ys, 2), chroma: Some(((&us, 1), (&vs, 1), (1, 1))) };
            let mut out = [0u8; 12];
            rgb_bt601(&planes, full, &mut out);
            [out[0], out[1], out[2]]
        };
        assert_eq!(rgb(16, 128, 128, false), [0, 0, 0]);
        assert_eq!(rgb(235, 128, 128, false), [255, 255, 255]);
        assert_eq!(rgb(0, 128, 128, true), [0, 0, 0]);
        assert_eq!(rgb(255, 128, 128, true), [255, 255, 255]);
        // Pure red in full range: Y 76, Cb 85, Cr 255 (JFIF).
        assert_eq!(rgb(76, 85, 255, true), [254, 0, 0]);
        let mono = Planes { width: 1, height: 1, y: (&[200], 1), chroma: None };
        let mut out = [0u8; 3];
        rgb_bt601(&mono, true, &mut out);
        assert_eq!(out, [200, 200, 200]);
    }
}
