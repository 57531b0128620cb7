//! Camera streams as video: `foxglove.CompressedVideo` access units decoded in order into grey
//! frames.
//!
//! Foxglove's schema (<https://docs.foxglove.dev/docs/sdk/schemas/compressed-video>) carries one
//! access unit per message: for H.264, the NAL units of one frame in Annex B form (start codes),
//! keyframes (IDR) with their parameter sets (SPS and PPS) in front, and no B-frames. An access
//! unit depends on the ones before it, so a stream is decoded in its message order, from its
//! first keyframe, by one [`H264Decoder`]; the frames before the first keyframe cannot be
//! decoded and come out as [`Decoded::BeforeKeyframe`].
//!
//! H.264 is decoded by Cisco's OpenH264 (the `openh264` crate, which compiles it from bundled
//! source: nothing to install). Its luma plane is the frame's grey image, expanded from the
//! video range 16..=235 that encoders write by default to 0..=255 (the range semseq's own grey
//! conversion of an RGB frame has). The other codecs of the schema (`h265`, `vp9`, `av1`) are
//! named by [`Codec`] and refused by [`H264Decoder`] users: no maintained crate decodes H.265
//! or VP9 without a system library.
//!
//! The traversal reader (`input::traversal`) runs the decoder on a video channel's messages in
//! log-time order and preprocesses the frames it keeps.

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

/// The NAL units of an Annex B byte stream: the bytes between start codes (`00 00 01`, or
/// `00 00 00 01`), each starting with its NAL header.
pub fn nal_units(stream: &[u8]) -> Vec<&[u8]> {
    let mut starts = Vec::new();
    let mut i = 0;
    while i + 3 <= stream.len() {
        if stream[i] == 0 && stream[i + 1] == 0 && stream[i + 2] == 1 {
            starts.push(i + 3);
            i += 3;
        } else {
            i += 1;
        }
    }
    let mut out = Vec::with_capacity(starts.len());
    for (k, &s) in starts.iter().enumerate() {
        let mut end = starts.get(k + 1).map_or(stream.len(), |&next| next - 3);
        // The zero byte of a four-byte start code, and trailing zeros, belong to no unit.
        while end > s && stream[end - 1] == 0 {
            end -= 1;
        }
        if end > s {
            out.push(&stream[s..end]);
        }
    }
    out
}

/// What an H.264 access unit holds, from its NAL headers and slice headers (ITU-T H.264
/// 7.3.1, 7.3.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct H264Unit {
    /// An IDR slice (`nal_unit_type` 5): decoding can start here.
    pub keyframe: bool,
    /// A sequence parameter set (type 7).
    pub sps: bool,
    /// A picture parameter set (type 8).
    pub pps: bool,
    /// A B slice (`slice_type` 1 or 6): frames presented out of their decoding order.
    pub b_slice: bool,
    /// Any slice at all (types 1 and 5).
    pub slice: bool,
}

/// [`H264Unit`] of one access unit.
pub fn inspect_h264(access_unit: &[u8]) -> H264Unit {
    let mut u = H264Unit::default();
    for nal in nal_units(access_unit) {
        match nal[0] & 0x1f {
            5 => {
                u.keyframe = true;
                u.slice = true;
            }
            1 => {
                u.slice = true;
                if slice_type(&nal[1..]).is_some_and(|t| t % 5 == 1) {
                    u.b_slice = true;
                }
            }
            7 => u.sps = true,
            8 => u.pps = true,
            _ => {}
        }
    }
    u
}

/// The `slice_type` of a slice header: its second Exp-Golomb number, after
/// `first_mb_in_slice` (emulation-prevention bytes removed first).
fn slice_type(header: &[u8]) -> Option<u32> {
    let mut rbsp = Vec::with_capacity(16);
    let mut zeros = 0;
    for &b in header.iter().take(16) {
        if zeros >= 2 && b == 3 {
            zeros = 0;
            continue;
        }
        zeros = if b == 0 { zeros + 1 } else { 0 };
        rbsp.push(b);
    }
    let mut bits = Bits { data: &rbsp, pos: 0 };
    bits.ue()?;
    bits.ue()
}

/// A big-endian bit reader over RBSP bytes.
struct Bits<'a> {
    data: &'a [u8],
    pos: usize,
}

impl Bits<'_> {
    fn bit(&mut self) -> Option<u32> {
        let byte = *self.data.get(self.pos / 8)?;
        let b = (byte >> (7 - self.pos % 8)) & 1;
        self.pos += 1;
        Some(b as u32)
    }

    /// An unsigned Exp-Golomb number (H.264 9.1).
    fn ue(&mut self) -> Option<u32> {
        let mut zeros = 0;
        while self.bit()? == 0 {
            zeros += 1;
            if zeros > 31 {
                return None;
            }
        }
        let mut v = 0u32;
        for _ in 0..zeros {
            v = (v << 1) | self.bit()?;
        }
        Some((1u32 << zeros) - 1 + v)
    }
}

/// What [`H264Decoder::decode`] made of one access unit.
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

/// Why [`H264Decoder::decode`] gave no frame.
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

