//! `semseq import VIDEO.mp4` (issue 20): MP4 files written by FFmpeg's muxer through PyAV
//! (`tools/write_video.py --mp4`), imported, and checked against the same stream as FFmpeg
//! demuxes it (`h264_mp4toannexb`) into an MCAP written by the Python `mcap` library.

use std::path::{Path, PathBuf};

use semseq::input::video::nal_units;

use crate::common::{arg, semseq, semseq_ok, shared, temp_dir};
use crate::video::{stream, units};

/// The Corridor `side` as an MP4 at crf 12 (in `dir`; `tag` names the test) and FFmpeg's demuxing of it as an MCAP;
/// `None` (skipped) without the shared data or PyAV outside CI.
fn mp4_and_stream(dir: &Path, tag: &str, side: &str, extra: &[&str]) -> Option<(PathBuf, PathBuf)> {
    let frames = shared("data/corridor")?.join(side);
    let mp4 = dir.join(format!("{side}.mp4"));
    let mut args = vec!["--mp4", arg(&mp4), "--crf", "12"];
    args.extend(extra);
    let (mcap, _) = stream(&format!("mp4-{tag}-{side}"), &frames, &args)?;
    Some((mp4, mcap))
}

/// The NAL units of an access unit, sorted: where the parameter sets go in a keyframe differs
/// between writers (FFmpeg puts them after the SEI, semseq first), not what is decoded.
fn sorted_nals(unit: &[u8]) -> Vec<Vec<u8>> {
    let mut n: Vec<Vec<u8>> = nal_units(unit).into_iter().map(<[u8]>::to_vec).collect();
    n.sort();
    n
}

/// `semseq run` of `reference` and `query` into `out`, both methods, with `extra` arguments.
fn run(reference: &Path, query: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["run", "--reference", arg(reference), "--query", arg(query), "--out", arg(out)];
    args.extend(["--attributes", "image-statistics", "--no-rrd"]);
    args.extend(extra);
    semseq_ok(&args)
}

/// `DIR/mcap` and `DIR/mp4`, created: the reference and query recordings of each kind, named
/// alike, so that `semseq diff` compares their outputs.
fn side_dirs(dir: &Path) -> (PathBuf, PathBuf) {
    let (mcap_dir, mp4_dir) = (dir.join("mcap"), dir.join("mp4"));
    for d in [&mcap_dir, &mp4_dir] {
        std::fs::create_dir_all(d).unwrap();
    }
    (mcap_dir, mp4_dir)
}

/// The runs on the recordings of `mcap_dir` and of `mp4_dir` (with `extra` arguments, into
/// `DIR/out-mcap{tag}` and `DIR/out-mp4{tag}`) give identical outputs (`semseq diff`: matches,
/// segments, matrices and metadata).
fn runs_are_identical(dir: &Path, mcap_dir: &Path, mp4_dir: &Path, extra: &[&str], tag: &str) {
    let (a, b) = (dir.join(format!("out-mcap{tag}")), dir.join(format!("out-mp4{tag}")));
    for (d, out) in [(mcap_dir, &a), (mp4_dir, &b)] {
        let stdout = run(&d.join("ref.mcap"), &d.join("query.mcap"), out, extra);
        assert!(stdout.contains("queries accepted"), "{stdout}");
    }
    let o = semseq(&["diff", arg(&a), arg(&b)]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "semseq diff {tag}:\n{text}");
}

