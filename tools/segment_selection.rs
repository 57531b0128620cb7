//! Measures the rules `--states auto` could choose N by, on data with a known segmentation and
//! on real traversals without one; prints the table quoted in docs/pipeline.md ("Choosing N").
//!
//! ```text
//! cargo run --no-default-features --example segment-selection            # everything
//! cargo run --no-default-features --example segment-selection -- --quick # fewer synthetic seeds
//! ```
//!
//! Run from the repository root: it reads `../shared/reference/hmm`, `fixtures/`,
//! `../shared/data/corridor` and `../shared/data/nordland-64x32` (skipped with a notice when
//! absent). Candidate rules: lowest BIC, lowest ICL-BIC, the highest held-out log-likelihood on 5
//! contiguous folds, and on 5 folds of interleaved 20-frame blocks; `cap16` is the old rule
//! (lowest BIC among N whose runs are all at least 16 frames). Every rule is followed by the
//! default flicker removal (runs shorter than L = 4 frames merged); the last two columns are
//! `cv5x20` with L = 1 (no merging) and L = 16 (the old default, ds). Cells: chosen N, number of
//! segments, adjusted Rand index and boundary F1 (+-2 frames) against the truth, or the shortest
//! segment where there is no truth.

use std::path::Path;

use semseq::attributes::SourceKind;
use semseq::input::{read_traversal, ReadOptions};
use semseq::params::{Params, Preset};
use semseq::segment::hmm::{self, HmmFit, HmmParams};
use semseq::segment::select::{heldout_log_likelihood, icl};
use semseq::segment::synthetic::{
    adjusted_rand_index, boundaries, boundary_f1, generate, random_run_lengths, DriveSpec,
};
use semseq::segment::{merge_runs, segments_from_labels, FlickerRule};

const MAX_STATES: usize = 8;
const RULES: [&str; 5] = ["bic", "icl", "cv5", "cv5x20", "cap16"];

struct Data {
    name: String,
    x: Vec<f64>,
    d: usize,
    truth: Option<Vec<usize>>,
}

/// Per N: the fit on all frames and its scores.
struct Row {
    fit: HmmFit,
    bic: f64,
    icl: f64,
    cv: f64,
    cvb: f64,
    shortest: usize,
}

fn rows_of(data: &Data) -> Vec<Row> {
    let t = data.x.len() / data.d;
    let mut rows = Vec::new();
    for n in 1..=MAX_STATES {
        let p = HmmParams { n_states: n, seed: 2017, ..HmmParams::default() };
        let Ok(fit) = hmm::fit(&data.x, t, data.d, &p) else { break };
        let cv = heldout_log_likelihood(&data.x, t, data.d, &p, 5, None).unwrap_or(f64::NEG_INFINITY);
        let cvb = heldout_log_likelihood(&data.x, t, data.d, &p, 5, Some(20)).unwrap_or(f64::NEG_INFINITY);
        let shortest = segments_from_labels(&fit.labels).iter().map(|s| s.len()).min().unwrap_or(0);
        rows.push(Row { bic: hmm::bic(&fit, t), icl: icl(&fit, t), cv, cvb, shortest, fit });
    }
    rows
}

fn pick(rows: &[Row], rule: &str) -> usize {
    let argmin =
        |f: &dyn Fn(&Row) -> f64| (0..rows.len()).min_by(|&a, &b| f(&rows[a]).total_cmp(&f(&rows[b]))).unwrap();
    match rule {
        "bic" => argmin(&|r| r.bic),
        "icl" => argmin(&|r| r.icl),
        "cv5" => argmin(&|r| -r.cv),
        "cv5x20" => argmin(&|r| -r.cvb),
        _ => {
            let cap = rows.iter().rposition(|r| r.fit.model.n_states == 1 || r.shortest >= 16).unwrap_or(0);
            (0..=cap).min_by(|&a, &b| rows[a].bic.total_cmp(&rows[b].bic)).unwrap()
        }
    }
}

/// (segments, shortest, ARI, boundary F1) of a fit after flicker removal.
fn quality(fit: &HmmFit, truth: Option<&[usize]>, rule: FlickerRule) -> (usize, usize, Option<(f64, f64)>) {
    let labels = merge_runs(&fit.labels, &fit.posteriors, fit.model.n_states, rule);
    let segs = segments_from_labels(&labels);
    let shortest = segs.iter().map(|s| s.len()).min().unwrap_or(0);
    let q = truth.map(|tr| (adjusted_rand_index(&labels, tr), boundary_f1(&boundaries(&labels), &boundaries(tr), 2)));
    (segs.len(), shortest, q)
}

const DEFAULT_FLICKER: FlickerRule = FlickerRule { min_len: 4, uncertain_len: 0, min_confidence: 0.0 };

fn print_data(data: &Data) {
    let rows = rows_of(data);
    let t = data.x.len() / data.d;
    let truth_segs = data.truth.as_ref().map(|tr| segments_from_labels(tr).len());
    let head = match truth_segs {
        Some(s) => format!("{} (T {t}, D {}, {s} true segments)", data.name, data.d),
        None => format!("{} (T {t}, D {}, no truth)", data.name, data.d),
    };
    let cells: Vec<String> = RULES
        .iter()
        .map(|rule| {
            let k = pick(&rows, rule);
            let (segs, shortest, q) = quality(&rows[k].fit, data.truth.as_deref(), DEFAULT_FLICKER);
            match q {
                Some((ari, f1)) => format!("N {} / {segs} seg / ARI {ari:.2} / bF1 {f1:.2}", k + 1),
                None => format!("N {} / {segs} seg / shortest {shortest}", k + 1),
            }
        })
        .collect();
    let k = pick(&rows, "cv5x20");
    let flicker: Vec<String> = [1, 16]
        .iter()
        .map(|&min_len| {
            let rule = FlickerRule { min_len, ..DEFAULT_FLICKER };
            let (segs, shortest, q) = quality(&rows[k].fit, data.truth.as_deref(), rule);
            match q {
                Some((ari, f1)) => format!("{segs} seg / ARI {ari:.2} / bF1 {f1:.2}"),
                None => format!("{segs} seg / shortest {shortest}"),
            }
        })
        .collect();
    println!("| {head} | {} | {} |", cells.join(" | "), flicker.join(" | "));
}

