//! `--ground-truth gps:RADIUS` and `pose:RADIUS`: the Corridor images (111 + 111 frames, frame
//! aligned) written with positions by independent writers (`tools/write_positions.py`:
//! `mcap-ros2-support`, `rosbags`, `mcap-protobuf-support` + `foxglove-schemas-protobuf`, the
//! `mcap` writer), fixes placed so that frame k of either traversal is k * D metres along one
//! line and half a second off the frames (so every frame's position is interpolated). The data
//! set's own ground truth (`ground_truth.csv`) gives query q the references q-2..=q+2, which is
//! exactly the reference frames within 2.5 D of it: the position ground truth must give the
//! same `correct` sets and the same evaluation. (2.5 D, not 2 D: a neighbour exactly on the
//! radius would depend on the last bit of the distance.)

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use semseq::input::ground_truth::{self, GroundTruthRows, GroundTruthSource};
use semseq::params::{Params, Preset};
use semseq::ReadOptions;

/// Metres between neighbouring frames.
const D: f64 = 2.0;
/// The first image's time, seconds (the generator's default).
const START: u64 = 1_650_000_000;
/// The mean Earth radius the haversine uses.
const R: f64 = 6_371_008.8;

fn tool() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/write_positions.py")
}

const MODULES: &str = "mcap, mcap_ros2.writer, mcap_protobuf.writer, foxglove_schemas_protobuf, rosbags, numpy";

/// One fix: time (ns), three coordinates, NavSatFix status, frame id.
type Fix = (u64, f64, f64, f64, i8, String);

/// Position j + 0.5 along the line, half a second after frame j: latitude 63.4 + (j + 0.5) D / R
/// (in degrees) along the meridian 10.4 E for gps (the haversine along a meridian is R |dphi|);
/// x, y = (j + 0.5) D (0.6, 0.8) for pose.
fn fix(kind: &str, j: i64) -> Fix {
    let s = j as f64 + 0.5;
    let t = (START as i64 * 1_000_000_000 + j * 1_000_000_000 + 500_000_000) as u64;
    if kind == "gps" {
        (t, 63.4 + (s * D / R).to_degrees(), 10.4, 5.0, 0, "gps".into())
    } else {
        (t, s * D * 0.6, s * D * 0.8, 1.0, 0, "map".into())
    }
}

/// The fixes around frames -1..=111 (every frame of 0..=110 lies between two).
fn line(kind: &str) -> Vec<Fix> {
    (-1..=111).map(|j| fix(kind, j)).collect()
}

struct Writer {
    dir: PathBuf,
    corridor: PathBuf,
    python: Command,
}

impl Writer {
    fn new(name: &str) -> Option<Self> {
        let corridor = common::shared("data/corridor")?;
        let python = common::python_with(MODULES)?;
        Some(Writer { dir: common::temp_dir(name), corridor, python })
    }

    /// Write the `side` (ref or query) images with `fixes` as `format` (`ros2`, `ros1`,
    /// `protobuf`, `json`; pose formats may add `:posestamped`), extra generator arguments after.
    fn write(&mut self, name: &str, side: &str, kind: &str, format: &str, fixes: &[Fix], extra: &[&str]) -> PathBuf {
        let csv = self.dir.join(format!("{name}.csv"));
        let mut text = String::from("time_ns,a,b,c,status,frame_id\n");
        for (t, a, b, c, status, frame) in fixes {
            text.push_str(&format!("{t},{a:?},{b:?},{c:?},{status},{frame}\n"));
        }
        std::fs::write(&csv, text).unwrap();
        let out = self.dir.join(format!("{name}.mcap"));
        let (format, pose_type) = format.split_once(':').unwrap_or((format, "odometry"));
        let python = Command::new(self.python.get_program())
            .arg(tool())
            .arg(self.corridor.join(side))
            .arg(&csv)
            .arg(&out)
            .args(["--format", format, "--kind", kind, "--pose-type", pose_type])
            .args(extra)
            .output()
            .unwrap();
        assert!(python.status.success(), "write_positions.py: {}", String::from_utf8_lossy(&python.stderr));
        out
    }

    fn truth_csv(&self) -> PathBuf {
        self.corridor.join("ground_truth.csv")
    }

