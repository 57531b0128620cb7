//! The paper's claim on the committed fixture (its Fig. 6): the semantic method, normalising over
//! the HMM segment, does not depend on R, and beats vanilla SeqSLAM once R is large.

use std::path::Path;

use semseq::enhance::{enhance, Window};
use semseq::evaluate::evaluate;
use semseq::input::ground_truth::GroundTruthRows;
use semseq::input::{read_traversal, ReadOptions};
use semseq::params::{Params, Preset};
use semseq::pipeline::{segment_reference, AttributeMatrix};
use semseq::search::search;

#[test]
fn semantic_beats_vanilla_at_large_r_on_the_fixture() {
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let params = Params::preset(Preset::Paper);
    let need = ReadOptions { need_attributes: true, every: 1, ..ReadOptions::default() };
    let reference = read_traversal(fx.join("reference.mcap"), &need, &params.preprocess).unwrap();
    let query =
        read_traversal(fx.join("query.mcap"), &ReadOptions { every: 1, ..ReadOptions::default() }, &params.preprocess)
            .unwrap();
    let truth = GroundTruthRows::read(&fx.join("ground_truth.csv"))
        .unwrap()
        .within(query.log_times.len(), Some(reference.log_times.len()))
        .unwrap();
    let attrs = reference.attributes.as_ref().unwrap();

    // The segmentation recovers the seven environment runs of the route (tools/make_fixture.rs).
    let seg = segment_reference(AttributeMatrix { values: &attrs.values, dims: attrs.dims }, &params).unwrap();
    let spans: Vec<_> = seg.segments.iter().map(|s| (s.start, s.end)).collect();
    println!("segments {spans:?}");
    assert_eq!(seg.segments.len(), 7, "{spans:?}");

    // D depends on P only: compute it once for every R and method.
    let d = semseq::difference::difference_matrix(&reference.normalised, &query.normalised, params.difference.scale);
    let max_f1 = |window: Window| {
        let dd = enhance(&d, window, params.enhance.zero_variance, params.enhance.arithmetic);
        evaluate(&search(&dd, &params.search), &truth, params.tolerance, params.search.threshold).max_f1
    };
    let semantic = max_f1(Window::Segments(&seg.segments));
    println!("semantic max F1 {semantic:.3}");
    assert!(semantic > 0.85, "semantic max F1 {semantic}");
    let n = d.n_ref;
    // The README's table, to its three decimals, read from README.md (its values are a
    // regression golden: measured with this code).
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let row = |name: &str| -> Vec<String> {
        let line = text.lines().find(|l| l.starts_with(&format!("| {name} |"))).expect("the README's R table");
        line.split('|').map(str::trim).filter(|c| !c.is_empty()).skip(1).map(String::from).collect()
    };
    let (vanilla_row, semantic_row) = (row("vanilla max F1"), row("semantic max F1"));
    assert_eq!((vanilla_row.len(), semantic_row.len()), (6, 6), "{vanilla_row:?} {semantic_row:?}");
    assert!(semantic_row.iter().all(|v| *v == format!("{semantic:.3}")), "the README's semantic row {semantic_row:?}");
    let readme: Vec<(usize, String)> = [10, 20, 40, 80, 160, n].into_iter().zip(vanilla_row).collect();
    for (r, want) in readme {
        let vanilla = max_f1(Window::Fixed(r));
        println!("R = {r:>3}: vanilla max F1 {vanilla:.3}, semantic {semantic:.3}");
        assert_eq!(format!("{vanilla:.3}"), want, "R = {r}: the README's vanilla max F1");
        assert!(semantic > vanilla, "R = {r}: vanilla {vanilla} >= semantic {semantic}");
        if (40..=160).contains(&r) {
            assert!(semantic - vanilla > 0.1, "R = {r}: semantic {semantic} not clearly above vanilla {vanilla}");
        }
    }
}

#[test]
fn a_traversal_matched_against_itself_gives_the_diagonal() {
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let params = Params::preset(Preset::Paper);
    let opts = ReadOptions { need_attributes: true, every: 1, ..ReadOptions::default() };
    let r = read_traversal(fx.join("reference.mcap"), &opts, &params.preprocess).unwrap();
    let a = r.attributes.as_ref().unwrap();
    let attrs = AttributeMatrix { values: &a.values, dims: a.dims };
    let methods = [semseq::types::Method::Vanilla, semseq::types::Method::Semantic];
    let run = semseq::pipeline::run_pipeline(&r.normalised, &r.normalised, Some(attrs), &methods, &params).unwrap();
    let n = r.normalised.len();
    for q in 0..n {
        assert_eq!(run.difference.get(q, q), 0.0);
    }
    let h = semseq::search::effective_ds(params.search.ds) / 2;
    for m in &run.methods {
        for x in &m.matches[h..n - h] {
            assert_eq!(x.reference_index, Some(x.query_index), "{:?}: {x:?}", m.method);
        }
        let accepted = m.matches.iter().filter(|x| x.accepted).count();
        assert!(accepted as f64 > 0.9 * (n - 2 * h) as f64, "{:?}: only {accepted} accepted", m.method);
    }
}
