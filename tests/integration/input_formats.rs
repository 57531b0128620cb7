//! Reading recordings: every image schema semseq supports gives the same frames, attributes are
//! paired by log time or header time, and `--embed` copies preserve what was there.

use crate::common;

use std::collections::BTreeMap;
use std::path::Path;

use semseq::input::{read_traversal, ReadOptions};
use semseq::output::recording::{ImageEncoding, TraversalWriter};
use semseq::params::{Params, Preset};
use semseq::Error;

/// Deterministic 48x24 grey frames with texture (so patch normalisation is not degenerate).
fn frames(n: usize) -> Vec<Vec<u8>> {
    (0..n)
        .map(|k| {
            (0..48 * 24)
                .map(|i| {
                    let (x, y) = (i % 48, i / 48);
                    ((x * 7 + y * 13 + k * 29 + (x * y) % 11) % 256) as u8
                })
                .collect()
        })
        .collect()
}

fn png(px: &[u8]) -> Vec<u8> {
    let img = image::GrayImage::from_raw(48, 24, px.to_vec()).unwrap();
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png).unwrap();
    out
}

const T0: u64 = 1_600_000_000_000_000_000;

fn write(path: &Path, enc: ImageEncoding, fr: &[Vec<u8>], attrs: bool) {
    let labels = vec!["a".to_string(), "b".to_string()];
    let mut w = TraversalWriter::create(path, "/cam", enc, attrs.then_some(labels.as_slice())).unwrap();
    for (k, px) in fr.iter().enumerate() {
        let t = T0 + k as u64 * 100_000_000;
        match enc {
            ImageEncoding::CompressedProtobuf | ImageEncoding::CompressedJson => w.compressed_image(t, &png(px), "png"),
            ImageEncoding::RawProtobuf | ImageEncoding::RawJson => w.raw_mono8(t, 48, 24, px),
            ImageEncoding::VideoProtobuf => panic!("frames of a video are not encoded one by one here"),
        }
        .unwrap();
        if attrs {
            w.attributes(t, &[k as f64 / 10.0, 1.0 - k as f64 / 10.0]).unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn every_schema_gives_the_same_preprocessed_frames() {
    let dir = common::temp_dir("formats");
    let fr = frames(6);
    let pre = Params::preset(Preset::Paper).preprocess;
    let mut results = Vec::new();
    for (name, enc) in [
        ("cp", ImageEncoding::CompressedProtobuf),
        ("cj", ImageEncoding::CompressedJson),
        ("rp", ImageEncoding::RawProtobuf),
        ("rj", ImageEncoding::RawJson),
    ] {
        let path = dir.join(format!("{name}.mcap"));
        write(&path, enc, &fr, true);
        let opts = ReadOptions { need_attributes: true, every: 1, ..ReadOptions::default() };
        let t = read_traversal(&path, &opts, &pre).unwrap();
        assert_eq!(t.source_size, (48, 24));
        assert_eq!(t.log_times.len(), 6);
        assert_eq!(t.header_times[2], Some(T0 + 200_000_000));
        let a = t.attributes.as_ref().unwrap();
        assert_eq!((a.dims, a.labels.as_deref()), (2, Some(&["a".to_string(), "b".to_string()][..])));
        assert_eq!(&a.values[4..6], &[0.2, 0.8]);
        results.push(t.normalised);
    }
    for r in &results[1..] {
        assert_eq!(r, &results[0]);
    }
    // --every 2 keeps frames 0, 2, 4.
    let opts = ReadOptions { every: 2, ..ReadOptions::default() };
    let t = read_traversal(dir.join("rp.mcap"), &opts, &pre).unwrap();
    assert_eq!(t.log_times, vec![T0, T0 + 200_000_000, T0 + 400_000_000]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn attributes_pair_by_header_time_and_missing_ones_are_named() {
    let dir = common::temp_dir("attrs");
    let fr = frames(4);
    let pre = Params::preset(Preset::Paper).preprocess;
    let labels: Vec<String> = vec![];
    // Attributes logged 50 ms after their images, stamped with the image time; frame 3 has none.
    let path = dir.join("late.mcap");
    let mut w = TraversalWriter::create(&path, "/cam", ImageEncoding::RawProtobuf, Some(&labels)).unwrap();
    for (k, px) in fr.iter().enumerate() {
        let t = T0 + k as u64 * 100_000_000;
        w.raw_mono8(t, 48, 24, px).unwrap();
        if k < 3 {
            w.attributes_stamped(t + 50_000_000, t, &[(k + 1) as f64 / 10.0]).unwrap();
        }
    }
    w.finish().unwrap();
    let opts = ReadOptions { need_attributes: true, every: 1, ..ReadOptions::default() };
    match read_traversal(&path, &opts, &pre) {
        Err(Error::MissingAttributes { missing: 1, total: 4, examples, .. }) => {
            assert_eq!(examples, vec![T0 + 300_000_000]);
        }
        other => panic!("expected MissingAttributes, got {other:?}"),
    }
    // With --every 2 only frames 0 and 2 are kept, and both have attributes via header time.
    let t = read_traversal(&path, &ReadOptions { every: 2, ..opts }, &pre).unwrap();
    assert_eq!(t.attributes.unwrap().values, vec![0.1, 0.3]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn several_image_channels_need_a_topic() {
    let dir = common::temp_dir("two-topics");
    let path = dir.join("two.mcap");
    let file = std::fs::File::create(&path).unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(file)).unwrap();
    let schema = <foxglove::messages::RawImage as foxglove::Encode>::get_schema().unwrap();
    let sid = w.add_schema(&schema.name, &schema.encoding, &schema.data).unwrap();
    for topic in ["/left", "/right"] {
        w.add_channel(sid, topic, "protobuf", &BTreeMap::new()).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let pre = Params::preset(Preset::Paper).preprocess;
    let opts = ReadOptions { every: 1, ..ReadOptions::default() };
    let err = read_traversal(&path, &opts, &pre).unwrap_err();
    let msg = err.to_string();
    // The library names the setting by its field; the binary words it as --image-topic.
    assert!(msg.contains("/left") && msg.contains("/right") && msg.contains("pick one with image_topic"), "{msg}");
    assert!(
        matches!(err, Error::AmbiguousImageChannel { setting: semseq::setting::Setting::ImageTopic, .. }),
        "{err:?}"
    );
    let named = ReadOptions { image_topic: Some("/left".into()), ..opts };
    assert!(matches!(read_traversal(&path, &named, &pre), Err(Error::NoFrames { .. })));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A raw mono8 recording with small chunks (about three frames each), frames at the given log
/// times in the given order.
fn small_chunk_recording(path: &Path, times: &[u64]) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(4096))
        .compression(None)
        .create(std::io::BufWriter::new(file))
        .unwrap();
    let schema = <foxglove::messages::RawImage as foxglove::Encode>::get_schema().unwrap();
    let sid = w.add_schema(&schema.name, &schema.encoding, &schema.data).unwrap();
    let ch = w.add_channel(sid, "/cam", "protobuf", &BTreeMap::new()).unwrap();
    let fr = frames(times.len());
    for (k, (&t, px)) in times.iter().zip(&fr).enumerate() {
        let m = foxglove::messages::RawImage {
            timestamp: None,
            frame_id: String::new(),
            width: 48,
            height: 24,
            encoding: "mono8".into(),
            step: 48,
            data: px.clone().into(),
        };
        let mut buf = Vec::new();
        foxglove::Encode::encode(&m, &mut buf).unwrap();
        let header = mcap::records::MessageHeader { channel_id: ch, sequence: k as u32, log_time: t, publish_time: t };
        w.write_to_known_channel(&header, &buf).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn a_cut_off_recording_yields_the_frames_of_its_complete_chunks() {
    let dir = common::temp_dir("truncated");
    let full = dir.join("full.mcap");
    let times: Vec<u64> = (0..40).map(|k| T0 + k * 100_000_000).collect();
    small_chunk_recording(&full, &times);
    let bytes = std::fs::read(&full).unwrap();
    let pre = Params::preset(Preset::Paper).preprocess;
    let opts = ReadOptions { every: 1, ..ReadOptions::default() };
    let mut recovered = Vec::new();
    for percent in [30, 50, 75, 90, 99] {
        let cut = dir.join(format!("cut{percent}.mcap"));
        std::fs::write(&cut, &bytes[..bytes.len() * percent / 100]).unwrap();
        let t = read_traversal(&cut, &opts, &pre).unwrap();
        let k = t.log_times.len();
        assert!(k > 0 && k < 40 || percent == 99, "{percent}%: {k} frames");
        assert_eq!(t.log_times, times[..k], "{percent}%: the frames are the first {k}, in order");
        assert!(t.warnings.iter().any(|w| w.contains("cut off") && w.contains("recovered")), "{:?}", t.warnings);
        recovered.push(k);
    }
    assert!(recovered.windows(2).all(|w| w[0] <= w[1]), "{recovered:?}");
    // Cut inside the header or the first chunk: a clear error, no panic.
    for len in [0, 5, 8, 20, 300] {
        let cut = dir.join(format!("head{len}.mcap"));
        std::fs::write(&cut, &bytes[..len]).unwrap();
        let err = read_traversal(&cut, &opts, &pre).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains(&format!("head{len}.mcap")), "{msg}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn out_of_order_and_duplicate_log_times_are_sorted_and_reported() {
    let dir = common::temp_dir("order");
    let path = dir.join("order.mcap");
    let ms = 1_000_000;
    small_chunk_recording(&path, &[T0, T0 + 200 * ms, T0 + 100 * ms, T0 + 300 * ms, T0 + 300 * ms]);
    let pre = Params::preset(Preset::Paper).preprocess;
    let t = read_traversal(&path, &ReadOptions { every: 1, ..ReadOptions::default() }, &pre).unwrap();
    assert_eq!(t.log_times, vec![T0, T0 + 100 * ms, T0 + 200 * ms, T0 + 300 * ms, T0 + 300 * ms]);
    // Frame 1 of the file (written second, at +200 ms) is frame 2 after sorting.
    let fr = frames(5);
    let expected = semseq::preprocess::preprocess(&semseq::types::GreyImage::new(48, 24, fr[1].clone()), &pre).1;
    assert_eq!(t.normalised[2], expected);
    let w = t.warnings.join("\n");
    assert!(w.contains("1 messages are out of log-time order"), "{w}");
    assert!(w.contains("1 messages share their log time"), "{w}");
    let _ = std::fs::remove_dir_all(&dir);
}
