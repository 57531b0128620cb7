//! The H.264 or AV1 track of an MP4 file, as the access units `foxglove.CompressedVideo`
//! carries.
//!
//! An MP4 sample holds one access unit as length-prefixed NAL units (ISO/IEC 14496-15 5.3.2),
//! and the track's parameter sets (SPS, PPS) sit once in its `avcC` box (5.3.3.1). Foxglove's
//! schema wants Annex B (ITU-T H.264 B.1: each NAL unit after a `00 00 00 01` start code) with
//! the parameter sets in every keyframe, so [`annex_b`] rewrites the prefixes and puts the
//! `avcC` parameter sets before each keyframe that does not carry its own. The slice data is
//! copied as it is: nothing is decoded or re-encoded.
//!
//! An AV1 sample is already a temporal unit of OBUs with their size fields (AV1-ISOBMFF 2.4),
//! as Foxglove's schema wants it; the track's sequence header sits in its `av1C` box
//! (`configOBUs`, 2.3), and [`with_sequence_header`] puts it before each key frame that does
//! not carry its own.
//!
//! The boxes are parsed by `re_mp4` (the MP4 demuxer Rerun maintains; it reads plain and
//! fragmented files). Only the boxes are held in memory; [`Mp4Video::sample`] reads one sample
//! at a time from the file.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The start code before each NAL unit of an Annex B access unit.
const START_CODE: [u8; 4] = [0, 0, 0, 1];

/// How a track's samples become access units.
enum TrackConfig {
    /// H.264: NAL units behind `length_size`-byte lengths; the `avcC` SPS and PPS.
    Avc { length_size: usize, parameter_sets: Vec<Vec<u8>> },
    /// AV1: the `av1C` configuration OBUs (its sequence header).
    Av1 { config_obus: Vec<u8> },
}

/// The H.264 or AV1 video track of an MP4 file, open for reading its samples.
pub(super) struct Mp4Video {
    path: PathBuf,
    file: File,
    /// The track's ID in the file.
    pub(super) track_id: u32,
    /// Coded size (width, height) from the sample entry.
    pub(super) size: (u32, u32),
    /// Samples in decoding order.
    samples: Vec<re_mp4::Sample>,
    config: TrackConfig,
}

fn refuse<T>(path: &Path, reason: impl Into<String>) -> Result<T> {
    Err(Error::VideoFile { path: path.to_path_buf(), reason: reason.into() })
}

/// Does `path` start like an MP4 (ISO base media) file: a box of type `ftyp` first?
pub(super) fn looks_like_mp4(path: &Path) -> Result<bool> {
    let mut head = [0u8; 8];
    let mut f = File::open(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let mut n = 0;
    while n < head.len() {
        match f.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(source) => return Err(Error::Io { path: path.to_path_buf(), source }),
        }
    }
    Ok(n == 8 && &head[4..8] == b"ftyp")
}

