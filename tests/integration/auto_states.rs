//! `--states auto` (the held-out log-likelihood on 5 folds of interleaved 20-frame blocks) and
//! the default flicker removal (`--min-segment` 4), with default flags, on data with a known
//! segmentation: the hmmlearn fixtures, the Gardens-Point-style case of issue 12 and synthetic
//! drives with 5-frame runs. The measurements behind these are `tools/segment_selection.rs`.

use crate::common;

use semseq::params::{Params, Preset, SegmentParams};
use semseq::pipeline::{choose_states, segment_reference, AttributeMatrix, SegmentationResult};
use semseq::segment::segments_from_labels;
use semseq::segment::synthetic::{adjusted_rand_index, boundaries, generate, random_run_lengths, DriveSpec};

fn read_csv(name: &str) -> Option<(Vec<f64>, usize, usize)> {
    let dir = common::shared("reference/hmm")?;
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect();
    let (t, d) = (rows.len(), rows[0].len());
    Some((rows.concat(), t, d))
}

/// The default segmentation (`paper` preset, `--states auto`, default `--min-segment`).
fn default_segmentation(x: &[f64], d: usize) -> SegmentationResult {
    segment_reference(AttributeMatrix { values: x, dims: d }, &Params::preset(Preset::Paper)).unwrap()
}

fn starts(s: &SegmentationResult) -> Vec<usize> {
    s.segments.iter().skip(1).map(|s| s.start).collect()
}

/// `data.csv`: 300 frames x 102 attributes, 3 regimes in 4 runs ([0,110) regime 0, [110,180) 1,
/// [180,250) 2, [250,300) 0): 3 states, the true boundaries, no extra segment.
#[test]
fn three_regimes_give_three_states() {
    let Some((x, t, d)) = read_csv("data.csv") else { return };
    let (fit, table) = choose_states(&x, t, d, &SegmentParams::default().hmm(), 8).unwrap();
    assert_eq!(fit.model.n_states, 3, "{table:?}");
    assert_eq!(table.len(), 8);
    assert!(table.iter().all(|c| c.heldout.is_some()));
    let bounds: Vec<usize> = segments_from_labels(&fit.labels).iter().skip(1).map(|s| s.start).collect();
    assert_eq!(bounds, vec![110, 180, 250]);
    assert_eq!(starts(&default_segmentation(&x, d)), vec![110, 180, 250]);
}

/// `data_hard.csv` (noise sd 0.25, where N = 4 flickers into 56 runs): still 3 states and the
/// true boundaries. `data_ar.csv` (AR(1) noise, rho 0.9, where BIC falls all the way to N = 8):
/// the held-out rule does not over-segment; it takes 2 states, which merge regimes 1 and 2, so
/// the boundaries it finds are 2 of the 3 true ones.
#[test]
fn hard_and_correlated_fixtures_are_not_over_segmented() {
    let Some((x, _, d)) = read_csv("data_hard.csv") else { return };
    let s = default_segmentation(&x, d);
    assert_eq!((s.n_states, starts(&s)), (3, vec![110, 180, 250]));
    let Some((x, _, d)) = read_csv("data_ar.csv") else { return };
    let s = default_segmentation(&x, d);
    let found = starts(&s);
    println!("data_ar: N = {}, boundaries {found:?}", s.n_states);
    assert_eq!(s.n_states, 2);
    assert_eq!(found.len(), 2, "{found:?}");
    assert!(found.iter().all(|b| [110, 180, 250].iter().any(|t| b.abs_diff(*t) <= 2)), "{found:?}");
}

/// Issue 12's Gardens-Point-style case: 4 categories in 11 runs of 6..46 frames, 20-D, noise
/// sd 0.08. The old minimum-run cap gave one segment; the default flags give the 11 runs exactly.
#[test]
fn gardens_point_style_short_places_survive() {
    for seed in 1..=3 {
        let spec = DriveSpec {
            categories: 4,
            dims: 20,
            run_lengths: vec![46, 12, 30, 6, 40, 18, 25, 9, 35, 14, 22],
            sigma: 0.08,
            rho: 0.0,
            seed,
        };
        let drive = generate(&spec);
        let s = default_segmentation(&drive.values, 20);
        assert_eq!(s.n_states, 4, "seed {seed}");
        assert_eq!(starts(&s), boundaries(&drive.labels), "seed {seed}");
        assert_eq!(s.merged_frames, 0);
    }
}

/// Synthetic drives with K categories, runs of 5..60 frames (one of exactly 5), independent and
/// AR(1)-correlated (rho 0.9) noise: the default flags find K states and the true segments.
#[test]
fn synthetic_categories_with_short_runs_are_recovered() {
    for (k, d, rho) in [(2, 20, 0.0), (3, 102, 0.9), (4, 20, 0.9), (6, 20, 0.0)] {
        let runs = random_run_lengths(2 * k + 3, 5, 60, 100 + k as u64);
        assert!(runs.contains(&5));
        let drive = generate(&DriveSpec { categories: k, dims: d, run_lengths: runs, sigma: 0.08, rho, seed: 1 });
        let s = default_segmentation(&drive.values, d);
        let what = format!("K {k} D {d} rho {rho}");
        assert_eq!(s.n_states, k, "{what}");
        assert_eq!(starts(&s), boundaries(&drive.labels), "{what}");
        assert_eq!(adjusted_rand_index(&s.labels, &drive.labels), 1.0, "{what}");
    }
}
