//! `semseq eval` and `semseq sweep` on the committed fixtures.

use crate::common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use semseq::command::run::{execute, RunConfig};
use semseq::command::sweep::{self, RValue, SweepConfig};
use semseq::input::ground_truth::GroundTruthSource;
use semseq::params::{Params, Preset};
use semseq::types::Method;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

fn config(out: PathBuf, params: Params) -> RunConfig {
    let fx = fixtures();
    RunConfig {
        ground_truth: Some(GroundTruthSource::File(fx.join("ground_truth.csv"))),
        ..RunConfig::new(
            fx.join("reference.mcap"),
            fx.join("query.mcap"),
            out,
            vec![Method::Vanilla, Method::Semantic],
            params,
        )
    }
}

fn assert_png(path: &Path) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!((img.width(), img.height()), (900, 600), "{}", path.display());
    let rgb = img.to_rgb8();
    assert!(rgb.pixels().any(|p| p.0 != [255, 255, 255]), "{} is blank", path.display());
}

#[test]
fn sweep_matches_separate_runs_point_for_point() {
    let dir = common::temp_dir("sweep-vs-run");
    let cfg = SweepConfig {
        run: config(dir.join("sweep"), Params::preset(Preset::Paper)),
        r_values: Some(vec![RValue::Frames(10), RValue::Frames(80), RValue::N]),
        p_values: vec![4, 8],
    };
    let outcome = sweep::execute(&cfg).unwrap();
    let report = &outcome.report;
    let n = report.reference_frames;
    assert_eq!(report.r_values, vec![10, 80, n]);
    assert_eq!(report.points.len(), 2 * (3 + 1));
    assert_png(&dir.join("sweep").join(semseq::format::SWEEP_PNG));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sweep").join(semseq::format::SWEEP_JSON)).unwrap())
            .unwrap();
    assert_eq!(json["points"].as_array().unwrap().len(), 8);
    for (k, (p, r)) in [(4, 10), (8, 80), (4, n)].into_iter().enumerate() {
        let mut params = Params::preset(Preset::Paper);
        params.preprocess.patch_size = p;
        params.enhance.window = r;
        let run = execute(&config(dir.join(format!("run{k}")), params)).unwrap();
        for (method, e) in &run.evaluations {
            let point = report.point(*method, p, r).unwrap();
            assert_eq!(point.evaluation, e.without_curve(), "{method:?} P = {p}, R = {r}");
        }
    }
    // Fig. 6 on the fixture: at the largest R the semantic method is at least as good, at every P.
    for &p in &report.p_values {
        let s = report.point(Method::Semantic, p, n).unwrap().evaluation.max_f1;
        let v = report.point(Method::Vanilla, p, n).unwrap().evaluation.max_f1;
        assert!(s >= v, "P = {p}: semantic {s} < vanilla {v}");
    }
}

fn semseq(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).output().expect("run semseq");
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "semseq {args:?} failed: {stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    stdout
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The `max F1 x.xxx` of each method in a run summary.
fn summary_max_f1(stdout: &str) -> BTreeMap<String, String> {
    stdout
        .lines()
        .filter_map(|l| {
            let (method, rest) = l.split_once(':')?;
            let v = rest.split("max F1 ").nth(1)?.split_whitespace().next()?;
            Some((method.trim().to_string(), v.trim_end_matches(',').to_string()))
        })
        .collect()
}