impl Mp4Video {
    /// The first video track of the MP4 at `path` (others are named in a warning), refused when
    /// it is neither H.264 nor AV1, has no samples, or presents frames out of decoding order (B-frames).
    pub(super) fn open(path: &Path) -> Result<Mp4Video> {
        let file = File::open(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        let len = file.metadata().map_err(|source| Error::Io { path: path.to_path_buf(), source })?.len();
        if let Some(reason) = implausible_sample_count(path, &file, len)? {
            return refuse(path, format!("not a readable MP4 file (damaged?): {reason}"));
        }
        (&file).seek(SeekFrom::Start(0)).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        // A damaged file must be an error, not a panic in the parser (nor its message).
        let hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let parsed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            re_mp4::Mp4::read(BufReader::new(&file), len).map_err(|e| e.to_string())
        }))
        .unwrap_or_else(|_| Err("the MP4 parser failed on it".to_string()));
        std::panic::set_hook(hook);
        let mp4 = match parsed {
            Ok(m) => m,
            Err(e) => return refuse(path, format!("not a readable MP4 file (damaged or cut off?): {e}")),
        };
        let mut videos: Vec<&re_mp4::Track> =
            mp4.tracks().values().filter(|t| t.kind == Some(re_mp4::TrackKind::Video)).collect();
        // The first H.264 or AV1 track, else the first video track (refused below, its codec named).
        let readable = |t: &&re_mp4::Track| {
            use re_mp4::StsdBoxContent as C;
            matches!(t.trak(&mp4).mdia.minf.stbl.stsd.contents, C::Avc1(_) | C::Av01(_))
        };
        if let Some(k) = videos.iter().position(readable) {
            videos.swap(0, k);
        }
        let Some(track) = videos.first() else {
            return refuse(path, "has no video track");
        };
        if videos.len() > 1 {
            let others: Vec<String> = videos[1..].iter().map(|t| t.track_id.to_string()).collect();
            log::warn!(
                "{}: {} video tracks; importing track {}, not {}",
                crate::display::display_path(path),
                videos.len(),
                track.track_id,
                others.join(", ")
            );
        }
        let (size, config) = track_config(path, &mp4, track)?;
        if size.0 == 0 || size.1 == 0 {
            return refuse(
                path,
                format!("video track {}: its sample entry gives a frame size of {}x{}", track.track_id, size.0, size.1),
            );
        }
        if track.samples.is_empty() {
            return refuse(path, format!("video track {} has no frames", track.track_id));
        }
        presentation_order(path, track)?;
        Ok(Mp4Video {
            path: path.to_path_buf(),
            file,
            track_id: track.track_id,
            size,
            samples: track.samples.clone(),
            config,
        })
    }

    /// The track's codec.
    pub(super) fn codec(&self) -> crate::input::video::Codec {
        match self.config {
            TrackConfig::Avc { .. } => crate::input::video::Codec::H264,
            TrackConfig::Av1 { .. } => crate::input::video::Codec::Av1,
        }
    }

    /// How many frames (samples) the track has.
    pub(super) fn frames(&self) -> usize {
        self.samples.len()
    }

    /// The presentation time of each frame, ns after the first one's (the MP4's timestamps:
    /// composition time over the track's timescale, rounded to the nanosecond).
    pub(super) fn times_ns(&self) -> Vec<u64> {
        self.samples
            .iter()
            .map(|s| {
                let ticks = s.composition_timestamp.max(0) as u128;
                let scale = s.timescale.max(1) as u128;
                ((ticks * 1_000_000_000 + scale / 2) / scale) as u64
            })
            .collect()
    }

    /// Frame `i` as an access unit: Annex B for H.264, a temporal unit for AV1 (see the module
    /// documentation).
    pub(super) fn sample(&mut self, i: usize) -> Result<Vec<u8>> {
        let s = self.samples[i];
        let io = |source| Error::Io { path: self.path.clone(), source };
        let len = self.file.metadata().map_err(io)?.len();
        if s.offset.checked_add(s.size).is_none_or(|end| end > len) {
            return refuse(
                &self.path,
                format!(
                    "frame {i} lies beyond the end of the file (bytes {}..{} of {len}): is it cut off?",
                    s.offset,
                    s.offset.saturating_add(s.size)
                ),
            );
        }
        let mut data = vec![0u8; s.size as usize];
        self.file.seek(SeekFrom::Start(s.offset)).map_err(io)?;
        self.file.read_exact(&mut data).map_err(io)?;
        let unit = match &self.config {
            TrackConfig::Avc { length_size, parameter_sets } => {
                annex_b(&data, *length_size, if s.is_sync { parameter_sets } else { &[] })
            }
            TrackConfig::Av1 { config_obus } => with_sequence_header(data, if s.is_sync { config_obus } else { &[] }),
        };
        unit.or_else(|reason| refuse(&self.path, format!("video track {}, frame {i}: {reason}", self.track_id)))
    }
}

