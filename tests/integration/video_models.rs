//! Models and `--matched-images` on `foxglove.CompressedVideo` (issue 20): the colour frames
//! semseq decodes from an H.264 stream against FFmpeg's frames of the same stream (PyAV,
//! `tools/write_video.py --rgb`, stored as lossless PNGs), and what the models and the
//! thumbnails make of each.

use std::path::{Path, PathBuf};

use semseq::input::video::{H264Decoder, Picture};

use crate::common::{arg, semseq_ok, shared, temp_dir};
use crate::video::{stream, units};

/// The stream of the Corridor `side` with `extra` arguments and FFmpeg's frames of it as PNGs
/// (`dir/rgb`), and those PNGs imported with the stream's log times of the frames they are:
/// `(stream, png recording, png folder)`.
pub(crate) fn stream_and_frames(
    dir: &Path,
    tag: &str,
    side: &str,
    extra: &[&str],
) -> Option<(PathBuf, PathBuf, PathBuf)> {
    let frames = shared("data/corridor")?.join(side);
    let rgb = dir.join(format!("{side}-rgb"));
    let (video, _) = stream(&format!("models-{tag}-{side}"), &frames, &[&["--rgb", arg(&rgb)][..], extra].concat())?;
    // FFmpeg's frames start at the first keyframe: the last ones of the stream's log times.
    let log_times: Vec<u64> = units(&video).iter().map(|u| u.0).collect();
    let count = std::fs::read_dir(&rgb).unwrap().count();
    let times = dir.join(format!("{side}-times.csv"));
    let text: String = log_times[log_times.len() - count..]
        .iter()
        .map(|t| format!("{}.{:09}\n", t / 1_000_000_000, t % 1_000_000_000))
        .collect();
    std::fs::write(&times, text).unwrap();
    let png = dir.join(format!("{side}-png.mcap"));
    semseq_ok(&["import", arg(&rgb), "-o", arg(&png), "--times", arg(&times)]);
    Some((video, png, rgb))
}

/// (log time, values) of each message of the vector recording `path`: `semseq attributes`'
/// JSON (`probabilities`) or `semseq descriptors`' protobuf.
pub(crate) fn vectors(path: &Path) -> Vec<(u64, Vec<f64>)> {
    use prost::Message as _;
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .map(|m| {
            let values = if m.channel.message_encoding == "protobuf" {
                let d = semseq::format::DescriptorProto::decode(m.data.as_ref()).unwrap();
                d.values.iter().map(|&x| f64::from(x)).collect()
            } else {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                v["probabilities"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
            };
            (m.log_time, values)
        })
        .collect()
}

/// The largest difference between two lists of vectors at the same log times.
pub(crate) fn max_difference(a: &[(u64, Vec<f64>)], b: &[(u64, Vec<f64>)]) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut max = 0f64;
    for ((ta, va), (tb, vb)) in a.iter().zip(b) {
        assert_eq!(ta, tb, "log times");
        assert_eq!(va.len(), vb.len());
        max = va.iter().zip(vb).map(|(x, y)| (x - y).abs()).fold(max, f64::max);
    }
    max
}

pub(crate) fn model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/models").join(name)
}

