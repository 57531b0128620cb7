//! The source crop (`semseq import --crop`, `semseq run --source-crop`): each decoded frame is
//! cropped before the resize. Checked against frames cropped independently (the `image` crate's
//! `crop_imm` on the files before import): every match, score and matrix row the same.

use crate::common;

use std::path::{Path, PathBuf};

use semseq::rng::SplitMix64;

use common::{arg as s, semseq, semseq_ok as ok};

/// The crop used throughout: 64x32 out of 96x64, so that the cropped frame needs no resize.
const RECT: [u32; 4] = [8, 4, 71, 35];
const CROP: &str = "8,4,71,35";

/// A 96x64 traversal of 40 frames: a textured route (a random walk of blocks) whose border
/// changes independently of the centre, so that cropping changes D. `seed` varies the noise.
fn frames(seed: u64) -> Vec<image::GrayImage> {
    let mut world = SplitMix64::new(7);
    let texture: Vec<u8> = (0..200 * 64).map(|_| (world.next_u64() % 256) as u8).collect();
    let mut noise = SplitMix64::new(seed);
    (0..40)
        .map(|k| {
            image::GrayImage::from_fn(96, 64, |x, y| {
                let inside = (RECT[0]..=RECT[2]).contains(&x) && (RECT[1]..=RECT[3]).contains(&y);
                let v = texture[(y as usize) * 200 + (x as usize + 3 * k) % 200] as u64;
                let n = noise.next_u64() % if inside { 24 } else { 255 };
                image::Luma([((v + n) % 256) as u8])
            })
        })
        .collect()
}

/// Write `frames` (cropped to RECT when `crop`) as numbered PNGs.
fn folder(dir: &Path, name: &str, frames: &[image::GrayImage], crop: bool) -> PathBuf {
    let folder = dir.join(name);
    std::fs::create_dir_all(&folder).unwrap();
    for (k, f) in frames.iter().enumerate() {
        let img = if crop {
            image::imageops::crop_imm(f, RECT[0], RECT[1], RECT[2] - RECT[0] + 1, RECT[3] - RECT[1] + 1).to_image()
        } else {
            f.clone()
        };
        img.save(folder.join(format!("{k:03}.png"))).unwrap();
    }
    folder
}

fn import(folder: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec!["import", s(folder), "-o", s(out)];
    args.extend(extra);
    ok(&args);
}

fn run(reference: &Path, query: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["run", "--reference", s(reference), "--query", s(query), "--out", s(out), "--no-rrd"];
    args.extend(["--method", "vanilla", "--ds", "6"]);
    args.extend(extra);
    ok(&args)
}

/// `semseq diff` of two outputs, ignoring what only names the inputs.
fn diff(a: &Path, b: &Path) -> (Option<i32>, String) {
    let mut args = vec!["diff".to_string(), s(a).to_string(), s(b).to_string()];
    for key in ["reference_file", "query_file", "reference_source_crop", "query_source_crop"] {
        args.push(format!("--ignore-metadata={key}"));
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = semseq(&args);
    (o.status.code(), String::from_utf8_lossy(&o.stdout).into_owned())
}

#[test]
fn a_recorded_or_given_source_crop_equals_frames_cropped_before_import() {
    let dir = common::temp_dir("source-crop");
    let (rf, qf) = (frames(1), frames(2));
    let r = |name: &str| dir.join(name);
    // Cropped independently, before import.
    import(&folder(&dir, "ref-cut", &rf, true), &r("ref-cut.mcap"), &[]);
    import(&folder(&dir, "query-cut", &qf, true), &r("query-cut.mcap"), &[]);
    // Whole frames, the crop recorded by import.
    let (ref_whole, query_whole) = (folder(&dir, "ref", &rf, false), folder(&dir, "query", &qf, false));
    import(&ref_whole, &r("ref-crop.mcap"), &["--crop", CROP]);
    import(&query_whole, &r("query-crop.mcap"), &["--crop", CROP]);
    // Whole frames, nothing recorded.
    import(&ref_whole, &r("ref.mcap"), &[]);
    import(&query_whole, &r("query.mcap"), &[]);

    run(&r("ref-cut.mcap"), &r("query-cut.mcap"), &r("out-cut"), &[]);
    run(&r("ref-crop.mcap"), &r("query-crop.mcap"), &r("out-recorded"), &[]);
    run(&r("ref.mcap"), &r("query.mcap"), &r("out-given"), &["--source-crop", CROP]);
    run(&r("ref-crop.mcap"), &r("query-crop.mcap"), &r("out-none"), &["--source-crop", "none"]);
    run(&r("ref.mcap"), &r("query.mcap"), &r("out-whole"), &[]);

    for name in ["out-recorded", "out-given"] {
        let (code, text) = diff(&r("out-cut"), &r(name));
        assert_eq!(code, Some(0), "{name} differs from frames cropped before import:\n{text}");
    }
    let (code, text) = diff(&r("out-whole"), &r("out-none"));
    assert_eq!(code, Some(0), "--source-crop none must read the whole frames:\n{text}");
    let (code, text) = diff(&r("out-cut"), &r("out-whole"));
    assert_eq!(code, Some(1), "cropping must change this traversal's D:\n{text}");
    // The run records the crop it applied.
    let meta = semseq::input::outdir::read_output(&r("out-recorded")).unwrap().metadata.unwrap();
    assert_eq!((meta["reference_source_crop"].as_str(), meta["query_source_crop"].as_str()), (CROP, CROP));
    let meta = semseq::input::outdir::read_output(&r("out-none")).unwrap().metadata.unwrap();
    assert!(!meta.contains_key("reference_source_crop"), "{meta:?}");

    // A crop that does not fit the frames is an input error naming it.
    let o = semseq(&[
        "run",
        "--reference",
        s(&r("ref.mcap")),
        "--query",
        s(&r("query.mcap")),
        "--out",
        s(&r("out-bad")),
        "--no-rrd",
        "--method",
        "vanilla",
        "--source-crop",
        "0,0,96,10",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("source crop 0,0,96,10 does not fit the 96x64 frame"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
