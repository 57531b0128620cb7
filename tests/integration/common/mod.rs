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
