//! Sharded runs (`semseq run --query-shard K/N`, `semseq merge`): the merged sidecars are the
//! one-process run's, byte for byte, for any split of the queries; bad merges are refused with
//! nothing written.

use crate::common;

use std::path::{Path, PathBuf};

use semseq::command::merge::{execute as merge, MergeConfig};
use semseq::command::run::{execute, RunConfig};
use semseq::output::rows::RowsMode;
use semseq::params::{Params, Preset};
use semseq::types::Method;

fn config(out: PathBuf, methods: Vec<Method>, preset: Preset) -> RunConfig {
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    RunConfig::new(fx.join("reference.mcap"), fx.join("query.mcap"), out, methods, Params::preset(preset))
}

/// Shard k of n of `base` into `dir/part-k`, for every k; the part directories.
fn shards(base: &RunConfig, dir: &Path, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|k| {
            let out = dir.join(format!("part-{k}"));
            let report = execute(&RunConfig { out: out.clone(), query_shard: Some((k, n)), ..base.clone() }).unwrap();
            assert_eq!(report.shard.as_ref().map(|s| (s.0, s.1)), Some((k, n)));
            out
        })
        .collect()
}

fn assert_same_files(a: &Path, b: &Path, what: &str) {
    for f in ["reference.semseq.mcap", "query.semseq.mcap"] {
        let (x, y) = (std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap());
        assert!(x == y, "{what}: {f} differs ({} and {} bytes)", x.len(), y.len());
    }
}

/// Every split: one shard, uneven shards (276 queries in 5); both methods, both presets, with
/// rows and without; the parts given in any order.
#[test]
fn merged_shards_are_the_one_process_run_byte_for_byte() {
    let dir = common::temp_dir("shards");
    let cases: [(Vec<Method>, Preset, RowsMode, &[usize]); 2] = [
        (vec![Method::Vanilla, Method::Semantic], Preset::Paper, RowsMode::Pooled, &[1, 5]),
        (vec![Method::Vanilla, Method::Semantic], Preset::Openseqslam, RowsMode::None, &[3]),
    ];
    for (c, (methods, preset, rows, counts)) in cases.into_iter().enumerate() {
        let base = RunConfig { difference_rows: rows, ..config(dir.join(format!("one-{c}")), methods, preset) };
        check_splits(&base, &dir, &format!("case {c}"), counts);
    }
}

/// The one-process run of `base`, then `base` split into each of `counts` shards and merged: the
/// same files.
fn check_splits(base: &RunConfig, dir: &Path, what: &str, counts: &[usize]) {
    execute(base).unwrap();
    for &n in counts {
        let mut parts = shards(base, &dir.join(format!("parts-{what}-{n}")), n);
        parts.reverse();
        let out = dir.join(format!("merged-{what}-{n}"));
        let report = merge(&MergeConfig { parts, out: out.clone(), force: false }).unwrap();
        assert_eq!(report.shards, n);
        assert_same_files(&base.out, &out, &format!("{what}, {n} shards"));
    }
}

/// Small shards on 24 queries (`--query-range 0..24`): shards smaller than ds (7 shards of 3 or
/// 4 queries, ds = 10: each needs context from its neighbours), shards of one query and empty
/// ones (30 shards).
#[test]
fn shards_smaller_than_ds_of_one_query_and_empty() {
    let dir = common::temp_dir("shards-small");
    let mut base = config(dir.join("one"), vec![Method::Vanilla], Preset::Openseqslam);
    base.query.window = Some(
        semseq::input::container::window::TimeWindow::parse("0..24", semseq::setting::Setting::QueryRange).unwrap(),
    );
    check_splits(&base, &dir, "small", &[7, 30]);
    let meta = std::fs::read(dir.join("one/query.semseq.mcap")).unwrap();
    assert!(String::from_utf8_lossy(&meta).contains("query_range"), "the window is in the metadata");
}

