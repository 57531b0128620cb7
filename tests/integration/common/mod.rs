//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod repack;

use std::path::{Path, PathBuf};

use semseq::output::recording::{ImageEncoding, TraversalWriter};

/// `../shared` next to the repository. Missing: a failure in CI (`CI` set), else `None` and a
/// printed notice (the caller returns early).
pub fn shared(sub: &str) -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("shared").join(sub);
    if dir.exists() {
        return Some(dir);
    }
    if std::env::var_os("CI").is_some() {
        panic!("{} is missing, and CI is set: the shared data must be present in CI", dir.display());
    }
    eprintln!("skipping: ../shared not found ({})", dir.display());
    None
}

/// A fresh, empty directory under the system temp dir, named after the test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("semseq-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Pack image files into a foxglove.CompressedImage (protobuf) recording, 1 s apart, bytes
/// copied as they are.
pub fn pack_images(files: &[PathBuf], out: &Path, start_ns: u64) {
    let mut w =
        TraversalWriter::create(out, "/camera/image/compressed", ImageEncoding::CompressedProtobuf, None).unwrap();
    for (i, f) in files.iter().enumerate() {
        let bytes = std::fs::read(f).unwrap();
        let format = if f.extension().is_some_and(|e| e == "png") { "png" } else { "jpeg" };
        w.compressed_image(start_ns + i as u64 * 1_000_000_000, &bytes, format).unwrap();
    }
    w.finish().unwrap();
}

/// Read a gzipped CSV of numbers (NaN allowed) into rows.
pub fn read_csv_gz(path: &Path) -> Vec<Vec<f64>> {
    use std::io::Read;
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap()).read_to_string(&mut text).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse::<f64>().unwrap_or(f64::NAN)).collect())
        .collect()
}

/// The `rerun` CLI of the PyPI package `rerun-sdk` (installed by `.ci/run`). Missing: a failure
/// in CI (`CI` set), else `None` and a printed notice (the caller returns early).
pub fn rerun_cli() -> Option<std::process::Command> {
    let found = std::process::Command::new("rerun").arg("--version").output().is_ok_and(|o| o.status.success());
    if found {
        return Some(std::process::Command::new("rerun"));
    }
    if std::env::var_os("CI").is_some() {
        panic!("the rerun CLI is missing, and CI is set: .ci/run installs rerun-sdk");
    }
    eprintln!("skipping: the rerun CLI is not on PATH (pip install rerun-sdk==0.36.3)");
    None
}

/// `python3` when it can import `modules` (comma-separated; `.ci/run` installs them). Missing:
/// a failure in CI (`CI` set), else `None` and a printed notice (the caller returns early).
pub fn python_with(modules: &str) -> Option<std::process::Command> {
    let ok = std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(std::process::Command::new("python3"));
    }
    if std::env::var_os("CI").is_some() {
        panic!("python3 cannot import {modules}, and CI is set: .ci/run must install them");
    }
    eprintln!("skipping: python3 cannot import {modules}");
    None
}

/// onnxruntime's vectors for the frames of `frames` (`tools/onnx_oracle.py` run by `python`, its
/// JSON written to `out`; with `tensor`, the input tensors too), in file order.
pub fn onnx_oracle(
    mut python: std::process::Command,
    model: &Path,
    frames: &Path,
    out: &Path,
    tensor: Option<&Path>,
) -> Vec<Vec<f64>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    python.arg(root.join("tools/onnx_oracle.py")).arg(model).arg(frames).arg("--out").arg(out);
    if let Some(t) = tensor {
        python.arg("--tensor-out").arg(t);
    }
    let o = python.output().unwrap();
    assert!(o.status.success(), "{python:?}: {}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap();
    j["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["values"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect()
}

/// Run the `semseq` binary with `args`.
pub fn semseq(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).output().expect("run semseq")
}

/// Run the `semseq` binary and require success; returns stdout.
pub fn semseq_ok(args: &[&str]) -> String {
    let o = semseq(args);
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "semseq {args:?} failed ({:?}):\n{out}\n{err}", o.status.code());
    out.into_owned()
}

/// A path as a command-line argument (the tests' paths are UTF-8).
pub fn arg(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// OpenSeqSLAM's `matches.txt` in a reference folder: per query, the 1-based reported reference
/// index and the ratio, NaN where undefined.
pub fn openseqslam_matches(reference: &Path) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(reference.join("matches.txt")).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse::<f64>().unwrap_or(f64::NAN)).collect();
            (v[0], v[1])
        })
        .collect()
}

/// Every match equal to OpenSeqSLAM's: undefined where it is undefined, else the same reference
/// (0-based here, 1-based there) and a score within `tolerance`. Returns (defined matches, the
/// largest score difference).
pub fn assert_matches_openseqslam(
    matches: &[semseq::types::Match],
    want: &[(f64, f64)],
    tolerance: f64,
) -> (usize, f64) {
    assert_eq!(matches.len(), want.len());
    let (mut defined, mut worst) = (0, 0f64);
    for (m, &(idx, ratio)) in matches.iter().zip(want) {
        if idx.is_nan() {
            assert!(m.reference_index.is_none() && m.score.is_none(), "query {} should be undefined", m.query_index);
            continue;
        }
        defined += 1;
        assert_eq!(m.reference_index.map(|r| r as f64 + 1.0), Some(idx), "query {}: reference differs", m.query_index);
        let e = (m.score.unwrap() - ratio).abs();
        assert!(e <= tolerance, "query {}: score {} vs OpenSeqSLAM's {ratio}", m.query_index, m.score.unwrap());
        worst = worst.max(e);
    }
    (defined, worst)
}
