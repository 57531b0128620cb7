//! Bad input through the binary: each case fails with a clear message and exit code 2 (input)
//! or 1 (writing), never panics, leaves no partial output and does not touch the inputs; or,
//! where docs/inputs.md says so (a cut-off recording, `--skip-bad-frames`, degenerate but valid
//! traversals), succeeds with a warning.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use semseq::output::recording::{ImageEncoding, TraversalWriter};

const W: usize = 32;
const H: usize = 16;
const N: usize = 40;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// Frame `i`: pseudo-random blocks of 4x4 pixels, a different pattern for every frame (every
/// place is distinct).
fn pixels(i: usize, w: usize, h: usize) -> Vec<u8> {
    (0..w * h)
        .map(|p| {
            let (x, y) = (p % w / 4, p / w / 4);
            let mut z = (i as u64) << 32 | (y as u64) << 16 | x as u64;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) % 200 + 20) as u8
        })
        .collect()
}

fn attrs(i: usize) -> Vec<f64> {
    let indoor = (i / 10).is_multiple_of(2);
    (0..6).map(|k| if (k < 3) == indoor { 0.8 - 0.01 * k as f64 } else { 0.1 + 0.01 * k as f64 }).collect()
}

fn t(i: usize) -> u64 {
    1_000_000_000 + i as u64 * 250_000_000
}

fn encode(px: &[u8], w: usize, h: usize, format: image::ImageFormat) -> Vec<u8> {
    let img = image::GrayImage::from_raw(w as u32, h as u32, px.to_vec()).unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageLuma8(img).write_to(&mut out, format).unwrap();
    out.into_inner()
}

/// The attribute vector of frame i, or none.
type AttrFn = Box<dyn Fn(usize) -> Option<Vec<f64>>>;

/// How one traversal is written; `corrupt` garbles the bytes of one frame (compressed only).
struct Spec {
    n: usize,
    encoding: ImageEncoding,
    format: image::ImageFormat,
    attributes: Option<AttrFn>,
    size: Box<dyn Fn(usize) -> (usize, usize)>,
    pixels: Box<dyn Fn(usize, usize, usize) -> Vec<u8>>,
    corrupt: Option<usize>,
}

impl Spec {
    fn raw(n: usize) -> Self {
        Spec {
            n,
            encoding: ImageEncoding::RawProtobuf,
            format: image::ImageFormat::Png,
            attributes: Some(Box::new(|i| Some(attrs(i)))),
            size: Box::new(|_| (W, H)),
            pixels: Box::new(pixels),
            corrupt: None,
        }
    }
    fn compressed(n: usize, format: image::ImageFormat) -> Self {
        Spec { encoding: ImageEncoding::CompressedProtobuf, format, ..Spec::raw(n) }
    }
    fn write(&self, path: &Path) {
        let labels: Vec<String> = (0..6).map(|k| format!("attr{k}")).collect();
        let mut w = TraversalWriter::create(
            path,
            "/camera",
            self.encoding,
            self.attributes.as_ref().map(|_| labels.as_slice()),
        )
        .unwrap();
        for i in 0..self.n {
            let (wd, ht) = (self.size)(i);
            let px = (self.pixels)(i, wd, ht);
            if self.encoding == ImageEncoding::RawProtobuf {
                w.raw_mono8(t(i), wd, ht, &px).unwrap();
            } else {
                let mut bytes = encode(&px, wd, ht, self.format);
                let name = if self.format == image::ImageFormat::Png { "png" } else { "jpeg" };
                if self.corrupt == Some(i) {
                    // Keep the signature, garble the rest: the codec is still recognised.
                    let keep = 12.min(bytes.len());
                    for b in &mut bytes[keep..] {
                        *b = b.wrapping_mul(31).wrapping_add(7);
                    }
                    bytes.truncate(bytes.len() / 2);
                }
                w.compressed_image(t(i), &bytes, name).unwrap();
            }
            if let Some(f) = &self.attributes {
                if let Some(v) = f(i) {
                    w.attributes(t(i), &v).unwrap();
                }
            }
        }
        w.finish().unwrap();
    }
}