/// Presentation (composition) order must be decoding order, without repeated times: semseq
/// decodes H.264 without B-frames, as Foxglove's schema does.
fn presentation_order(path: &Path, track: &re_mp4::Track) -> Result<()> {
    if let Some(i) = track.samples.windows(2).position(|w| w[1].composition_timestamp == w[0].composition_timestamp) {
        return refuse(
            path,
            format!(
                "video track {}: frames {i} and {} have the same presentation time (a damaged timing table?): \
                 semseq needs one time per frame",
                track.track_id,
                i + 1
            ),
        );
    }
    if let Some(i) = track.samples.windows(2).position(|w| w[1].composition_timestamp < w[0].composition_timestamp) {
        return refuse(
            path,
            format!(
                "video track {}: frame {} is presented before frame {} of the decoding order (B-frames); semseq \
                 reads H.264 without B-frames, as foxglove.CompressedVideo carries it: re-encode without them, \
                 e.g. ffmpeg -i IN.mp4 -c:v libx264 -bf 0 OUT.mp4",
                track.track_id,
                i + 1,
                i
            ),
        );
    }
    Ok(())
}

/// A reason to refuse the file before parsing it: a sample-size box (`stsz`, ISO/IEC 14496-12
/// 8.7.3) that declares more samples than the file has bytes (the parser would make a list of
/// them all, gigabytes for a crafted file of a few bytes). Found by scanning the `moov` box's
/// bytes for the box type (a match inside other data only makes the check stricter on a file
/// that is damaged anyway).
fn implausible_sample_count(path: &Path, file: &File, len: u64) -> Result<Option<String>> {
    let io = |source| Error::Io { path: path.to_path_buf(), source };
    let mut f = file;
    let mut at = 0u64;
    // The top-level boxes: size (u32, 1: a u64 follows, 0: to the end), type.
    while at + 8 <= len {
        let mut head = [0u8; 16];
        f.seek(SeekFrom::Start(at)).map_err(io)?;
        let n = f.read(&mut head).map_err(io)?;
        if n < 8 {
            break;
        }
        let size32 = u64::from(u32::from_be_bytes([head[0], head[1], head[2], head[3]]));
        let size = match size32 {
            0 => len - at,
            1 if n >= 16 => u64::from_be_bytes(head[8..16].try_into().expect("8 bytes")),
            _ => size32,
        };
        if size < 8 {
            break;
        }
        if &head[4..8] == b"moov" && size <= len - at && size <= 1 << 30 {
            let mut moov = vec![0u8; size as usize];
            f.seek(SeekFrom::Start(at)).map_err(io)?;
            f.read_exact(&mut moov).map_err(io)?;
            for p in moov.windows(4).enumerate().filter(|(_, w)| *w == b"stsz").map(|(p, _)| p) {
                // type, version and flags (4), sample_size (4), sample_count (4).
                let Some(b) = moov.get(p + 8..p + 16) else { continue };
                let count = u64::from(u32::from_be_bytes([b[4], b[5], b[6], b[7]]));
                if count > len {
                    return Ok(Some(format!("it declares {count} samples in a file of {len} bytes")));
                }
            }
        }
        at = at.saturating_add(size);
    }
    Ok(None)
}

