//! H.264 streams in `foxglove.CompressedVideo` (issue 20, the decoding stage): streams encoded
//! by FFmpeg through PyAV from the Corridor frames and written by the Python `mcap` library
//! (`tools/write_video.py`), decoded by [`semseq::input::video`], checked against FFmpeg's own
//! decoding of the same stream (H.264 decoding is bit-exact: every conforming decoder gives the
//! same luma) and against the source frames.

use std::path::{Path, PathBuf};

use semseq::input::video::{
    compressed_video_protobuf, grey_of, grey_of_luma, Codec, DecodeError, Decoded, H264Decoder, Picture,
};
use semseq::types::GreyImage;

use crate::common::{arg, python_with, shared, temp_dir};

/// The stream `tools/write_video.py` writes of `frames` with `extra` arguments, and FFmpeg's
/// luma planes of it; `None` (skipped) without the shared data or PyAV outside CI.
pub(crate) fn stream(name: &str, frames: &Path, extra: &[&str]) -> Option<(PathBuf, Vec<u8>)> {
    let mut python = python_with("av, mcap_protobuf, foxglove_schemas_protobuf, PIL")?;
    let dir = temp_dir(name);
    let (out, luma) = (dir.join("video.mcap"), dir.join("luma.bin"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/write_video.py");
    let status = python
        .arg(script)
        .args([arg(frames), arg(&out), "--luma", arg(&luma)])
        .args(extra)
        .status()
        .expect("python3 tools/write_video.py");
    assert!(status.success(), "tools/write_video.py failed");
    let planes = std::fs::read(&luma).unwrap();
    Some((out, planes))
}

/// The video messages in log-time order: (log time, access unit's header time, format, data).
pub(crate) fn units(path: &Path) -> Vec<(u64, Option<u64>, String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let mut out: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.schema.as_ref().unwrap().name == "foxglove.CompressedVideo")
        .map(|m| {
            let au = compressed_video_protobuf(&m.data).unwrap();
            (m.log_time, au.header_time, au.format, au.data.into_owned())
        })
        .collect();
    out.sort_by_key(|u| u.0);
    out
}

/// Every access unit of an H.264 stream through one decoder: the frames, and how many came
/// before the first keyframe.
fn decode_all(units: &[(u64, Option<u64>, String, Vec<u8>)]) -> (Vec<GreyImage>, usize) {
    decode_all_of(Codec::H264, units)
}

/// [`decode_all`] for a stream of `codec`: every access unit gives a picture from the first
/// keyframe on.
pub(crate) fn decode_all_of(codec: Codec, units: &[(u64, Option<u64>, String, Vec<u8>)]) -> (Vec<GreyImage>, usize) {
    let mut d = semseq::input::video::VideoDecoder::new(codec).unwrap();
    let (mut frames, mut before) = (Vec::new(), 0);
    for (k, (_, _, _, data)) in units.iter().enumerate() {
        match d.decode(data).unwrap_or_else(|e| panic!("access unit {k}: {e}")) {
            Decoded::Frame(f) => frames.push(f),
            Decoded::BeforeKeyframe => before += 1,
            Decoded::NoPicture => panic!("access unit {k}: the encoder writes a picture in every one"),
        }
    }
    (frames, before)
}

pub(crate) fn corridor_frames() -> Option<(PathBuf, Vec<PathBuf>)> {
    let dir = shared("data/corridor/ref")?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    Some((dir, files))
}

#[test]
fn an_ffmpeg_h264_stream_decodes_to_ffmpegs_own_luma_and_close_to_the_frames() {
    let Some((dir, files)) = corridor_frames() else { return };
    let Some((path, ffmpeg)) = stream("video-h264", &dir, &[]) else { return };
    let units = units(&path);
    assert_eq!(units.len(), files.len());
    assert!(units.iter().all(|u| Codec::parse(&u.2) == Some(Codec::H264)));
    // Log times 0.1 s apart from 1 s; header stamps are the presentation times, equal here.
    for (k, u) in units.iter().enumerate() {
        assert_eq!(u.0, 1_000_000_000 + k as u64 * 100_000_000);
        assert_eq!(u.1, Some(u.0));
    }
    let (frames, before) = decode_all(&units);
    assert_eq!((frames.len(), before), (files.len(), 0));
    let mut d = H264Decoder::new().unwrap();
    d.decode(&units[0].3).unwrap();
    assert!(!d.full_range(), "x264's default: video range");
    let (w, h) = (frames[0].width, frames[0].height);
    assert_eq!((w, h), (160, 120));
    let ours: Vec<u8> = frames.iter().flat_map(|f| f.pixels.iter().copied()).collect();
    assert_eq!(ours.len(), ffmpeg.len());
    assert!(ours == ffmpeg, "the luma differs from FFmpeg's decoding of the same stream");
    // Lossy, but close: the grey of each decoded frame against semseq's grey of the JPEG it was
    // encoded from.
    let mut worst = 0f64;
    for (f, file) in frames.into_iter().zip(&files) {
        let source = semseq::input::image::decode_compressed(&std::fs::read(file).unwrap()).unwrap();
        let grey = grey_of_luma(f);
        let mean = grey.pixels.iter().zip(&source.pixels).map(|(&a, &b)| (a as f64 - b as f64).abs()).sum::<f64>()
            / grey.pixels.len() as f64;
        worst = worst.max(mean);
    }
    println!("mean |grey - source grey| per frame: at most {worst:.2} of 255");
    assert!(worst < 4.0, "decoded frames far from their sources: {worst}");
}

#[test]
fn a_stream_that_starts_between_keyframes_decodes_from_the_next_one() {
    let Some((dir, files)) = corridor_frames() else { return };
    let Some((full, _)) = stream("video-full", &dir, &[]) else { return };
    let Some((cut, ffmpeg)) = stream("video-cut", &dir, &["--first", "5"]) else { return };
    let (all, _) = decode_all(&units(&full));
    let (frames, before) = decode_all(&units(&cut));
    // Keyframes every 30 frames: frames 5..30 cannot be decoded, 30.. can.
    assert_eq!((before, frames.len()), (25, files.len() - 30));
    assert_eq!(frames, all[30..], "decoding from the keyframe at 30 gives the full stream's frames");
    let ours: Vec<u8> = frames.iter().flat_map(|f| f.pixels.iter().copied()).collect();
    assert!(ours == ffmpeg, "the luma differs from FFmpeg's decoding of the same stream");
}

#[test]
fn b_frames_and_a_keyframe_without_parameter_sets_are_refused() {
    let Some((dir, _)) = corridor_frames() else { return };
    let Some((path, _)) = stream("video-b", &dir, &["--bframes", "2"]) else { return };
    let units = units(&path);
    let mut d = H264Decoder::new().unwrap();
    let refusal = units.iter().find_map(|u| d.decode(&u.3).err()).expect("a B-frame stream refused");
    assert!(matches!(&refusal, DecodeError::Unsupported(r) if r.contains("B-frames")), "{refusal}");

    let Some((path, _)) = stream("video-nosps", &dir, &[]) else { return };
    let first = &units_of(&path)[0];
    // The first access unit without its SPS (type 7) and PPS (type 8) NAL units.
    let mut stripped = Vec::new();
    for nal in semseq::input::video::nal_units(first) {
        if !matches!(nal[0] & 0x1f, 7 | 8) {
            stripped.extend_from_slice(&[0, 0, 0, 1]);
            stripped.extend_from_slice(nal);
        }
    }
    let err = H264Decoder::new().unwrap().decode(&stripped).unwrap_err();
    assert!(matches!(&err, DecodeError::Bad(r) if r.contains("parameter sets")), "{err}");
    // The parameter sets in a message of their own before the keyframe: no picture, then the
    // keyframe decodes to the frame the whole access unit gives.
    let mut sets = Vec::new();
    for nal in semseq::input::video::nal_units(first) {
        if matches!(nal[0] & 0x1f, 7 | 8) {
            sets.extend_from_slice(&[0, 0, 0, 1]);
            sets.extend_from_slice(nal);
        }
    }
    let mut d = H264Decoder::new().unwrap();
    assert_eq!(d.decode(&sets).unwrap(), Decoded::NoPicture);
    let Decoded::Frame(split) = d.decode(&stripped).unwrap() else { panic!("no frame") };
    let Decoded::Frame(whole) = H264Decoder::new().unwrap().decode(first).unwrap() else { panic!("no frame") };
    assert_eq!(split, whole);
}

fn units_of(path: &Path) -> Vec<Vec<u8>> {
    units(path).into_iter().map(|u| u.3).collect()
}

/// `semseq run` on Corridor as H.264 streams (reference and query, x264 at `--crf 12`) against
/// the same run on the JPEG frames they were encoded from, with the JPEG run's segmentation
/// (`--segments`: the comparison is of the images, not of an HMM refitted on stand-in attributes
/// that moved): the lossy encoding moves pixels a little, the matches stay within one frame on
/// at least 90% of the queries. (Measured on this data: vanilla 0.955 at crf 12, 0.784 at 18,
/// 0.757 at x264's default 23; the small 160x120 frames suffer most.)
#[test]
fn a_run_on_h264_streams_matches_the_run_on_their_frames() {
    runs_on_streams_match_the_runs_on_their_frames("h264", &["--crf", "12"]);
}

/// `semseq run` on the Corridor streams `tools/write_video.py` writes with `stream_args`, with
/// the segmentation of the run on their JPEG frames, against that run: at least 90% of the
/// matches within one frame, per method.
pub(crate) fn runs_on_streams_match_the_runs_on_their_frames(tag: &str, stream_args: &[&str]) {
    let Some(corridor) = shared("data/corridor") else { return };
    let dir = temp_dir(&format!("video-run-{tag}"));
    let mut recordings = Vec::new();
    for side in ["ref", "query"] {
        let Some((video, _)) = stream(&format!("video-run-{tag}-{side}"), &corridor.join(side), stream_args) else {
            return;
        };
        let jpeg = dir.join(format!("{side}.mcap"));
        crate::common::semseq_ok(&["import", arg(&corridor.join(side)), "-o", arg(&jpeg), "--rate", "10"]);
        recordings.push((video, jpeg));
    }
    let run = |reference: &Path, query: &Path, out: &Path, extra: &[&str]| {
        let mut args = vec!["run", "--reference", arg(reference), "--query", arg(query), "--out", arg(out)];
        args.extend(["--attributes", "image-statistics", "--no-rrd"]);
        args.extend(extra);
        let stdout = crate::common::semseq_ok(&args);
        assert!(stdout.contains("111 frames"), "{stdout}");
        semseq::input::outdir::read_run(out).unwrap()
    };
    let jpeg = run(&recordings[0].1, &recordings[1].1, &dir.join("out-jpeg"), &[]);
    let segments = dir.join("out-jpeg/reference.semseq.mcap");
    let video = run(&recordings[0].0, &recordings[1].0, &dir.join("out-video"), &["--segments", arg(&segments)]);
    assert_eq!(video.methods.len(), 2);
    for ((name, v), (_, j)) in video.methods.iter().zip(&jpeg.methods) {
        assert_eq!(v.len(), 111);
        let close = v
            .iter()
            .zip(j)
            .filter(|(a, b)| match (a.reference_index, b.reference_index) {
                (Some(x), Some(y)) => x.abs_diff(y) <= 1,
                (None, None) => true,
                _ => false,
            })
            .count();
        let share = close as f64 / v.len() as f64;
        println!("{name}: {close} of {} queries match within one frame of the JPEG run ({share:.3})", v.len());
        assert!(share >= 0.9, "{name}: only {share:.3} of the matches within one frame");
    }
}

/// `semseq run` with the reference `reference` against the full Corridor query stream: its
/// output (exit code, stdout, stderr) and whether OUT_DIR exists after it.
pub(crate) fn run_on(
    reference: &Path,
    query: &Path,
    out: &Path,
    extra: &[&str],
) -> (Option<i32>, String, String, bool) {
    let mut args = vec!["run", "--reference", arg(reference), "--query", arg(query), "--out", arg(out)];
    args.extend(["--method", "vanilla", "--no-rrd"]);
    args.extend(extra);
    let o = crate::common::semseq(&args);
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (o.status.code(), text(&o.stdout), text(&o.stderr), out.exists())
}

/// The stream `path` with access unit `k` cut to its first half, written to `out`.
pub(crate) fn with_truncated_unit(path: &Path, k: usize, out: &Path) {
    use prost::Message as _;
    let mut msgs = crate::common::repack::messages(&std::fs::read(path).unwrap());
    let mut m = foxglove::messages::CompressedVideo::decode(msgs[k].data.as_slice()).unwrap();
    let half = m.data.len() / 2;
    m.data = m.data.slice(..half);
    msgs[k].data = m.encode_to_vec();
    let file = std::io::BufWriter::new(std::fs::File::create(out).unwrap());
    crate::common::repack::write(&msgs, file, mcap::WriteOptions::new(), |m| m.log_time);
}

#[test]
fn bad_streams_at_the_command_line() {
    let Some((dir, _)) = corridor_frames() else { return };
    let Some((query, _)) = stream("video-cli-query", &dir, &[]) else { return };
    let work = temp_dir("video-cli");
    // H.265: refused with exit 2, naming the codec and the channel; nothing written.
    let Some((h265, _)) = stream("video-cli-h265", &dir, &["--codec", "h265"]) else { return };
    let (code, _, err, wrote) = run_on(&h265, &query, &work.join("out-h265"), &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("h265") && err.contains("/camera/video"), "{err}");
    assert!(!wrote);
    // B-frames: refused, even with --skip-bad-frames.
    let Some((bframes, _)) = stream("video-cli-b", &dir, &["--bframes", "2"]) else { return };
    let (code, _, err, wrote) = run_on(&bframes, &query, &work.join("out-b"), &["--skip-bad-frames"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("B-frames"), "{err}");
    assert!(!wrote);
    // Starting between keyframes: the frames before the first are skipped and reported.
    let Some((cut, _)) = stream("video-cli-cut", &dir, &["--first", "5"]) else { return };
    let (code, out, err, _) = run_on(&cut, &query, &work.join("out-cut"), &[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("reference: 81 frames (/camera/video); 25 frames before the first keyframe skipped"), "{out}");
    assert!(err.contains("skipped the first 25 of 106 frames, before the video stream's first keyframe"), "{err}");
    // A corrupt access unit: an error naming the frame; with --skip-bad-frames the frames up to
    // the next keyframe are lost, and reported.
    let Some((full, _)) = stream("video-cli-full", &dir, &[]) else { return };
    let corrupt = work.join("corrupt.mcap");
    with_truncated_unit(&full, 40, &corrupt);
    let (code, _, err, wrote) = run_on(&corrupt, &query, &work.join("out-corrupt"), &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("frame 40 on \"/camera/video\""), "{err}");
    assert!(!wrote);
    let (code, out, err, _) = run_on(&corrupt, &query, &work.join("out-skip"), &["--skip-bad-frames"]);
    assert_eq!(code, Some(0), "{err}");
    // Frames 40..60 are lost (the next keyframe is frame 60).
    assert!(out.contains("reference: 91 frames (/camera/video); 20 bad frames skipped"), "{out}\n{err}");
    assert!(err.contains("lost: the stream decodes again from the keyframe after access unit 40"), "{err}");
    // With --every 2 a bad access unit between two kept frames (41) still costs the kept frames
    // up to the next keyframe (42..=58: 9 of the 56), each naming it.
    let corrupt = work.join("corrupt41.mcap");
    with_truncated_unit(&full, 41, &corrupt);
    let (code, out, err, _) = run_on(&corrupt, &query, &work.join("out-every"), &["--skip-bad-frames", "--every", "2"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("reference: 47 frames (/camera/video); 9 bad frames skipped"), "{out}\n{err}");
    assert!(
        err.contains(
            "frame 21 at log time 5200000000 ns: lost: the stream decodes again from the keyframe after access unit 41"
        ),
        "{err}"
    );
    let (code, _, err, wrote) = run_on(&corrupt, &query, &work.join("out-every-stop"), &["--every", "2"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("frame 21 on \"/camera/video\"") && err.contains("access unit 41"), "{err}");
    assert!(!wrote);
}

/// A stream whose resolution changes at a keyframe (160x120, then 80x60 from frame 30): refused
/// with exit 2, even with --skip-bad-frames.
#[test]
fn a_resolution_change_is_refused() {
    let Some((dir, _)) = corridor_frames() else { return };
    let Some((big, _)) = stream("video-size-big", &dir, &[]) else { return };
    let Some((small, _)) = stream("video-size-small", &dir, &["--size", "80x60"]) else { return };
    let Some((query, _)) = stream("video-size-query", &dir, &[]) else { return };
    resolution_change_is_refused(&big, &small, &query, &temp_dir("video-size"));
}

/// The first 30 frames of `big` (160x120) then the rest of `small` (80x60), spliced into
/// `work/mixed.mcap`: `semseq run` on it (into `work/out`, even with `--skip-bad-frames`)
/// exits 2 naming frame 30 and both sizes, and writes nothing.
pub(crate) fn resolution_change_is_refused(big: &Path, small: &Path, query: &Path, work: &Path) {
    let mut msgs = crate::common::repack::messages(&std::fs::read(big).unwrap());
    let tail = crate::common::repack::messages(&std::fs::read(small).unwrap());
    msgs.truncate(30);
    msgs.extend(tail.into_iter().skip(30));
    let mixed = work.join("mixed.mcap");
    let file = std::io::BufWriter::new(std::fs::File::create(&mixed).unwrap());
    crate::common::repack::write(&msgs, file, mcap::WriteOptions::new(), |m| m.log_time);
    let (code, _, err, wrote) = run_on(&mixed, query, &work.join("out"), &["--skip-bad-frames"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("frame 30 on") && err.contains("resolution changes from 160x120 to 80x60"), "{err}");
    assert!(!wrote);
}

/// The JSON form of the schema (`tools/write_video.py --json`, `data` base64) reads as the
/// protobuf form: the same traversal, frame for frame.
#[test]
fn the_json_form_reads_as_the_protobuf_form() {
    let Some((dir, files)) = corridor_frames() else { return };
    let Some((proto, _)) = stream("video-proto", &dir, &[]) else { return };
    let Some((json, _)) = stream("video-json", &dir, &["--json"]) else { return };
    let read = |p: &Path| {
        let opts = semseq::input::ReadOptions::default();
        let pre = semseq::params::Params::preset(semseq::params::Preset::Paper).preprocess;
        semseq::input::read_traversal(p, &opts, &pre).unwrap()
    };
    let (a, b) = (read(&proto), read(&json));
    assert_eq!(a.log_times.len(), files.len());
    assert_eq!((a.log_times.clone(), a.header_times.clone()), (b.log_times.clone(), b.header_times.clone()));
    assert_eq!(a.header_times[3], Some(1_300_000_000));
    assert_eq!(a.source_size, (160, 120));
    assert!(a.images == b.images && a.normalised == b.normalised);
}

/// Mean |a - b| over two images' bytes.
fn mean_difference(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| x.abs_diff(y) as f64).sum::<f64>() / a.len() as f64
}

/// A stream encoded in full range (luma 0..=255, `video_full_range_flag` in its SPS) is read as
/// such: its luma is the grey as it is, and its colour uses the full-range matrix; the
/// video-range reading would stretch it past its sources.
#[test]
fn a_full_range_stream_is_read_as_full_range() {
    let Some((dir, files)) = corridor_frames() else { return };
    let Some((path, ffmpeg)) = stream("video-full-range", &dir, &["--full-range"]) else { return };
    let units = units(&path);
    let mut d = H264Decoder::new().unwrap();
    let (mut luma, mut rgb) = (Vec::new(), Vec::new());
    let mut colour = H264Decoder::new().unwrap();
    for (_, _, _, data) in &units {
        match d.decode(data).unwrap() {
            Decoded::Frame(f) => luma.push(f),
            other => panic!("{other:?}"),
        }
        if let Picture::Frame(f) = colour.decode_rgb(data).unwrap() {
            rgb.push(f);
        }
    }
    assert!(d.full_range(), "the SPS says full range");
    let all: Vec<u8> = luma.iter().flat_map(|f| f.pixels.iter().copied()).collect();
    assert!(all == ffmpeg, "the luma differs from FFmpeg's decoding of the same stream");
    let (mut as_full, mut as_video, mut colour_full) = (0f64, 0f64, 0f64);
    for ((f, (px, _, _)), file) in luma.into_iter().zip(&rgb).zip(&files) {
        let bytes = std::fs::read(file).unwrap();
        let source = semseq::input::image::decode_compressed(&bytes).unwrap();
        as_video = as_video.max(mean_difference(&grey_of_luma(f.clone()).pixels, &source.pixels));
        as_full = as_full.max(mean_difference(&grey_of(f, true).pixels, &source.pixels));
        let source_rgb = image::load_from_memory(&bytes).unwrap().to_rgb8();
        colour_full = colour_full.max(mean_difference(px, source_rgb.as_raw()));
    }
    println!(
        "full range, worst frame: grey {as_full:.2} of 255 from its source (read as video range: {as_video:.2}), \
         colour {colour_full:.2}"
    );
    assert!(as_full < 4.0, "{as_full}");
    assert!(as_video > as_full + 4.0, "the video-range reading is not worse: {as_video} against {as_full}");
    assert!(colour_full < 6.0, "{colour_full}");
    // The traversal reader reads it so: its 64x32 frames as those of the JPEG frames.
    let pre = semseq::params::Params::preset(semseq::params::Preset::Paper).preprocess;
    let opts = semseq::input::ReadOptions::default();
    let video = semseq::input::read_traversal(path.as_path(), &opts, &pre).unwrap();
    let jpeg_rec = temp_dir("video-full-range-jpeg").join("ref.mcap");
    crate::common::semseq_ok(&["import", arg(&dir), "-o", arg(&jpeg_rec), "--rate", "10"]);
    let jpeg = semseq::input::read_traversal(jpeg_rec.as_path(), &opts, &pre).unwrap();
    let worst =
        video.images.iter().zip(&jpeg.images).map(|(a, b)| mean_difference(&a.pixels, &b.pixels)).fold(0f64, f64::max);
    println!("full range, 64x32 frames: at most {worst:.2} of 255 from the JPEG run's");
    assert!(worst < 3.0, "{worst}");
}
