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
    // The foxglove recordings start where the ROS 2 ones do, so that log times agree too.
    python(&[&fox, &rf, &s(&p("ref_fox.mcap")), "--glob", "*.jpg", "--start", "1650000000"]);
    python(&[&fox, &qf, &s(&p("query_fox.mcap")), "--glob", "*.jpg", "--start", "1650000000"]);
    let truth = corridor.join("ground_truth.csv");

    python(&[&ros2, &qf, &s(&p("query_ros2.mcap")), "--glob", "*.jpg"]);

    // ROS 2 CompressedImage reference against a ROS 2 raw mono8 query (padded rows).
    let a = run(&p("ref_ros2.mcap"), &p("query_ros2_raw.mcap"), &p("out-ros2"), &truth);
    // The same images as foxglove.CompressedImage.
    let b = run(&p("ref_fox.mcap"), &p("query_fox.mcap"), &p("out-fox"), &truth);
    // Both sides as ROS 2 CompressedImage: the same JPEG bytes as the foxglove recordings.
    let c = run(&p("ref_ros2.mcap"), &p("query_ros2.mcap"), &p("out-ros2-compressed"), &truth);
    println!("ROS 2:\n{a}\nfoxglove:\n{b}\nROS 2 compressed:\n{c}");
    assert!(a.contains("111 frames"), "{a}");
    // Two writers, one schema family each, the same bytes: every match, score and matrix row
    // equal (only the file names and topics in the metadata differ).
    let o = Command::new(env!("CARGO_BIN_EXE_semseq"))
        .arg("diff")
        .args([p("out-fox"), p("out-ros2-compressed")])
        .args(
            ["reference_file", "query_file", "reference_image_topic", "query_image_topic"]
                .map(|k| format!("--ignore-metadata={k}")),
        )
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "foxglove and ROS 2 recordings of the same JPEGs differ:\n{text}");
    let (fa, fb) = (max_f1(&a), max_f1(&b));
    println!("corridor max F1: ROS 2 raw query {fa:.3}, foxglove {fb:.3}");
    // The raw query holds Pillow's luma of each JPEG (ITU-R 601 weights, rounded), the compressed
    // one is decoded by semseq with MATLAB's rgb2gray weights: grey levels differ by rounding,
    // the decisions at the threshold do not (measured: max F1 0.796 and 0.788).
    let accepted = |t: &str| t.lines().find(|l| l.contains("queries accepted")).map(str::to_string);
    assert_eq!(accepted(&a), accepted(&b), "the raw query changes the accepted matches");
    assert!((fa - fb).abs() <= 0.02, "ROS 2 {fa} vs foxglove {fb}");
    let _ = std::fs::remove_dir_all(&dir);
}