/// Refused, naming the part, with nothing written: K >= N; a shard missing; a shard twice; a part
/// of a different run; a directory that is not a part; a part whose rows are cut off.
#[test]
fn bad_merges_are_refused_and_write_nothing() {
    let dir = common::temp_dir("shards-bad");
    let base = config(dir.join("unused"), vec![Method::Vanilla], Preset::Paper);
    let err = execute(&RunConfig { query_shard: Some((3, 3)), ..base.clone() }).unwrap_err();
    assert!(err.to_string().contains("3/3: expected K/N with 0 <= K < N"), "{err}");
    assert!(!dir.join("unused").exists());
    let parts = shards(&base, &dir.join("parts"), 3);
    let other = dir.join("other");
    let mut changed = base.clone();
    changed.params.search.ds = 12;
    execute(&RunConfig { out: other.clone(), query_shard: Some((1, 3)), ..changed }).unwrap();
    let out = dir.join("out");
    let refused = |parts: Vec<PathBuf>, want: &str| {
        let err = merge(&MergeConfig { parts, out: out.clone(), force: false }).unwrap_err();
        assert!(err.to_string().contains(want), "{err}");
        assert!(!out.exists(), "nothing written ({want})");
    };
    refused(vec![parts[0].clone(), parts[2].clone()], "shard 1 of 3 missing");
    refused(vec![parts[0].clone(), parts[1].clone(), parts[1].clone(), parts[2].clone()], "shard 1/3 given twice");
    let different = vec![parts[0].clone(), other.clone(), parts[2].clone()];
    refused(different, "from a different run than");
    refused(vec![dir.join("parts")], "no part.json");
    refused(Vec::new(), "needs the part directories");
    // Rows cut off: the part's rows.bin one byte short.
    let rows = parts[2].join("rows.bin");
    let bytes = std::fs::read(&rows).unwrap();
    std::fs::write(&rows, &bytes[..bytes.len() - 1]).unwrap();
    refused(parts.clone(), "bytes of rows, expected");
    // And the error of a different run names the entry that differs.
    let err = merge(&MergeConfig { parts: vec![parts[0].clone(), other], out: out.clone(), force: false }).unwrap_err();
    assert!(err.to_string().contains("(metadata effective_ds: 12 here, 16 there)"), "{err}");
}

/// Through the binary: `--query-shard` needs `--no-rrd`, the flags are worded, exit 2.
#[test]
fn the_binary_words_shard_errors_with_flags() {
    let dir = common::temp_dir("shards-cli");
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let out = dir.join("p");
    let args = |extra: &[&str]| {
        let mut a = vec!["run", "--reference", common::arg(&r), "--query", common::arg(&q), "--out", common::arg(&out)];
        a.extend_from_slice(extra);
        common::semseq(&a)
    };
    let o = args(&["--query-shard", "0/2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--query-shard writes a partial output and no .rrd"), "{o:?}");
    let o = args(&["--query-shard", "2/x", "--no-rrd"]);
    assert_eq!(o.status.code(), Some(2));
    let o = args(&["--query-shard", "1/2", "--no-rrd"]);
    assert!(o.status.success(), "{o:?}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("shard 1/2: queries 138..276 of 276"), "{o:?}");
    let o = common::semseq(&["merge", common::arg(&out), "--out", common::arg(&dir.join("m"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("shard 0 of 2 missing"), "{o:?}");
}

/// The segmentation computed once (`--segment-only`) and handed to every shard
/// (`--segmentation-from`): the merged sidecars are still the one-process run's; a segmentation
/// made for another request is refused, naming the entry that differs.
#[test]
fn the_segmentation_is_computed_once_and_handed_to_every_shard() {
    let dir = common::temp_dir("shards-seg");
    let base = config(dir.join("one"), vec![Method::Vanilla, Method::Semantic], Preset::Paper);
    execute(&base).unwrap();
    let seg = dir.join("seg");
    let report = execute(&RunConfig { out: seg.clone(), segment_only: true, ..base.clone() }).unwrap();
    assert!(report.result.segmentation.is_some());
    assert!(seg.join("segmentation.bin").is_file() && seg.join("reference.semseq.mcap").is_file());
    assert!(!seg.join("query.semseq.mcap").exists(), "no D, no query sidecar");
    let parts: Vec<PathBuf> = (0..3)
        .map(|k| {
            let out = dir.join(format!("part-{k}"));
            let cfg = RunConfig {
                out: out.clone(),
                query_shard: Some((k, 3)),
                segmentation_from: Some(seg.clone()),
                ..base.clone()
            };
            execute(&cfg).unwrap();
            out
        })
        .collect();
    let out = dir.join("merged");
    merge(&MergeConfig { parts, out: out.clone(), force: false }).unwrap();
    assert_same_files(&base.out, &out, "segmentation handed over");
    // Made for another request: refused before anything is written.
    let mut other = base.clone();
    other.params.segment.min_segment = Some(9);
    let refused = dir.join("refused");
    let err = execute(&RunConfig {
        out: refused.clone(),
        query_shard: Some((0, 3)),
        segmentation_from: Some(seg.clone()),
        ..other
    })
    .unwrap_err();
    assert!(err.to_string().contains("made for another request: metadata"), "{err}");
    assert!(!refused.exists());
    // Not a segmentation directory; and without --query-shard.
    let err = execute(&RunConfig {
        out: refused.clone(),
        query_shard: Some((0, 3)),
        segmentation_from: Some(dir.join("part-0")),
        ..base.clone()
    })
    .unwrap_err();
    assert!(err.to_string().contains("not the output of semseq run --segment-only"), "{err}");
    let err = execute(&RunConfig { out: refused.clone(), segmentation_from: Some(seg), ..base.clone() }).unwrap_err();
    assert!(err.to_string().contains("is for the shards of a run"), "{err}");
    assert!(!refused.exists());
}
