//! Streaming mode (`--block-queries N`): the same matches and the same rows as the whole-matrix
//! run, for any block size, on the fixtures (both methods, both presets).

use crate::common;

use std::path::{Path, PathBuf};

use semseq::command::run::{execute, RunConfig};
use semseq::input::ground_truth::GroundTruthSource;
use semseq::output::rows::RowsMode;
use semseq::params::{Params, Preset};
use semseq::types::Method;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

fn config(out: PathBuf, preset: Preset, block_queries: Option<usize>) -> RunConfig {
    let fx = fixtures();
    RunConfig {
        ground_truth: Some(GroundTruthSource::File(fx.join("ground_truth.csv"))),
        block_queries,
        ..RunConfig::new(
            fx.join("reference.mcap"),
            fx.join("query.mcap"),
            out,
            vec![Method::Vanilla, Method::Semantic],
            Params::preset(preset),
        )
    }
}

/// (topic, log time, bytes) of every message but the matrices, in file order.
fn messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| !m.channel.topic.ends_with("_matrix"))
        .map(|m| (m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        .collect()
}

fn topics(path: &Path) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut t: Vec<String> = summary.channels.values().map(|c| c.topic.clone()).collect();
    t.sort();
    t
}

#[test]
fn streaming_gives_the_rows_and_matches_of_the_whole_matrix() {
    let dir = common::temp_dir("streaming");
    for (preset, blocks) in [(Preset::Openseqslam, &[1, 64][..]), (Preset::Paper, &[7][..])] {
        let whole = execute(&config(dir.join(format!("{preset:?}-whole")), preset, None)).unwrap();
        let want = messages(&dir.join(format!("{preset:?}-whole")).join("query.semseq.mcap"));
        let want_ref = messages(&dir.join(format!("{preset:?}-whole")).join("reference.semseq.mcap"));
        assert!(want.len() > 1000);
        for &block in blocks {
            let out = dir.join(format!("{preset:?}-{block}"));
            let streamed = execute(&config(out.clone(), preset, Some(block))).unwrap();
            for (a, b) in whole.result.methods.iter().zip(&streamed.result.methods) {
                assert_eq!(a.matches, b.matches, "{preset:?} block {block} {:?}", a.method);
            }
            assert_eq!(whole.evaluations.len(), streamed.evaluations.len());
            let got = messages(&out.join("query.semseq.mcap"));
            assert_eq!(got.len(), want.len(), "{preset:?} block {block}");
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(g == w, "{preset:?} block {block}: message {k} on {} differs", w.0);
            }
            // The same channels as the whole-matrix run; the same segments on the reference side.
            let whole_dir = dir.join(format!("{preset:?}-whole"));
            assert_eq!(topics(&out.join("query.semseq.mcap")), topics(&whole_dir.join("query.semseq.mcap")));
            assert!(messages(&out.join("reference.semseq.mcap")) == want_ref);
        }
    }
}

#[test]
fn streaming_refuses_matrix_images() {
    let dir = common::temp_dir("streaming-images");
    let mut cfg = config(dir.join("out"), Preset::Paper, Some(16));
    cfg.matrix_images = true;
    let err = execute(&cfg).unwrap_err();
    // The library names its fields; a front end words them (the binary as --matrix-images).
    assert!(err.to_string().contains("cannot write matrix_images"), "{err}");
    let worded = err.render(&|s| format!("<{}>", s.field()));
    assert!(worded.contains("<block_queries> (streaming)") && worded.contains("write <matrix_images>;"), "{worded}");
    assert!(!dir.join("out").exists());
}

#[test]
fn streaming_refuses_an_rrd() {
    let dir = common::temp_dir("streaming-rrd");
    let mut cfg = config(dir.join("out"), Preset::Paper, Some(16));
    cfg.rrd = true;
    let err = execute(&cfg).unwrap_err();
    // The library names its fields; a front end words them (the binary as --no-rrd).
    assert!(err.to_string().contains("add rrd = false"), "{err}");
    assert!(err.render(&|s| format!("<{}>", s.field())).ends_with("add <rrd = false>"), "{err}");
}

