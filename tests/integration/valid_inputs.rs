//! Valid recordings that semseq used to read wrongly (issue 13): the committed fixture rewritten
//! without channels in its summary, with every log time zero (header stamps still unique), and cut
//! off between an image and its attribute vector.

use crate::common;
use crate::common::repack::{self, Msg};

use std::path::{Path, PathBuf};

use semseq::command::run::{execute, RunConfig};
use semseq::error::Error;
use semseq::input::{read_traversal, ReadOptions, Traversal};
use semseq::params::{Params, Preset};
use semseq::pipeline::{segment_reference, AttributeMatrix};
use semseq::types::Method;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

fn messages(path: &Path) -> Vec<Msg> {
    repack::messages(&std::fs::read(path).unwrap())
}

/// Write `msgs` in this order with the writer `opts` (log time = publish time = `time(msg)`).
fn write(msgs: &[Msg], path: &Path, opts: mcap::WriteOptions, time: impl Fn(&Msg) -> u64) {
    repack::write(msgs, std::io::BufWriter::new(std::fs::File::create(path).unwrap()), opts, time);
}

#[allow(clippy::result_large_err)] // semseq::Error as the library returns it
fn read(path: &Path, attributes: bool) -> semseq::error::Result<Traversal> {
    let opts = ReadOptions { need_attributes: attributes, every: 1, ..ReadOptions::default() };
    read_traversal(path, &opts, &Params::preset(Preset::Paper).preprocess)
}

fn segments(t: &Traversal) -> usize {
    let a = t.attributes.as_ref().unwrap();
    let params = Params::preset(Preset::Paper);
    segment_reference(AttributeMatrix { values: &a.values, dims: a.dims }, &params).unwrap().segments.len()
}