fn semseq(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).env_remove("RUST_LOG").output().expect("run semseq")
}

/// `semseq run --reference REFERENCE --query QUERY --out OUT EXTRA...`.
fn run(reference: &Path, query: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["run", "--reference", s(reference), "--query", s(query), "--out", s(out)];
    args.extend_from_slice(extra);
    semseq(&args)
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// Hash of a file or `None`, to prove inputs are untouched.
fn fingerprint(p: &Path) -> Option<(u64, Vec<u8>)> {
    std::fs::read(p).ok().map(|b| (b.len() as u64, b))
}

/// Everything in `dir`, to prove nothing was left behind.
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

struct Case<'a> {
    name: &'a str,
    reference: &'a Path,
    query: &'a Path,
    extra: &'a [&'a str],
}

/// Run `semseq run` on the case into `dir/out`; assert it fails with `code` and every needle on
/// stderr, no panic, nothing new in `dir`, the inputs unchanged.
fn assert_fails(dir: &Path, case: &Case, code: i32, needles: &[&str]) -> String {
    let out = dir.join("out");
    let before = listing(dir);
    let inputs = [fingerprint(case.reference), fingerprint(case.query)];
    let o = run(case.reference, case.query, &out, case.extra);
    let all = text(&o);
    assert_eq!(o.status.code(), Some(code), "{}: expected exit {code}:\n{all}", case.name);
    assert!(!all.contains("panicked"), "{}: {all}", case.name);
    assert!(all.contains("semseq: error: "), "{}: one error line expected: {all}", case.name);
    assert_eq!(all.matches("semseq: error: ").count(), 1, "{}: {all}", case.name);
    for n in needles {
        assert!(all.contains(n), "{}: {n:?} not in:\n{all}", case.name);
    }
    assert_eq!(listing(dir), before, "{}: output left behind", case.name);
    assert!([fingerprint(case.reference), fingerprint(case.query)] == inputs, "{}: inputs changed", case.name);
    println!("{:<40} exit {code}: {}", case.name, all.lines().last().unwrap_or(""));
    all
}

#[test]
fn broken_files_fail_with_exit_2_and_a_message_naming_the_problem() {
    let dir = common::temp_dir("bad-files");
    let good = dir.join("good.mcap");
    Spec::raw(N).write(&good);
    let bytes = std::fs::read(&good).unwrap();
    let put = |name: &str, data: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, data).unwrap();
        p
    };
    let work = common::temp_dir("bad-files-out");

    let text_file = put("notes.mcap", b"hello, this is not a recording\n");
    let empty = put("empty.mcap", b"");
    let mut magic = bytes.clone();
    magic[5] = b'1';
    let wrong_magic = put("wrong-magic.mcap", &magic);
    let png = put("image.mcap", &encode(&pixels(0, W, H), W, H, image::ImageFormat::Png));
    for (p, needles) in [
        (&text_file, vec!["notes.mcap", "not an MCAP file"]),
        (&empty, vec!["empty.mcap", "empty"]),
        (&wrong_magic, vec!["wrong-magic.mcap", "not an MCAP file"]),
        (&png, vec!["image.mcap", "not an MCAP file"]),
    ] {
        let c =
            Case { name: p.file_name().unwrap().to_str().unwrap(), reference: p, query: &good, extra: &["--no-rrd"] };
        assert_fails(&work, &c, 2, &needles);
        let c = Case { reference: &good, query: p, ..c };
        assert_fails(&work, &c, 2, &needles);
    }

    // A chunk whose CRC does not match its records.
    let chunk = first_chunk_offset(&bytes);
    let mut crc = bytes.clone();
    // Chunk record: opcode, length u64, start u64, end u64, uncompressed size u64, crc u32.
    crc[chunk + 1 + 8 + 24] ^= 0x5a;
    let bad_crc = put("bad-crc.mcap", &crc);
    let c = Case { name: "bad chunk CRC", reference: &bad_crc, query: &good, extra: &["--no-rrd"] };
    assert_fails(&work, &c, 2, &["bad-crc.mcap", "invalid MCAP", "CRC"]);

    // Empty recording: header and footer, no channel.
    let empty_rec = dir.join("no-channels.mcap");
    mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&empty_rec).unwrap())).unwrap().finish().unwrap();
    let c = Case { name: "empty recording", reference: &empty_rec, query: &good, extra: &["--no-rrd"] };
    assert_fails(&work, &c, 2, &["no-channels.mcap", "no image channel", "(none)"]);

    // Only an attribute channel.
    let attrs_only = dir.join("attrs-only.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&attrs_only).unwrap())).unwrap();
        let sid = w.add_schema("semseq.SceneAttributes", "jsonschema", b"{}").unwrap();
        let ch = w.add_channel(sid, "/scene_attributes", "json", &Default::default()).unwrap();
        let h = mcap::records::MessageHeader { channel_id: ch, sequence: 1, log_time: 1, publish_time: 1 };
        w.write_to_known_channel(&h, br#"{"probabilities":[0.5]}"#).unwrap();
        w.finish().unwrap();
    }
    let c = Case { name: "no image channel", reference: &attrs_only, query: &good, extra: &["--no-rrd"] };
    assert_fails(&work, &c, 2, &["attrs-only.mcap", "no image channel", "/scene_attributes"]);

    // An image channel without messages.
    let silent = dir.join("silent.mcap");
    TraversalWriter::create(&silent, "/camera", ImageEncoding::RawProtobuf, None).unwrap().finish().unwrap();
    let c = Case { name: "zero messages", reference: &good, query: &silent, extra: &["--no-rrd"] };
    assert_fails(&work, &c, 2, &["silent.mcap", "\"/camera\" has no messages"]);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&work);
}