/// Every message of both sidecars, in file order (the matrices included).
fn all_messages(dir: &Path, file: &str) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(dir.join(file)).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .map(|m| (m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        .collect()
}

fn assert_same_sidecars(a: &Path, b: &Path, what: &str) {
    for file in ["query.semseq.mcap", "reference.semseq.mcap"] {
        let (x, y) = (all_messages(a, file), all_messages(b, file));
        assert_eq!(x.len(), y.len(), "{what}: {file} message counts");
        for (k, (g, w)) in x.iter().zip(&y).enumerate() {
            assert!(g == w, "{what}: {file} message {k} on {} differs", w.0);
        }
    }
}

/// The run metadata of a sidecar.
fn metadata(path: &Path) -> std::collections::BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap();
    let reader = mcap::read::LinearReader::new(&bytes).unwrap();
    for record in reader {
        if let mcap::records::Record::Metadata(m) = record.unwrap() {
            if m.name == "semseq.run" {
                return m.metadata;
            }
        }
    }
    panic!("no semseq.run metadata in {}", path.display())
}

/// Single-pass streaming on a real traversal: Nordland summer against winter, all 3576 frames,
/// both presets, vanilla and semantic (over a given segmentation of four segments: the HMM is not
/// what is tested here, and costs minutes at this length): the sidecars of blocks of 256 and 1000
/// queries equal the whole-matrix run's message for message, with pooled rows (the default: 3576
/// values pooled by 2) and, in the paper preset, with full rows.
#[test]
fn single_pass_streaming_equals_the_whole_matrix_on_nordland() {
    let Some(data) = common::shared("data/nordland-64x32") else { return };
    let dir = common::temp_dir("streaming-nordland");
    let files = |season: &str| -> Vec<_> {
        let mut f: Vec<_> = std::fs::read_dir(data.join(season)).unwrap().map(|e| e.unwrap().path()).collect();
        f.sort();
        f
    };
    let (r, q) = (dir.join("summer.mcap"), dir.join("winter.mcap"));
    common::pack_images(&files("summer"), &r, 1_000_000_000);
    common::pack_images(&files("winter"), &q, 1_000_000_000);
    let segments = dir.join("segments.csv");
    std::fs::write(&segments, "0,999\n1000,1999\n2000,2999\n3000,3575\n").unwrap();
    let run = |name: &str, preset: Preset, block: Option<usize>, rows: RowsMode| {
        let out = dir.join(name);
        let cfg = RunConfig {
            block_queries: block,
            difference_rows: rows,
            segments: Some(segments.clone()),
            ..RunConfig::new(
                r.clone(),
                q.clone(),
                out.clone(),
                vec![Method::Vanilla, Method::Semantic],
                Params::preset(preset),
            )
        };
        (execute(&cfg).unwrap(), out)
    };
    for preset in [Preset::Openseqslam, Preset::Paper] {
        let (whole, whole_dir) = run(&format!("{preset:?}-whole"), preset, None, RowsMode::Pooled);
        assert_eq!(whole.reference_frames, 3576);
        let meta = metadata(&whole_dir.join("query.semseq.mcap"));
        assert_eq!(meta.get("difference_rows").map(String::as_str), Some("pooled"));
        assert_eq!(meta.get("difference_row_pool").map(String::as_str), Some("2"));
        let blocks: &[usize] = if preset == Preset::Paper { &[256] } else { &[256, 1000] };
        for &block in blocks {
            let (streamed, out) = run(&format!("{preset:?}-{block}"), preset, Some(block), RowsMode::Pooled);
            for (a, b) in whole.result.methods.iter().zip(&streamed.result.methods) {
                assert_eq!(a.matches, b.matches, "{preset:?} block {block} {:?}", a.method);
                assert_eq!(a.candidates, b.candidates, "{preset:?} block {block} {:?}", a.method);
                assert_eq!(a.shift.to_bits(), b.shift.to_bits());
            }
            assert_same_sidecars(&whole_dir, &out, &format!("{preset:?} block {block}"));
        }
        if preset == Preset::Paper {
            let (_, full_whole) = run(&format!("{preset:?}-whole-full"), preset, None, RowsMode::Full);
            let (_, full_streamed) = run(&format!("{preset:?}-256-full"), preset, Some(256), RowsMode::Full);
            assert_same_sidecars(&full_whole, &full_streamed, &format!("{preset:?} full rows"));
        }
    }
}

