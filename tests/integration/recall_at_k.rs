//! The sequence candidates and Recall@K end to end on the fixtures: the
//! `/semseq/<method>/candidates` channel read back by our reader and by the Python `mcap` reader
//! (`tools/check_outputs.py`), `eval.json`'s `recall_at_k`, R@1 against the fraction of correct
//! best matches computed here from the match messages and the ground-truth CSV, a run without
//! candidates (`--candidates 0`, and the goldens semseq 0.1 wrote) evaluated without Recall@K,
//! and `--candidates` out of range refused.

use crate::common::{self, arg, semseq, semseq_ok};

use std::path::{Path, PathBuf};

use semseq::input::outdir::{read_output, read_run};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures").join(name)
}

fn run(out: &Path, extra: &[&str]) {
    let (r, q, gt) = (fixture("reference.mcap"), fixture("query.mcap"), fixture("ground_truth.csv"));
    let mut args = vec!["run", "--reference", arg(&r), "--query", arg(&q), "--out", arg(out), "--no-rrd"];
    args.extend(["--ground-truth", arg(&gt)]);
    args.extend(extra);
    semseq_ok(&args);
}

/// query -> true reference of `fixtures/ground_truth.csv`, parsed here (not by semseq).
fn truth() -> Vec<(usize, usize)> {
    let text = std::fs::read_to_string(fixture("ground_truth.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split_once(',').unwrap())
        .map(|(q, r)| (q.parse().unwrap(), r.parse().unwrap()))
        .collect()
}

fn eval_json(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap()
}

#[test]
fn candidates_channel_eval_json_and_r_at_1() {
    let dir = common::temp_dir("recall-at-k");
    let out = dir.join("out");
    run(&out, &[]);
    // Our reader: one list per query, at most 20, the first the match, scores ascending,
    // distinct reference indices.
    let finished = read_run(&out).unwrap();
    assert_eq!(finished.kept_candidates, 20);
    for ((method, matches), lists) in finished.methods.iter().zip(&finished.candidates) {
        let lists = lists.as_ref().unwrap_or_else(|| panic!("{method}: no candidates channel"));
        assert_eq!(lists.len(), matches.len());
        for (m, c) in matches.iter().zip(lists) {
            assert!(c.len() <= 20);
            assert_eq!(c.first().map(|c| c.reference_index), m.reference_index, "{method} query {}", m.query_index);
            assert!(c.windows(2).all(|p| p[0].score <= p[1].score));
            let mut refs: Vec<usize> = c.iter().map(|c| c.reference_index).collect();
            refs.sort_unstable();
            refs.dedup();
            assert_eq!(refs.len(), c.len(), "{method} query {}: a place twice", m.query_index);
        }
        // With radius 10 over 280 frames, some query has more than one candidate but fewer
        // than 20 (the windows cover the traversal first): K larger than the candidates.
        assert!(lists.iter().any(|c| c.len() > 1 && c.len() < 20), "{method}");
    }
    let stdout = semseq_ok(&["eval", arg(&out), "--ground-truth", arg(&fixture("ground_truth.csv"))]);
    assert!(stdout.contains("R@1") && stdout.contains("R@20"), "{stdout}");
    assert!(out.join("recall_at_k.png").is_file());
    let report = eval_json(&out);
    // R@1 = the fraction of queries with ground truth whose best match (accepted or not) is
    // within 5 frames of the truth, from the match messages as `semseq diff` reads them.
    let matches = read_output(&out).unwrap().matches;
    let truth = truth();
    for entry in report["methods"].as_array().unwrap() {
        let method = entry["method"].as_str().unwrap();
        let rk = entry["recall_at_k"].as_object().unwrap();
        let keys: Vec<&str> = rk.keys().map(String::as_str).collect();
        assert_eq!(keys.len(), 4);
        for k in ["1", "5", "10", "20"] {
            assert!(rk.contains_key(k), "{method}: {keys:?}");
        }
        let values: Vec<f64> = ["1", "5", "10", "20"].iter().map(|k| rk[*k].as_f64().unwrap()).collect();
        assert!(values.windows(2).all(|p| p[0] <= p[1]), "{method}: {values:?}");
        let by_query = &matches[method];
        let correct =
            truth.iter().filter(|&&(q, r)| by_query[q].reference_index.is_some_and(|m| m.abs_diff(r) <= 5)).count();
        let want = correct as f64 / truth.len() as f64;
        assert_eq!(values[0], want, "{method}: R@1");
        // ... which is correct_matches over queries_with_truth of the PR evaluation.
        let (c, n) = (entry["correct_matches"].as_f64().unwrap(), entry["queries_with_truth"].as_f64().unwrap());
        assert_eq!(values[0], c / n);
        // The run printed the same figures.
    }
    // The Python mcap reader decodes the channel, checks it and recomputes recall_at_k.
    if let Some(mut python) = common::python_with("mcap, jsonschema, mcap_protobuf") {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let o = python
            .arg(root.join("tools/check_outputs.py"))
            .arg(&out)
            .arg("--recall-at-k")
            .arg(fixture("ground_truth.csv"))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
        assert!(text.contains("recall_at_k of eval.json equals the candidates"), "{text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_keeping_fewer_or_no_candidates() {
    let dir = common::temp_dir("recall-at-k-fewer");
    let gt = fixture("ground_truth.csv");
    // --candidates 5: R@1 and R@5 only, with a note; the parameter is recorded.
    let five = dir.join("five");
    run(&five, &["--candidates", "5"]);
    let stdout = semseq_ok(&["eval", arg(&five), "--ground-truth", arg(&gt)]);
    assert!(stdout.contains("kept 5 candidates"), "{stdout}");
    let report = eval_json(&five);
    let rk = report["methods"][0]["recall_at_k"].as_object().unwrap();
    assert_eq!(rk.keys().collect::<Vec<_>>(), ["1", "5"]);
    // The same R@1 and R@5 as the default run's: the first five of 20 are the five.
    let twenty = dir.join("twenty");
    run(&twenty, &[]);
    semseq_ok(&["eval", arg(&twenty), "--ground-truth", arg(&gt)]);
    let full = eval_json(&twenty);
    for k in ["1", "5"] {
        assert_eq!(rk[k], full["methods"][0]["recall_at_k"][k]);
    }
    // semseq diff sees the parameter and the shorter lists.
    let o = semseq(&["diff", arg(&twenty), arg(&five)]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(text.contains("parameters.search.candidates: (absent) -> 5"), "{text}");
    assert!(text.contains("DIFF vanilla candidates"), "{text}");
    // --candidates 0: no channel; eval works without recall_at_k and says why.
    let none = dir.join("none");
    run(&none, &["--candidates", "0"]);
    let q = std::fs::read(none.join("query.semseq.mcap")).unwrap();
    let summary = mcap::Summary::read(&q).unwrap().unwrap();
    assert!(summary.channels.values().all(|c| !c.topic.ends_with("/candidates")));
    let stdout = semseq_ok(&["eval", arg(&none), "--ground-truth", arg(&gt)]);
    assert!(stdout.contains("note: vanilla: no recall_at_k") && stdout.contains("--candidates 0"), "{stdout}");
    assert!(!none.join("recall_at_k.png").exists());
    let report = eval_json(&none);
    assert!(report["methods"][0].get("recall_at_k").is_none());
    assert_eq!(report["notes"].as_array().unwrap().len(), 2);
    // Out of range: a usage error naming the flag, nothing written.
    let bad = dir.join("bad");
    let (r, qf) = (fixture("reference.mcap"), fixture("query.mcap"));
    let o = semseq(&["run", "--reference", arg(&r), "--query", arg(&qf), "--out", arg(&bad), "--candidates", "1001"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--candidates 1001 must be at most 1000"), "{err}");
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// An OUT_DIR written before the candidates channel (the goldens of semseq 0.1) still evaluates:
/// the PR figures as before, recall_at_k left out with a note.
#[test]
fn an_older_run_without_candidates_still_evaluates() {
    let dir = common::temp_dir("recall-at-k-old");
    let old = fixture("golden/v0.1");
    let gt = fixture("ground_truth.csv");
    let stdout = semseq_ok(&["eval", arg(&old), "--ground-truth", arg(&gt), "--report", arg(&dir.join("report"))]);
    assert!(stdout.contains("no recall_at_k: the run has no /semseq/semantic/candidates channel"), "{stdout}");
    assert!(!stdout.contains("R@20"), "{stdout}");
    let report = eval_json(&dir.join("report"));
    for m in report["methods"].as_array().unwrap() {
        assert!(m.get("recall_at_k").is_none() && m["max_f1"].as_f64().unwrap() > 0.8);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
