//! AV1 streams in `foxglove.CompressedVideo` (issue 20, "other codecs: read them if a maintained
//! crate decodes them without system libraries"): streams encoded by SVT-AV1 through PyAV from
//! the Corridor frames (`tools/write_video.py --codec av1`), decoded by rav1d
//! ([`semseq::input::video::Av1Decoder`]), checked against FFmpeg's decoding of the same stream
//! with VideoLAN's dav1d in C (AV1 decoding is bit-exact: every conforming decoder gives the same
//! frames) and against the source frames.

use std::path::Path;

use semseq::input::video::{grey_of_luma, is_keyframe, Av1Decoder, Codec, Decoded, Picture};
use semseq::types::GreyImage;

use crate::common::{arg, temp_dir};
use crate::video::{corridor_frames, stream, units};

/// Every temporal unit through one decoder: the frames, and how many came before the first
/// key frame.
fn decode_all(units: &[(u64, Option<u64>, String, Vec<u8>)]) -> (Vec<GreyImage>, usize) {
    crate::video::decode_all_of(Codec::Av1, units)
}

#[test]
fn an_svt_av1_stream_decodes_to_dav1ds_own_frames_and_close_to_the_sources() {
    let Some((dir, files)) = corridor_frames() else { return };
    let rgb_dir = temp_dir("video-av1-rgb");
    let Some((path, dav1d)) = stream("video-av1", &dir, &["--codec", "av1", "--rgb", arg(&rgb_dir)]) else { return };
    let units = units(&path);
    assert_eq!(units.len(), files.len());
    assert!(units.iter().all(|u| Codec::parse(&u.2) == Some(Codec::Av1)));
    let keys: Vec<usize> = (0..units.len()).filter(|&k| is_keyframe(Codec::Av1, &units[k].3)).collect();
    assert_eq!(keys, [0, 30, 60, 90], "a key frame every 30 frames");
    // SVT-AV1 reorders frames as hidden frames: some units carry several frames, some only
    // show_existing_frame. Each shows one frame, in presentation order.
    let obus = |k: usize| semseq::input::video::av1::obus(&units[k].3).unwrap().len();
    assert!((0..units.len()).any(|k| obus(k) > 3), "no unit with hidden frames: the test stream lost its point");
    let (frames, before) = decode_all(&units);
    assert_eq!((frames.len(), before), (files.len(), 0));
    assert_eq!((frames[0].width, frames[0].height), (160, 120));
    let ours: Vec<u8> = frames.iter().flat_map(|f| f.pixels.iter().copied()).collect();
    assert_eq!(ours.len(), dav1d.len());
    assert!(ours == dav1d, "the luma differs from dav1d's decoding of the same stream");
    let mut d = Av1Decoder::new().unwrap();
    d.decode(&units[0].3).unwrap();
    assert!(!d.full_range(), "SVT-AV1's default: video range");
    // Lossy, but close to the JPEGs the stream was encoded from.
    let mut worst = 0f64;
    for (f, file) in frames.into_iter().zip(&files) {
        let source = semseq::input::image::decode_compressed(&std::fs::read(file).unwrap()).unwrap();
        worst = worst.max(mean_difference(&grey_of_luma(f).pixels, &source.pixels));
    }
    println!("mean |grey - source grey| per frame: at most {worst:.2} of 255");
    assert!(worst < 4.0, "decoded frames far from their sources: {worst}");
    // In colour: against FFmpeg's RGB of dav1d's frames (swscale, BT.601 video range).
    let mut colour = Av1Decoder::new().unwrap();
    let mut worst = 0f64;
    for (k, (_, _, _, data)) in units.iter().enumerate() {
        let Ok(Picture::Frame((rgb, w, h))) = colour.decode_rgb(data) else { panic!("unit {k}: no frame") };
        let theirs = image::open(rgb_dir.join(format!("frame-{k:05}.png"))).unwrap().to_rgb8();
        assert_eq!((w as u32, h as u32), theirs.dimensions());
        worst = worst.max(mean_difference(&rgb, theirs.as_raw()));
    }
    println!("mean |RGB - FFmpeg's RGB| per frame: at most {worst:.2} of 255");
    assert!(worst < 1.5, "colour far from FFmpeg's conversion: {worst}");
}

/// Mean |a - b| over two images' bytes.
fn mean_difference(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| x.abs_diff(y) as f64).sum::<f64>() / a.len() as f64
}

