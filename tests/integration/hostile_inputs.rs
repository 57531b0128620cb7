//! Hostile input through the binary: inputs built to crash semseq or blow up its memory (huge
//! ground-truth indices, a damaged zstd chunk, decompression bombs, FIFOs and directories as
//! files) fail fast with exit 2 and a message naming the file, line or flag, in bounded memory
//! (the binary reports its peak resident set with `SEMSEQ_REPORT_PEAK_RSS=1`).

use crate::common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use semseq::output::recording::{ImageEncoding, TraversalWriter};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

fn semseq(args: &[&str]) -> Output {
    semseq_with(args, &[])
}

fn semseq_with(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_semseq"));
    c.args(args).env_remove("RUST_LOG").env("SEMSEQ_REPORT_PEAK_RSS", "1");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("run semseq")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The peak resident set the binary reported, in MB.
fn peak_mb(o: &Output) -> f64 {
    let all = text(o);
    let line =
        all.lines().find(|l| l.starts_with("semseq: peak RSS ")).unwrap_or_else(|| panic!("no peak RSS in {all}"));
    let kb: f64 = line.trim_start_matches("semseq: peak RSS ").trim_end_matches(" kB").parse().unwrap();
    kb / 1024.0
}

/// Exit 2, one error line holding every needle, no panic.
fn assert_exit_2(what: &str, o: &Output, needles: &[&str]) {
    let all = text(o);
    assert_eq!(o.status.code(), Some(2), "{what}: expected exit 2:\n{all}");
    assert!(!all.contains("panicked"), "{what}: {all}");
    assert_eq!(all.matches("semseq: error: ").count(), 1, "{what}: one error line expected:\n{all}");
    for n in needles {
        assert!(all.contains(n), "{what}: {n:?} not in:\n{all}");
    }
    println!("{what:<50} exit 2: {}", all.lines().find(|l| l.starts_with("semseq: error")).unwrap_or(""));
}

fn frames_of(path: &Path) -> usize {
    semseq::command::info::describe(path).unwrap().images[0].frames as usize
}

/// `semseq run` of the fixtures with `extra`, into `out`.
fn run_fixtures(out: &Path, extra: &[&str]) -> Output {
    let fx = fixtures();
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let mut args = vec!["run", "--reference", s(&r), "--query", s(&q), "--out", s(out), "--no-rrd"];
    args.extend_from_slice(extra);
    semseq(&args)
}

#[test]
fn ground_truth_indices_are_checked_against_the_frame_counts_before_allocating() {
    let dir = common::temp_dir("hostile-gt");
    let fx = fixtures();
    let (n_ref, n_query) = (frames_of(&fx.join("reference.mcap")), frames_of(&fx.join("query.mcap")));
    let out = dir.join("out");
    // Each was a panic (index out of bounds), an abort (a 103 GB allocation), 2.4 GB of memory
    // from a 16-byte file, or silently accepted.
    let case = |name: &str, row: String, needle: String| (name.to_string(), row, needle);
    let cases = [
        case(
            "query index 2^64-1",
            "18446744073709551615,0".into(),
            "query index 18446744073709551615 is beyond".into(),
        ),
        case("query index 2^32", "4294967296,0".into(), "query index 4294967296 is beyond".into()),
        case("query index 1e8", "100000000,0".into(), "query index 100000000 is beyond".into()),
        case("query index = query frames", format!("{n_query},0"), format!("query index {n_query} is beyond")),
        case(
            "reference index 2^64-1",
            "0,18446744073709551615".into(),
            "reference index 18446744073709551615 is beyond".into(),
        ),
        case(
            "reference index = reference frames",
            format!("0,1 {n_ref}"),
            format!("reference index {n_ref} is beyond"),
        ),
    ];
    for (name, row, needle) in &cases {
        let gt = dir.join("gt.csv");
        std::fs::write(&gt, format!("query_index,reference_index\n0,2\n{row}\n")).unwrap();
        let clock = Instant::now();
        let o = run_fixtures(&out, &["--ground-truth", s(&gt)]);
        let frames = format!("the query has {n_query} frames (indices 0..={})", n_query - 1);
        let reference = format!("the reference has {n_ref} frames (indices 0..={})", n_ref - 1);
        let side = if name.starts_with("query") { &frames } else { &reference };
        assert_exit_2(name, &o, &[&format!("ground truth {}: line 3: ", gt.display()), needle, side]);
        assert!(clock.elapsed() < Duration::from_secs(60), "{name}: took {:?}", clock.elapsed());
        assert!(peak_mb(&o) < 400.0, "{name}: peak RSS {} MB", peak_mb(&o));
        assert!(!out.exists(), "{name}: output left behind");
    }

    // The same checks for the semseq.GroundTruth channel of an MCAP file.
    let gt_mcap = dir.join("gt.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&gt_mcap).unwrap())).unwrap();
        let schema = w.add_schema("semseq.GroundTruth", "jsonschema", b"{}").unwrap();
        let ch = w.add_channel(schema, "/ground_truth", "json", &BTreeMap::new()).unwrap();
        for (seq, body) in
            [r#"{"query_index": 0, "reference_index": 2}"#, r#"{"query_index": 4294967296, "reference_index": [1, 2]}"#]
                .iter()
                .enumerate()
        {
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: seq as u32,
                log_time: seq as u64,
                publish_time: 0,
            };
            w.write_to_known_channel(&h, body.as_bytes()).unwrap();
        }
        w.finish().unwrap();
    }
    let o = run_fixtures(&out, &["--ground-truth", s(&gt_mcap)]);
    assert_exit_2(
        "GT channel query index 2^32",
        &o,
        &["gt.mcap: semseq.GroundTruth message 1: query index 4294967296 is beyond"],
    );
    assert!(peak_mb(&o) < 400.0, "GT channel: peak RSS {} MB", peak_mb(&o));
    assert!(!out.exists());

    // semseq eval: the frame counts come from the run's metadata.
    let o = run_fixtures(&out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    for (name, row, needle) in &cases {
        let gt = dir.join("gt.csv");
        std::fs::write(&gt, format!("0,2\n{row}\n")).unwrap();
        let o = semseq(&["eval", s(&out), "--ground-truth", s(&gt), "--report", s(&dir.join("report"))]);
        assert_exit_2(&format!("eval: {name}"), &o, &[&format!("ground truth {}: line 2: ", gt.display()), needle]);
        assert!(peak_mb(&o) < 400.0, "eval {name}: peak RSS {} MB", peak_mb(&o));
        assert!(!dir.join("report").exists(), "eval {name}: report written");
    }
    let o = semseq(&[
        "eval",
        s(&out),
        "--ground-truth",
        s(&fx.join("ground_truth.csv")),
        "--report",
        s(&dir.join("report")),
    ]);
    assert_eq!(o.status.code(), Some(0), "the fixture's ground truth: {}", text(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A small traversal with zstd chunks and a summary (semseq's own writer): raw frames and attributes.
fn zstd_recording(path: &Path, frames: usize) {
    let labels = vec!["a".to_string(), "b".to_string()];
    let mut w = TraversalWriter::create(path, "/cam", ImageEncoding::RawProtobuf, Some(&labels)).unwrap();
    for i in 0..frames {
        let px: Vec<u8> = (0..32 * 16).map(|p| ((p * 31 + i * 97) % 251) as u8).collect();
        let t = 1_000_000_000 + i as u64 * 100_000_000;
        w.raw_mono8(t, 32, 16, &px).unwrap();
        w.attributes(t, &[0.3, 0.1 + 0.01 * i as f64]).unwrap();
    }
    w.finish().unwrap();
}

/// (offset of the compressed records, their length, offset of uncompressed_size) of every zstd chunk.
fn zstd_chunks(bytes: &[u8]) -> Vec<(usize, usize, usize)> {
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let (op, len) = (bytes[at], u64_at(at + 1));
        let body = at + 9;
        if op == 0x06 {
            let name_len = u32::from_le_bytes(bytes[body + 28..body + 32].try_into().unwrap()) as usize;
            if &bytes[body + 32..body + 32 + name_len] == b"zstd" {
                let size = u64_at(body + 32 + name_len);
                out.push((body + 40 + name_len, size, body + 16));
            }
        }
        if op == 0x02 {
            break;
        }
        at = body + len;
    }
    out
}

#[test]
fn a_damaged_zstd_chunk_is_an_error_for_info_diff_and_eval_never_an_abort() {
    let dir = common::temp_dir("hostile-zstd");
    // info: a recording of semseq's writer; diff and eval: a run's query sidecar with zstd chunks.
    let rec = dir.join("rec.mcap");
    zstd_recording(&rec, 12);
    let run = dir.join("run");
    let o = run_fixtures(&run, &["--compression", "zstd"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let sidecar = run.join(semseq::format::QUERY_SIDECAR);

    // Every byte of the first chunk's compressed data flipped in turn: what the unguarded
    // readers did with the garbage lengths that come out of it (`semseq info` aborted on a
    // 531795373157593386-byte allocation) is an error now, or the damage goes unnoticed by a
    // reader that does not need the bytes; never an abort (which would end this test).
    let mut limited = 0;
    for (name, original) in [("info", &rec), ("diff", &sidecar), ("eval", &sidecar)] {
        let bytes = std::fs::read(original).unwrap();
        let chunks = zstd_chunks(&bytes);
        assert!(!chunks.is_empty(), "{name}: no zstd chunk");
        let (start, len, _) = chunks[0];
        let copy = dir.join(format!("flipped-{name}"));
        std::fs::create_dir_all(&copy).unwrap();
        let file = copy.join(semseq::format::QUERY_SIDECAR);
        let mut errors = 0;
        for i in (start..start + len).step_by(if len > 600 { len / 600 } else { 1 }) {
            let mut b = bytes.clone();
            b[i] ^= 0xff;
            std::fs::write(&file, &b).unwrap();
            let r = match name {
                "info" => semseq::command::info::describe(&file).map(|_| ()),
                "diff" => semseq::input::outdir::read_output(&file).map(|_| ()),
                _ => semseq::input::outdir::read_run(&copy).map(|_| ()),
            };
            if let Err(e) = r {
                errors += 1;
                let m = e.to_string();
                if m.contains("length exceeds limit") {
                    limited += 1;
                }
                assert!(!m.contains("Record parse failed"), "{name}: byte {i}: {m}");
            }
        }
        assert!(errors > 0, "{name}: no flip was noticed");
        println!("{name}: {errors} of the flips in {len} compressed bytes are errors");
    }
    assert!(limited > 0, "no flip produced a garbage record length: the test misses the case it is for");

    // Through the binary: a declared uncompressed size of 2^62 and a flipped compressed byte.
    let bytes = std::fs::read(&sidecar).unwrap();
    let (start, _, size_at) = zstd_chunks(&bytes)[0];
    let bad = dir.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    let bad_file = bad.join(semseq::format::QUERY_SIDECAR);
    let mut huge = bytes.clone();
    huge[size_at..size_at + 8].copy_from_slice(&(1u64 << 62).to_le_bytes());
    let mut flipped = bytes.clone();
    for b in &mut flipped[start + 20..start + 60] {
        *b ^= 0x5a;
    }
    for (what, b) in [("huge uncompressed_size", &huge), ("flipped bytes", &flipped)] {
        std::fs::write(&bad_file, b).unwrap();
        let needle = bad_file.display().to_string();
        let o = semseq(&["info", s(&bad_file)]);
        if what.starts_with("huge") {
            assert_exit_2(&format!("info: {what}"), &o, &[&needle, "declares 4611686018427387904 uncompressed bytes"]);
        } else {
            // info reports damage past the summary as an error or a warning, never an abort.
            assert!(matches!(o.status.code(), Some(0 | 2)), "info: {what}: {}", text(&o));
        }
        assert!(peak_mb(&o) < 300.0, "info {what}: peak RSS {} MB", peak_mb(&o));
        let o = semseq(&["diff", s(&sidecar), s(&bad_file)]);
        assert_exit_2(&format!("diff: {what}"), &o, &[&needle]);
        let o = semseq(&["eval", s(&bad), "--ground-truth", "identity", "--report", s(&dir.join("report"))]);
        assert_exit_2(&format!("eval: {what}"), &o, &[&needle]);
        assert!(peak_mb(&o) < 300.0, "eval {what}: peak RSS {} MB", peak_mb(&o));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fifos_and_directories_are_refused_up_front() {
    let dir = common::temp_dir("hostile-fifo");
    let fifo = dir.join("pipe.mcap");
    let made = Command::new("mkfifo").arg(&fifo).status();
    let folder = dir.join("folder.mcap");
    std::fs::create_dir_all(&folder).unwrap();
    let rec = dir.join("rec.mcap");
    zstd_recording(&rec, 12);
    let mut cases: Vec<(String, Vec<String>, String)> = Vec::new();
    let args = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let out = dir.join("out");
    for (kind, path) in [("a directory", &folder), ("a FIFO", &fifo)] {
        if kind == "a FIFO" && !made.as_ref().is_ok_and(|s| s.success()) {
            assert!(std::env::var_os("CI").is_none(), "mkfifo failed: {made:?}");
            println!("SKIP the FIFO cases: mkfifo failed ({made:?})");
            continue;
        }
        let p = s(path);
        let needle = format!("{p} is {kind}, not a file");
        // A directory is a recording too (a ROS 2 bag, a folder of .mcap files): an empty one
        // is neither.
        let recording = if kind == "a directory" {
            format!("{p}: a directory without metadata.yaml holds no .mcap file")
        } else {
            needle.clone()
        };
        cases.push((format!("info {kind}"), args(&["info", p]), recording.clone()));
        cases.push((
            format!("run --query {kind}"),
            args(&["run", "--reference", s(&rec), "--query", p, "--out", s(&out), "--no-rrd", "--method", "vanilla"]),
            recording,
        ));
        cases.push((
            format!("run --ground-truth {kind}"),
            args(&[
                "run",
                "--reference",
                s(&rec),
                "--query",
                s(&rec),
                "--out",
                s(&out),
                "--no-rrd",
                "--method",
                "vanilla",
                "--ground-truth",
                p,
            ]),
            needle.clone(),
        ));
        if kind == "a FIFO" {
            // (A directory is an OUT_DIR to diff.)
            cases.push((format!("diff {kind}"), args(&["diff", p, s(&rec)]), needle.clone()));
        }
    }
    for (name, a, needle) in cases {
        // Bounded: a FIFO used to block forever on open.
        let mut child = Command::new(env!("CARGO_BIN_EXE_semseq"))
            .args(&a)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let clock = Instant::now();
        while child.try_wait().unwrap().is_none() {
            if clock.elapsed() > Duration::from_secs(30) {
                let _ = child.kill();
                panic!("{name}: still running after 30 s");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let o = child.wait_with_output().unwrap();
        assert_exit_2(&name, &o, &[&needle]);
        assert!(!out.exists(), "{name}: output left behind");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_malformed_record_is_worded_with_its_cause_and_field() {
    // The topic length of the summary's Channel record runs past the record: the message was
    // "Record parse failed: " and binrw's multi-line backtrace.
    let dir = common::temp_dir("hostile-record");
    let mut bytes = std::fs::read(fixtures().join("query.mcap")).unwrap();
    let summary_channel = {
        let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
        let mut at = 8;
        let mut found = None;
        while at + 9 <= bytes.len() && bytes[at] != 0x02 {
            if bytes[at] == 0x04 {
                found = Some(at);
            }
            at += 9 + u64_at(at + 1);
        }
        found.expect("a top-level Channel record")
    };
    bytes[summary_channel + 13..summary_channel + 17].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    for args in
        [vec!["info", s(&bad)], vec!["run", "--reference", s(&bad), "--query", s(&bad), "--out", s(&dir.join("out"))]]
    {
        let o = semseq(&args);
        assert_exit_2(
            args[0],
            &o,
            &[s(&bad), "invalid MCAP: a record's fields are malformed: a field runs past the end of its record (field 'topic' in Channel)"],
        );
        let all = text(&o);
        assert!(!all.contains("Record parse failed"), "{all}");
        assert_eq!(all.lines().filter(|l| !l.starts_with("semseq: peak RSS")).count(), 1, "one line: {all}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A PNG that declares `w` x `h` grey pixels but holds (zlib-compressed) only its first row:
/// a few hundred bytes whose full decode would allocate w x h bytes.
fn png_bomb(w: u32, h: u32) -> Vec<u8> {
    use std::io::Write;
    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut crc = flate2::Crc::new();
        crc.update(kind);
        crc.update(data);
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        out.extend_from_slice(&crc.sum().to_be_bytes());
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // 8-bit grey, deflate, no interlace
    chunk(&mut out, b"IHDR", &ihdr);
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
    z.write_all(&vec![0u8; w as usize + 1]).unwrap();
    chunk(&mut out, b"IDAT", &z.finish().unwrap());
    chunk(&mut out, b"IEND", &[]);
    out
}

/// A real PNG of `w` x `h` (a smooth gradient, so that it compresses well).
fn png(w: u32, h: u32, k: u32) -> Vec<u8> {
    let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([((x / 7 + y / 5 + k * 9) % 256) as u8]));
    let mut out = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageLuma8(img).write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn png_recording(path: &Path, frames: &[Vec<u8>]) {
    let mut w = TraversalWriter::create(path, "/cam", ImageEncoding::CompressedProtobuf, None).unwrap();
    for (i, f) in frames.iter().enumerate() {
        w.compressed_image(1_000_000_000 + i as u64 * 100_000_000, f, "png").unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn decompression_bombs_are_refused_and_large_frames_decode_one_at_a_time() {
    let dir = common::temp_dir("hostile-bombs");
    let out = dir.join("out");
    let vanilla = ["--method", "vanilla", "--no-rrd", "--ds", "4"];
    let run = |r: &Path, q: &Path, extra: &[&str], threads: &str| {
        let mut a = vec!["run", "--reference", s(r), "--query", s(q), "--out", s(&out)];
        a.extend_from_slice(&vanilla);
        a.extend_from_slice(extra);
        semseq_with(&a, &[("RAYON_NUM_THREADS", threads)])
    };

    // 20 frames declaring 20000 x 20000 in a recording of a few KB: took 7.8 GB and minutes.
    let bomb = dir.join("bomb.mcap");
    png_recording(&bomb, &vec![png_bomb(20000, 20000); 20]);
    assert!(std::fs::metadata(&bomb).unwrap().len() < 100_000);
    let clock = Instant::now();
    let o = run(&bomb, &bomb, &[], "2");
    let budget = "frame declares 20000x20000 = 400000000 pixels, more than --max-frame-pixels 50000000";
    assert_exit_2("PNG bomb 20000x20000", &o, &[s(&bomb), "frame 0", budget]);
    assert!(clock.elapsed() < Duration::from_secs(30), "bomb: took {:?}", clock.elapsed());
    assert!(peak_mb(&o) < 200.0, "bomb: peak RSS {} MB", peak_mb(&o));
    let o = run(&bomb, &bomb, &["--skip-bad-frames"], "2");
    assert_exit_2("PNG bomb, --skip-bad-frames", &o, &["none of the 20 frames can be decoded", budget]);
    let o = semseq(&["info", s(&bomb)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("more than --max-frame-pixels"), "info names the budget: {}", text(&o));
    assert!(peak_mb(&o) < 200.0, "info bomb: peak RSS {} MB", peak_mb(&o));

    // Frames under the budget decode and preprocess one at a time: with one thread the peak is
    // about one full-resolution frame, not all 30 of them (14.7 MB) as when every decoded frame
    // was held until preprocessing. (Small frames, many: the Lanczos resize of the debug build
    // takes about a second per megapixel.)
    let large = dir.join("large.mcap");
    png_recording(&large, &(0..30).map(|k| png(700, 700, k)).collect::<Vec<_>>());
    let small = dir.join("small.mcap");
    png_recording(&small, &(0..30).map(|k| png(64, 32, k)).collect::<Vec<_>>());
    let o = run(&small, &small, &[], "1");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let baseline = peak_mb(&o);
    std::fs::remove_dir_all(&out).unwrap();
    let clock = Instant::now();
    let o = run(&small, &large, &[], "1");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let peak = peak_mb(&o);
    println!(
        "peak RSS: {baseline:.1} MB with 64x32 frames, {peak:.1} MB with 30 query frames of 700x700 (0.5 MB each) in {:?}",
        clock.elapsed()
    );
    assert!(peak < baseline + 7.0, "peak RSS {peak:.1} MB, baseline {baseline:.1} MB: decoded frames are held");
    std::fs::remove_dir_all(&out).unwrap();

    // The budget is the flag's.
    let o = run(&small, &large, &["--max-frame-pixels", "400000"], "2");
    assert_exit_2(
        "--max-frame-pixels 400000",
        &o,
        &[s(&large), "700x700 = 490000 pixels, more than --max-frame-pixels 400000"],
    );
    assert!(!out.exists());
    // Raw frames: the declared size is refused before the pixels are touched.
    let raw = dir.join("raw.mcap");
    zstd_recording(&raw, 12);
    let o = run(&raw, &raw, &["--max-frame-pixels", "100"], "2");
    assert_exit_2(
        "raw frame over the budget",
        &o,
        &["frame declares 32x16 = 512 pixels, more than --max-frame-pixels 100"],
    );

    // semseq attributes decodes colour frames with the same budget.
    let model = fixtures().join("models").join("tiny.onnx");
    let attrs = dir.join("attrs.mcap");
    let o = semseq(&["attributes", s(&bomb), "--model", s(&model), "-o", s(&attrs)]);
    assert_exit_2("attributes: PNG bomb", &o, &[budget]);
    assert!(!attrs.exists());
    // semseq import refuses what run would refuse, from the header.
    let folder = dir.join("folder");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::write(folder.join("0001.png"), png(64, 32, 0)).unwrap();
    std::fs::write(folder.join("0002.png"), png_bomb(20000, 20000)).unwrap();
    let imported = dir.join("imported.mcap");
    let o = semseq(&["import", s(&folder), "-o", s(&imported)]);
    assert_exit_2("import: PNG bomb", &o, &["0002.png", budget]);
    assert!(!imported.exists());
    let _ = std::fs::remove_dir_all(&dir);
}
