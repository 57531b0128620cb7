//! Streaming mode (`--block-queries N`): the same matches and the same rows as the whole-matrix
//! run, for any block size, on the fixtures (both methods, both presets).

use crate::common;

use std::path::{Path, PathBuf};

use semseq::command::run::{execute, RunConfig};
use semseq::input::ground_truth::GroundTruthSource;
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
