//! AV1 access units: temporal units in the low-overhead bitstream format (AV1 specification
//! 5.2: OBUs, each with its size field), one per message as `foxglove.CompressedVideo` carries
//! them, and their decoding by rav1d (the Rust port of dav1d, as Rerun maintains it in the
//! `re_rav1d` crate; pure Rust, nothing to install).
//!
//! A temporal unit holds exactly one shown frame (AV1 7.5), in presentation order: frames an
//! encoder reorders travel as hidden frames inside earlier units, so AV1 has no equivalent of
//! H.264's B-frame problem and every unit gives its picture on its own.

use re_rav1d::dav1d;

use super::{DecodeError, Decoded, Picture, Planes};

/// `obu_type` values (AV1 6.2.2).
const OBU_SEQUENCE_HEADER: u8 = 1;
const OBU_FRAME_HEADER: u8 = 3;
const OBU_FRAME: u8 = 6;

/// One OBU of a temporal unit (AV1 5.3.1): its `obu_type` and payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Obu<'a> {
    /// `obu_type`.
    pub kind: u8,
    /// The bytes after the header and the size field.
    pub payload: &'a [u8],
    /// Where in the unit the OBU ends (the next one starts).
    pub end: usize,
}

/// The OBUs of a temporal unit; an error when a header is malformed or a size runs past the
/// unit's end. An OBU without a size field takes the rest of the unit (AV1 5.3.1).
pub fn obus(unit: &[u8]) -> Result<Vec<Obu<'_>>, String> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < unit.len() {
        let header = unit[i];
        if header & 0x80 != 0 {
            return Err(format!("OBU at byte {i}: the forbidden bit is set (not an AV1 OBU)"));
        }
        let kind = (header >> 3) & 0x0f;
        let extension = header & 0x04 != 0;
        let has_size = header & 0x02 != 0;
        let mut at = i + 1 + usize::from(extension);
        if at > unit.len() {
            return Err(format!("OBU at byte {i}: cut off in its header"));
        }
        let size = if has_size {
            let (size, n) = leb128(&unit[at..]).ok_or_else(|| format!("OBU at byte {i}: a bad size field"))?;
            at += n;
            usize::try_from(size).map_err(|_| format!("OBU at byte {i}: a size of {size} bytes"))?
        } else {
            unit.len() - at
        };
        let end = at.checked_add(size).filter(|&e| e <= unit.len()).ok_or_else(|| {
            format!("OBU at byte {i}: {size} bytes declared, {} left in the access unit", unit.len() - at)
        })?;
        out.push(Obu { kind, payload: &unit[at..end], end });
        i = end;
    }
    Ok(out)
}

/// An unsigned LEB128 number (AV1 4.10.5): its value and length in bytes (at most 8).
fn leb128(data: &[u8]) -> Option<(u64, usize)> {
    let mut value = 0u64;
    for (k, &b) in data.iter().take(8).enumerate() {
        value |= u64::from(b & 0x7f) << (7 * k);
        if b & 0x80 == 0 {
            return Some((value, k + 1));
        }
    }
    None
}

/// What an AV1 temporal unit holds, from its OBU headers and the first bits of its sequence and
/// frame headers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Av1Unit {
    /// Its first frame is a key frame (`frame_type` KEY_FRAME, AV1 6.8.2): decoding can start.
    pub keyframe: bool,
    /// A sequence header OBU (what H.264's parameter sets are to it).
    pub sequence_header: bool,
    /// Any frame header at all (a frame header or frame OBU).
    pub frame: bool,
}

/// [`Av1Unit`] of one temporal unit; an error when its OBUs do not parse.
pub fn inspect_av1(unit: &[u8]) -> Result<Av1Unit, String> {
    let mut u = Av1Unit::default();
    // reduced_still_picture_header (AV1 5.5.1): every frame is a key frame, with no header bits.
    let mut reduced_still = false;
    for obu in obus(unit)? {
        match obu.kind {
            OBU_SEQUENCE_HEADER => {
                u.sequence_header = true;
                // seq_profile (3 bits), still_picture (1), reduced_still_picture_header (1).
                reduced_still = obu.payload.first().is_some_and(|b| b & 0x08 != 0);
            }
            OBU_FRAME_HEADER | OBU_FRAME if !u.frame => {
                u.frame = true;
                // uncompressed_header (AV1 5.9.2): show_existing_frame (1 bit), frame_type (2).
                let first = obu.payload.first().copied().unwrap_or(0xff);
                u.keyframe = reduced_still || (first & 0x80 == 0 && (first >> 5) & 0x03 == 0);
            }
            _ => {}
        }
    }
    Ok(u)
}

