//! H.264 access units (Annex B, start codes): their NAL and slice headers (ITU-T H.264 7.3),
//! and their decoding by Cisco's OpenH264 (the `openh264` crate, which compiles it from bundled
//! source: nothing to install).

use super::{DecodeError, Decoded, Picture, Planes};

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
        Ok(self.step(access_unit, |yuv, _| planes_of(yuv).luma())?.into())
    }

    /// [`decode`](Self::decode) to colour: the frame as interleaved 8-bit RGB (OpenH264's
    /// conversion of its YUV 4:2:0, `write_rgb8`), with its width and height. What a model sees.
    pub fn decode_rgb(&mut self, access_unit: &[u8]) -> Result<Picture<(Vec<u8>, usize, usize)>, DecodeError> {
        self.step(access_unit, |yuv, full_range| {
            use openh264::formats::YUVSource as _;
            let (w, h) = yuv.dimensions();
            let mut rgb = vec![0u8; w * h * 3];
            if full_range {
                super::rgb_bt601(&planes_of(yuv), true, &mut rgb);
            } else {
                yuv.write_rgb8(&mut rgb);
            }
            (rgb, w, h)
        })
    }

    /// Whether the stream's parameter sets (the last SPS seen) say full range (luma 0..=255,
    /// `video_full_range_flag`); its frames' luma is then their grey as it is ([`grey_of`](super::grey_of)).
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
        super::same_size(&mut self.size, (width, height))?;
        Ok(Picture::Frame(take(&yuv, self.full_range)))
    }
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

/// The planes of an OpenH264 picture (YUV 4:2:0).
fn planes_of<'a>(yuv: &'a openh264::decoder::DecodedYUV<'_>) -> Planes<'a> {
    use openh264::formats::YUVSource as _;
    let (width, height) = yuv.dimensions();
    let (sy, su, sv) = yuv.strides();
    Planes { width, height, y: (yuv.y(), sy), chroma: Some(((yuv.u(), su), (yuv.v(), sv), (1, 1))) }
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
}
