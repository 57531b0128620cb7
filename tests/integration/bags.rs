//! ROS bags and multi-file inputs written by an independent library (`rosbags`, through
//! `tools/write_bags.py`) from the real Corridor images: a ROS 2 bag directory with sqlite3
//! storage, one with mcap storage split into 2 files, ROS 1 bags with bz2 and lz4 chunks, each
//! with a NavSatFix channel at another rate than the images. Each gives the same matches as the
//! single MCAP recording of the same frames (written by `mcap-ros2-support`,
//! `tools/write_ros2_bag.py`), as do repeated `--reference` flags and a directory of `.mcap`
//! files; time windows select the expected frames; every bad input is a clear error.
//! CI installs the packages; elsewhere the tests are skipped with a notice without them.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The bags, written once for all tests of this module (`None`: skipped).
struct Bags {
    dir: PathBuf,
    truth: PathBuf,
}

fn bags() -> Option<&'static Bags> {
    static BAGS: OnceLock<Option<Bags>> = OnceLock::new();
    BAGS.get_or_init(|| {
        let corridor = common::shared("data/corridor")?;
        common::python_with("rosbags, ruamel.yaml, numpy, mcap_ros2.writer")?;
        let dir = common::temp_dir("bags");
        let tools = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools");
        let py = |args: &[&str]| {
            let o = Command::new("python3").args(args).output().unwrap();
            assert!(o.status.success(), "python3 {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        };
        let s = |p: &Path| p.to_str().unwrap().to_string();
        let (write_bags, write_mcap) = (s(&tools.join("write_bags.py")), s(&tools.join("write_ros2_bag.py")));
        for side in ["ref", "query"] {
            let images = s(&corridor.join(side));
            py(&[&write_mcap, &images, &s(&dir.join(format!("{side}.mcap"))), "--glob", "*.jpg"]);
            for (kind, name) in [
                ("sqlite3", format!("{side}_sqlite3")),
                ("mcap-split", format!("{side}_split")),
                ("ros1-bz2", format!("{side}_bz2.bag")),
                ("ros1-lz4", format!("{side}_lz4.bag")),
            ] {
                py(&[&write_bags, kind, &images, &s(&dir.join(name)), "--glob", "*.jpg"]);
            }
        }
        Some(Bags { dir, truth: corridor.join("ground_truth.csv") })
    })
    .as_ref()
}

fn semseq(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).output().unwrap()
}

