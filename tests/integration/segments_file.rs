//! `--segments FILE`: a given segmentation instead of the HMM, through the binary. CSV and MCAP
//! give the same outputs; the HMM's own segmentation given back gives the HMM run's matches; a
//! file that does not cover the reference frames exactly is refused (exit 2) naming the file,
//! the row and what is wrong.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use semseq::input::outdir::read_output;
use semseq::input::segments::parse_segments;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn semseq(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).current_dir(root()).args(args).output().expect("run semseq")
}

fn run(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        "--reference",
        "fixtures/reference.mcap",
        "--query",
        "fixtures/query.mcap",
        "--ground-truth",
        "fixtures/ground_truth.csv",
        "--no-rrd",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    semseq(&args)
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn csv_and_mcap_segments_reproduce_the_hmm_run() {
    let dir = common::temp_dir("segments-file");
    let hmm = dir.join("hmm");
    let printed = ok(&run(&hmm, &[]));
    assert!(printed.contains("chosen by held-out likelihood"), "{printed}");
    // The HMM's segmentation, as the reference sidecar holds it, back as CSV.
    let sidecar = hmm.join("reference.semseq.mcap");
    let segs = parse_segments(&std::fs::read(&sidecar).unwrap(), 280).unwrap();
    assert_eq!(segs.len(), 7);
    let csv = dir.join("segments.csv");
    let rows: String = segs.iter().map(|s| format!("{},{},{}\n", s.start, s.end, s.label)).collect();
    std::fs::write(&csv, format!("first,last,label\n{rows}")).unwrap();

    let from_mcap = dir.join("from-mcap");
    let from_csv = dir.join("from-csv");
    let printed = ok(&run(&from_mcap, &["--segments", sidecar.to_str().unwrap()]));
    assert!(printed.contains("segments:  7 (given: file reference.semseq.mcap)"), "{printed}");
    let printed = ok(&run(&from_csv, &["--segments", csv.to_str().unwrap()]));
    assert!(printed.contains("segments:  7 (given: file segments.csv)"), "{printed}");

    // CSV and MCAP: the same outputs, except the recorded source.
    let d =
        semseq(&["diff", from_mcap.to_str().unwrap(), from_csv.to_str().unwrap(), "--ignore-metadata", "segmentation"]);
    assert_eq!(d.status.code(), Some(0), "{}", String::from_utf8_lossy(&d.stdout));
    let (a, b, h) = (read_output(&from_mcap).unwrap(), read_output(&from_csv).unwrap(), read_output(&hmm).unwrap());
    let meta = |o: &semseq::input::outdir::Output, k: &str| o.metadata.as_ref().unwrap().get(k).cloned();
    assert_eq!(meta(&a, "segmentation").as_deref(), Some("file reference.semseq.mcap"));
    assert_eq!(meta(&b, "segmentation").as_deref(), Some("file segments.csv"));
    assert_eq!(meta(&h, "segmentation").as_deref(), Some("hmm"));
    assert_eq!(meta(&a, "hmm_state_selection"), None);
    // The HMM's own segmentation given back: the same matches and boundaries as the HMM run.
    assert_eq!(a.matches, h.matches);
    assert_eq!(a.boundaries, h.boundaries);
    assert_eq!(a.matrices, h.matrices);
}

#[test]
fn the_semantic_method_with_segments_needs_no_attributes() {
    let dir = common::temp_dir("segments-no-attributes");
    let csv = dir.join("two.csv");
    std::fs::write(&csv, "0,99\n100,275\n").unwrap();
    // fixtures/query.mcap has no attribute channel; as a reference it needs --segments.
    let out = dir.join("out");
    let o = semseq(&[
        "run",
        "--reference",
        "fixtures/query.mcap",
        "--query",
        "fixtures/query.mcap",
        "--method",
        "semantic",
        "--no-rrd",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    let o = semseq(&[
        "run",
        "--reference",
        "fixtures/query.mcap",
        "--query",
        "fixtures/query.mcap",
        "--method",
        "semantic",
        "--no-rrd",
        "--out",
        out.to_str().unwrap(),
        "--segments",
        csv.to_str().unwrap(),
    ]);
    let printed = ok(&o);
    assert!(printed.contains("segments:  2 (given: file two.csv)"), "{printed}");
}

#[test]
fn segment_files_that_do_not_cover_the_reference_are_refused() {
    let dir = common::temp_dir("segments-bad");
    let cases = [
        ("gap.csv", "first,last\n0,99\n101,279\n", "line 3: gap: frames 100..=100 are in no segment"),
        ("overlap.csv", "0,99\n99,279\n", "line 2: 99..=279 overlaps the previous row 0..=99"),
        (
            "order.csv",
            "0,99\n100,199\n50,279\n",
            "line 3: out of order: 50..=279 starts before the previous row 100..=199",
        ),
        ("range.csv", "0,99\n100,280\n", "line 2: 100..=280 goes past the last reference frame 279 (280 frames)"),
        ("short.csv", "0,99\n100,278\n", "frames 279..=279 are in no segment (the last row ends at 278)"),
    ];
    for (name, text, reason) in cases {
        let file = dir.join(name);
        std::fs::write(&file, text).unwrap();
        let out = dir.join(format!("out-{name}"));
        let o = run(&out, &["--segments", file.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(&format!("--segments {}: {reason}", file.display())), "{name}: {err}");
        assert!(!out.exists(), "{name}: a failed run left {}", out.display());
    }
    // An MCAP without boundaries (a traversal) is refused too.
    let o = run(&dir.join("out-mcap"), &["--segments", "fixtures/query.mcap"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("no /semseq/segment_boundary channel"), "{err}");
}

#[test]
fn sweep_takes_segments_too() {
    let dir = common::temp_dir("segments-sweep");
    let csv = dir.join("route.csv");
    // The seven environment runs of fixtures/segments.csv.
    let rows = "0,49\n50,94\n95,129\n130,159\n160,204\n205,239\n240,279\n";
    std::fs::write(&csv, rows).unwrap();
    let out = dir.join("sweep");
    let o = semseq(&[
        "sweep",
        "--reference",
        "fixtures/reference.mcap",
        "--query",
        "fixtures/query.mcap",
        "--ground-truth",
        "fixtures/ground_truth.csv",
        "--r-values",
        "10",
        "--p-values",
        "4",
        "--out",
        out.to_str().unwrap(),
        "--segments",
        csv.to_str().unwrap(),
    ]);
    let printed = ok(&o);
    assert!(printed.contains("semantic: 7 segments (file route.csv;"), "{printed}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(json["segmentation"], "file route.csv");
    assert_eq!(json["segments"], 7);
    // The same segments as the HMM finds on the fixture: the same max F1 as the HMM run (0.926).
    let semantic = json["points"].as_array().unwrap().iter().find(|p| p["method"] == "semantic").unwrap();
    assert!((semantic["max_f1"].as_f64().unwrap() - 0.926).abs() < 5e-4, "{semantic}");
}