/// An AV1 stream's decoder: temporal units in order, one frame out for each.
pub struct Av1Decoder {
    decoder: dav1d::Decoder,
    started: bool,
    /// A sequence header seen in a message of its own before the first key frame.
    sequence_header: bool,
    size: Option<(usize, usize)>,
    /// The `color_range` of the last picture (AV1 6.4.2; full range: luma 0..=255).
    full_range: bool,
    /// Part of the last unit is still to be sent ([`send`](Self::send)).
    pending: bool,
}

impl Av1Decoder {
    /// A decoder at the start of a stream: one thread and one frame of delay, so that every
    /// temporal unit gives its picture before the next is sent (and the output is the same on
    /// every machine).
    pub fn new() -> Result<Av1Decoder, String> {
        let mut settings = dav1d::Settings::new();
        settings.set_n_threads(1);
        settings.set_max_frame_delay(1);
        let decoder =
            dav1d::Decoder::with_settings(&settings).map_err(|e| format!("the AV1 decoder did not start: {e}"))?;
        Ok(Av1Decoder {
            decoder,
            started: false,
            sequence_header: false,
            size: None,
            full_range: false,
            pending: false,
        })
    }

    /// The next temporal unit. Refused: a first key frame without a sequence header, a
    /// bitstream error, a picture of another size than the stream's first, a bit depth over 8.
    pub fn decode(&mut self, unit: &[u8]) -> Result<Decoded, DecodeError> {
        Ok(self.step(unit, |planes, _| planes.luma())?.into())
    }

    /// [`decode`](Self::decode) to colour: interleaved 8-bit RGB (BT.601, [`super::rgb_bt601`]),
    /// with its width and height.
    pub fn decode_rgb(&mut self, unit: &[u8]) -> Result<Picture<(Vec<u8>, usize, usize)>, DecodeError> {
        self.step(unit, |planes, full_range| {
            let mut rgb = vec![0u8; planes.width * planes.height * 3];
            super::rgb_bt601(planes, full_range, &mut rgb);
            (rgb, planes.width, planes.height)
        })
    }

    /// Whether the stream's last picture is full range (`color_range` 1).
    pub fn full_range(&self) -> bool {
        self.full_range
    }