/// `semseq run` (vanilla, no .rrd) of `reference` against `query` (each a list of paths, with
/// extra flags) into `out`; its stdout.
fn run(reference: &[&Path], query: &[&Path], extra: &[&str], out: &Path) -> String {
    let mut args: Vec<String> = ["run", "--method", "vanilla", "--no-rrd", "--out"].map(String::from).to_vec();
    args.push(common::arg(out).to_string());
    for (flag, paths) in [("--reference", reference), ("--query", query)] {
        for p in paths {
            args.push(flag.to_string());
            args.push(common::arg(p).to_string());
        }
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = semseq(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "semseq {args:?}:\n{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    stdout
}

/// `semseq diff` of two runs ignoring `ignore` metadata: every match, score and matrix equal,
/// the scores exactly (max score difference 0).
fn assert_same_run(a: &Path, b: &Path, ignore: &[&str]) {
    let mut args = vec!["diff".to_string(), common::arg(a).into(), common::arg(b).into()];
    args.extend(ignore.iter().map(|k| format!("--ignore-metadata={k}")));
    let o = semseq(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{} and {} differ:\n{text}", a.display(), b.display());
    assert!(text.contains("max score difference 0.000e0"), "{text}");
    assert!(text.contains("max abs 0.000e0"), "{text}");
}

#[test]
fn every_bag_kind_gives_the_single_mcap_matches() {
    let Some(b) = bags() else { return };
    let p = |n: &str| b.dir.join(n);
    let truth = ["--ground-truth", common::arg(&b.truth)];
    let single = run(&[&p("ref.mcap")], &[&p("query.mcap")], &truth, &p("out-single"));
    assert!(single.contains("reference: 111 frames"), "{single}");
    for kind in ["sqlite3", "split", "bz2.bag", "lz4.bag"] {
        let (r, q) = (p(&format!("ref_{kind}")), p(&format!("query_{kind}")));
        let out = p(&format!("out-{kind}"));
        let text = run(&[&r], &[&q], &truth, &out);
        // The same accepted matches and evaluation line as the single recording.
        let summary = |t: &str| t.lines().filter(|l| l.starts_with("vanilla:")).map(str::to_string).collect::<Vec<_>>();
        assert_eq!(summary(&text), summary(&single), "{kind}");
        assert_same_run(&p("out-single"), &out, &["reference_file", "query_file"]);
    }
    // A ROS 1 reference against a ROS 2 sqlite3 query.
    run(&[&p("ref_lz4.bag")], &[&p("query_sqlite3")], &truth, &p("out-mixed"));
    assert_same_run(&p("out-single"), &p("out-mixed"), &["reference_file", "query_file"]);
}

#[test]
fn several_mcap_files_read_as_one_traversal() {
    let Some(b) = bags() else { return };
    let p = |n: &str| b.dir.join(n);
    // The two split files of the mcap bag, as MCAP files: repeated flags (in either order) and
    // a directory of .mcap files without metadata.yaml.
    let folder = p("ref_folder");
    std::fs::create_dir_all(&folder).unwrap();
    let parts: Vec<PathBuf> = (0..2).map(|k| p(&format!("ref_split/ref_split_{k}.mcap"))).collect();
    for f in &parts {
        std::fs::copy(f, folder.join(f.file_name().unwrap())).unwrap();
    }
    let q = p("query.mcap");
    run(&[&p("ref.mcap")], &[&q], &[], &p("out-multi-single"));
    run(&[&parts[0], &parts[1]], &[&q], &[], &p("out-multi-flags"));
    run(&[&parts[1], &parts[0]], &[&q], &[], &p("out-multi-reversed"));
    run(&[&folder], &[&q], &[], &p("out-multi-folder"));
    for out in ["out-multi-flags", "out-multi-reversed", "out-multi-folder"] {
        assert_same_run(&p("out-multi-single"), &p(out), &["reference_file", "reference_files"]);
    }
    // The list is recorded only when there are several files.
    let md = semseq::input::outdir::read_run(&p("out-multi-flags")).unwrap().metadata;
    assert_eq!(md.get("reference_files").map(String::as_str), Some(r#"["ref_split_0.mcap","ref_split_1.mcap"]"#));
    let md = semseq::input::outdir::read_run(&p("out-multi-folder")).unwrap().metadata;
    assert!(!md.contains_key("reference_files") && !md.contains_key("reference_range"), "{md:?}");
}

#[test]
fn time_windows_select_the_expected_frames() {
    let Some(b) = bags() else { return };
    let p = |n: &str| b.dir.join(n);
    let first = 1_650_000_000u64; // tools/write_bags.py: frame i at START + i s
    let r = p("ref_sqlite3");
    // Query frames 20..=79: relative seconds, absolute Unix seconds, on a bag and on an MCAP file.
    let windows = [
        ("out-window-rel", p("query_lz4.bag"), "20..80".to_string()),
        ("out-window-abs", p("query_lz4.bag"), format!("{}u..{}u", first + 20, first + 80)),
        ("out-window-mcap", p("query.mcap"), "19.5..79.5".to_string()),
    ];
    for (out, q, range) in &windows {
        let text = run(&[&r], &[q], &["--query-range", range], &p(out));
        assert!(text.contains("query:     60 frames"), "{range}: {text}");
        let output = semseq::input::outdir::read_output(&p(out)).unwrap();
        let matches = &output.matches["vanilla"];
        assert_eq!(matches.len(), 60);
        assert_eq!((matches[0].timestamp.sec, matches[0].timestamp.nsec), (first + 20, 0));
        assert_eq!((matches[59].timestamp.sec, matches[59].timestamp.nsec), (first + 79, 0));
        assert_eq!(output.metadata.as_ref().unwrap().get("query_range"), Some(range));
    }
    assert_same_run(&p("out-window-rel"), &p("out-window-abs"), &["query_range"]);
    assert_same_run(&p("out-window-rel"), &p("out-window-mcap"), &["query_range", "query_file"]);
    // Open ends: from 90 s to the end (frames 90..=110), and the reference up to 50 s.
    let text = run(&[&r], &[&p("query_split")], &["--query-range", "90..", "--reference-range", "..50"], &p("out-w2"));
    assert!(text.contains("query:     21 frames") && text.contains("reference: 50 frames"), "{text}");
}

#[test]
fn info_lists_every_channel_and_the_time_span_of_each_bag_kind() {
    let Some(b) = bags() else { return };
    for (name, container, schema) in [
        ("ref_sqlite3", "ROS 2 bag directory (sqlite3 storage, 1 file)", "sensor_msgs/msg/NavSatFix (ros2msg)"),
        ("ref_split", "ROS 2 bag directory (mcap storage, 2 files)", "sensor_msgs/msg/NavSatFix (ros2msg)"),
        ("ref_bz2.bag", "ROS 1 bag", "sensor_msgs/NavSatFix (ros1msg)"),
        ("ref_lz4.bag", "ROS 1 bag", "sensor_msgs/NavSatFix (ros1msg)"),
    ] {
        let o = semseq(&["info", common::arg(&b.dir.join(name))]);
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{name}: {text}{}", String::from_utf8_lossy(&o.stderr));
        assert!(text.contains(&format!("container:   {container}")), "{name}: {text}");
        // 111 images 1 s apart and 78 fixes at 0.7 Hz, the last 1 ns after its image.
        assert!(
            text.contains(
                "189 on 2 channels, log time 1650000000.000000000 .. 1650000110.000000001 s (duration 110.000 s)"
            ),
            "{name}: {text}"
        );
        assert!(text.contains("111 frames"), "{name}: {text}");
        let gps = text.lines().find(|l| l.contains("/gps/fix")).unwrap_or_default();
        assert!(gps.contains(schema) && gps.contains("78 msgs"), "{name}: {text}");
    }
}

/// `semseq run` that must fail with exit 2, leave no OUT_DIR and say each of `says`.
fn refused(reference: &Path, query: &Path, extra: &[&str], says: &[&str]) {
    let out = reference.with_extension("refused-out");
    let mut args = vec!["run", "--no-rrd", "--method", "vanilla", "--out", common::arg(&out)];
    args.extend(["--reference", common::arg(reference), "--query", common::arg(query)]);
    args.extend(extra);
    let o = semseq(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    for s in says {
        assert!(err.contains(s), "{args:?}: {err:?} does not say {s:?}");
    }
    assert!(!out.exists(), "{args:?} left {}", out.display());
}

#[test]
fn bad_bags_and_windows_are_clear_errors() {
    let Some(b) = bags() else { return };
    let p = |n: &str| b.dir.join(n);
    let q = p("query.mcap");
    let copy_dir = |from: &str, to: &str| {
        let to = p(to);
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(p(from)).unwrap() {
            let e = e.unwrap().path();
            std::fs::copy(&e, to.join(e.file_name().unwrap())).unwrap();
        }
        to
    };
    // A bag directory without metadata.yaml.
    let no_meta = copy_dir("ref_sqlite3", "bad_no_meta");
    std::fs::remove_file(no_meta.join("metadata.yaml")).unwrap();
    refused(&no_meta, &q, &[], &["bad_no_meta", "without metadata.yaml", "holds .db3 files"]);
    // A split file missing.
    let missing = copy_dir("ref_split", "bad_missing");
    std::fs::remove_file(missing.join("ref_split_1.mcap")).unwrap();
    refused(&missing, &q, &[], &["bad_missing/ref_split_1.mcap", "listed in", "metadata.yaml is missing"]);
    // A corrupt sqlite file: its header kept, the pages overwritten.
    let corrupt = copy_dir("ref_sqlite3", "bad_corrupt");
    let db = corrupt.join("ref_sqlite3.db3");
    let mut bytes = std::fs::read(&db).unwrap();
    for (i, x) in bytes.iter_mut().enumerate().skip(16) {
        *x = (i * 7 % 251) as u8;
    }
    std::fs::write(&db, &bytes).unwrap();
    refused(&corrupt, &q, &[], &["ref_sqlite3.db3", "not a readable rosbag2 sqlite3 file"]);
    // A window outside the recording, a malformed one, an end before the start.
    refused(
        &p("ref_lz4.bag"),
        &q,
        &["--reference-range", "500.."],
        &["--reference-range", "selects no message", "110.000 s"],
    );
    refused(&p("ref_lz4.bag"), &q, &["--query-range", "5"], &["--query-range", "no `..`"]);
    refused(&p("ref_lz4.bag"), &q, &["--query-range", "-3..5"], &["--query-range", "not a number of seconds"]);
    refused(&p("ref_lz4.bag"), &q, &["--query-range", "9..2"], &["--query-range", "not after the start"]);
    // One file twice for one side.
    let r = p("ref.mcap");
    let out = p("out-twice");
    let o = semseq(
        &["run", "--no-rrd", "--out", common::arg(&out), "--reference", common::arg(&r), "--reference"]
            .into_iter()
            .chain([common::arg(&r), "--query", common::arg(&q)])
            .collect::<Vec<_>>(),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(2) && err.contains("ref.mcap: given twice for one side"), "{err}");
    assert!(!out.exists());
    // --embed copies one MCAP file.
    refused(&p("ref_lz4.bag"), &q, &["--embed"], &["--embed", "--reference", "ref_lz4.bag"]);
}

#[test]
fn a_cut_off_ros1_bag_keeps_its_complete_chunks() {
    let Some(b) = bags() else { return };
    let bag = std::fs::read(b.dir.join("ref_bz2.bag")).unwrap();
    // Cut in the middle: no index, the last chunk incomplete: a warning, the complete chunks read.
    let cut = b.dir.join("cut.bag");
    std::fs::write(&cut, &bag[..bag.len() * 6 / 10]).unwrap();
    let o = semseq(&["info", common::arg(&cut)]);
    let (text, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{text}{err}");
    assert!(err.contains("cut.bag is cut off") && err.contains("messages of"), "{err}");
    let frames: usize = text
        .lines()
        .find(|l| l.contains("frames, sensor_msgs/CompressedImage"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    assert!((20..111).contains(&frames), "{frames} frames recovered: {text}");
    // Cut before the first chunk ends: nothing to recover.
    let early = b.dir.join("early.bag");
    std::fs::write(&early, &bag[..5000]).unwrap();
    let o = semseq(&["info", common::arg(&early)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("early.bag") && err.contains("before its first complete chunk"), "{err}");
}

/// The parts of issue 17 together on every bag kind: ground truth from the bags' own NavSatFix
/// channel (`gps:RADIUS`), Recall@K from the candidates, matched images. The fixes lie on one
/// straight path for both traversals (tools/write_bags.py), about 1.32 m per frame, so a radius
/// of 3.3 m holds q-2..=q+2 as Corridor's CSV does; the first frame of each side comes before the
/// first fix and has no position. Every kind gives the same figures.
#[test]
fn gps_ground_truth_recall_and_matched_images_on_every_bag_kind() {
    let Some(b) = bags() else { return };
    let p = |n: &str| b.dir.join(n);
    let extra = ["--ground-truth", "gps:3.3", "--matched-images"];
    let figures = |t: &str| t.lines().filter(|l| l.starts_with("vanilla:")).map(str::to_string).collect::<Vec<_>>();
    let mut first: Option<Vec<String>> = None;
    for kind in ["sqlite3", "split", "bz2.bag", "lz4.bag"] {
        let (r, q) = (p(&format!("ref_{kind}")), p(&format!("query_{kind}")));
        let out = p(&format!("out-gps-{kind}"));
        let text = run(&[&r], &[&q], &extra, &out);
        assert!(text.contains("recall over 110 queries with ground truth"), "{kind}: {text}");
        assert!(text.contains("R@1 "), "{kind}: {text}");
        let info = semseq(&["info", common::arg(&out.join("query.semseq.mcap"))]);
        let info = String::from_utf8_lossy(&info.stdout);
        assert!(
            info.contains("/semseq/vanilla/matched_image") && info.contains("/semseq/vanilla/candidates"),
            "{info}"
        );
        match &first {
            None => first = Some(figures(&text)),
            Some(f) => assert_eq!(&figures(&text), f, "{kind}"),
        }
    }
    // The CSV's ground truth on the same bag: the same accepted matches; its recall counts the
    // one query without a position too.
    let csv = run(
        &[&p("ref_sqlite3")],
        &[&p("query_sqlite3")],
        &["--ground-truth", common::arg(&b.truth)],
        &p("out-gps-csv"),
    );
    assert!(csv.contains("recall over 111 queries with ground truth"), "{csv}");
    assert_eq!(figures(&csv)[0], first.unwrap()[0]);
}

/// Position ground truth through a time window, in `run` and in `eval`: every frame of the
/// window has a position (the fixes are read from the window widened by the interpolation's
/// longest gap: the window's first frame at 20 s comes just before the first fix inside it), and
/// `eval` with the same bag files applies the run's window and finds the run's figures.
#[test]
fn gps_ground_truth_through_a_time_window_in_run_and_eval() {
    let Some(b) = bags() else { return };
    let p = |n: &str| b.dir.join(n);
    let (r, q, out) = (p("ref_lz4.bag"), p("query_lz4.bag"), p("out-gps-window"));
    let text = run(&[&r], &[&q], &["--ground-truth", "gps:3.3", "--query-range", "20..80"], &out);
    assert!(text.contains("query:     60 frames"), "{text}");
    assert!(text.contains("recall over 60 queries with ground truth"), "{text}");
    let figure = |t: &str, key: &str| {
        let line = t.lines().find(|l| l.starts_with("vanilla:") && l.contains(key)).unwrap_or_else(|| panic!("{t}"));
        line[line.find(key).unwrap() + key.len()..].split_whitespace().next().unwrap().to_string()
    };
    let o = semseq(&[
        "eval",
        common::arg(&out),
        "--ground-truth",
        "gps:3.3",
        "--reference",
        common::arg(&r),
        "--query",
        common::arg(&q),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    let m = &json["methods"][0];
    assert_eq!(format!("{:.3}", m["max_f1"].as_f64().unwrap()), figure(&text, "max F1 "));
    assert_eq!(format!("{:.3}", m["recall_at_k"]["1"].as_f64().unwrap()), figure(&text, "R@1 "));
    // Without the run's files eval cannot place the frames: a clear error, not a wrong figure.
    let o = semseq(&["eval", common::arg(&out), "--ground-truth", "gps:3.3"]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
}