#[test]
fn an_imported_mp4_gives_the_outputs_of_the_same_stream_in_mcap() {
    let dir = temp_dir("mp4-import");
    let (mcap_dir, mp4_dir) = side_dirs(&dir);
    for side in ["ref", "query"] {
        let Some((mp4, mcap)) = mp4_and_stream(&dir, "same", side, &[]) else { return };
        std::fs::copy(&mcap, mcap_dir.join(format!("{side}.mcap"))).unwrap();
        let imported = mp4_dir.join(format!("{side}.mcap"));
        let report = semseq_ok(&["import", arg(&mp4), "-o", arg(&imported), "--start", "1"]);
        assert!(report.contains("160x120, 111 frames (4 keyframes)"), "{report}");
        assert!(report.contains("log times:   1.000000000 .. 12.000000000 s"), "{report}");
        // The same access units at the same times: inter frames byte for byte, keyframes the
        // same NAL units (FFmpeg's filter and semseq place the parameter sets differently).
        let (ffmpeg, ours) = (units(&mcap), units(&imported));
        assert_eq!(ffmpeg.len(), 111);
        assert_eq!(ours.len(), 111);
        for (k, (a, b)) in ffmpeg.iter().zip(&ours).enumerate() {
            assert_eq!((a.0, a.1, &a.2), (b.0, b.1, &b.2), "frame {k}: times or format");
            if a.3 != b.3 {
                assert!(semseq::input::video::inspect_h264(&a.3).keyframe, "inter frame {k} differs");
                assert_eq!(sorted_nals(&a.3), sorted_nals(&b.3), "keyframe {k}: other NAL units");
            }
        }
    }
    // Identical outputs (`semseq diff`: matches, segments, matrices and metadata; the files are
    // named alike).
    let runs = |extra: &[&str], tag: &str| runs_are_identical(&dir, &mcap_dir, &mp4_dir, extra, tag);
    runs(&[], "");
    // `import --every 2` records 2; the run keeps the frames `run --every 2` keeps.
    for side in ["ref", "query"] {
        let every = mp4_dir.join(format!("{side}.mcap"));
        semseq_ok(&[
            "import",
            arg(&dir.join(format!("{side}.mp4"))),
            "-o",
            arg(&every),
            "--start",
            "1",
            "--every",
            "2",
            "--force",
        ]);
    }
    let info = semseq_ok(&["info", arg(&mp4_dir.join("ref.mcap"))]);
    assert!(info.contains("semseq.every"), "{info}");
    let (a, b) = (dir.join("out-mcap-every"), dir.join("out-mp4-every"));
    let via_run = run(&mcap_dir.join("ref.mcap"), &mcap_dir.join("query.mcap"), &a, &["--every", "2"]);
    let via_import = run(&mp4_dir.join("ref.mcap"), &mp4_dir.join("query.mcap"), &b, &[]);
    assert!(via_import.contains("56 frames"), "{via_import}");
    let o = semseq(&["diff", arg(&a), arg(&b)]);
    let text = String::from_utf8_lossy(&o.stdout);
    // Only the recorded --every differs: the run's own setting (2 against 1).
    let differing: Vec<&str> = text.lines().filter(|l| l.trim_start().starts_with("DIFF")).collect();
    assert!(differing.iter().all(|l| l.contains("metadata") || l.contains("parameters")), "{text}");
    for section in ["vanilla matches", "semantic matches", "segment boundaries", "difference matrix"] {
        assert!(text.contains(&format!("ok   {section}")), "{section}: {text}");
    }
    println!("{via_run}{via_import}");
}

/// The messages of `path` on `topic`: (log time, JSON payload).
fn json_messages(path: &Path, topic: &str) -> Vec<(u64, serde_json::Value)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topic)
        .map(|m| (m.log_time, serde_json::from_slice(&m.data).unwrap()))
        .collect()
}