/// The coded size and [`TrackConfig`] of an H.264 track (its `avc1`/`avc3` sample entry and
/// `avcC` box) or an AV1 track (`av01`, `av1C`); other codecs are refused, named.
fn track_config(path: &Path, mp4: &re_mp4::Mp4, track: &re_mp4::Track) -> Result<((u32, u32), TrackConfig)> {
    use re_mp4::StsdBoxContent as C;
    let id = track.track_id;
    let other = |codec: &str| {
        refuse(
            path,
            format!(
                "video track {id} is {codec}; semseq imports H.264 (avc1) and AV1 (av01) video: re-encode it, e.g. \
                 ffmpeg -i IN.mp4 -c:v libx264 -bf 0 OUT.mp4"
            ),
        )
    };
    match &track.trak(mp4).mdia.minf.stbl.stsd.contents {
        C::Avc1(avc1) => {
            let c = &avc1.avcc.contents;
            let length_size = usize::from(c.length_size_minus_one & 3) + 1;
            if length_size == 3 {
                return refuse(
                    path,
                    format!("video track {id}: avcC gives NAL lengths of 3 bytes, which H.264 does not allow"),
                );
            }
            let sets = c.sequence_parameter_sets.iter().chain(&c.picture_parameter_sets);
            let parameter_sets: Vec<Vec<u8>> = sets.map(|n| n.bytes.clone()).filter(|b| !b.is_empty()).collect();
            Ok(((avc1.width.into(), avc1.height.into()), TrackConfig::Avc { length_size, parameter_sets }))
        }
        C::Av01(av01) => {
            let config_obus = av01.av1c.contents.config_obus.clone();
            if let Err(e) = crate::input::video::av1::obus(&config_obus) {
                return refuse(path, format!("video track {id}: the av1C configuration OBUs do not parse: {e}"));
            }
            Ok(((av01.width.into(), av01.height.into()), TrackConfig::Av1 { config_obus }))
        }
        C::Hvc1(_) | C::Hev1(_) => other("H.265 (HEVC)"),
        C::Vp08(_) => other("VP8"),
        C::Vp09(_) => other("VP9"),
        _ => other(&format!("not a video codec semseq knows ({})", track.codec_string(mp4).unwrap_or_default())),
    }
}

/// An AV1 sample as it is, checked to be OBUs, with `config_obus` (the `av1C` sequence header)
/// in front when given and the sample has no sequence header of its own (after a temporal
/// delimiter, if it starts with one: AV1 7.5).
pub(super) fn with_sequence_header(sample: Vec<u8>, config_obus: &[u8]) -> std::result::Result<Vec<u8>, String> {
    const SEQUENCE_HEADER: u8 = 1;
    const TEMPORAL_DELIMITER: u8 = 2;
    let obus = crate::input::video::av1::obus(&sample)?;
    if obus.is_empty() {
        return Err("holds no OBU".to_string());
    }
    if config_obus.is_empty() || obus.iter().any(|o| o.kind == SEQUENCE_HEADER) {
        return Ok(sample);
    }
    let lead = if obus[0].kind == TEMPORAL_DELIMITER { obus[0].end } else { 0 };
    let mut out = Vec::with_capacity(sample.len() + config_obus.len());
    out.extend_from_slice(&sample[..lead]);
    out.extend_from_slice(config_obus);
    out.extend_from_slice(&sample[lead..]);
    Ok(out)
}