#[test]
fn run_reads_recordings_whose_summary_repeats_no_channels() {
    let dir = common::temp_dir("no-repeated-channels");
    let fx = fixtures();
    let opts = || mcap::WriteOptions::new().repeat_channels(false).repeat_schemas(false);
    for side in ["reference", "query"] {
        write(&messages(&fx.join(format!("{side}.mcap"))), &dir.join(format!("{side}.mcap")), opts(), |m| m.log_time);
        let summary = mcap::Summary::read(&std::fs::read(dir.join(format!("{side}.mcap"))).unwrap()).unwrap().unwrap();
        assert!(summary.channels.is_empty(), "the rewritten {side} must have no channels in its summary");
    }
    let original = read(&fx.join("reference.mcap"), true).unwrap();
    let rewritten = read(&dir.join("reference.mcap"), true).unwrap();
    assert_eq!(rewritten.image_topic, original.image_topic);
    assert_eq!(rewritten.log_times, original.log_times);
    assert!(rewritten.normalised == original.normalised);
    assert!(rewritten.attributes == original.attributes, "the attribute vectors differ");

    let run = |reference: PathBuf, query: PathBuf, out: &str| {
        let params = Params::preset(Preset::Paper);
        let cfg = RunConfig::new(reference, query, dir.join(out), vec![Method::Vanilla, Method::Semantic], params);
        execute(&cfg).unwrap()
    };
    let want = run(fx.join("reference.mcap"), fx.join("query.mcap"), "original");
    let got = run(dir.join("reference.mcap"), dir.join("query.mcap"), "rewritten");
    assert_eq!(got.reference_frames, want.reference_frames);
    assert_eq!(got.result.methods.len(), 2);
    for (g, w) in got.result.methods.iter().zip(&want.result.methods) {
        assert_eq!(g.matches, w.matches, "{:?}", w.method);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn colliding_log_times_pair_attributes_by_header_stamp() {
    let dir = common::temp_dir("zero-log-times");
    let msgs = messages(&fixtures().join("reference.mcap"));
    let original = read(&fixtures().join("reference.mcap"), true).unwrap();
    assert_eq!(segments(&original), 7);

    let zero = dir.join("zero.mcap");
    write(&msgs, &zero, mcap::WriteOptions::new(), |_| 0);
    let t = read(&zero, true).unwrap();
    assert!(t.log_times.iter().all(|&l| l == 0));
    let same = t.attributes.as_ref().unwrap().values == original.attributes.as_ref().unwrap().values;
    assert!(same, "the vectors are not paired with their frames");
    assert_eq!(segments(&t), 7);
    assert!(t.warnings.iter().any(|w| w.contains("paired by header stamp")), "{:?}", t.warnings);

    // Without the vectors' own stamps nothing tells them apart: refused, not paired by guess.
    let unstamped: Vec<Msg> = msgs
        .into_iter()
        .map(|mut m| {
            if m.schema.0 == "semseq.SceneAttributes" {
                let mut v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert!(v.as_object_mut().unwrap().remove("timestamp").is_some());
                m.data = serde_json::to_vec(&v).unwrap();
            }
            m
        })
        .collect();
    let bare = dir.join("unstamped.mcap");
    write(&unstamped, &bare, mcap::WriteOptions::new(), |_| 0);
    match read(&bare, true) {
        Err(e @ Error::AmbiguousAttributes { .. }) => {
            assert_eq!(e.kind(), semseq::ErrorKind::Input);
            assert!(e.to_string().contains("header stamps cannot stand in"), "{e}");
        }
        other => panic!("expected AmbiguousAttributes, got {:?}", other.map(|t| t.log_times.len())),
    }
    // With distinct log times the stamps are not needed.
    let fine = dir.join("unstamped-timed.mcap");
    write(&unstamped, &fine, mcap::WriteOptions::new(), |m| m.log_time);
    assert!(read(&fine, true).unwrap().attributes == original.attributes, "paired wrongly by log time");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Offsets of the top-level chunk records of an MCAP file.
fn chunk_offsets(bytes: &[u8]) -> Vec<usize> {
    let (mut at, mut out) = (8, Vec::new());
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        match bytes[at] {
            0x06 => out.push(at),
            0x0F => break, // data end
            _ => {}
        }
        at += 9 + len;
    }
    out
}

#[test]
fn a_cut_off_file_loses_its_trailing_frame_not_the_run() {
    let dir = common::temp_dir("cut-pair");
    let msgs = messages(&fixtures().join("reference.mcap"));
    let original = read(&fixtures().join("reference.mcap"), true).unwrap();
    let n = original.log_times.len();
    // Image before attribute vector for each frame, every message its own chunk; then cut the
    // file inside the last chunk, which holds the vector of the last frame.
    let mut ordered: Vec<&Msg> = msgs.iter().collect();
    ordered.sort_by_key(|m| (m.log_time, m.schema.0 == "semseq.SceneAttributes"));
    let write_cut = |keep: &dyn Fn(usize, &Msg) -> bool, name: &str| {
        let chosen: Vec<Msg> =
            ordered.iter().enumerate().filter(|(i, m)| keep(*i, m)).map(|(_, m)| (*m).clone()).collect();
        let whole = dir.join(format!("{name}-whole.mcap"));
        write(&chosen, &whole, mcap::WriteOptions::new().compression(None).chunk_size(Some(1)), |m| m.log_time);
        let bytes = std::fs::read(&whole).unwrap();
        let last = *chunk_offsets(&bytes).last().unwrap();
        let cut = dir.join(format!("{name}.mcap"));
        std::fs::write(&cut, &bytes[..last + 40]).unwrap();
        cut
    };

    let cut = write_cut(&|_, _| true, "trailing");
    let t = read(&cut, true).unwrap();
    assert_eq!(t.log_times, original.log_times[..n - 1]);
    assert!(t.normalised[..] == original.normalised[..n - 1]);
    let want = original.attributes.as_ref().unwrap();
    assert!(t.attributes.as_ref().unwrap().values[..] == want.values[..(n - 1) * want.dims], "vectors differ");
    let w = t.warnings.join("\n");
    assert!(w.contains("dropped the last 1 of 280 frames"), "{w}");
    // Without attributes the frame is kept: only a missing vector drops it.
    assert_eq!(read(&cut, false).unwrap().log_times.len(), n);

    // A vector missing in the middle stays an error, cut off or not.
    let attribute_of_frame_100 = 2 * 100 + 1;
    let cut = write_cut(&|i, _| i != attribute_of_frame_100, "middle");
    match read(&cut, true) {
        Err(Error::MissingAttributes { missing: 2, total: 280, examples, .. }) => {
            assert_eq!(examples, vec![original.log_times[100], original.log_times[n - 1]]);
        }
        other => panic!("expected MissingAttributes, got {:?}", other.map(|t| t.log_times.len())),
    }
    let _ = std::fs::remove_dir_all(&dir);
}