/// Offset of the first chunk record (opcode 0x06) after the header record.
fn first_chunk_offset(bytes: &[u8]) -> usize {
    let mut at = 8;
    loop {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if op == 0x06 {
            return at;
        }
        at += 9 + len;
    }
}

#[test]
fn a_cut_off_recording_is_recovered_with_a_warning_or_refused_clearly() {
    let dir = common::temp_dir("bad-truncated");
    let work = common::temp_dir("bad-truncated-out");
    let reference = fixtures().join("reference.mcap");
    let query = fixtures().join("query.mcap");
    let bytes = std::fs::read(&query).unwrap();
    let (mut recovered, mut refused) = (0, 0);
    for cut in [9, 40, 300, bytes.len() / 3, bytes.len() * 9 / 10, bytes.len() - 1] {
        let p = dir.join(format!("cut-{cut}.mcap"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let out = work.join(format!("out-{cut}"));
        let o = run(&reference, &p, &out, &["--no-rrd", "--method", "vanilla"]);
        let all = text(&o);
        assert!(!all.contains("panicked"), "cut at {cut}: {all}");
        match o.status.code() {
            Some(0) => {
                recovered += 1;
                assert!(all.contains("cut off") || all.contains("no summary"), "cut at {cut}: no warning: {all}");
                assert!(out.join("query.semseq.mcap").is_file());
            }
            Some(2) => {
                refused += 1;
                assert!(all.contains(&format!("cut-{cut}.mcap")), "cut at {cut}: the file is not named: {all}");
                assert!(all.contains("cut off"), "cut at {cut}: {all}");
                assert!(!out.exists());
            }
            other => panic!("cut at {cut}: exit {other:?}: {all}"),
        }
        println!(
            "cut at {cut:>7} of {}: exit {:?}: {}",
            bytes.len(),
            o.status.code(),
            all.lines().next().unwrap_or("")
        );
    }
    assert!(recovered > 0 && refused > 0, "recovered {recovered}, refused {refused}");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&work);
}

#[test]
fn corrupt_frames_name_the_frame_and_skip_bad_frames_drops_them_consistently() {
    let dir = common::temp_dir("bad-frames");
    let work = common::temp_dir("bad-frames-out");
    let good = dir.join("good.mcap");
    Spec::raw(N).write(&good);
    for (format, name) in [(image::ImageFormat::Jpeg, "jpeg"), (image::ImageFormat::Png, "png")] {
        let bad = dir.join(format!("corrupt-{name}.mcap"));
        Spec { corrupt: Some(7), ..Spec::compressed(N, format) }.write(&bad);
        let c = Case { name: &format!("corrupt {name} frame"), reference: &good, query: &bad, extra: &["--no-rrd"] };
        let time = t(7).to_string();
        assert_fails(&work, &c, 2, &["frame 7", &time, "--skip-bad-frames"]);
    }

    // --skip-bad-frames: frame 7 of the query and frame 12 of the reference are dropped.
    let query = dir.join("corrupt-query.mcap");
    Spec { corrupt: Some(7), ..Spec::compressed(N, image::ImageFormat::Png) }.write(&query);
    let reference = dir.join("corrupt-reference.mcap");
    Spec { corrupt: Some(12), ..Spec::compressed(N, image::ImageFormat::Png) }.write(&reference);
    let truth = dir.join("truth.csv");
    std::fs::write(&truth, (0..N).map(|i| format!("{i},{i}\n")).collect::<String>()).unwrap();
    let out = work.join("skipped");
    let o = run(
        &reference,
        &query,
        &out,
        &["--no-rrd", "--method", "vanilla", "--ds", "6", "--ground-truth", s(&truth), "--skip-bad-frames"],
    );
    let all = text(&o);
    assert!(o.status.success(), "{all}");
    assert!(all.contains("reference: 39 frames (/camera); 1 bad frames skipped"), "{all}");
    assert!(all.contains("query:     39 frames (/camera); 1 bad frames skipped"), "{all}");
    assert!(all.contains("skipped 1 of 40 frames"), "the warning names the count: {all}");
    let record = semseq::input::outdir::read_run(&out).unwrap();
    assert_eq!(record.metadata["query_skipped_frames"], format!("[[7,{}]]", t(7)));
    assert_eq!(record.metadata["reference_skipped_frames"], format!("[[12,{}]]", t(12)));
    let matches = &record.methods[0].1;
    assert_eq!(matches.len(), 39);
    // The log times of the match messages skip the dropped frame.
    let out_ref = semseq::input::outdir::read_output(&out).unwrap();
    let times: Vec<u64> =
        out_ref.matches["vanilla"].iter().map(|m| m.timestamp.sec * 1_000_000_000 + m.timestamp.nsec as u64).collect();
    let expected: Vec<u64> = (0..N).filter(|&i| i != 7).map(t).collect();
    assert_eq!(times, expected);
    // Ground truth indexes the recorded frames and is remapped: the matches stay correct.
    // Kept query k is recorded frame k (k < 7) or k + 1; kept reference j is j (j < 12) or j + 1.
    let correct = matches
        .iter()
        .filter(|m| m.accepted)
        .filter(|m| {
            let q_rec = if m.query_index < 7 { m.query_index } else { m.query_index + 1 };
            let r = m.reference_index.unwrap();
            let r_rec = if r < 12 { r } else { r + 1 };
            q_rec.abs_diff(r_rec) <= 1
        })
        .count();
    let accepted = matches.iter().filter(|m| m.accepted).count();
    assert!(accepted > 20 && correct == accepted, "{correct} of {accepted} accepted are correct");
    assert!(all.contains("precision 1.000"), "remapped ground truth, all accepted correct: {all}");
    // semseq eval reads the skipped frames from the metadata and remaps the same way.
    let o = semseq(&["eval", s(&out), "--ground-truth", s(&truth), "--report", s(&work.join("eval"))]);
    assert!(o.status.success(), "{}", text(&o));
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("eval/eval.json")).unwrap()).unwrap();
    let m = &eval["methods"][0];
    assert_eq!(m["precision"], 1.0, "{m}");
    assert_eq!(m["correct_matches"], m["accepted"], "{m}");

    // Frames of differing sizes.
    let sizes = dir.join("sizes.mcap");
    Spec { size: Box::new(|i| if i == 5 { (W + 2, H) } else { (W, H) }), ..Spec::raw(N) }.write(&sizes);
    let c = Case { name: "frames of differing sizes", reference: &sizes, query: &good, extra: &["--no-rrd"] };
    assert_fails(&work, &c, 2, &["sizes.mcap", "differ in size", "frame 5", "(34, 16)"]);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&work);
}

