//! Recordings written by independent writers (the Python `mcap`, `mcap-ros2-support` and
//! `foxglove-schemas-protobuf` packages, through `tools/write_ros2_bag.py` and
//! `tools/pack_images.py`) from the real Corridor images, run through semseq end to end.
//! CI installs the packages; elsewhere the test is skipped with a notice when they are missing.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn python_has(modules: &str) -> bool {
    let ok =
        Command::new("python3").args(["-c", &format!("import {modules}")]).output().is_ok_and(|o| o.status.success());
    if !ok {
        if std::env::var_os("CI").is_some() {
            panic!("python3 cannot import {modules}, and CI is set: .ci/run must install them");
        }
        eprintln!("skipping: python3 cannot import {modules}");
    }
    ok
}

fn tool(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools").join(name)
}

fn python(args: &[&str]) {
    let o = Command::new("python3").args(args).output().unwrap();
    assert!(o.status.success(), "python3 {args:?}: {}", String::from_utf8_lossy(&o.stderr));
}

fn run(reference: &Path, query: &Path, out: &Path, truth: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_semseq"))
        .args(["run", "--method", "vanilla", "--no-rrd", "--ground-truth"])
        .arg(truth)
        .arg("--reference")
        .arg(reference)
        .arg("--query")
        .arg(query)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    stdout
}

fn max_f1(summary: &str) -> f64 {
    let line = summary.lines().find(|l| l.starts_with("vanilla:") && l.contains("max F1")).expect("an F1 line");
    let after = line.split("max F1 ").nth(1).unwrap();
    after.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn ros2_bags_and_foxglove_recordings_from_python_run_end_to_end() {
    let Some(corridor) = common::shared("data/corridor") else { return };
    if !python_has("mcap_ros2.writer, foxglove_schemas_protobuf, mcap_protobuf, PIL") {
        return;
    }
    let dir = common::temp_dir("independent-writers");
    let p = |n: &str| dir.join(n);
    let s = |x: &Path| x.to_str().unwrap().to_string();
    let (rf, qf) = (s(&corridor.join("ref")), s(&corridor.join("query")));
    let ros2 = s(&tool("write_ros2_bag.py"));
    let fox = s(&tool("pack_images.py"));
    python(&[&ros2, &rf, &s(&p("ref_ros2.mcap")), "--glob", "*.jpg"]);
    python(&[&ros2, &qf, &s(&p("query_ros2_raw.mcap")), "--glob", "*.jpg", "--raw"]);
    python(&[&fox, &rf, &s(&p("ref_fox.mcap")), "--glob", "*.jpg"]);
    python(&[&fox, &qf, &s(&p("query_fox.mcap")), "--glob", "*.jpg"]);
    let truth = corridor.join("ground_truth.csv");

    // ROS 2 CompressedImage reference against a ROS 2 raw mono8 query (padded rows).
    let a = run(&p("ref_ros2.mcap"), &p("query_ros2_raw.mcap"), &p("out-ros2"), &truth);
    // The same images as foxglove.CompressedImage.
    let b = run(&p("ref_fox.mcap"), &p("query_fox.mcap"), &p("out-fox"), &truth);
    println!("ROS 2:\n{a}\nfoxglove:\n{b}");
    assert!(a.contains("111 frames"), "{a}");
    let (fa, fb) = (max_f1(&a), max_f1(&b));
    println!("corridor max F1: ROS 2 {fa:.3}, foxglove {fb:.3}");
    assert!(fa > 0.5 && fb > 0.5, "max F1 {fa} / {fb}");
    // The JPEG bytes are identical in both references; grey from the decoded JPEG query (Pillow's
    // luma vs semseq's rgb2gray on a colour JPEG) may differ by rounding, so F1 only roughly agrees.
    assert!((fa - fb).abs() < 0.1, "ROS 2 {fa} vs foxglove {fb}");
    let _ = std::fs::remove_dir_all(&dir);
}
