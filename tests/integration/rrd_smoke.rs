//! Smoke test of the Rerun writer: a small synthetic run becomes a non-empty `.rrd`.
#![cfg(feature = "rerun")]

use semseq::attributes::SourceKind;
use semseq::output::rrd::{write_rrd, AttributeOrigin, RrdError, RrdInput};
use semseq::pipeline::{AttributeMatrix, MethodResult, PipelineResult, SegmentationResult, TraversalView};
use semseq::types::{GreyImage, Match, Matrix, Method, Segment};

const N_REF: usize = 12;
const N_QUERY: usize = 10;

fn images(n: usize, seed: u8) -> Vec<GreyImage> {
    (0..n)
        .map(|i| {
            let px = (0..8 * 6).map(|p| (p as u8).wrapping_mul(7).wrapping_add(i as u8 * 13 + seed)).collect();
            GreyImage::new(8, 6, px)
        })
        .collect()
}

fn matrix(f: impl Fn(usize, usize) -> f32) -> Matrix {
    let mut m = Matrix::zeros(N_REF, N_QUERY);
    for q in 0..N_QUERY {
        for r in 0..N_REF {
            m.data[q * N_REF + r] = f(r, q);
        }
    }
    m
}

fn matches(offset: usize) -> Vec<Match> {
    (0..N_QUERY)
        .map(|q| {
            let defined = (1..N_QUERY - 1).contains(&q);
            Match {
                query_index: q,
                // One match past the last reference frame, as the openseqslam preset can report.
                reference_index: defined.then_some(if q == 5 { N_REF + 1 } else { q + offset }),
                score: defined.then_some(0.5 + q as f64 / 100.0),
                accepted: defined && q % 3 != 0,
            }
        })
        .collect()
}

fn run() -> PipelineResult {
    let difference = matrix(|r, q| if (r, q) == (3, 3) { f32::NAN } else { (r as f32 - q as f32).abs() });
    let segments = vec![
        Segment { id: 0, label: 0, start: 0, end: 3 },
        Segment { id: 1, label: 2, start: 4, end: 7 },
        Segment { id: 2, label: 0, start: 8, end: 11 },
    ];
    let labels = segments.iter().flat_map(|s| std::iter::repeat_n(s.label, s.len())).collect();
    PipelineResult {
        segmentation: Some(SegmentationResult {
            n_states: 3,
            labels,
            posterior: vec![0.9; N_REF],
            segments,
            log_likelihood: -12.5,
            means: vec![0.7, 0.2, 0.1, 0.3, 0.3, 0.4, 0.0, 0.1, 0.9],
            n_attributes: 3,
            model_selection: Vec::new(),
            merged_frames: 0,
            source: Default::default(),
        }),
        methods: vec![
            MethodResult {
                method: Method::Vanilla,
                enhanced: matrix(|r, q| difference.get(r, q) * 0.5),
                shift: 0.0,
                matches: matches(0),
                candidates: vec![Vec::new(); N_QUERY],
            },
            MethodResult {
                method: Method::Semantic,
                enhanced: matrix(|r, q| difference.get(r, q) * 2.0 - 1.0),
                shift: 0.0,
                matches: matches(1),
                candidates: vec![Vec::new(); N_QUERY],
            },
        ],
        difference,
    }
}

fn out_dir(name: &str) -> std::path::PathBuf {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn writes_a_non_empty_rrd() {
    let run = run();
    let (ref_images, query_images) = (images(N_REF, 0), images(N_QUERY, 100));
    let ref_times: Vec<u64> = (0..N_REF as u64).map(|i| 1_700_000_000_000_000_000 + i * 100_000_000).collect();
    let query_times: Vec<u64> = (0..N_QUERY as u64).map(|i| 1_700_000_100_000_000_000 + i * 120_000_000).collect();
    // Two attributes named alike (one entity each), one constant (not plotted).
    let attribute_labels: Vec<String> = ["road", "road", "vegetation"].map(String::from).to_vec();
    let values: Vec<f64> = (0..N_REF).flat_map(|r| [r as f64 / 12.0, 1.0 - r as f64 / 12.0, 0.5]).collect();
    let source = SourceKind::Model("tiny.onnx".into());
    let input = RrdInput {
        difference_source: None,
        reference: TraversalView { log_times: &ref_times, images: &ref_images },
        query: TraversalView { log_times: &query_times, images: &query_images },
        run: &run,
        attribute_labels: Some(&attribute_labels),
        attributes: Some(AttributeMatrix { values: &values, dims: 3 }),
        attribute_origin: Some(AttributeOrigin {
            source: &source,
            topic: "(model:tiny.onnx)",
            model: Some(("tiny.onnx", "4ed2718b2156f98865723f0cedae410007d908161fc631e7b8cd0747a44f6d71")),
        }),
        window: 4,
        ground_truth: None,
        evaluations: &[],
        pr_figure: None,
        max_side: 2048,
        recording_id: "semseq-smoke-0001",
    };
    let path = out_dir("rrd_smoke").join("semseq.rrd");
    let _ = std::fs::remove_file(&path);
    write_rrd(&path, &input).unwrap();
    let len = std::fs::metadata(&path).unwrap().len();
    assert!(len > 0, "empty rrd");

    // Without segmentation or attribute labels (the plot in the reference tab), still fine; and
    // without attributes at all.
    let mut plain = run.clone();
    plain.segmentation = None;
    let input = RrdInput { run: &plain, attribute_labels: None, ..input };
    let path = out_dir("rrd_smoke").join("plain.rrd");
    write_rrd(&path, &input).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > 0);
    let input = RrdInput { attributes: None, attribute_origin: None, ..input };
    let path = out_dir("rrd_smoke").join("plain-no-attributes.rrd");
    write_rrd(&path, &input).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > 0);
}

#[test]
fn inconsistent_input_is_an_error() {
    let run = run();
    let (ref_images, query_images) = (images(N_REF, 0), images(N_QUERY, 100));
    let ref_times = vec![0u64; N_REF];
    let query_times = vec![0u64; N_QUERY - 1];
    let input = RrdInput {
        difference_source: None,
        reference: TraversalView { log_times: &ref_times, images: &ref_images },
        query: TraversalView { log_times: &query_times, images: &query_images },
        run: &run,
        attribute_labels: None,
        attributes: None,
        attribute_origin: None,
        window: 4,
        ground_truth: None,
        evaluations: &[],
        pr_figure: None,
        max_side: 2048,
        recording_id: "semseq-smoke-bad",
    };
    let path = out_dir("rrd_smoke").join("bad.rrd");
    let _ = std::fs::remove_file(&path);
    assert!(matches!(write_rrd(&path, &input), Err(RrdError::Input(_))));
    assert!(!path.exists(), "nothing is written for invalid input");
}