/// A stream that starts between key frames decodes from the next one; a first key frame without
/// its sequence header is a bad frame, and the header in a message of its own before it gives
/// no picture, then the frame the whole unit gives.
#[test]
fn key_frames_and_sequence_headers() {
    let Some((dir, files)) = corridor_frames() else { return };
    let Some((full, _)) = stream("video-av1-full", &dir, &["--codec", "av1"]) else { return };
    let Some((cut, dav1d)) = stream("video-av1-cut", &dir, &["--codec", "av1", "--first", "5"]) else { return };
    let (all, _) = decode_all(&units(&full));
    let (frames, before) = decode_all(&units(&cut));
    assert_eq!((before, frames.len()), (25, files.len() - 30));
    assert_eq!(frames, all[30..], "decoding from the key frame at 30 gives the full stream's frames");
    let ours: Vec<u8> = frames.iter().flat_map(|f| f.pixels.iter().copied()).collect();
    assert!(ours == dav1d, "the luma differs from dav1d's decoding of the same stream");

    let first = &units(&full)[0].3;
    let obus = semseq::input::video::av1::obus(first).unwrap();
    assert!(obus.iter().any(|o| o.kind == 1), "SVT-AV1 writes a sequence header with the first key frame");
    // The OBUs again, with their size fields (AV1 5.3.1), with or without the sequence header.
    let rebuild = |keep: &dyn Fn(u8) -> bool| -> Vec<u8> {
        let mut out = Vec::new();
        for o in obus.iter().filter(|o| keep(o.kind)) {
            out.push((o.kind << 3) | 0x02);
            let mut n = o.payload.len();
            loop {
                let b = (n & 0x7f) as u8;
                n >>= 7;
                out.push(if n > 0 { b | 0x80 } else { b });
                if n == 0 {
                    break;
                }
            }
            out.extend_from_slice(o.payload);
        }
        out
    };
    let (stripped, header) = (rebuild(&|k| k != 1), rebuild(&|k| k == 1));
    let err = Av1Decoder::new().unwrap().decode(&stripped).unwrap_err();
    assert!(matches!(&err, semseq::input::video::DecodeError::Bad(r) if r.contains("sequence header")), "{err}");
    let mut d = Av1Decoder::new().unwrap();
    assert_eq!(d.decode(&header).unwrap(), Decoded::NoPicture);
    assert_eq!(d.decode(&stripped).unwrap(), Decoded::Frame(all[0].clone()));
    // Bytes that are not OBUs: a bad frame, not a panic.
    assert!(matches!(Av1Decoder::new().unwrap().decode(&[0xff, 0x00]), Err(semseq::input::video::DecodeError::Bad(_))));
}

/// `semseq run` on AV1 streams against the run on their JPEG frames, with `--matched-images`
/// (thumbnails decoded from the stream), and `semseq info` on one.
#[test]
fn a_run_on_av1_streams_matches_the_run_on_their_frames() {
    crate::video::runs_on_streams_match_the_runs_on_their_frames("av1", &["--codec", "av1", "--crf", "14"]);
}

#[test]
fn info_and_thumbnails_on_an_av1_stream() {
    let dir = temp_dir("video-av1-thumbs");
    let args = ["--codec", "av1"];
    let stream_and_frames = crate::video_models::stream_and_frames;
    let Some((ref_video, _, _)) = stream_and_frames(&dir, "av1", "ref", &args) else { return };
    let Some((query_video, query_png, _)) = stream_and_frames(&dir, "av1", "query", &args) else { return };
    let info = crate::common::semseq_ok(&["info", arg(&ref_video)]);
    assert!(info.contains("111 frames (4 keyframes)") && info.contains("av1") && info.contains("160x120"), "{info}");
    // The query thumbnails are dav1d's frames (FFmpeg's RGB of them), made smaller: as the run
    // on their PNGs makes them.
    let run = |query: &Path, out: &Path| {
        let mut args = vec!["run", "--reference", arg(&ref_video), "--query", arg(query), "--out", arg(out)];
        args.extend(["--attributes", "image-statistics", "--no-rrd", "--matched-images"]);
        crate::common::semseq_ok(&args)
    };
    let (video_run, png_run) = (dir.join("out-video"), dir.join("out-png"));
    let stdout = run(&query_video, &video_run);
    assert!(stdout.contains("reference: 111 frames") && stdout.contains("query:     111 frames"), "{stdout}");
    run(&query_png, &png_run);
    let thumbnails = crate::video_models::query_thumbnails;
    let (ours, theirs) = (thumbnails(&video_run), thumbnails(&png_run));
    assert_eq!((ours.len(), theirs.len()), (111, 111));
    let mean = ours.iter().zip(&theirs).map(|(a, b)| mean_difference(a.as_raw(), b.as_raw())).sum::<f64>() / 111.0;
    println!("query thumbnails: mean |video - FFmpeg frames| {mean:.3} of 255");
    assert!(mean < 2.5, "{mean}");
}