fn read_csv(path: &Path) -> Option<(Vec<f64>, usize)> {
    let text = std::fs::read_to_string(path).ok()?;
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect();
    let d = rows[0].len();
    Some((rows.concat(), d))
}

fn hmmlearn_sets() -> Vec<Data> {
    let dir = Path::new("../shared/reference/hmm");
    let Ok(truth) = std::fs::read_to_string(dir.join("truth.json")) else {
        eprintln!("skipping the hmmlearn fixtures: {} not found", dir.display());
        return Vec::new();
    };
    let truth: serde_json::Value = serde_json::from_str(&truth).unwrap();
    let labels: Vec<usize> = truth["labels"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
    ["data.csv", "data_hard.csv", "data_ar.csv"]
        .iter()
        .filter_map(|f| {
            let (x, d) = read_csv(&dir.join(f))?;
            Some(Data { name: format!("hmmlearn {f}"), x, d, truth: Some(labels.clone()) })
        })
        .collect()
}

fn fixture() -> Data {
    let params = Params::preset(Preset::Paper);
    let opts = ReadOptions { need_attributes: true, every: 1, ..ReadOptions::default() };
    let r = read_traversal(Path::new("fixtures/reference.mcap"), &opts, &params.preprocess).unwrap();
    let a = r.attributes.unwrap();
    let text = std::fs::read_to_string("fixtures/segments.csv").unwrap();
    let mut names: Vec<String> = Vec::new();
    let truth = text
        .lines()
        .skip(1)
        .filter(|l| !l.is_empty())
        .map(|l| {
            let env = l.split_once(',').unwrap().1.to_string();
            names.iter().position(|n| *n == env).unwrap_or_else(|| {
                names.push(env);
                names.len() - 1
            })
        })
        .collect();
    Data { name: "fixture (recorded)".into(), x: a.values, d: a.dims, truth: Some(truth) }
}

fn image_statistics(name: &str, folder: &str, glob: &str, last: Option<usize>) -> Option<Data> {
    let folder = Path::new(folder);
    if !folder.exists() {
        eprintln!("skipping {name}: {} not found", folder.display());
        return None;
    }
    let tmp = std::env::temp_dir().join(format!("semseq-selection-{}-{name}.mcap", std::process::id()));
    let mut opts = semseq::command::import::ImportOptions::new(folder, &tmp);
    opts.glob = Some(glob.into());
    opts.force = true;
    semseq::command::import::import_folder(&opts).unwrap();
    let params = Params::preset(Preset::Paper);
    let tr = read_traversal(&tmp, &ReadOptions { every: 1, ..ReadOptions::default() }, &params.preprocess).unwrap();
    let _ = std::fs::remove_file(&tmp);
    let a = SourceKind::ImageStatistics.source(None, None, &Default::default()).unwrap().compute(&tr).unwrap();
    let mut x = a.values;
    if let Some(n) = last {
        x.truncate(n * a.dims);
    }
    Some(Data { name: format!("{name} (image-statistics)"), x, d: a.dims, truth: None })
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    println!("| data | {} | cv5x20, L = 1 | cv5x20, L = 16 |", RULES.join(" | "));
    println!("|---|{}", "---|".repeat(RULES.len() + 2));
    for data in hmmlearn_sets() {
        print_data(&data);
    }
    print_data(&fixture());
    // The Gardens-Point-style case of issue 12: 4 categories, 11 runs of 6..46 frames, 20-D.
    for seed in 1..=3 {
        let spec = DriveSpec {
            categories: 4,
            dims: 20,
            run_lengths: vec![46, 12, 30, 6, 40, 18, 25, 9, 35, 14, 22],
            sigma: 0.08,
            rho: 0.0,
            seed,
        };
        let dr = generate(&spec);
        print_data(&Data {
            name: format!("GP-style 4 cat, 11 runs 6..46, seed {seed}"),
            x: dr.values,
            d: 20,
            truth: Some(dr.labels),
        });
    }
    let seeds: Vec<u64> = if quick { vec![1] } else { vec![1, 2] };
    for &rho in &[0.0, 0.9] {
        for &d in &[20usize, 102] {
            for k in [2usize, 3, 4, 6] {
                for &seed in &seeds {
                    let runs = random_run_lengths(2 * k + 3, 5, 60, seed * 100 + k as u64);
                    let spec = DriveSpec { categories: k, dims: d, run_lengths: runs, sigma: 0.08, rho, seed };
                    let dr = generate(&spec);
                    let name = format!("synthetic K {k} D {d} rho {rho} seed {seed}");
                    print_data(&Data { name, x: dr.values, d, truth: Some(dr.labels) });
                }
            }
        }
    }
    let corridor = image_statistics("Corridor", "../shared/data/corridor/ref", "*.jpg", None);
    let nordland =
        image_statistics("Nordland summer, first 1000", "../shared/data/nordland-64x32/summer", "*.png", Some(1000));
    for data in [corridor, nordland].into_iter().flatten() {
        print_data(&data);
    }
}
