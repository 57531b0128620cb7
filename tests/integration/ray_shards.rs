//! `tools/ray_semseq.py` on a local Ray instance (docs/distributed.md): `--shards` gives the
//! sidecars of the one-process run byte for byte (Nordland, 3576 x 3576), `--pairs` collects each
//! pair's eval.json into summary.csv, and a failing shard writes no OUT. One Ray start per test.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/ray_semseq.py")
}

/// `python3 tools/ray_semseq.py ARGS` with this build's semseq.
fn ray_semseq(mut python: Command, args: &[&str]) -> std::process::Output {
    python.arg(script()).args(args).env("SEMSEQ_BIN", env!("CARGO_BIN_EXE_semseq"));
    python.output().expect("run tools/ray_semseq.py")
}

fn sorted_files(dir: &Path) -> Vec<PathBuf> {
    let mut f: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    f.sort();
    f
}

/// Nordland summer against winter, all 3576 frames, `--method vanilla`: four shards on a local
/// Ray instance of two CPUs, merged, equal the one-process run's sidecars byte for byte; the
/// parts are removed after the merge.
#[test]
fn four_ray_shards_equal_the_one_process_run_on_nordland() {
    let Some(python) = common::python_with("ray") else { return };
    let Some(data) = common::shared("data/nordland-64x32") else { return };
    let dir = common::temp_dir("ray-shards-nordland");
    let (r, q) = (dir.join("summer.mcap"), dir.join("winter.mcap"));
    common::pack_images(&sorted_files(&data.join("summer")), &r, 1_000_000_000);
    common::pack_images(&sorted_files(&data.join("winter")), &q, 1_000_000_000);
    let run_args = ["--reference", common::arg(&r), "--query", common::arg(&q), "--method", "vanilla"];

    let one = dir.join("one");
    let mut args = run_args.to_vec();
    args.extend(["--out", common::arg(&one), "--no-rrd"]);
    let mut full = vec!["run"];
    full.extend(&args);
    common::semseq_ok(&full);

    let out = dir.join("ray");
    let mut args = vec!["--shards", "4", "--num-cpus", "2", "--out", common::arg(&out), "--"];
    args.extend(run_args);
    let o = ray_semseq(python, &args);
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "ray_semseq.py {args:?} ({:?}):\n{stdout}\n{stderr}", o.status.code());
    eprintln!("{stdout}");
    for k in 0..4 {
        assert!(stderr.contains(&format!("shard {k}/4: ")), "no progress line for shard {k}:\n{stderr}");
        assert!(stdout.contains(&format!("  shard {k}/4: ")), "no time for shard {k}:\n{stdout}");
    }
    assert!(stdout.contains("merged 4 shards: 3576 query frames against 3576 reference frames"), "{stdout}");
    assert!(stdout.contains("wall time: "), "{stdout}");
    for file in ["query.semseq.mcap", "reference.semseq.mcap"] {
        let (a, b) = (std::fs::read(one.join(file)).unwrap(), std::fs::read(out.join(file)).unwrap());
        assert!(
            a == b,
            "{file}: the Ray shards' merge differs from the one-process run ({} vs {} bytes)",
            b.len(),
            a.len()
        );
    }
    assert!(!dir.join("ray.parts").exists(), "the parts should be removed after the merge");
}

/// The fixtures with both methods (the default): the script fits the segmentation once
/// (`--segment-only`) and hands it to the three shards (`--segmentation-from`); the merge equals
/// the one-process run byte for byte.
#[test]
fn ray_shards_of_a_semantic_run_share_one_segmentation() {
    let Some(python) = common::python_with("ray") else { return };
    let dir = common::temp_dir("ray-shards-semantic");
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let one = dir.join("one");
    common::semseq_ok(&[
        "run",
        "--reference",
        common::arg(&r),
        "--query",
        common::arg(&q),
        "--no-rrd",
        "--out",
        common::arg(&one),
    ]);
    let out = dir.join("ray");
    let args = [
        "--shards",
        "3",
        "--num-cpus",
        "2",
        "--out",
        common::arg(&out),
        "--",
        "--reference",
        common::arg(&r),
        "--query",
        common::arg(&q),
    ];
    let o = ray_semseq(python, &args);
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "ray_semseq.py {args:?} ({:?}):\n{stdout}\n{stderr}", o.status.code());
    assert!(stderr.contains("(once, for every shard)"), "no segmentation phase:\n{stderr}");
    for file in ["query.semseq.mcap", "reference.semseq.mcap"] {
        let (a, b) = (std::fs::read(one.join(file)).unwrap(), std::fs::read(out.join(file)).unwrap());
        assert!(a == b, "{file}: the Ray shards' merge differs from the one-process run");
    }
    assert!(!dir.join("ray.parts").exists(), "the parts (and the segmentation) are removed after the merge");
}