/// The Annex B form of one MP4 sample: each of its NAL units (after a `length_size`-byte
/// big-endian length) after a start code, and `parameter_sets` first when given and the sample
/// carries no SPS of its own.
pub(super) fn annex_b(
    sample: &[u8],
    length_size: usize,
    parameter_sets: &[Vec<u8>],
) -> std::result::Result<Vec<u8>, String> {
    let mut nals: Vec<&[u8]> = Vec::new();
    let mut at = 0;
    while at < sample.len() {
        let Some(prefix) = sample.get(at..at + length_size) else {
            return Err(format!("{} stray bytes after its last NAL unit", sample.len() - at));
        };
        let n = prefix.iter().fold(0usize, |acc, &b| (acc << 8) | usize::from(b));
        at += length_size;
        let Some(nal) = sample.get(at..at + n) else {
            return Err(format!(
                "a NAL unit of {n} bytes at byte {} runs past the end of the sample ({} bytes): damaged",
                at - length_size,
                sample.len()
            ));
        };
        if !nal.is_empty() {
            nals.push(nal);
        }
        at += n;
    }
    if nals.is_empty() {
        return Err("holds no NAL unit".to_string());
    }
    let has_sps = nals.iter().any(|n| n[0] & 0x1f == 7);
    let lead: &[Vec<u8>] = if has_sps { &[] } else { parameter_sets };
    // An access unit delimiter (type 9) stays first (ITU-T H.264 7.4.1.2.3).
    let aud = usize::from(nals[0][0] & 0x1f == 9);
    let mut out = Vec::with_capacity(sample.len() + 64);
    for nal in nals[..aud].iter().copied().chain(lead.iter().map(Vec::as_slice)).chain(nals[aud..].iter().copied()) {
        out.extend_from_slice(&START_CODE);
        out.extend_from_slice(nal);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn length_prefixes_become_start_codes_and_keyframes_get_the_parameter_sets() {
        // An IDR slice (type 5) of 3 bytes and an SEI (type 6) of 2, 4-byte lengths.
        let sample = [0, 0, 0, 2, 0x06, 0xaa, 0, 0, 0, 3, 0x65, 0x88, 0x80];
        let params = vec![vec![0x67, 1, 2], vec![0x68, 3]];
        let out = annex_b(&sample, 4, &params).unwrap();
        assert_eq!(
            out,
            [0, 0, 0, 1, 0x67, 1, 2, 0, 0, 0, 1, 0x68, 3, 0, 0, 0, 1, 0x06, 0xaa, 0, 0, 0, 1, 0x65, 0x88, 0x80]
        );
        // A sample that carries its own SPS gets none added; 2-byte lengths.
        let own = [0, 2, 0x67, 9, 0, 1, 0x41];
        assert_eq!(annex_b(&own, 2, &params).unwrap(), [0, 0, 0, 1, 0x67, 9, 0, 0, 0, 1, 0x41]);
        // Without parameter sets (an inter frame) only the prefixes change.
        assert_eq!(annex_b(&[0, 0, 0, 1, 0x41], 4, &[]).unwrap(), [0, 0, 0, 1, 0x41]);
    }

    #[test]
    fn an_access_unit_delimiter_stays_first() {
        let sample = [0, 0, 0, 2, 0x09, 0xf0, 0, 0, 0, 2, 0x65, 0x88];
        let out = annex_b(&sample, 4, &[vec![0x67, 1], vec![0x68, 2]]).unwrap();
        assert_eq!(out, [0, 0, 0, 1, 0x09, 0xf0, 0, 0, 0, 1, 0x67, 1, 0, 0, 0, 1, 0x68, 2, 0, 0, 0, 1, 0x65, 0x88]);
    }

    #[test]
    fn av1_key_frames_get_the_sequence_header() {
        // A frame OBU (type 6, 2 bytes); the configuration: a sequence header (type 1, 1 byte).
        let frame = vec![0x32, 0x02, 0x10, 0x00];
        let config = [0x0a, 0x01, 0x00];
        assert_eq!(with_sequence_header(frame.clone(), &config).unwrap(), [0x0a, 0x01, 0x00, 0x32, 0x02, 0x10, 0x00]);
        assert_eq!(with_sequence_header(frame.clone(), &[]).unwrap(), frame);
        // After a temporal delimiter (type 2, size 0).
        let td = vec![0x12, 0x00, 0x32, 0x02, 0x10, 0x00];
        assert_eq!(with_sequence_header(td, &config).unwrap(), [0x12, 0x00, 0x0a, 0x01, 0x00, 0x32, 0x02, 0x10, 0x00]);
        // A sample with its own sequence header gets none added.
        let own = vec![0x0a, 0x01, 0x08, 0x32, 0x02, 0x10, 0x00];
        assert_eq!(with_sequence_header(own.clone(), &config).unwrap(), own);
        assert!(with_sequence_header(vec![0x32, 0x09, 0x00], &config).unwrap_err().contains("declared"));
        assert!(with_sequence_header(Vec::new(), &config).unwrap_err().contains("no OBU"));
    }

    #[test]
    fn a_damaged_sample_is_an_error() {
        let long = annex_b(&[0, 0, 0, 9, 0x41, 1], 4, &[]).unwrap_err();
        assert!(long.contains("runs past the end"), "{long}");
        let stray = annex_b(&[0, 0, 0, 1, 0x41, 0, 0], 4, &[]).unwrap_err();
        assert!(stray.contains("2 stray bytes"), "{stray}");
        assert!(annex_b(&[], 4, &[]).unwrap_err().contains("no NAL unit"));
        assert!(annex_b(&[0, 0, 0, 0], 4, &[]).unwrap_err().contains("no NAL unit"));
    }
}
