//! The `semseq` binary at the process boundary, on the committed fixtures.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

fn semseq(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).output().expect("run semseq")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// (topic -> message count) and the metadata records of an MCAP file, read with the mcap crate.
fn read_mcap(path: &Path) -> (std::collections::BTreeMap<String, usize>, Vec<mcap::records::Metadata>) {
    let bytes = std::fs::read(path).unwrap();
    let mut counts = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_insert(0) += 1;
    }
    let summary = mcap::Summary::read(&bytes).unwrap().expect("summary");
    let meta = summary.metadata_indexes.iter().map(|i| mcap::read::metadata(&bytes, i).unwrap()).collect();
    (counts, meta)
}

#[test]
fn run_on_fixtures_writes_sidecars_and_summary() {
    let dir = common::temp_dir("cli-run");
    let out = dir.join("out");
    let fx = fixtures();
    let (r, q, gt) = (fx.join("reference.mcap"), fx.join("query.mcap"), fx.join("ground_truth.csv"));
    let mut args = vec!["run", "--reference", s(&r), "--query", s(&q), "--out", s(&out), "--ground-truth", s(&gt)];
    if !cfg!(feature = "rerun") {
        args.push("--no-rrd");
    }
    let o = semseq(&args);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "semseq failed: {}\n{}", stdout, String::from_utf8_lossy(&o.stderr));
    for needle in ["reference:", "query:", "segments:", "vanilla:", "semantic:", "max F1"] {
        assert!(stdout.contains(needle), "summary lacks {needle:?}:\n{stdout}");
    }
    if cfg!(feature = "rerun") {
        let rrd = std::fs::metadata(out.join("semseq.rrd")).expect("semseq.rrd written");
        assert!(rrd.len() > 1000);
    }

    let (q, qmeta) = read_mcap(&out.join("query.semseq.mcap"));
    let n_query = q["/semseq/vanilla/match"];
    assert!(n_query > 200);
    for topic in [
        "/semseq/semantic/match",
        "/semseq/difference_row",
        "/semseq/vanilla/enhanced_row",
        "/semseq/semantic/enhanced_row",
    ] {
        assert_eq!(q[topic], n_query, "{topic}");
    }
    for topic in ["/semseq/difference_matrix", "/semseq/vanilla/enhanced_matrix", "/semseq/semantic/enhanced_matrix"] {
        assert_eq!(q[topic], 1, "{topic}");
    }
    let (r, rmeta) = read_mcap(&out.join("reference.semseq.mcap"));
    assert!(r["/semseq/segment"] > 200);
    assert!(r["/semseq/segment_boundary"] >= 2);
    for meta in [&qmeta, &rmeta] {
        let run = meta.iter().find(|m| m.name == "semseq.run").expect("semseq.run metadata");
        assert_eq!(run.metadata["preset"], "paper");
        assert_eq!(run.metadata["reference_file"], "reference.mcap");
        let all: String = run.metadata.values().cloned().collect();
        assert!(!all.contains(s(&fx)), "metadata names an absolute path");
    }
    // The output directory holds only finished files.
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, vec![std::ffi::OsString::from("out")]);

    // An existing OUT_DIR is refused without --force, and replaced with it.
    let again = semseq(&args);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    let mut forced = args.clone();
    forced.push("--force");
    assert!(semseq(&forced).status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

fn assert_fails_cleanly(args: &[&str], out: &Path, needles: &[&str]) {
    let o = semseq(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "expected exit 2, stderr: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "stderr lacks {n:?}: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.exists(), "output left behind after a failure");
    let parent = out.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(parent).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(leftovers.iter().all(|n| !n.to_string_lossy().contains("partial")), "{leftovers:?}");
}

#[test]
fn wrong_topic_missing_file_and_non_mcap_fail_with_a_clear_message() {
    let dir = common::temp_dir("cli-errors");
    let out = dir.join("out");
    let fx = fixtures();
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let base = |rr: &str, qq: &str| -> Vec<String> {
        ["run", "--reference", rr, "--query", qq, "--out", s(&out), "--no-rrd"].iter().map(|x| x.to_string()).collect()
    };
    // A wrong topic: the message lists the image channels that exist.
    let mut a = base(s(&r), s(&q));
    a.extend(["--query-image-topic".to_string(), "/nope".to_string()]);
    let a: Vec<&str> = a.iter().map(|x| x.as_str()).collect();
    assert_fails_cleanly(&a, &out, &["/nope", "/camera/image_raw", "--query-image-topic"]);
    // A missing file.
    let missing = dir.join("missing.mcap");
    let a = base(s(&r), s(&missing));
    let a: Vec<&str> = a.iter().map(|x| x.as_str()).collect();
    assert_fails_cleanly(&a, &out, &["missing.mcap"]);
    // Not an MCAP file.
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "hello, not an mcap").unwrap();
    let a = base(s(&text), s(&q));
    let a: Vec<&str> = a.iter().map(|x| x.as_str()).collect();
    assert_fails_cleanly(&a, &out, &["notes.mcap", "not an MCAP file"]);
    // The semantic method on a recording without attributes.
    let a = base(s(&q), s(&q));
    let a: Vec<&str> = a.iter().map(|x| x.as_str()).collect();
    assert_fails_cleanly(&a, &out, &["semseq.SceneAttributes", "--method vanilla"]);
    // Inputs are untouched.
    assert!(std::fs::read(&r).unwrap().starts_with(semseq::input::MCAP_MAGIC));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_and_usage_errors() {
    let o = semseq(&["run", "--help"]);
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout);
    for flag in
        ["--reference", "--query", "--out", "--method", "--preset", "--states", "--ground-truth", "--embed", "--no-rrd"]
    {
        assert!(help.contains(flag), "help lacks {flag}");
    }
    assert_eq!(semseq(&["run", "--reference", "a.mcap"]).status.code(), Some(2));
    assert_eq!(
        semseq(&["run", "--reference", "a", "--query", "b", "--out", "c", "--vmin", "0"]).status.code(),
        Some(2)
    );
}