    fn out(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// The `correct` sets of `source` over the two recordings, through the library.
fn correct(reference: &Path, query: &Path, source: &str, topic: Option<&str>) -> semseq::Result<Vec<Vec<usize>>> {
    let pre = Params::preset(Preset::Paper).preprocess;
    let r = semseq::read_traversal(reference, &ReadOptions::default(), &pre)?;
    let q = semseq::read_traversal(query, &ReadOptions::default(), &pre)?;
    let source: GroundTruthSource = source.parse().unwrap();
    let early = ground_truth::read_early(Some(&source))?;
    Ok(ground_truth::resolve(Some(&source), early, topic, &q, &r)?.unwrap().correct)
}

/// The Corridor's own ground truth: q -> q-2..=q+2.
fn csv_correct(w: &Writer) -> Vec<Vec<usize>> {
    let c = GroundTruthRows::read_file(&w.truth_csv()).unwrap().within(111, Some(111)).unwrap().correct;
    assert_eq!(c[50], vec![48, 49, 50, 51, 52]);
    c
}

/// `semseq run` with `args` after the inputs; (stdout, stderr).
fn run(reference: &Path, query: &Path, out: &Path, args: &[&str]) -> (String, String) {
    let mut all = vec!["run", "--method", "vanilla", "--no-rrd", "--force", "--reference"];
    all.extend([common::arg(reference), "--query", common::arg(query), "--out", common::arg(out)]);
    all.extend(args);
    let o = common::semseq(&all);
    let (stdout, stderr) =
        (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned());
    assert!(o.status.success(), "semseq {all:?}:\n{stdout}\n{stderr}");
    (stdout, stderr)
}

/// The evaluation lines of a run's summary.
fn figures(summary: &str) -> Vec<String> {
    summary.lines().filter(|l| l.contains("max F1")).map(String::from).collect()
}

/// The methods of an `eval.json`.
fn eval_methods(dir: &Path) -> serde_json::Value {
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("eval.json")).unwrap()).unwrap();
    j["methods"].clone()
}

/// A failing `semseq run`: its exit code, its message, and no OUT_DIR left.
fn refused(reference: &Path, query: &Path, out: &Path, args: &[&str]) -> String {
    let mut all = vec!["run", "--method", "vanilla", "--no-rrd", "--reference"];
    all.extend([common::arg(reference), "--query", common::arg(query), "--out", common::arg(out)]);
    all.extend(args);
    let o = common::semseq(&all);
    assert_eq!(o.status.code(), Some(2), "semseq {all:?}: {}", String::from_utf8_lossy(&o.stdout));
    assert!(!out.exists(), "{} left behind", out.display());
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn gps_ground_truth_equals_the_index_ground_truth() {
    let Some(mut w) = Writer::new("gps-truth") else { return };
    let expected = csv_correct(&w);
    let fixes = line("gps");
    // ROS 2 NavSatFix against foxglove.LocationFix (protobuf); ROS 1 NavSatFix against JSON.
    for (rf, qf) in [("ros2", "protobuf"), ("ros1", "json")] {
        let r = w.write(&format!("ref-{rf}"), "ref", "gps", rf, &fixes, &[]);
        let q = w.write(&format!("query-{qf}"), "query", "gps", qf, &fixes, &[]);
        assert_eq!(correct(&r, &q, "gps:5", None).unwrap(), expected, "{rf} / {qf}");
        // Just inside and outside 2 D: the +-2 band, and +-1.
        let band1: Vec<Vec<usize>> =
            (0..111usize).map(|q| (q.saturating_sub(1)..=(q + 1).min(110)).collect()).collect();
        assert_eq!(correct(&r, &q, "gps:3.9", None).unwrap(), band1);
        // The run and eval figures equal those of the CSV.
        let (a, _) = run(&r, &q, &w.out("run-gps"), &["--ground-truth", "gps:5"]);
        let (b, _) = run(&r, &q, &w.out("run-csv"), &["--ground-truth", common::arg(&w.truth_csv())]);
        assert_eq!(figures(&a), figures(&b));
        assert_eq!(figures(&a).len(), 1);
        let out = w.out("run-gps");
        let (ra, qa) = (common::arg(&r), common::arg(&q));
        common::semseq_ok(&["eval", common::arg(&out), "--ground-truth", "gps:5", "--reference", ra, "--query", qa]);
        let gps = eval_methods(&out);
        common::semseq_ok(&["eval", common::arg(&out), "--ground-truth", common::arg(&w.truth_csv())]);
        assert_eq!(gps, eval_methods(&out));
        // With --every 2, eval finds the run's frames again (every second image) and agrees with the run.
        let out = w.out("run-every");
        let (summary, _) = run(&r, &q, &out, &["--ground-truth", "gps:5", "--every", "2"]);
        common::semseq_ok(&["eval", common::arg(&out), "--ground-truth", "gps:5", "--reference", ra, "--query", qa]);
        let e = &eval_methods(&out)[0];
        let (f1, n) = (e["max_f1"].as_f64().unwrap(), e["queries_with_truth"].as_u64().unwrap());
        assert_eq!(n, 56, "{e}");
        assert!(
            summary.contains(&format!("max F1 {f1:.3}")) && summary.contains("recall over 56 queries"),
            "{summary}"
        );
        // The same step recorded on the image channels (`semseq.every`, what `semseq import
        // VIDEO.mp4 --every 2` writes) instead of given: the run and eval agree as with --every 2.
        let recorded = |path: &Path| {
            let mut msgs = common::repack::messages(&std::fs::read(path).unwrap());
            for m in msgs.iter_mut().filter(|m| m.topic == "/camera/image") {
                m.metadata.insert(semseq::format::EVERY_METADATA.into(), "2".into());
            }
            let out = path.with_extension("every2.mcap");
            let file = std::io::BufWriter::new(std::fs::File::create(&out).unwrap());
            common::repack::write(&msgs, file, mcap::WriteOptions::new(), |m| m.log_time);
            out
        };
        let (r2, q2) = (recorded(&r), recorded(&q));
        let out = w.out("run-recorded-every");
        let (recorded_summary, _) = run(&r2, &q2, &out, &["--ground-truth", "gps:5"]);
        let (ra, qa) = (common::arg(&r2), common::arg(&q2));
        common::semseq_ok(&["eval", common::arg(&out), "--ground-truth", "gps:5", "--reference", ra, "--query", qa]);
        assert_eq!(&eval_methods(&out)[0], e, "eval with the step recorded");
        assert_eq!(figures(&recorded_summary), figures(&summary));
    }
}

#[test]
fn pose_ground_truth_equals_the_index_ground_truth() {
    let Some(mut w) = Writer::new("pose-truth") else { return };
    let expected = csv_correct(&w);
    let fixes = line("pose");
    for (rf, qf) in [("ros2", "json"), ("ros1:posestamped", "protobuf"), ("ros2:posestamped", "ros1")] {
        let name = |side: &str, f: &str| format!("{side}-{}", f.replace(':', "-"));
        let r = w.write(&name("ref", rf), "ref", "pose", rf, &fixes, &[]);
        let q = w.write(&name("query", qf), "query", "pose", qf, &fixes, &[]);
        assert_eq!(correct(&r, &q, "pose:5", None).unwrap(), expected, "{rf} / {qf}");
    }
    // The run and a sweep give the CSV's figures.
    let (r, q) = (w.dir.join("ref-ros2.mcap"), w.dir.join("query-json.mcap"));
    let (a, _) = run(&r, &q, &w.out("run-pose"), &["--ground-truth", "pose:5"]);
    let (b, _) = run(&r, &q, &w.out("run-csv"), &["--ground-truth", common::arg(&w.truth_csv())]);
    assert_eq!(figures(&a), figures(&b));
    let sweep = |gt: &str, out: &Path| {
        let args = ["sweep", "--reference", common::arg(&r), "--query", common::arg(&q), "--out", common::arg(out)];
        common::semseq_ok(
            &[&args[..], &["--method", "vanilla", "--ground-truth", gt, "--r-values", "10", "--p-values", "8"]]
                .concat(),
        );
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("sweep.json")).unwrap()).unwrap();
        j["points"].clone()
    };
    assert_eq!(sweep("pose:5", &w.out("sweep-pose")), sweep(common::arg(&w.truth_csv()), &w.out("sweep-csv")));
}