/// `--memory-budget`: a run whose whole matrices would exceed it streams by itself (the same
/// sidecars as the whole-matrix run), says so in the metadata, writes no .rrd; one that needs the
/// whole matrices is refused naming the budget.
#[test]
fn a_run_over_the_memory_budget_streams_by_itself() {
    let dir = common::temp_dir("streaming-budget");
    let whole_dir = dir.join("whole");
    execute(&config(whole_dir.clone(), Preset::Paper, None)).unwrap();
    // 280 x 276 frames, two methods: 3 x 4 x 280 x 276 = 927 360 bytes. The 276 queries are one
    // automatic block of 384; block to block is covered by the explicit block sizes of the other tests here.
    let auto_dir = dir.join("auto");
    let cfg = RunConfig { memory_budget: 900_000, rrd: true, ..config(auto_dir.clone(), Preset::Paper, None) };
    let report = execute(&cfg).unwrap();
    assert!(!report.files.iter().any(|f| f.ends_with(".rrd")), "{:?}", report.files);
    assert!(!auto_dir.join("semseq.rrd").exists());
    assert_same_sidecars(&whole_dir, &auto_dir, "auto streaming");
    let meta = metadata(&auto_dir.join("query.semseq.mcap"));
    assert_eq!(meta.get("streaming").map(String::as_str), Some("memory-budget"));
    assert_eq!(meta.get("block_queries").map(String::as_str), Some("384"));
    // At the budget exactly: the whole matrix.
    let at = dir.join("at");
    execute(&RunConfig { memory_budget: 927_360, ..config(at.clone(), Preset::Paper, None) }).unwrap();
    assert!(!metadata(&at.join("query.semseq.mcap")).contains_key("streaming"));
    // What needs the whole matrices is refused, and nothing is written.
    let refused = dir.join("refused");
    let err = execute(&RunConfig {
        memory_budget: 900_000,
        matrix_images: true,
        ..config(refused.clone(), Preset::Paper, None)
    })
    .unwrap_err();
    let worded = err.render(&|s| format!("<{}>", s.field()));
    assert!(
        worded.contains("<matrix_images> needs the whole matrices") && worded.contains("raise <memory_budget>"),
        "{worded}"
    );
    assert!(!refused.exists());
}

/// `--difference-rows none` writes no row channels (matches and candidates unchanged);
/// `full` on a reference of at most 2048 frames is what `pooled` writes (no pooling needed).
#[test]
fn difference_rows_none_and_full() {
    let dir = common::temp_dir("streaming-rows");
    let base = dir.join("pooled");
    execute(&config(base.clone(), Preset::Paper, None)).unwrap();
    let full = dir.join("full");
    execute(&RunConfig { difference_rows: RowsMode::Full, ..config(full.clone(), Preset::Paper, None) }).unwrap();
    assert_same_sidecars(&base, &full, "full = pooled below 2048 frames");
    assert!(!metadata(&base.join("query.semseq.mcap")).contains_key("difference_rows"));
    for block in [None, Some(16)] {
        let none = dir.join(format!("none-{block:?}"));
        execute(&RunConfig { difference_rows: RowsMode::None, ..config(none.clone(), Preset::Paper, block) }).unwrap();
        let t = topics(&none.join("query.semseq.mcap"));
        assert!(!t.iter().any(|t| t.ends_with("_row")), "{t:?}");
        assert_eq!(metadata(&none.join("query.semseq.mcap")).get("difference_rows").map(String::as_str), Some("none"));
        let without_rows = |d: &Path| -> Vec<_> {
            messages(&d.join("query.semseq.mcap")).into_iter().filter(|m| !m.0.ends_with("_row")).collect()
        };
        assert!(without_rows(&none) == without_rows(&base), "{block:?}: the same matches and candidates");
    }
}
