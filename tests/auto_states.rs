//! `--states auto` (BIC over N = 1..=Nmax capped by the minimum segment length) on data with a
//! known number of regimes.

mod common;

use semseq::pipeline::choose_states;
use semseq::segment::hmm::HmmParams;
use semseq::segment::segments_from_labels;

/// `../shared/reference/hmm/data.csv`: 300 frames x 102 attributes, 3 regimes in 4 runs
/// ([0,110) regime 0, [110,180) 1, [180,250) 2, [250,300) 0). BIC picks 3.
#[test]
fn three_regimes_give_three_states() {
    let Some(dir) = common::shared("reference/hmm") else { return };
    let text = std::fs::read_to_string(dir.join("data.csv")).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect();
    let (t, d) = (rows.len(), rows[0].len());
    let (fit, table) = choose_states(&rows.concat(), t, d, &HmmParams::default(), 8, 16).unwrap();
    assert_eq!(fit.model.n_states, 3, "{table:?}");
    let bounds: Vec<usize> = segments_from_labels(&fit.labels).iter().skip(1).map(|s| s.start).collect();
    assert_eq!(bounds, vec![110, 180, 250]);
    assert_eq!(table.len(), 8);
}

/// Synthetic frames: 4 well-separated regimes, one of which is a 6-frame burst. Without a minimum
/// length BIC takes 4 states; a minimum of 10 frames caps N below the fit with the burst.
#[test]
fn the_minimum_segment_length_caps_n() {
    let mut state = 12345u64;
    let mut noise = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1
    };
    let d = 4;
    let regimes = [[0.1, 0.1, 0.9, 0.5], [0.9, 0.2, 0.1, 0.5], [0.5, 0.9, 0.5, 0.1], [0.1, 0.9, 0.1, 0.9]];
    let layout = [(0, 60), (1, 50), (3, 6), (2, 60), (0, 40)];
    let mut x = Vec::new();
    for &(r, len) in &layout {
        for _ in 0..len {
            x.extend(regimes[r].iter().map(|m| m + noise()));
        }
    }
    let t = x.len() / d;
    let (free, _) = choose_states(&x, t, d, &HmmParams::default(), 6, 0).unwrap();
    assert_eq!(free.model.n_states, 4);
    let (capped, table) = choose_states(&x, t, d, &HmmParams::default(), 6, 10).unwrap();
    assert_eq!(capped.model.n_states, 3, "{table:?}");
    assert!(segments_from_labels(&capped.labels).iter().all(|s| s.len() >= 10));
}
