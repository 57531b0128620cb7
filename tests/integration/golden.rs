//! Golden regression: the committed fixture run (`fixtures/golden/args`) regenerated and compared
//! with `fixtures/golden/` by `semseq diff`, as a team's CI would do. Bless deliberate changes
//! with `tools/bless_goldens.sh`.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn semseq(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).current_dir(root()).args(args).output().expect("run semseq")
}

fn golden_args() -> Vec<String> {
    let text = std::fs::read_to_string(root().join("fixtures/golden/args")).unwrap();
    text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(String::from).collect()
}

fn run_into(out: &Path, extra: &[&str]) {
    let mut args = golden_args();
    args.extend(["--out".to_string(), out.display().to_string()]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = semseq(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn diff(golden: &Path, actual: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let mut args = vec!["diff".to_string(), golden.display().to_string(), actual.display().to_string()];
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = semseq(&args);
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    (o.status.code(), text)
}

#[test]
fn regenerated_fixture_run_equals_the_goldens() {
    let dir = common::temp_dir("golden-regenerate");
    let out = dir.join("out");
    run_into(&out, &[]);
    let golden = root().join("fixtures/golden");
    let (code, text) = diff(&golden, &out, &[]);
    println!("{text}");
    assert_eq!(code, Some(0), "the outputs drifted from fixtures/golden (bless with tools/bless_goldens.sh):\n{text}");
    for section in ["metadata", "vanilla matches", "semantic matches", "segment boundaries", "difference matrix"] {
        assert!(text.contains(section), "no {section} section in:\n{text}");
    }
    // Deterministic outputs: the same version on the same inputs writes the same bytes.
    for f in ["query.semseq.mcap", "reference.semseq.mcap"] {
        assert!(
            std::fs::read(golden.join(f)).unwrap() == std::fs::read(out.join(f)).unwrap(),
            "{f} is not byte-identical to the golden"
        );
    }
    // JSON form, as a CI step would parse it.
    let (code, json) = diff(&golden, &out, &["--json"]);
    assert_eq!(code, Some(0));
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["equal"], true);
    assert_eq!(v["differences"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_changed_parameter_is_reported_with_the_queries_it_changes() {
    let dir = common::temp_dir("golden-changed");
    let out = dir.join("out");
    run_into(&out, &["--window", "14"]);
    let golden = root().join("fixtures/golden");
    let (code, text) = diff(&golden, &out, &[]);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("parameters.enhance.window: 10 -> 14"), "{text}");
    assert!(text.contains("DIFF vanilla matches"), "{text}");
    assert!(text.contains("DIFF vanilla/enhanced matrix"), "{text}");
    // The semantic method does not use R: its matches are unchanged.
    assert!(text.contains("ok   semantic matches"), "{text}");
    // A looser tolerance does not hide exact fields.
    let (code, _) = diff(&golden, &out, &["--score-tolerance", "10", "--matrix-tolerance", "10"]);
    assert_eq!(code, Some(1));
    // Single sidecars compare too.
    let (code, text) = diff(&golden.join("reference.semseq.mcap"), &out.join("reference.semseq.mcap"), &[]);
    assert_eq!(code, Some(1), "the metadata differs: {text}");
    let (code, text) = diff(
        &golden.join("reference.semseq.mcap"),
        &out.join("reference.semseq.mcap"),
        &["--ignore-metadata", "parameters"],
    );
    assert_eq!(code, Some(0), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn diff_errors_exit_2() {
    let dir = common::temp_dir("golden-errors");
    let golden = root().join("fixtures/golden");
    let not_mcap = dir.join("x.mcap");
    std::fs::write(&not_mcap, b"not an mcap").unwrap();
    for (actual, needle) in [
        (dir.join("missing"), "missing"),
        (not_mcap, "not an MCAP file"),
        (dir.clone(), "neither reference.semseq.mcap nor query.semseq.mcap"),
        (root().join("fixtures/query.mcap"), "no semseq.run metadata"),
    ] {
        let (code, text) = diff(&golden, &actual, &[]);
        assert_eq!(code, Some(2), "{text}");
        assert!(text.contains(needle), "{needle:?} not in {text}");
        assert!(!text.contains("panicked"), "{text}");
    }
    let (code, text) = diff(&golden, &golden, &["--score-tolerance", "-1"]);
    assert_eq!(code, Some(2), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Goldens a team blessed with semseq 0.1 (matrix rows as JSON, plus the whole-matrix images)
/// still compare with today's outputs (rows as protobuf `semseq.DifferenceRow`): the same run,
/// only the version differs, which `--strict-version` counts.
#[test]
fn goldens_written_by_semseq_0_1_still_compare() {
    let dir = common::temp_dir("golden-v0.1");
    let out = dir.join("out");
    run_into(&out, &[]);
    let old = root().join("fixtures/golden/v0.1");
    // Issue 12 changed how `--states auto` chooses N and records it (the same N, segments and
    // matches on this fixture): the 0.1 files have the old selection metadata.
    let changed = ["hmm_state_criterion", "hmm_state_selection", "min_segment", "segmentation"];
    let ignore: Vec<&str> = changed.iter().flat_map(|k| ["--ignore-metadata", k]).collect();
    let (code, text) = diff(&old, &out, &ignore);
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("semseq 0.1.0 -> "), "{text}");
    for section in ["difference matrix", "vanilla/enhanced matrix", "semantic/enhanced matrix"] {
        assert!(text.contains(&format!("ok   {section}")), "{section} not equal in:\n{text}");
    }
    let (code, _) = diff(&old, &out, &[&ignore[..], &["--strict-version"]].concat());
    assert_eq!(code, Some(1));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The README's worked example: the seven segments the fixture run finds are exactly the seven
/// environment runs the generator laid out (`fixtures/segments.csv`, written by
/// tools/make_fixture.rs from its own layout, not by the segmentation).
#[test]
fn the_golden_segments_are_the_generators_environment_runs() {
    let text = std::fs::read_to_string(root().join("fixtures/segments.csv")).unwrap();
    let envs: Vec<String> = text.lines().skip(1).map(|l| l.split_once(',').unwrap().1.to_string()).collect();
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for (i, e) in envs.iter().enumerate() {
        if i == 0 || *e != envs[i - 1] {
            runs.push((i, i));
        }
        runs.last_mut().unwrap().1 = i;
    }
    assert_eq!(runs.len(), 7, "the generator lays out seven environment runs");
    let golden = semseq::input::outdir::read_output(&root().join("fixtures/golden")).unwrap();
    let found: Vec<(usize, usize)> =
        golden.boundaries.unwrap().iter().map(|b| (b.segment_start, b.segment_end)).collect();
    assert_eq!(found, runs);
    // And the run itself reproduces them (the golden could be stale otherwise).
    let dir = common::temp_dir("golden-segments");
    run_into(&dir.join("out"), &[]);
    let again = semseq::input::outdir::read_output(&dir.join("out")).unwrap();
    let found: Vec<(usize, usize)> =
        again.boundaries.unwrap().iter().map(|b| (b.segment_start, b.segment_end)).collect();
    assert_eq!(found, runs);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The README's worked example prints what the README shows: every line of its two output
/// blocks (but the elided `...` and the `wrote` lines, which name the outputs) is a line the
/// commands print on the fixtures.
#[test]
fn the_readme_worked_example_prints_what_the_readme_shows() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let blocks: Vec<&str> = readme.split("```text\n").skip(1).map(|b| b.split("```").next().unwrap()).collect();
    let run_block = blocks.iter().find(|b| b.starts_with("reference: ")).expect("the run output block");
    let eval_block = blocks.iter().find(|b| b.starts_with("ground truth ")).expect("the eval output block");
    let dir = common::temp_dir("readme-example");
    let out = dir.join("out");
    let o = out.display().to_string();
    let args = ["run", "--reference", "fixtures/reference.mcap", "--query", "fixtures/query.mcap", "--out", &o];
    let args: Vec<String> = args
        .iter()
        .chain(&["--ground-truth", "fixtures/ground_truth.csv", "--no-rrd"])
        .map(|s| s.to_string())
        .collect();
    let run = semseq(&args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let eval: Vec<String> =
        ["eval", &o, "--ground-truth", "fixtures/ground_truth.csv"].iter().map(|s| s.to_string()).collect();
    let eval = semseq(&eval);
    assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
    for (block, printed) in [(run_block, &run.stdout), (eval_block, &eval.stdout)] {
        // In order: each README line is a later line of what was printed.
        let printed = String::from_utf8_lossy(printed);
        let mut rest = printed.lines();
        for line in block.lines().filter(|l| l.trim() != "..." && !l.starts_with("wrote ")) {
            assert!(
                rest.any(|p| p == line),
                "the README shows {line:?} (in this order), the command printed:\n{printed}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