#[test]
fn frames_beyond_the_fixes_gaps_nan_and_no_fix() {
    let Some(mut w) = Writer::new("gps-gaps") else { return };
    let expected = csv_correct(&w);
    // Query fixes: none after frame 100 (the last fix is at 100.5 s: frames 101..=110 are past it),
    // none between 40.5 and 47.5 (a 7 s gap: frames 41..=47 have no position); NaN fixes and
    // no-fix fixes (status -1, at a wrong place) elsewhere are skipped: the line stays the line.
    let mut q: Vec<Fix> = line("gps")
        .into_iter()
        .filter(|f| {
            let j = (f.0 / 1_000_000_000) as i64 - START as i64;
            j <= 100 && !(41..=46).contains(&j)
        })
        .collect();
    q[10].1 = f64::NAN;
    q[20].2 = f64::NAN;
    for k in [30, 31, 60] {
        q[k].4 = -1;
        q[k].1 = 0.0;
        q[k].2 = 0.0;
    }
    // Reference: fixes start at frame 3's (frames 0..=2 have no position).
    let r: Vec<Fix> = line("gps").into_iter().filter(|f| f.0 >= (START + 2) * 1_000_000_000 + 500_000_000).collect();
    let rp = w.write("ref", "ref", "gps", "ros2", &r, &[]);
    let qp = w.write("query", "query", "gps", "ros2", &q, &[]);
    let got = correct(&rp, &qp, "gps:5", None).unwrap();
    for (k, (g, e)) in got.iter().zip(&expected).enumerate() {
        let placed = k <= 100 && !(41..=47).contains(&k);
        let want: Vec<usize> = if placed { e.iter().copied().filter(|&r| r >= 3).collect() } else { Vec::new() };
        assert_eq!(g, &want, "query frame {k}");
    }
    let (stdout, stderr) = run(&rp, &qp, &w.out("run"), &["--ground-truth", "gps:5"]);
    let says = |s: &str| assert!(stderr.contains(s), "{s:?} not in:\n{stderr}");
    says("query: 17 of 111 frames have no position");
    says("reference: 3 of 111 frames have no position");
    says("skipped 3 messages without a fix (STATUS_NO_FIX) and 2 with a NaN or infinite coordinate");
    // 111 - 17 queries have a position; query 0's references 0..=2 have none: 93 have ground truth.
    assert!(stdout.contains("recall over 93 queries with ground truth"), "{stdout}");
    // The run metadata records the source and the radius.
    let meta = semseq::input::Recording::open(&w.out("run").join("query.semseq.mcap")).unwrap();
    let meta = meta.last_metadata("semseq.run").unwrap().unwrap();
    assert_eq!((meta["ground_truth_positions"].as_str(), meta["ground_truth_radius_m"].as_str()), ("gps", "5"));
}