#[test]
fn bad_attribute_vectors_are_refused_naming_the_message() {
    let dir = common::temp_dir("bad-attrs");
    let work = common::temp_dir("bad-attrs-out");
    let query = dir.join("query.mcap");
    Spec { attributes: None, ..Spec::raw(N) }.write(&query);
    let cases: Vec<(&str, AttrFn, Vec<&str>)> = vec![
        (
            "wrong length",
            Box::new(|i| Some(if i == 9 { vec![0.5; 5] } else { attrs(i) })),
            vec!["attribute message 9", "has 5 probabilities, the first message has 6"],
        ),
        (
            "NaN",
            Box::new(|i| Some(if i == 3 { vec![f64::NAN; 6] } else { attrs(i) })),
            vec!["attribute message 3", "finite"],
        ),
        (
            "negative",
            Box::new(|i| Some(if i == 4 { vec![0.5, -0.2, 0.1, 0.1, 0.1, 0.1] } else { attrs(i) })),
            vec!["attribute message 4", "probability 1 is -0.2, outside [0, 1]"],
        ),
        (
            "above one",
            Box::new(|i| Some(if i == 4 { vec![0.5, 1.5, 0.1, 0.1, 0.1, 0.1] } else { attrs(i) })),
            vec!["attribute message 4", "1.5, outside [0, 1]"],
        ),
        (
            "all zeros",
            Box::new(|i| Some(if i == 6 { vec![0.0; 6] } else { attrs(i) })),
            vec!["attribute message 6", "all 6 probabilities are zero"],
        ),
        (
            "missing for some frames",
            Box::new(|i| (i % 10 != 3).then(|| attrs(i))),
            vec!["4 of 40 frames have no attribute vector", "1750000000"],
        ),
    ];
    for (name, f, needles) in cases {
        let reference = dir.join(format!("{}.mcap", name.replace(' ', "-")));
        Spec { attributes: Some(f), ..Spec::raw(N) }.write(&reference);
        let c = Case { name, reference: &reference, query: &query, extra: &["--no-rrd"] };
        let mut needles = needles;
        let file = reference.file_name().unwrap().to_str().unwrap().to_string();
        needles.push(&file);
        assert_fails(&work, &c, 2, &needles);
        // The vanilla method does not read attributes: the same recording runs.
        let out = work.join("vanilla");
        let o = run(&reference, &query, &out, &["--no-rrd", "--method", "vanilla"]);
        assert!(o.status.success(), "{name}: {}", text(&o));
        std::fs::remove_dir_all(&out).unwrap();
    }
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&work);
}