/// A recording with the fixture's ground truth as a semseq.GroundTruth channel.
fn ground_truth_mcap(path: &Path) {
    let text = std::fs::read_to_string(fixtures().join("ground_truth.csv")).unwrap();
    let gt = semseq::input::ground_truth::GroundTruthRows::parse(&text, Path::new("gt.csv"))
        .unwrap()
        .within(usize::MAX, None)
        .unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(path).unwrap())).unwrap();
    let schema = w.add_schema("semseq.GroundTruth", "jsonschema", b"{}").unwrap();
    let ch = w.add_channel(schema, "/ground_truth", "json", &BTreeMap::new()).unwrap();
    for (q, refs) in gt.correct.iter().enumerate() {
        let t = 1_000_000_000 + q as u64;
        // both forms: a number and a list
        let r = if q % 2 == 0 { serde_json::json!(refs[0]) } else { serde_json::json!(refs) };
        let msg = serde_json::json!({"timestamp": {"sec": 1, "nsec": q}, "query_index": q, "reference_index": r});
        let header = mcap::records::MessageHeader { channel_id: ch, sequence: q as u32, log_time: t, publish_time: t };
        w.write_to_known_channel(&header, &serde_json::to_vec(&msg).unwrap()).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn eval_on_a_finished_run_gives_the_run_summary() {
    let dir = common::temp_dir("eval-cli");
    let out = dir.join("out");
    let fx = fixtures();
    let (r, q, gt) = (fx.join("reference.mcap"), fx.join("query.mcap"), fx.join("ground_truth.csv"));
    let run = semseq(&[
        "run",
        "--reference",
        s(&r),
        "--query",
        s(&q),
        "--out",
        s(&out),
        "--ground-truth",
        s(&gt),
        "--no-rrd",
    ]);
    let expected = summary_max_f1(&run);
    assert_eq!(expected.len(), 2, "{run}");

    let stdout = semseq(&["eval", s(&out), "--ground-truth", s(&gt)]);
    assert!(stdout.contains("vanilla") && stdout.contains("semantic"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    let methods = json["methods"].as_array().unwrap();
    assert_eq!(methods.len(), 2);
    for m in methods {
        let name = m["method"].as_str().unwrap();
        let f = m["max_f1"].as_f64().unwrap();
        assert_eq!(format!("{f:.3}"), expected[name], "{name}");
        assert!(m["curve"].as_array().unwrap().len() > 10);
        for k in
            ["recall_lab", "max_f1_lab", "auc", "auc_lab", "recall_at_full_precision", "recall_lab_at_full_precision"]
        {
            assert!(m[k].is_number(), "{k} missing");
        }
    }
    assert_eq!(json["tolerance"], 5);
    assert_eq!(json["threshold"], 0.9);
    for png in ["pr.png", "pr_lab.png"] {
        assert_png(&out.join(png));
    }

    // The same ground truth from a semseq.GroundTruth channel gives the same report.
    let gt_mcap = dir.join("gt.mcap");
    ground_truth_mcap(&gt_mcap);
    let report = dir.join("from-channel");
    semseq(&["eval", s(&out), "--ground-truth", s(&gt_mcap), "--report", s(&report)]);
    let json2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("eval.json")).unwrap()).unwrap();
    assert_eq!(json2["methods"], json["methods"]);
    // `--ground-truth query` with the query recording that holds the channel.
    let report3 = dir.join("from-query");
    semseq(&["eval", s(&out), "--ground-truth", "query", "--query", s(&gt_mcap), "--report", s(&report3)]);
    let json3: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report3.join("eval.json")).unwrap()).unwrap();
    assert_eq!(json3["methods"], json["methods"]);

    // identity: a defined report (the fixture's query is not frame-aligned, so recall is low).
    let report4 = dir.join("identity");
    semseq(&["eval", s(&out), "--ground-truth", "identity", "--report", s(&report4)]);
    let json4: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report4.join("eval.json")).unwrap()).unwrap();
    assert_eq!(json4["ground_truth"], "identity");
    assert_eq!(json4["methods"][0]["queries_with_truth"], 276);
}

#[test]
fn sweep_cli_prints_the_table() {
    let dir = common::temp_dir("sweep-cli");
    let fx = fixtures();
    let (r, q, gt) = (fx.join("reference.mcap"), fx.join("query.mcap"), fx.join("ground_truth.csv"));
    let out = dir.join("sweep");
    let stdout = semseq(&[
        "sweep",
        "--reference",
        s(&r),
        "--query",
        s(&q),
        "--out",
        s(&out),
        "--ground-truth",
        s(&gt),
        "--r-values",
        "20,n",
        "--p-values",
        "4",
    ]);
    for needle in ["R=20", "R=280(n)", "vanilla P=4", "semantic P=4", "sweep.json", "R@1 (the best sequence candidate"]
    {
        assert!(stdout.contains(needle), "{needle:?} missing:\n{stdout}");
    }
    // The R@1 table: a value per point, the semantic one the same at every R.
    let r1 = stdout.split("R@1 (").nth(1).unwrap();
    let semantic: Vec<&str> = r1.lines().find(|l| l.starts_with("semantic P=4")).unwrap().split_whitespace().collect();
    assert_eq!(semantic.len(), 4, "{r1}");
    assert_eq!(semantic[2], semantic[3]);
    let v: f64 = semantic[2].parse().unwrap();
    assert!(v > 0.5 && v <= 1.0, "{r1}");
    assert_png(&out.join("sweep.png"));
    // a sweep without ground truth is a usage error
    let o = Command::new(env!("CARGO_BIN_EXE_semseq"))
        .args(["sweep", "--reference", s(&r), "--query", s(&q), "--out", s(&out)])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}