#[test]
fn import_options_on_a_video() {
    let dir = temp_dir("mp4-options");
    let Some((mp4, _)) = mp4_and_stream(&dir, "options", "ref", &[]) else { return };
    // --times (one per frame), --every 3, attributes and ground truth on the kept frames, a crop.
    let times = dir.join("times.csv");
    std::fs::write(&times, (0..111).map(|k| format!("{}.5\n", 100 + 2 * k)).collect::<String>()).unwrap();
    let attrs = dir.join("attrs.csv");
    std::fs::write(&attrs, (0..111).map(|k| format!("{},0.5,1\n", k as f64 / 200.0)).collect::<String>()).unwrap();
    let gt = dir.join("gt.csv");
    std::fs::write(&gt, (0..37).map(|j| format!("{j},{j}\n")).collect::<String>()).unwrap();
    let out = dir.join("every3.mcap");
    let a = [arg(&mp4), "-o", arg(&out), "--times", arg(&times), "--every", "3", "--attributes", arg(&attrs)];
    let report = semseq_ok(&[&["import"][..], &a, &["--ground-truth", arg(&gt), "--crop", "10,0,149,119"]].concat());
    assert!(report.contains("keeps 37 frames"), "{report}");
    assert!(report.contains("log times:   100.500000000 .. 320.500000000 s"), "{report}");
    assert!(report.contains("ground truth: 37 query frames"), "{report}");
    let video = units(&out);
    assert_eq!(video.len(), 111, "every access unit is stored");
    assert_eq!(video[1].0, 102_500_000_000);
    let attributes = json_messages(&out, "/scene_attributes");
    assert_eq!(attributes.len(), 37);
    for (j, (t, v)) in attributes.iter().enumerate() {
        assert_eq!(*t, video[3 * j].0, "attribute {j} at kept frame {}", 3 * j);
        assert_eq!(v["probabilities"][0].as_f64().unwrap(), (3 * j) as f64 / 200.0);
    }
    let truth = json_messages(&out, "/semseq/ground_truth");
    assert_eq!(truth.len(), 37);
    assert_eq!(truth[5].0, video[15].0);
    let info = semseq_ok(&["info", arg(&out)]);
    assert!(info.contains("semseq.every") && info.contains("semseq.crop"), "{info}");
    // semseq run keeps every third frame, cropped.
    let ran =
        semseq_ok(&["run", "--reference", arg(&out), "--query", arg(&out), "--out", arg(&dir.join("o")), "--no-rrd"]);
    assert!(ran.contains("37 frames"), "{ran}");
}