/// Bad AV1 input at the command line: a corrupt temporal unit (an error naming the frame; with
/// `--skip-bad-frames` the frames up to the next key frame lost and reported), a 10-bit stream
/// (refused: semseq decodes 8-bit AV1), a resolution change. Exit 2 and nothing written.
#[test]
fn bad_av1_streams_at_the_command_line() {
    use crate::video::{run_on, with_truncated_unit};
    let Some((dir, _)) = corridor_frames() else { return };
    let Some((query, _)) = stream("video-av1-cli-query", &dir, &["--codec", "av1"]) else { return };
    let work = temp_dir("video-av1-cli");
    // A unit from 40 on with a coded frame in it (some units only show a frame decoded before,
    // in a few bytes), cut in half.
    let k = (40..60).find(|&k| units(&query)[k].3.len() > 100).unwrap();
    let corrupt = work.join("corrupt.mcap");
    with_truncated_unit(&query, k, &corrupt);
    let (code, _, err, wrote) = run_on(&corrupt, &query, &work.join("out-corrupt"), &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(&format!("frame {k} on \"/camera/video\"")) && err.contains("AV1"), "{err}");
    assert!(!wrote);
    let (code, out, err, _) = run_on(&corrupt, &query, &work.join("out-skip"), &["--skip-bad-frames"]);
    assert_eq!(code, Some(0), "{err}");
    // Frames k..60 are lost (the next key frame is frame 60).
    let lost = 60 - k;
    let line = format!("reference: {} frames (/camera/video); {lost} bad frames skipped", 111 - lost);
    assert!(out.contains(&line), "{out}\n{err}");
    let why = format!("lost: the stream decodes again from the keyframe after access unit {k}");
    assert!(err.contains(&why), "{err}");

    let Some((deep, _)) = stream("video-av1-cli-10bit", &dir, &["--codec", "av1", "--ten-bit"]) else { return };
    let (code, _, err, wrote) = run_on(&deep, &query, &work.join("out-10bit"), &["--skip-bad-frames"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("10-bit AV1") && err.contains("/camera/video"), "{err}");
    assert!(!wrote);

    let Some((small, _)) = stream("video-av1-cli-small", &dir, &["--codec", "av1", "--size", "80x60"]) else { return };
    crate::video::resolution_change_is_refused(&query, &small, &query, &work);
}

/// Damaged temporal units (bytes overwritten at places a fixed generator picks, units cut short)
/// through the decoder, in colour and to luma: errors, never a panic; the decoder resumes at the
/// next key frame after each error, as the traversal reader drives it.
#[test]
fn damaged_units_are_errors_not_panics() {
    let Some((dir, _)) = corridor_frames() else { return };
    let Some((path, _)) = stream("video-av1-damaged", &dir, &["--codec", "av1"]) else { return };
    let units = units(&path);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (mut errors, mut frames) = (0, 0);
    for round in 0..4 {
        let mut d = semseq::input::video::VideoDecoder::new(Codec::Av1).unwrap();
        for (k, (_, _, _, data)) in units.iter().enumerate() {
            let mut unit = data.clone();
            if next() % 4 == 0 && !unit.is_empty() {
                for _ in 0..1 + next() % 8 {
                    let at = (next() % unit.len() as u64) as usize;
                    unit[at] = next() as u8;
                }
            }
            if next() % 16 == 0 {
                unit.truncate((next() % (unit.len() as u64 + 1)) as usize);
            }
            let out = if round % 2 == 0 { d.decode(&unit).map(|_| ()) } else { d.decode_rgb(&unit).map(|_| ()) };
            match out {
                Ok(()) => frames += 1,
                Err(e) => {
                    errors += 1;
                    assert!(!e.to_string().is_empty(), "unit {k}: an error without a reason");
                    d = semseq::input::video::VideoDecoder::new(Codec::Av1).unwrap();
                }
            }
        }
    }
    println!("damaged AV1 units: {errors} errors, {frames} decoded (or before a key frame)");
    assert!(errors > 0, "no damage was detected: the test lost its point");
}