/// A number of summary.csv, or None for an empty field; parsed as serde_json parses eval.json
/// (its default float parser can differ from `str::parse` in the last bit), so the same digits
/// give the same value.
fn number(s: &str) -> Option<f64> {
    (!s.is_empty()).then(|| serde_json::from_str(s).unwrap())
}

/// Three pairs (the fixtures, Corridor, every 10th frame of Nordland's first 1000) from a
/// manifest with relative paths and per-pair args: summary.csv has one row per pair and method,
/// with the figures of each pair's eval.json. A fourth pair, whose reference does not exist, is a
/// `failed` row with its error, and the script exits 1.
#[test]
fn ray_pairs_collect_each_eval_into_the_summary() {
    let Some(python) = common::python_with("ray") else { return };
    let Some(corridor) = common::shared("data/corridor") else { return };
    let Some(nordland) = common::shared("data/nordland-64x32") else { return };
    let dir = common::temp_dir("ray-pairs");
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");

    common::pack_images(&sorted_files(&corridor.join("ref")), &dir.join("corridor-ref.mcap"), 1_000_000_000);
    common::pack_images(&sorted_files(&corridor.join("query")), &dir.join("corridor-query.mcap"), 1_000_000_000);
    std::fs::copy(corridor.join("ground_truth.csv"), dir.join("corridor-gt.csv")).unwrap();
    // Nordland is index-aligned: query i is reference i.
    let slice = |season: &str| -> Vec<PathBuf> {
        sorted_files(&nordland.join(season)).into_iter().take(1000).step_by(10).collect()
    };
    let (summer, winter) = (slice("summer"), slice("winter"));
    assert_eq!((summer.len(), winter.len()), (100, 100));
    common::pack_images(&summer, &dir.join("nordland-summer.mcap"), 1_000_000_000);
    common::pack_images(&winter, &dir.join("nordland-winter.mcap"), 1_000_000_000);
    let gt: String = (0..100).map(|i| format!("{i},{i}\n")).collect();
    std::fs::write(dir.join("nordland-gt.csv"), format!("query_index,reference_index\n{gt}")).unwrap();

    let manifest = dir.join("pairs.csv");
    std::fs::write(
        &manifest,
        format!(
            "name,reference,query,ground_truth,args\n\
             fixtures,{0}/reference.mcap,{0}/query.mcap,{0}/ground_truth.csv,\n\
             corridor,corridor-ref.mcap,corridor-query.mcap,corridor-gt.csv,--attributes image-statistics\n\
             nordland,nordland-summer.mcap,nordland-winter.mcap,nordland-gt.csv,\"--method vanilla --ds 10\"\n\
             missing,no-such-reference.mcap,nordland-winter.mcap,nordland-gt.csv,\n",
            fx.display()
        ),
    )
    .unwrap();

    let out = dir.join("out");
    let args = ["--pairs", common::arg(&manifest), "--num-cpus", "2", "--out", common::arg(&out)];
    let o = ray_semseq(python, &args);
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    // The failed pair: exit 1 once both tables are written.
    assert_eq!(o.status.code(), Some(1), "ray_semseq.py {args:?}:\n{stdout}\n{stderr}");
    eprintln!("{stdout}");
    assert!(out.join("summary.md").exists());

    let text = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    // `error`, the last column, is the only one here that may hold a comma (then quoted).
    assert_eq!(header.last(), Some(&"error"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.splitn(header.len(), ',').collect()).collect();
    let col = |row: &[&str], name: &str| -> String {
        row[header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"))].to_string()
    };
    let (failed, rows): (Vec<_>, Vec<_>) = rows.into_iter().partition(|r| col(r, "name") == "missing");
    assert_eq!(failed.len(), 1, "{text}");
    assert_eq!((col(&failed[0], "status"), col(&failed[0], "method")), ("failed".into(), String::new()));
    let error = col(&failed[0], "error");
    assert!(error.starts_with("semseq run exit 2: ") && error.contains("no-such-reference.mcap"), "{error}");
    assert!(!out.join("missing").exists());
    let keys: Vec<(String, String)> = rows.iter().map(|r| (col(r, "name"), col(r, "method"))).collect();
    let want = [("fixtures", "semantic"), ("fixtures", "vanilla"), ("corridor", "semantic"), ("corridor", "vanilla")];
    let mut want: Vec<(String, String)> = want.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect();
    want.push(("nordland".into(), "vanilla".into()));
    let mut sorted_keys = keys.clone();
    sorted_keys.sort();
    want.sort();
    assert_eq!(sorted_keys, want, "one row per pair and method:\n{text}");

    for row in &rows {
        let (name, method) = (col(row, "name"), col(row, "method"));
        assert_eq!(col(row, "status"), "ok", "{name}");
        let ev: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join(&name).join("eval.json")).unwrap()).unwrap();
        let m = ev["methods"].as_array().unwrap().iter().find(|m| m["method"] == method.as_str()).unwrap();
        let what = format!("{name} {method}");
        assert_eq!(number(&col(row, "reference_frames")), ev["reference_frames"].as_f64(), "{what}");
        assert_eq!(number(&col(row, "query_frames")), ev["query_frames"].as_f64(), "{what}");
        assert_eq!(number(&col(row, "max_f1")), m["max_f1"].as_f64(), "{what}");
        assert_eq!(number(&col(row, "max_f1_threshold")), m["max_f1_threshold"].as_f64(), "{what}");
        assert_eq!(number(&col(row, "recall_at_1")), m["recall_at_k"]["1"].as_f64(), "{what}");
        assert_eq!(number(&col(row, "recall_at_5")), m["recall_at_k"]["5"].as_f64(), "{what}");
        // Precision and recall at max F1: the curve's point at max_f1_threshold, whose F1 is max_f1.
        let thr = m["max_f1_threshold"].as_f64().unwrap();
        let point = m["curve"].as_array().unwrap().iter().find(|p| p["threshold"].as_f64() == Some(thr)).unwrap();
        let (p, r) = (number(&col(row, "precision_at_max_f1")), number(&col(row, "recall_at_max_f1")));
        assert_eq!((p, r), (point["precision"].as_f64(), point["recall"].as_f64()), "{what}");
        let (p, r) = (p.unwrap(), r.unwrap());
        assert!((2.0 * p * r / (p + r) - m["max_f1"].as_f64().unwrap()).abs() < 1e-12, "{what}");
    }
    // The per-pair args reached the runs: Nordland vanilla only, 100 x 100 frames.
    let nordland = rows.iter().find(|r| col(r, "name") == "nordland").unwrap();
    assert_eq!((col(nordland, "reference_frames"), col(nordland, "query_frames")), ("100".into(), "100".into()));
}