    fn step<T>(&mut self, unit: &[u8], take: impl FnOnce(&Planes<'_>, bool) -> T) -> Result<Picture<T>, DecodeError> {
        if self.pending {
            // Left by an error before the unit was finished (send_data must not see it).
            self.decoder.flush();
            self.pending = false;
        }
        let info = inspect_av1(unit).map_err(|e| DecodeError::Bad(format!("AV1 bitstream error: {e}")))?;
        if !info.frame {
            // A sequence header (or metadata) on its own: the decoder keeps it for what follows.
            self.send(unit)?;
            self.finish_unit()?;
            self.sequence_header |= info.sequence_header;
            return Ok(Picture::NoPicture);
        }
        if !self.started {
            if !info.keyframe {
                return Ok(Picture::BeforeKeyframe);
            }
            if !(info.sequence_header || self.sequence_header) {
                return Err(DecodeError::Bad("the first key frame has no sequence header OBU before it".into()));
            }
            self.started = true;
        }
        self.send(unit)?;
        let picture = match self.decoder.get_picture() {
            Ok(p) => p,
            Err(dav1d::Error::Again) => {
                return Err(DecodeError::Bad("the AV1 decoder gave no picture for this temporal unit".into()))
            }
            Err(e) => return Err(DecodeError::Bad(format!("AV1 bitstream error: {e}"))),
        };
        self.finish_unit()?;
        if picture.bit_depth() != 8 {
            return Err(DecodeError::Unsupported(format!(
                "{}-bit AV1: semseq decodes 8-bit streams",
                picture.bits_per_component().map_or(picture.bit_depth(), |b| b.0)
            )));
        }
        let (width, height) = (picture.width() as usize, picture.height() as usize);
        super::same_size(&mut self.size, (width, height))?;
        self.full_range = matches!(picture.color_range(), dav1d::pixel::YUVRange::Full);
        let y = picture.plane(dav1d::PlanarImageComponent::Y);
        let (u, v) = (picture.plane(dav1d::PlanarImageComponent::U), picture.plane(dav1d::PlanarImageComponent::V));
        let chroma_stride = picture.stride(dav1d::PlanarImageComponent::U) as usize;
        let shifts = match picture.pixel_layout() {
            dav1d::PixelLayout::I400 => None,
            dav1d::PixelLayout::I420 => Some((1, 1)),
            dav1d::PixelLayout::I422 => Some((1, 0)),
            dav1d::PixelLayout::I444 => Some((0, 0)),
        };
        let planes = Planes {
            width,
            height,
            y: (&y, picture.stride(dav1d::PlanarImageComponent::Y) as usize),
            chroma: shifts.map(|s| ((&*u, chroma_stride), (&*v, chroma_stride), s)),
        };
        Ok(Picture::Frame(take(&planes, self.full_range)))
    }

    /// `unit` into the decoder (a copy: the decoder keeps its data until it is done with it).
    /// The decoder takes only part of a unit while it holds a picture to hand out: the rest
    /// waits ([`finish_unit`](Self::finish_unit)).
    fn send(&mut self, unit: &[u8]) -> Result<(), DecodeError> {
        match self.decoder.send_data(unit.to_vec(), None, None, None) {
            Ok(()) => Ok(()),
            Err(dav1d::Error::Again) => {
                self.pending = true;
                Ok(())
            }
            Err(e) => Err(DecodeError::Bad(format!("AV1 bitstream error: {e}"))),
        }
    }

    /// The rest of a unit the decoder took only part of, once its picture has been taken: a
    /// second shown frame in it is an error (a temporal unit shows one frame, AV1 7.5).
    fn finish_unit(&mut self) -> Result<(), DecodeError> {
        while self.pending {
            match self.decoder.send_pending_data() {
                Ok(()) => self.pending = false,
                Err(dav1d::Error::Again) => {
                    self.decoder.flush();
                    self.pending = false;
                    return Err(DecodeError::Bad("the temporal unit shows more than one frame".into()));
                }
                Err(e) => {
                    self.pending = false;
                    return Err(DecodeError::Bad(format!("AV1 bitstream error: {e}")));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leb128_sizes() {
        assert_eq!(leb128(&[0x05]), Some((5, 1)));
        assert_eq!(leb128(&[0x80, 0x01]), Some((128, 2)));
        assert_eq!(leb128(&[0xff; 9]), None);
        assert_eq!(leb128(&[]), None);
    }

    #[test]
    fn obus_split_and_check_sizes() {
        // A temporal delimiter (type 2, size 0), then a frame OBU (type 6) of 2 bytes.
        let tu = [0x12, 0x00, 0x32, 0x02, 0x10, 0x00];
        let o = obus(&tu).unwrap();
        assert_eq!(o, vec![Obu { kind: 2, payload: &[], end: 2 }, Obu { kind: 6, payload: &[0x10, 0x00], end: 6 }]);
        // A size past the end, the forbidden bit, a header cut off after its extension flag.
        assert!(obus(&[0x32, 0x05, 0x00]).unwrap_err().contains("5 bytes declared"));
        assert!(obus(&[0x80]).unwrap_err().contains("forbidden"));
        assert!(obus(&[0x36]).unwrap_err().contains("cut off"));
    }

    #[test]
    fn the_decoder_starts_and_refuses_what_is_no_stream() {
        let mut d = Av1Decoder::new().unwrap();
        // An inter frame before any key frame: nothing to decode it from.
        assert_eq!(d.decode(&[0x32, 0x01, 0x30]).unwrap(), Decoded::BeforeKeyframe);
        // A key frame without a sequence header, bytes that are no OBUs: bad frames.
        assert!(matches!(d.decode(&[0x32, 0x01, 0x10]), Err(DecodeError::Bad(r)) if r.contains("sequence header")));
        assert!(matches!(d.decode(&[0xff]), Err(DecodeError::Bad(r)) if r.contains("forbidden")));
        // A sequence header that does not parse, on its own: the decoder's error, not a panic.
        assert!(matches!(d.decode_rgb(&[0x0a, 0x01, 0x00]), Err(DecodeError::Bad(_))));
    }

    #[test]
    fn key_frames_from_frame_headers() {
        // Sequence header (type 1) with reduced_still_picture_header 0, then a frame OBU whose
        // header starts show_existing_frame 0, frame_type 0 (KEY_FRAME).
        let key = [0x0a, 0x01, 0x00, 0x32, 0x01, 0x10];
        assert_eq!(inspect_av1(&key).unwrap(), Av1Unit { keyframe: true, sequence_header: true, frame: true });
        // frame_type 1 (INTER_FRAME): "0 01 ...".
        let inter = [0x32, 0x01, 0x30];
        assert_eq!(inspect_av1(&inter).unwrap(), Av1Unit { keyframe: false, sequence_header: false, frame: true });
        // show_existing_frame 1.
        assert!(!inspect_av1(&[0x1a, 0x01, 0x80]).unwrap().keyframe);
        // A reduced still picture header: every frame is a key frame.
        assert!(inspect_av1(&[0x0a, 0x01, 0x18, 0x32, 0x01, 0xff]).unwrap().keyframe);
        // A sequence header alone.
        assert_eq!(inspect_av1(&[0x0a, 0x01, 0x00]).unwrap(), Av1Unit { sequence_header: true, ..Av1Unit::default() });
    }
}