#[test]
fn bad_position_ground_truth_is_refused() {
    let Some(mut w) = Writer::new("gps-bad") else { return };
    let gps = line("gps");
    let r = w.write("ref", "ref", "gps", "ros2", &gps, &[]);
    let q = w.write("query", "query", "gps", "protobuf", &gps, &[]);
    let out = w.out("out");
    for (bad, says) in [
        ("gps:0", "must be a positive number of metres"),
        ("gps:-3", "must be a positive number of metres"),
        ("pose:nan", "must be a positive number of metres"),
        ("gps:", "the radius is missing"),
        ("gps:x", "is not a number of metres"),
    ] {
        let e = refused(&r, &q, &out, &["--ground-truth", bad]);
        assert!(e.contains(says), "{bad}: {e}");
    }
    // --position-topic without positions.
    let e = refused(&r, &q, &out, &["--ground-truth", "identity", "--position-topic", "/gps/fix"]);
    assert!(e.contains("--position-topic names the position channel of --ground-truth gps:RADIUS"), "{e}");
    // No position channel of the kind: poses asked of GNSS recordings.
    let e = refused(&r, &q, &out, &["--ground-truth", "pose:5"]);
    assert!(e.contains("ground truth") && e.contains("query.mcap: no position channel for pose:RADIUS"), "{e}");
    // Two channels: refused without --position-topic, either chosen with it.
    let q2 = w.write("query2", "query", "gps", "protobuf", &gps, &["--topic2", "/gps/other"]);
    let e = refused(&r, &q2, &out, &["--ground-truth", "gps:5"]);
    assert!(
        e.contains(r#"several gps position channels ("/gps/fix", "/gps/other"): choose one with --position-topic"#),
        "{e}"
    );
    let e = refused(&r, &q2, &out, &["--ground-truth", "gps:5", "--position-topic", "/gps/other"]);
    assert!(e.contains(r#"ref.mcap: no channel "/gps/other" (--position-topic)"#), "{e}");
    let expected = csv_correct(&w);
    assert_eq!(correct(&r, &q2, "gps:5", Some("/gps/fix")).unwrap(), expected);
    // Poses in different map frames.
    let pose = line("pose");
    let rp = w.write("ref-pose", "ref", "pose", "ros2", &pose, &[]);
    let other: Vec<Fix> = pose
        .iter()
        .cloned()
        .map(|mut f| {
            f.5 = "odom".into();
            f
        })
        .collect();
    let qp = w.write("query-pose", "query", "pose", "json", &other, &[]);
    let e = refused(&rp, &qp, &out, &["--ground-truth", "pose:5"]);
    assert!(e.contains(r#"the query's poses are in frame "odom" but the reference's in "map""#), "{e}");
    // Only NaN fixes: nothing usable.
    let nan: Vec<Fix> = gps
        .iter()
        .cloned()
        .map(|mut f| {
            f.1 = f64::NAN;
            f
        })
        .collect();
    let qn = w.write("query-nan", "query", "gps", "ros1", &nan, &[]);
    let e = refused(&r, &qn, &out, &["--ground-truth", "gps:5"]);
    assert!(e.contains("has no usable position: 113 messages, 0 without a fix, 113 with a NaN"), "{e}");
    // eval of a run that wrote sidecars, without the recordings.
    run(&r, &q, &out, &["--ground-truth", "gps:5"]);
    let o = common::semseq(&["eval", common::arg(&out), "--ground-truth", "gps:5"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(e.contains("give the recording with --query"), "{e}");
}