/// A shard that fails (the reference does not exist): exit 1, its stderr printed, nothing
/// merged: OUT is not written and the parts are removed.
#[test]
fn a_failing_ray_shard_writes_no_out() {
    let Some(python) = common::python_with("ray") else { return };
    let dir = common::temp_dir("ray-shards-fail");
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let (missing, query) = (dir.join("missing.mcap"), fx.join("query.mcap"));
    // `--method vanilla`: the shards themselves fail; the default (both methods): the
    // segmentation phase before them does.
    for (what, extra, line) in [
        ("shards", &["--method", "vanilla"][..], "--- shard 0/2: "),
        ("segmentation", &[][..], "--- segmentation failed"),
    ] {
        let out = dir.join(format!("out-{what}"));
        let mut args = vec!["--shards", "2", "--num-cpus", "2", "--out", common::arg(&out), "--"];
        args.extend(["--reference", common::arg(&missing), "--query", common::arg(&query)]);
        args.extend(extra);
        let o = ray_semseq(python_again(&python), &args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{what}: {stderr}");
        assert!(stderr.contains("missing.mcap") && stderr.contains("nothing merged"), "{what}: {stderr}");
        assert!(stderr.contains(line), "{what}: no {line:?} line:\n{stderr}");
        assert!(!out.exists(), "{what}: OUT written after a failure");
        assert!(!dir.join(format!("out-{what}.parts")).exists(), "{what}: parts left after a failure");
    }
    // A directory in the parts' place that this run did not create is refused and kept.
    let parts = dir.join("mine");
    std::fs::create_dir_all(parts.join("segmentation")).unwrap();
    std::fs::write(parts.join("segmentation/keep.txt"), "mine").unwrap();
    let out = dir.join("out-mine");
    let args = [
        "--shards",
        "2",
        "--parts",
        common::arg(&parts),
        "--out",
        common::arg(&out),
        "--",
        "--reference",
        common::arg(&missing),
        "--query",
        common::arg(&query),
    ];
    let o = ray_semseq(python, &args);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(parts.join("segmentation/keep.txt").is_file(), "a directory the run did not create was removed");
}

/// Another `python3` like `python` (a `Command` runs once per use).
fn python_again(python: &Command) -> Command {
    Command::new(python.get_program())
}

/// Usage errors exit 2 before Ray starts: RUN_ARGS that set --query-shard or --out, a missing
/// semseq binary.
#[test]
fn ray_script_usage_errors_exit_2() {
    let Some(_) = common::python_with("ray") else { return };
    let dir = common::temp_dir("ray-usage");
    let out = dir.join("out");
    for bad in [["--query-shard", "0/2"], ["--out", "elsewhere"]] {
        let mut args = vec!["--shards", "2", "--out", common::arg(&out), "--"];
        args.extend(bad);
        let o = ray_semseq(Command::new("python3"), &args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(&format!("must not contain {}", bad[0])), "{stderr}");
    }
    let o = Command::new("python3")
        .arg(script())
        .args(["--shards", "2", "--out", common::arg(&out)])
        .env("SEMSEQ_BIN", dir.join("no-such-semseq"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-semseq"));
    assert!(!out.exists());
}

/// What docs/distributed.md says of the merge without Ray: the fixtures in two shards merge in
/// either order to the one-process sidecars; a missing shard or a shard given twice is refused
/// (exit 2) and nothing is written.
#[test]
fn merge_of_two_fixture_shards_and_its_refusals() {
    let dir = common::temp_dir("ray-merge-fixtures");
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec!["run", "--reference", common::arg(&r), "--query", common::arg(&q), "--no-rrd"];
        args.extend(["--out", common::arg(out)]);
        args.extend(extra);
        common::semseq_ok(&args);
    };
    let (one, p0, p1) = (dir.join("one"), dir.join("p0"), dir.join("p1"));
    run(&one, &[]);
    run(&p0, &["--query-shard", "0/2"]);
    run(&p1, &["--query-shard", "1/2"]);
    let merged = dir.join("merged");
    common::semseq_ok(&["merge", common::arg(&p1), common::arg(&p0), "--out", common::arg(&merged)]);
    for file in ["query.semseq.mcap", "reference.semseq.mcap"] {
        assert!(std::fs::read(one.join(file)).unwrap() == std::fs::read(merged.join(file)).unwrap(), "{file}");
    }
    let refused = dir.join("refused");
    for parts in [vec![&p0], vec![&p0, &p0]] {
        let mut args = vec!["merge"];
        args.extend(parts.iter().map(|p| common::arg(p)));
        args.extend(["--out", common::arg(&refused)]);
        let o = common::semseq(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(!refused.exists(), "{args:?} wrote OUT");
    }
}