/// An H.264 stream's decoder: access units in decoding order, one frame out for each.
pub struct H264Decoder {
    decoder: openh264::decoder::Decoder,
    started: bool,
    /// Parameter sets seen in messages of their own before the first keyframe.
    sps: bool,
    pps: bool,
    size: Option<(usize, usize)>,
    /// The `video_full_range_flag` of the last SPS seen (ITU-T H.264 E.2.1; absent: video range).
    full_range: bool,
}

impl H264Decoder {
    /// A decoder at the start of a stream.
    pub fn new() -> Result<H264Decoder, String> {
        let decoder = openh264::decoder::Decoder::new().map_err(|e| format!("the H.264 decoder did not start: {e}"))?;
        Ok(H264Decoder { decoder, started: false, sps: false, pps: false, size: None, full_range: false })
    }

    /// The next access unit. Refused: an access unit with B slices (presented out of order),
    /// a first keyframe without its parameter sets, a bitstream error, a picture of another
    /// size than the stream's first.
    pub fn decode(&mut self, access_unit: &[u8]) -> Result<Decoded, DecodeError> {
        Ok(match self.step(access_unit, |yuv, _| luma_of(yuv))? {
            Picture::Frame(luma) => Decoded::Frame(luma),
            Picture::BeforeKeyframe => Decoded::BeforeKeyframe,
            Picture::NoPicture => Decoded::NoPicture,
        })
    }

    /// [`decode`](Self::decode) to colour: the frame as interleaved 8-bit RGB (OpenH264's
    /// conversion of its YUV 4:2:0, `write_rgb8`), with its width and height. What a model sees.
    pub fn decode_rgb(&mut self, access_unit: &[u8]) -> Result<Picture<(Vec<u8>, usize, usize)>, DecodeError> {
        self.step(access_unit, |yuv, full_range| {
            use openh264::formats::YUVSource as _;
            let (w, h) = yuv.dimensions();
            let mut rgb = vec![0u8; w * h * 3];
            if full_range {
                rgb_full_range(yuv, &mut rgb);
            } else {
                yuv.write_rgb8(&mut rgb);
            }
            (rgb, w, h)
        })
    }

    /// Whether the stream's parameter sets (the last SPS seen) say full range (luma 0..=255,
    /// `video_full_range_flag`); its frames' luma is then their grey as it is ([`grey_of`]).
    pub fn full_range(&self) -> bool {
        self.full_range
    }