#[test]
fn degenerate_traversals_run_or_fail_clearly() {
    let dir = common::temp_dir("bad-degenerate");
    let work = common::temp_dir("bad-degenerate-out");
    let good = dir.join("good.mcap");
    Spec::raw(N).write(&good);
    let short = dir.join("short.mcap");
    Spec::raw(5).write(&short);
    let single = dir.join("single.mcap");
    Spec::raw(1).write(&single);
    let flat = dir.join("identical.mcap");
    Spec {
        pixels: Box::new(|_, w, h| vec![128; w * h]),
        attributes: Some(Box::new(|_| Some(vec![0.5; 6]))),
        ..Spec::raw(N)
    }
    .write(&flat);

    // Fewer query frames than ds, a single frame: refused before any work, naming ds.
    for (name, p) in [("fewer frames than ds", &short), ("single frame", &single)] {
        for (reference, query) in [(p, &good), (&good, p)] {
            let c = Case { name, reference, query, extra: &["--no-rrd", "--ds", "10"] };
            assert_fails(&work, &c, 2, &["--ds", p.file_name().unwrap().to_str().unwrap()]);
        }
    }
    // Identical frames throughout: every difference and every window variance is zero; the run
    // completes, nothing is accepted, and the outputs say why.
    let out = work.join("identical");
    let o = run(&flat, &flat, &out, &["--no-rrd"]);
    let all = text(&o);
    assert!(o.status.success(), "{all}");
    assert!(!all.contains("panicked"));
    let record = semseq::input::outdir::read_run(&out).unwrap();
    for (name, matches) in &record.methods {
        assert!(matches.iter().all(|m| !m.accepted), "{name}: a match accepted among identical frames");
    }
    println!("identical frames: {}", all.trim());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&work);
}