/// `semseq import` of `input` with `extra`: exit 2, the message holds each of `words`, and
/// nothing is written.
fn refused(input: &Path, extra: &[&str], words: &[&str]) {
    let out = input.with_extension("imported.mcap");
    let mut args = vec!["import", arg(input), "-o", arg(&out)];
    args.extend(extra);
    let o = semseq(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{input:?} {extra:?}: {err}");
    for w in words {
        assert!(err.contains(w), "{input:?}: {w:?} not in {err}");
    }
    assert_eq!(err.lines().count(), 1, "one error line: {err}");
    assert!(!out.exists(), "{out:?} written");
}

#[test]
fn bad_videos_are_refused() {
    let dir = temp_dir("mp4-bad");
    let Some((mp4, _)) = mp4_and_stream(&dir, "bad", "ref", &[]) else { return };
    let Some((h265, _)) = mp4_and_stream(&dir, "bad-h265", "query", &["--codec", "h265"]) else { return };
    refused(&h265, &[], &["H.265", "H.264"]);
    let bdir = dir.join("b");
    std::fs::create_dir_all(&bdir).unwrap();
    let Some((bframes, _)) = mp4_and_stream(&bdir, "bad-b", "ref", &["--bframes", "2"]) else { return };
    refused(&bframes, &[], &["B-frames", "-bf 0"]);
    // Cut off: the index (moov, written last) is lost.
    let bytes = std::fs::read(&mp4).unwrap();
    let cut = dir.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    refused(&cut, &[], &["not a readable MP4 file"]);
    // A damaged sample: the first NAL length of the first one (right after the mdat header)
    // runs past the sample.
    let at = bytes.windows(4).position(|w| w == b"mdat").unwrap() + 4;
    let mut damaged = bytes.clone();
    damaged[at..at + 4].copy_from_slice(&[0x7f, 0xff, 0xff, 0xff]);
    let bad = dir.join("damaged.mp4");
    std::fs::write(&bad, &damaged).unwrap();
    refused(&bad, &[], &["frame 0", "runs past the end of the sample"]);
    // A crafted sample table: one size for all of 2^32 - 1 samples (the parser would list them
    // all, hundreds of GB) is refused before parsing.
    let stsz = bytes.windows(4).position(|w| w == b"stsz").unwrap();
    let mut crafted = bytes.clone();
    crafted[stsz + 8..stsz + 16].copy_from_slice(&[0, 0, 0, 1, 0xff, 0xff, 0xff, 0xff]);
    let huge = dir.join("crafted.mp4");
    std::fs::write(&huge, &crafted).unwrap();
    refused(&huge, &[], &["declares 4294967295 samples"]);
    // Not an MP4; settings of folders.
    let text = dir.join("notes.txt");
    std::fs::write(&text, "not a video\n").unwrap();
    refused(&text, &[], &["neither a folder of images nor an MP4"]);
    refused(&mp4, &["--rate", "10"], &["--rate", "--times"]);
    refused(&mp4, &["--glob", "*.mp4"], &["--glob"]);
    refused(&mp4, &["--crop", "0,0,160,10"], &["--crop", "does not fit"]);
    refused(&mp4, &["--max-frame-pixels", "1000"], &["--max-frame-pixels"]);
}

#[test]
fn a_fragmented_mp4_imports_as_the_plain_one() {
    let dir = temp_dir("mp4-fragmented");
    let (plain_dir, frag_dir) = (dir.join("plain"), dir.join("fragmented"));
    for d in [&plain_dir, &frag_dir] {
        std::fs::create_dir_all(d).unwrap();
    }
    let Some((plain, _)) = mp4_and_stream(&plain_dir, "plain", "ref", &[]) else { return };
    let Some((fragmented, _)) = mp4_and_stream(&frag_dir, "fragmented", "ref", &["--fragmented"]) else { return };
    let bytes = std::fs::read(&fragmented).unwrap();
    assert!(bytes.windows(4).any(|w| w == b"moof"), "tools/write_video.py --fragmented writes moof boxes");
    let (a, b) = (dir.join("plain.mcap"), dir.join("fragmented.mcap"));
    semseq_ok(&["import", arg(&plain), "-o", arg(&a)]);
    let report = semseq_ok(&["import", arg(&fragmented), "-o", arg(&b)]);
    assert!(report.contains("111 frames (4 keyframes)"), "{report}");
    assert_eq!(units(&a), units(&b), "the same access units at the same times");
}

/// An AV1 MP4 (SVT-AV1 through FFmpeg's muxer): imported, its temporal units are FFmpeg's
/// demuxing of the file byte for byte (the samples are already what the schema carries), and
/// the runs on the two give identical outputs.
#[test]
fn an_imported_av1_mp4_is_ffmpegs_demuxing_of_it() {
    let dir = temp_dir("mp4-import-av1");
    let (mcap_dir, mp4_dir) = side_dirs(&dir);
    for side in ["ref", "query"] {
        let Some((mp4, mcap)) = mp4_and_stream(&dir, "av1", side, &["--codec", "av1"]) else { return };
        std::fs::copy(&mcap, mcap_dir.join(format!("{side}.mcap"))).unwrap();
        let imported = mp4_dir.join(format!("{side}.mcap"));
        let report = semseq_ok(&["import", arg(&mp4), "-o", arg(&imported), "--start", "1"]);
        assert!(report.contains("AV1 track 1, 160x120, 111 frames (4 keyframes)"), "{report}");
        let (ffmpeg, ours) = (units(&mcap), units(&imported));
        assert_eq!(ffmpeg.len(), 111);
        assert!(ours.iter().all(|u| u.2 == "av1"));
        assert!(ffmpeg == ours, "the imported temporal units or their times differ from FFmpeg's demuxing");
    }
    runs_are_identical(&dir, &mcap_dir, &mp4_dir, &[], "");
}