#[test]
fn models_on_a_stream_see_what_ffmpeg_decodes() {
    let dir = temp_dir("video-models");
    // A stream that starts 5 frames before a keyframe boundary: its first 25 access units
    // cannot be decoded.
    let Some((video, png, rgb)) = stream_and_frames(&dir, "first", "ref", &["--first", "5"]) else { return };
    // The colour frames themselves: OpenH264's conversion against FFmpeg's (both BT.601 video
    // range; they round and place the chroma differently).
    let mut d = H264Decoder::new().unwrap();
    let mut ours = Vec::new();
    for (_, _, _, data) in units(&video) {
        if let Picture::Frame(f) = d.decode_rgb(&data).unwrap() {
            ours.push(f);
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(&rgb).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert_eq!(ours.len(), 81);
    assert_eq!(files.len(), 81);
    let (mut sum, mut count, mut max) = (0u64, 0u64, 0u8);
    for ((px, w, h), file) in ours.iter().zip(&files) {
        let theirs = image::open(file).unwrap().to_rgb8();
        assert_eq!((theirs.width() as usize, theirs.height() as usize), (*w, *h));
        for (a, b) in px.iter().zip(theirs.as_raw()) {
            let diff = a.abs_diff(*b);
            sum += diff as u64;
            max = max.max(diff);
            count += 1;
        }
    }
    let mean = sum as f64 / count as f64;
    println!("colour frames: mean |semseq - FFmpeg| {mean:.3} of 255, max {max}");
    assert!(mean < 1.5 && max <= 4, "mean difference {mean}, max {max}");
    // semseq attributes: a vector for each frame from the keyframe on, at its log time, as the
    // model gives on FFmpeg's frames.
    let (on_video, on_png) = (dir.join("attrs-video.mcap"), dir.join("attrs-png.mcap"));
    let tiny = model("tiny.onnx");
    let out = semseq_ok(&["attributes", arg(&video), "--model", arg(&tiny), "-o", arg(&on_video)]);
    assert!(out.contains("frames:     81 on /camera/video"), "{out}");
    semseq_ok(&["attributes", arg(&png), "--model", arg(&tiny), "-o", arg(&on_png)]);
    let (a, b) = (vectors(&on_video), vectors(&on_png));
    let diff = max_difference(&a, &b);
    println!("attributes (tiny.onnx): max |video - FFmpeg frames| {diff:.4}");
    assert!(diff < 0.02, "{diff}");
    // --every 2 keeps the even messages: the same vectors at those frames' log times.
    let every = dir.join("attrs-every.mcap");
    semseq_ok(&["attributes", arg(&video), "--model", arg(&tiny), "-o", arg(&every), "--every", "2"]);
    let kept = vectors(&every);
    let all_times: Vec<u64> = units(&video).iter().map(|u| u.0).collect();
    let expected: Vec<&(u64, Vec<f64>)> =
        a.iter().filter(|(t, _)| all_times.iter().position(|x| x == t).unwrap() % 2 == 0).collect();
    assert_eq!(kept.len(), 40);
    assert_eq!(kept.iter().collect::<Vec<_>>(), expected);
    // semseq descriptors likewise.
    let (d_video, d_png) = (dir.join("desc-video.mcap"), dir.join("desc-png.mcap"));
    let desc = model("tiny_descriptor.onnx");
    semseq_ok(&["descriptors", arg(&video), "--model", arg(&desc), "-o", arg(&d_video)]);
    semseq_ok(&["descriptors", arg(&png), "--model", arg(&desc), "-o", arg(&d_png)]);
    let (a, b) = (vectors(&d_video), vectors(&d_png));
    let scale = b.iter().flat_map(|v| &v.1).fold(0f64, |m, x| m.max(x.abs()));
    let diff = max_difference(&a, &b);
    println!("descriptors (tiny_descriptor.onnx): max |video - FFmpeg frames| {diff:.4} (largest value {scale:.3})");
    assert!(diff < 0.05 * scale, "{diff} of {scale}");
    // An .npy has a row per message: the frames before the keyframe would leave gaps, refused
    // (before the model runs).
    let npy = dir.join("desc.npy");
    let o = crate::common::semseq(&["descriptors", arg(&video), "--model", arg(&desc), "-o", arg(&npy)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("does not start with a keyframe") && err.contains("write a .mcap"), "{err}");
    assert!(!npy.exists());
}

/// The `/semseq/query_image` thumbnails of a run, decoded.
pub(crate) fn query_thumbnails(out: &Path) -> Vec<image::RgbImage> {
    let bytes = std::fs::read(out.join("query.semseq.mcap")).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == semseq::format::QUERY_IMAGE_TOPIC)
        .map(|m| {
            use prost::Message as _;
            let c = foxglove::messages::CompressedImage::decode(m.data.as_ref()).unwrap();
            image::load_from_memory(&c.data).unwrap().to_rgb8()
        })
        .collect()
}

#[test]
fn a_run_with_a_model_and_matched_images_on_streams() {
    let dir = temp_dir("video-run-models");
    let Some((ref_video, _, _)) = stream_and_frames(&dir, "run", "ref", &["--crf", "12"]) else { return };
    let Some((query_video, query_png, _)) = stream_and_frames(&dir, "run", "query", &["--crf", "12"]) else { return };
    let tiny = format!("model:{}", model("tiny.onnx").display());
    let run = |reference: &Path, query: &Path, out: &Path, attributes: &str| {
        let mut args = vec!["run", "--reference", arg(reference), "--query", arg(query), "--out", arg(out)];
        args.extend(["--attributes", attributes, "--no-rrd", "--matched-images"]);
        semseq_ok(&args)
    };
    let inline = dir.join("out-inline");
    let stdout = run(&ref_video, &query_video, &inline, &tiny);
    assert!(stdout.contains("reference: 111 frames"), "{stdout}");
    // The model inline gives what its attribute file gives (`semseq attributes` on the stream).
    let attrs = dir.join("ref-attrs.mcap");
    semseq_ok(&["attributes", arg(&ref_video), "--model", arg(&model("tiny.onnx")), "-o", arg(&attrs)]);
    let from_file = dir.join("out-file");
    run(&ref_video, &query_video, &from_file, arg(&attrs));
    let diff = semseq_ok(&["diff", arg(&inline), arg(&from_file), "--ignore-metadata", "attribute_source"]);
    assert!(diff.contains("ok   segment labels") && diff.contains("ok   semantic matches"), "{diff}");
    // The query thumbnails are FFmpeg's frames, made smaller: as the run on its PNGs makes them.
    let png_run = dir.join("out-png");
    run(&ref_video, &query_png, &png_run, &tiny);
    let (ours, theirs) = (query_thumbnails(&inline), query_thumbnails(&png_run));
    assert_eq!(ours.len(), 111);
    assert_eq!(theirs.len(), 111);
    let (mut sum, mut n) = (0u64, 0u64);
    for (a, b) in ours.iter().zip(&theirs) {
        assert_eq!(a.dimensions(), b.dimensions());
        sum += a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| x.abs_diff(*y) as u64).sum::<u64>();
        n += a.as_raw().len() as u64;
    }
    let mean = sum as f64 / n as f64;
    println!("query thumbnails: mean |video - FFmpeg frames| {mean:.3} of 255");
    assert!(mean < 2.5, "{mean}");
}