#[test]
fn output_directory_problems_leave_nothing_half_written() {
    let dir = common::temp_dir("bad-out");
    let fx = fixtures();
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let base = ["run", "--reference", s(&r), "--query", s(&q), "--no-rrd", "--out"];
    let args = |out: &Path, extra: &[&str]| -> Vec<String> {
        base.iter()
            .map(|s| s.to_string())
            .chain([s(out).to_string()])
            .chain(extra.iter().map(|s| s.to_string()))
            .collect()
    };

    // OUT_DIR exists: refused without --force, untouched.
    let out = dir.join("existing");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "old").unwrap();
    let a = args(&out, &[]);
    let o = semseq(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("already exists (give --force to replace it)"));
    assert_eq!(std::fs::read_to_string(out.join("keep.txt")).unwrap(), "old");

    // Cannot be written: a path below a regular file. Fails before reading the inputs.
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let blocked = file.join("out");
    let a = args(&blocked, &[]);
    let o = semseq(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("cannot write") && text(&o).contains("a-file"), "{}", text(&o));
    assert_eq!(listing(&dir), vec!["a-file".to_string(), "existing".to_string()]);

    // A missing parent is created, and removed again when the run fails.
    let nested = dir.join("new-parent/deeper/out");
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, "not mcap").unwrap();
    let o = run(&bad, &q, &nested, &["--no-rrd"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(!dir.join("new-parent").exists(), "created parents left behind");
    std::fs::remove_file(&bad).unwrap();

    // The disk fills up (a file-size limit: writes fail with EFBIG like ENOSPC). Nothing
    // half-written is left, and with --force the old OUT_DIR survives intact. (--force replaces
    // only a directory semseq wrote: its marker lists keep.txt.)
    let marker = r#"{"written_by": "semseq", "semseq_version": "0", "command": "run", "files": ["keep.txt"]}"#;
    std::fs::write(dir.join("existing").join(semseq::format::MARKER), marker).unwrap();
    for force in [false, true] {
        let out = if force { dir.join("existing") } else { dir.join("full") };
        let mut a = args(&out, if force { &["--force"] } else { &[] });
        a.insert(0, env!("CARGO_BIN_EXE_semseq").to_string());
        let script = format!(
            "ulimit -f 64; trap '' XFSZ; exec {}",
            a.iter().map(|x| format!("'{x}'")).collect::<Vec<_>>().join(" ")
        );
        let o = Command::new("sh").args(["-c", &script]).output().unwrap();
        let all = text(&o);
        assert_eq!(o.status.code(), Some(1), "disk full (force {force}): {all}");
        assert!(all.contains("cannot write") && all.contains("File too large"), "{all}");
        assert!(!all.contains("panicked"), "{all}");
        let names = listing(&dir);
        assert!(names.iter().all(|n| !n.contains("partial") && !n.contains(".old")), "{names:?}");
        if force {
            assert_eq!(std::fs::read_to_string(out.join("keep.txt")).unwrap(), "old", "the old OUT_DIR was damaged");
            assert_eq!(listing(&out), vec![semseq::format::MARKER.to_string(), "keep.txt".to_string()]);
        } else {
            assert!(!out.exists());
        }
        println!("disk full, --force {force}: {}", all.trim());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
