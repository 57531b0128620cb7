//! OpenSeqSLAM where the drive stands still: the `openseqslam` preset against OpenSeqSLAM's own
//! outputs (Octave run of the 2013 MATLAB code, `../shared/reference/openseqslam-stationary`)
//! on 200 Nordland frames per side whose first 17 are identical on both sides. Windows of D are
//! then constant, and MATLAB's `single` arithmetic decides which enhanced values are NaN.

use std::path::{Path, PathBuf};

use crate::common;

use semseq::command::run::{execute, RunConfig, RunReport};
use semseq::params::{Params, Preset};
use semseq::types::Method;

/// Frame k of a side: `images-<20010 + 10 k>.png`, except frames 0..=16, all `images-20010.png`
/// (the reference's README).
fn frames(data: &Path, season: &str) -> Vec<PathBuf> {
    (0..200usize)
        .map(|k| {
            let index = if k <= 16 { 20010 } else { 20010 + 10 * k };
            data.join(season).join(format!("images-{index:05}.png"))
        })
        .collect()
}

fn run(dir: &Path, data: &Path, preset: Preset) -> RunReport {
    let (reference, query) = (dir.join("summer.mcap"), dir.join("winter.mcap"));
    if !reference.exists() {
        common::pack_images(&frames(data, "summer"), &reference, 1_000_000_000);
        common::pack_images(&frames(data, "winter"), &query, 1_000_000_000);
    }
    let out = dir.join(format!("out-{preset:?}"));
    execute(&RunConfig::new(reference, query, out, vec![Method::Vanilla], Params::preset(preset))).unwrap()
}

#[test]
fn openseqslam_preset_reproduces_openseqslam_standing_still() {
    let (Some(data), Some(reference)) =
        (common::shared("data/nordland-64x32"), common::shared("reference/openseqslam-stationary"))
    else {
        return;
    };
    let dir = common::temp_dir("oss-stationary");
    let report = run(&dir, &data, Preset::Openseqslam);
    assert_eq!((report.reference_frames, report.query_frames), (200, 200));
    let method = &report.result.methods[0];

    // The enhanced matrix after the global-minimum shift: NaN exactly where OpenSeqSLAM has NaN
    // (1064 entries, all in reference rows 0..=11), every other value to float precision.
    let dd = common::read_csv_gz(&reference.join("DD.csv.gz"));
    let (mut nan, mut worst) = (0, 0f64);
    for (i, row) in dd.iter().enumerate() {
        for (j, &want) in row.iter().enumerate() {
            let got = method.enhanced.get(i, j) as f64;
            assert_eq!(got.is_nan(), want.is_nan(), "NaN differs at reference {i}, query {j}: {got} vs {want}");
            if want.is_nan() {
                assert!(i <= 11, "a NaN outside the standing-still rows: reference {i}, query {j}");
                nan += 1;
            } else {
                worst = worst.max((got - want).abs() / want.abs().max(1.0));
            }
        }
    }
    println!("DD: {nan} NaN as OpenSeqSLAM, max error {worst:e}");
    assert_eq!(nan, 1064);
    assert!(worst < 1e-8, "enhanced matrix differs from OpenSeqSLAM: max error {worst}");

    // Every match: the same reference and the same score, undefined where OpenSeqSLAM's is.
    let want = common::openseqslam_matches(&reference);
    assert_eq!(want.len(), 200);
    let (defined, worst) = common::assert_matches_openseqslam(&method.matches, &want, 1e-6);
    println!("matches: {defined} of {defined} defined matches and scores equal, max score error {worst:e}");
    assert_eq!(defined, 190);
    // Accepted at 0.9 exactly where OpenSeqSLAM's ratio is at most 0.9.
    let accepted: Vec<usize> = method.matches.iter().filter(|m| m.accepted).map(|m| m.query_index).collect();
    let oss: Vec<usize> = want.iter().enumerate().filter(|(_, (_, r))| *r <= 0.9).map(|(q, _)| q).collect();
    assert_eq!(accepted, oss);
    let _ = std::fs::remove_dir_all(&dir);
}

/// What the `paper` preset (f64; a constant window's z-score 0 instead of NaN; ds 16) does on
/// the same input, as docs/fidelity.md states it: no NaN anywhere, and no standing-still query
/// (0..=16) accepted. The counts are a regression golden (measured with this code).
#[test]
fn paper_preset_standing_still() {
    let Some(data) = common::shared("data/nordland-64x32") else { return };
    let dir = common::temp_dir("paper-stationary");
    let report = run(&dir, &data, Preset::Paper);
    let method = &report.result.methods[0];
    assert!(method.enhanced.data.iter().all(|v| !v.is_nan()), "paper: no NaN in the enhanced matrix");
    for m in method.matches.iter().filter(|m| m.query_index <= 16) {
        assert!(!m.accepted, "paper: standing-still query {} accepted: {m:?}", m.query_index);
        if let Some(score) = m.score {
            assert!(score > 0.97, "paper: query {} ratio {score}", m.query_index);
        }
    }
    let defined = method.matches.iter().filter(|m| m.score.is_some()).count();
    let accepted = method.matches.iter().filter(|m| m.accepted).count();
    println!("paper: {defined} defined matches, {accepted} accepted");
    assert_eq!(defined, 184, "ds 16: queries 8..=191 (regression golden)");
    let _ = std::fs::remove_dir_all(&dir);
}