    /// The next access unit through the decoder, its picture (if any) taken by `take`.
    fn step<T>(
        &mut self,
        access_unit: &[u8],
        take: impl FnOnce(&openh264::decoder::DecodedYUV<'_>, bool) -> T,
    ) -> Result<Picture<T>, DecodeError> {
        use openh264::formats::YUVSource as _;
        let unit = inspect_h264(access_unit);
        if unit.sps {
            self.full_range = sps_full_range(access_unit);
        }
        if unit.b_slice {
            return Err(DecodeError::Unsupported(
                "B-frames (frames presented out of decoding order) are not supported: encode the stream without \
                 them (FFmpeg: -bf 0)"
                    .into(),
            ));
        }
        if !unit.slice {
            // Parameter sets (or SEI) on their own: the decoder keeps them for what follows.
            self.decoder.decode(access_unit).map_err(|e| DecodeError::Bad(format!("H.264 bitstream error: {e}")))?;
            self.sps |= unit.sps;
            self.pps |= unit.pps;
            return Ok(Picture::NoPicture);
        }
        if !self.started {
            if !unit.keyframe {
                return Ok(Picture::BeforeKeyframe);
            }
            if !((unit.sps || self.sps) && (unit.pps || self.pps)) {
                return Err(DecodeError::Bad(
                    "the first keyframe has no parameter sets (SPS and PPS) before it".into(),
                ));
            }
            self.started = true;
        }
        let picture =
            self.decoder.decode(access_unit).map_err(|e| DecodeError::Bad(format!("H.264 bitstream error: {e}")))?;
        let Some(yuv) = picture else {
            return Err(DecodeError::Bad("the H.264 decoder gave no picture for this access unit".into()));
        };
        let (width, height) = yuv.dimensions();
        if let Some(first) = self.size.filter(|&s| s != (width, height)) {
            return Err(DecodeError::Unsupported(format!(
                "the resolution changes from {}x{} to {width}x{height} within the stream: SeqSLAM compares frames \
                 of one size",
                first.0, first.1
            )));
        }
        self.size = Some((width, height));
        Ok(Picture::Frame(take(&yuv, self.full_range)))
    }
}

/// What [`H264Decoder::decode_rgb`] made of one access unit (as [`Decoded`], any picture type).
#[derive(Debug, Clone, PartialEq)]
pub enum Picture<T> {
    /// The decoded frame.
    Frame(T),
    /// Before the stream's first keyframe.
    BeforeKeyframe,
    /// A message without a picture.
    NoPicture,
}

/// The `video_full_range_flag` of the last SPS in `access_unit` (ITU-T H.264 E.1.1, E.2.1),
/// read with `h264-reader`; false when it has none or it does not parse (video range, the
/// default when the VUI says nothing).
fn sps_full_range(access_unit: &[u8]) -> bool {
    use h264_reader::nal::sps::SeqParameterSet;
    let sps = nal_units(access_unit).into_iter().rev().find(|n| n[0] & 0x1f == 7);
    sps.and_then(|nal| {
        let rbsp = h264_reader::rbsp::decode_nal(nal).ok()?;
        let sps = SeqParameterSet::from_bits(h264_reader::rbsp::BitReader::new(&*rbsp)).ok()?;
        Some(sps.vui_parameters?.video_signal_type?.video_full_range_flag)
    })
    .unwrap_or(false)
}

/// A full-range YUV 4:2:0 picture as interleaved RGB: BT.601 with the full-range (JFIF) matrix,
/// R = Y + 1.402 (Cr - 128), G = Y - 0.344136 (Cb - 128) - 0.714136 (Cr - 128),
/// B = Y + 1.772 (Cb - 128), each chroma sample for its 2x2 pixels (as OpenH264's own
/// video-range conversion places it).
fn rgb_full_range(yuv: &openh264::decoder::DecodedYUV<'_>, rgb: &mut [u8]) {
    use openh264::formats::YUVSource as _;
    let (w, h) = yuv.dimensions();
    let (sy, su, sv) = yuv.strides();
    let (y, u, v) = (yuv.y(), yuv.u(), yuv.v());
    for row in 0..h {
        for col in 0..w {
            let luma = f32::from(y[row * sy + col]);
            let cb = f32::from(u[(row / 2) * su + col / 2]) - 128.0;
            let cr = f32::from(v[(row / 2) * sv + col / 2]) - 128.0;
            let px = &mut rgb[(row * w + col) * 3..][..3];
            px[0] = (luma + 1.402 * cr).round().clamp(0.0, 255.0) as u8;
            px[1] = (luma - 0.344_136 * cb - 0.714_136 * cr).round().clamp(0.0, 255.0) as u8;
            px[2] = (luma + 1.772 * cb).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// The grey image of a decoded luma plane: [`grey_of_luma`] for video range, the plane as it is
/// for full range ([`H264Decoder::full_range`]).
pub fn grey_of(luma: GreyImage, full_range: bool) -> GreyImage {
    if full_range {
        luma
    } else {
        grey_of_luma(luma)
    }
}

/// The luma plane of a decoded picture, rows without their stride padding.
fn luma_of(yuv: &openh264::decoder::DecodedYUV<'_>) -> GreyImage {
    use openh264::formats::YUVSource as _;
    let (width, height) = yuv.dimensions();
    let stride = yuv.strides().0;
    let y = yuv.y();
    let mut pixels = Vec::with_capacity(width * height);
    for row in 0..height {
        pixels.extend_from_slice(&y[row * stride..row * stride + width]);
    }
    GreyImage { width, height, pixels }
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
    let mut d = H264Decoder::new().map_err(|e| (wanted[0], e))?;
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
                d = H264Decoder::new().map_err(|e| (i, e))?;
            }
            Err(e) => return Err((i, e.to_string())),
        }
    }
    Ok(())
}

/// The size and codec of a video channel's first access unit (`schema` one of the video
/// schemas), decoded on its own: what `semseq info` shows. An error when it is not an H.264
/// keyframe with its parameter sets.
pub fn first_frame(schema: crate::input::image::ImageSchema, data: &[u8]) -> Result<(usize, usize, String), String> {
    let au = schema.access_unit(data).ok_or("not a video schema")??;
    match Codec::parse(&au.format) {
        Some(Codec::H264) => {}
        Some(c) => return Err(format!("video codec {}: semseq decodes h264", c.name())),
        None => return Err(format!("video format {:?}: semseq decodes h264", au.format)),
    }
    match H264Decoder::new()?.decode(&au.data).map_err(|e| e.to_string())? {
        Decoded::Frame(f) => Ok((f.width, f.height, "h264".into())),
        Decoded::BeforeKeyframe | Decoded::NoPicture => {
            Err("h264, the first access unit is no keyframe (semseq run skips the frames before the first one)".into())
        }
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
    fn start_codes_split_nal_units() {
        let s = [0, 0, 0, 1, 0x67, 1, 2, 0, 0, 1, 0x68, 3, 0, 0, 0, 1, 0x65, 4, 5, 0];
        let units = nal_units(&s);
        assert_eq!(units, vec![&[0x67, 1, 2][..], &[0x68, 3][..], &[0x65, 4, 5][..]]);
        assert!(nal_units(&[1, 2, 3]).is_empty());
    }

    #[test]
    fn exp_golomb_slice_types() {
        // first_mb_in_slice = 0 ("1"), slice_type = 1 ("010"): a B slice; 5 ("00110"): P.
        assert_eq!(slice_type(&[0b1010_0000]), Some(1));
        assert_eq!(slice_type(&[0b1001_1000]), Some(5));
        // first_mb_in_slice = 3 ("00100"), slice_type = 7 ("0001000"): I.
        assert_eq!(slice_type(&[0b0010_0000, 0b1000_0000]), Some(7));
        assert_eq!(slice_type(&[]), None);
    }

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
}
