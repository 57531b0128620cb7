//! Every image schema and raw encoding decodes to the same frames as the mono8 original.
//!
//! One set of colour frames, constant over each 2x2 cell (so the Bayer demosaic is exact), and
//! their grey conversion (MATLAB `rgb2gray`) as the reference. Each schema x encoding is
//! written to its own MCAP with `mcap::Writer`, as real recordings name them (ROS 2 messages
//! serialised with the `cdr` crate, ROS 1 by a small encoder here), read back through
//! `read_traversal`, and must give the reference's preprocessed images exactly.

use crate::common;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use base64::Engine;
use foxglove::Encode;
use serde::Serialize;

use semseq::input::{read_traversal, ReadOptions, Traversal};
use semseq::params::{Params, Preset};
use semseq::preprocess::rgb_to_grey;

const W: usize = 96;
const H: usize = 48;
const FRAMES: usize = 2;
const T0: u64 = 1_700_000_000_000_000_000;
/// Header stamps lag the log times, so a header time read from the log time would show.
const STAMP_LAG: u64 = 3_000_000;
/// Extra bytes at the end of each row in the padded cases (odd, to break any alignment guess).
const PAD: usize = 5;

fn log_time(k: usize) -> u64 {
    T0 + k as u64 * 100_000_000
}

fn stamp(k: usize) -> u64 {
    log_time(k) - STAMP_LAG
}

/// Frame `k`: RGB, constant over 2x2 cells, with texture in every channel.
fn colour(k: usize) -> Vec<[u8; 3]> {
    (0..W * H)
        .map(|i| {
            let (cx, cy) = ((i % W) / 2, (i / W) / 2);
            [
                ((cx * 37 + cy * 11 + k * 53) % 256) as u8,
                ((cx * 5 + cy * 29 + (cx * cy) % 17 + k * 7) % 256) as u8,
                ((cx * cy * 3 + k * 91 + 13) % 256) as u8,
            ]
        })
        .collect()
}

fn grey(k: usize) -> Vec<u8> {
    colour(k).iter().map(|p| rgb_to_grey(p[0], p[1], p[2])).collect()
}

/// A 16-bit sample whose high byte is `v` and whose low byte is noise (it must be ignored).
fn wide(v: u8, i: usize, big_endian: bool) -> [u8; 2] {
    let s = (u16::from(v) << 8) | ((i * 7 + 3) % 256) as u16;
    if big_endian {
        s.to_be_bytes()
    } else {
        s.to_le_bytes()
    }
}

/// The raw encodings under test (every one semseq reads).
const ENCODINGS: &[&str] = &[
    "mono8",
    "8UC1",
    "mono16",
    "16UC1",
    "rgb8",
    "rgba8",
    "bgr8",
    "8UC3",
    "bgra8",
    "rgb16",
    "rgba16",
    "bgr16",
    "bgra16",
    "32FC1",
    "uyvy",
    "yuv422",
    "yuyv",
    "yuv422_yuy2",
    "nv12",
    "nv21",
    "nv24",
    "bayer_rggb8",
    "bayer_bggr8",
    "bayer_gbrg8",
    "bayer_grbg8",
    "bayer_rggb16",
    "bayer_bggr16",
    "bayer_gbrg16",
    "bayer_grbg16",
];

/// A raw image: `data` holds `H` rows of `step` bytes (plus any chroma plane).
struct Raw {
    encoding: String,
    big_endian: bool,
    step: usize,
    data: Vec<u8>,
}

/// Frame `k` in `encoding`; rows padded with `PAD` bytes when `padded`.
fn raw(k: usize, encoding: &str, big_endian: bool, padded: bool) -> Raw {
    let rgb = colour(k);
    let g = grey(k);
    let bayer = |pattern: &str, x: usize, y: usize, p: [u8; 3]| {
        let c = pattern.as_bytes()[(y % 2) * 2 + x % 2];
        p[match c {
            b'r' => 0,
            b'g' => 1,
            _ => 2,
        }]
    };
    let mut rows: Vec<Vec<u8>> = Vec::new();
    for y in 0..H {
        let mut row = Vec::new();
        for x in 0..W {
            let i = y * W + x;
            let [r, gr, b] = rgb[i];
            let alpha = (i * 13 % 256) as u8;
            // chroma samples that must not matter
            let (u, v) = ((i * 3 % 256) as u8, (i * 5 % 256) as u8);
            match encoding {
                "mono8" | "8UC1" | "nv12" | "nv21" | "nv24" => row.push(g[i]),
                "mono16" | "16UC1" => row.extend(wide(g[i], i, big_endian)),
                "rgb8" => row.extend([r, gr, b]),
                "rgba8" => row.extend([r, gr, b, alpha]),
                "bgr8" | "8UC3" => row.extend([b, gr, r]),
                "bgra8" => row.extend([b, gr, r, alpha]),
                "rgb16" | "rgba16" | "bgr16" | "bgra16" => {
                    let order = if encoding.starts_with("rgb") { [r, gr, b] } else { [b, gr, r] };
                    for c in order {
                        row.extend(wide(c, i, big_endian));
                    }
                    if encoding.ends_with("a16") {
                        row.extend(wide(alpha, i, big_endian));
                    }
                }
                "32FC1" => {
                    let f = g[i] as f32 / 255.0;
                    row.extend(if big_endian { f.to_be_bytes() } else { f.to_le_bytes() });
                }
                "uyvy" | "yuv422" => row.extend(if x % 2 == 0 { [u, g[i]] } else { [v, g[i]] }),
                "yuyv" | "yuv422_yuy2" => row.extend(if x % 2 == 0 { [g[i], u] } else { [g[i], v] }),
                e if e.starts_with("bayer_") && e.ends_with('8') => row.push(bayer(&e[6..10], x, y, rgb[i])),
                e if e.starts_with("bayer_") => row.extend(wide(bayer(&e[6..10], x, y, rgb[i]), i, big_endian)),
                e => panic!("no test encoder for {e}"),
            }
        }
        if padded {
            row.extend([0xEE; PAD]);
        }
        rows.push(row);
    }
    let step = rows[0].len();
    let mut data = rows.concat();
    // The chroma plane of the semi-planar formats (never read).
    match encoding {
        "nv12" | "nv21" => data.extend(vec![128; step * H / 2]),
        "nv24" => data.extend(vec![128; step * H * 2]),
        _ => {}
    }
    Raw { encoding: encoding.to_string(), big_endian, step, data }
}

// ---------------------------------------------------------------------------------------------
// Message encoders

#[derive(Serialize)]
struct Ros2Time {
    sec: i32,
    nanosec: u32,
}

#[derive(Serialize)]
struct Ros2Header {
    stamp: Ros2Time,
    frame_id: String,
}

#[derive(Serialize)]
struct Ros2Image {
    header: Ros2Header,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    data: Vec<u8>,
}

#[derive(Serialize)]
struct Ros2CompressedImage {
    header: Ros2Header,
    format: String,
    data: Vec<u8>,
}

fn ros2_header(t: u64) -> Ros2Header {
    Ros2Header {
        stamp: Ros2Time { sec: (t / 1_000_000_000) as i32, nanosec: (t % 1_000_000_000) as u32 },
        frame_id: "camera_optical_frame".into(),
    }
}

fn ros2_image(t: u64, r: &Raw, big_endian_cdr: bool) -> Vec<u8> {
    let m = Ros2Image {
        header: ros2_header(t),
        height: H as u32,
        width: W as u32,
        encoding: r.encoding.clone(),
        is_bigendian: r.big_endian as u8,
        step: r.step as u32,
        data: r.data.clone(),
    };
    if big_endian_cdr {
        cdr::serialize::<_, _, cdr::CdrBe>(&m, cdr::Infinite).unwrap()
    } else {
        cdr::serialize::<_, _, cdr::CdrLe>(&m, cdr::Infinite).unwrap()
    }
}

fn ros2_compressed(t: u64, bytes: &[u8], format: &str) -> Vec<u8> {
    let m = Ros2CompressedImage { header: ros2_header(t), format: format.into(), data: bytes.to_vec() };
    cdr::serialize::<_, _, cdr::CdrLe>(&m, cdr::Infinite).unwrap()
}

/// ROS 1 serialisation: packed little endian, length-prefixed strings and arrays.
#[derive(Default)]
struct Ros1(Vec<u8>);

impl Ros1 {
    fn u32(mut self, v: u32) -> Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
    fn bytes(mut self, v: &[u8]) -> Self {
        self.0.extend((v.len() as u32).to_le_bytes());
        self.0.extend(v);
        self
    }
    fn header(self, seq: u32, t: u64) -> Self {
        self.u32(seq).u32((t / 1_000_000_000) as u32).u32((t % 1_000_000_000) as u32).bytes(b"camera")
    }
}

fn ros1_image(k: usize, r: &Raw) -> Vec<u8> {
    Ros1::default()
        .header(k as u32, stamp(k))
        .u32(H as u32)
        .u32(W as u32)
        .bytes(r.encoding.as_bytes())
        .u8(r.big_endian as u8)
        .u32(r.step as u32)
        .bytes(&r.data)
        .0
}

fn ros1_compressed(k: usize, bytes: &[u8], format: &str) -> Vec<u8> {
    Ros1::default().header(k as u32, stamp(k)).bytes(format.as_bytes()).bytes(bytes).0
}

fn foxglove_time(t: u64) -> foxglove::messages::Timestamp {
    foxglove::messages::Timestamp::new((t / 1_000_000_000) as u32, (t % 1_000_000_000) as u32)
}

fn json_time(t: u64) -> serde_json::Value {
    serde_json::json!({"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000})
}

fn b64(bytes: &[u8]) -> String {
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn foxglove_raw_protobuf(t: u64, r: &Raw) -> Vec<u8> {
    let m = foxglove::messages::RawImage {
        timestamp: Some(foxglove_time(t)),
        frame_id: "camera".into(),
        width: W as u32,
        height: H as u32,
        encoding: r.encoding.clone(),
        step: r.step as u32,
        data: r.data.clone().into(),
    };
    let mut buf = Vec::new();
    m.encode(&mut buf).unwrap();
    buf
}

fn foxglove_raw_json(t: u64, r: &Raw) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({
        "timestamp": json_time(t), "frame_id": "camera", "width": W, "height": H,
        "encoding": r.encoding, "step": r.step, "data": b64(&r.data),
    }))
    .unwrap()
}

fn foxglove_compressed_protobuf(t: u64, bytes: &[u8], format: &str) -> Vec<u8> {
    let m = foxglove::messages::CompressedImage {
        timestamp: Some(foxglove_time(t)),
        frame_id: "camera".into(),
        data: bytes.to_vec().into(),
        format: format.into(),
    };
    let mut buf = Vec::new();
    m.encode(&mut buf).unwrap();
    buf
}

fn foxglove_compressed_json(t: u64, bytes: &[u8], format: &str) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({
        "timestamp": json_time(t), "frame_id": "camera", "format": format, "data": b64(bytes),
    }))
    .unwrap()
}

// ---------------------------------------------------------------------------------------------
// Recordings

/// The schema record of a channel, as recorders write it.
struct Schema {
    name: &'static str,
    encoding: &'static str,
    text: Vec<u8>,
    message_encoding: &'static str,
}

const ROS2_IMAGE_MSG: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const ROS2_COMPRESSED_MSG: &str = "std_msgs/Header header\nstring format\nuint8[] data\n================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const ROS1_IMAGE_MSG: &str = "Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n================================================================================\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n";
const ROS1_COMPRESSED_MSG: &str = "Header header\nstring format\nuint8[] data\n================================================================================\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    FoxgloveProtobuf,
    FoxgloveJson,
    Ros2,
    Ros1,
}

const KINDS: [Kind; 4] = [Kind::FoxgloveProtobuf, Kind::FoxgloveJson, Kind::Ros2, Kind::Ros1];

fn schema(kind: Kind, compressed: bool) -> Schema {
    let proto = |s: Option<foxglove::Schema>| {
        let s = s.unwrap();
        (s.data.into_owned(), "protobuf")
    };
    let (name, encoding, message_encoding, text) = match (kind, compressed) {
        (Kind::FoxgloveProtobuf, true) => {
            let (text, enc) = proto(foxglove::messages::CompressedImage::get_schema());
            ("foxglove.CompressedImage", enc, "protobuf", text)
        }
        (Kind::FoxgloveProtobuf, false) => {
            let (text, enc) = proto(foxglove::messages::RawImage::get_schema());
            ("foxglove.RawImage", enc, "protobuf", text)
        }
        (Kind::FoxgloveJson, true) => {
            ("foxglove.CompressedImage", "jsonschema", "json", br#"{"type":"object"}"#.to_vec())
        }
        (Kind::FoxgloveJson, false) => ("foxglove.RawImage", "jsonschema", "json", br#"{"type":"object"}"#.to_vec()),
        (Kind::Ros2, true) => ("sensor_msgs/msg/CompressedImage", "ros2msg", "cdr", ROS2_COMPRESSED_MSG.into()),
        (Kind::Ros2, false) => ("sensor_msgs/msg/Image", "ros2msg", "cdr", ROS2_IMAGE_MSG.into()),
        (Kind::Ros1, true) => ("sensor_msgs/CompressedImage", "ros1msg", "ros1", ROS1_COMPRESSED_MSG.into()),
        (Kind::Ros1, false) => ("sensor_msgs/Image", "ros1msg", "ros1", ROS1_IMAGE_MSG.into()),
    };
    Schema { name, encoding, text, message_encoding }
}

/// One image channel `/camera/image` with `messages[k]` at `log_time(k)`.
fn write_mcap(path: &Path, schema: &Schema, messages: &[Vec<u8>]) {
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(File::create(path).unwrap()))
        .unwrap();
    let sid = w.add_schema(schema.name, schema.encoding, &schema.text).unwrap();
    let ch = w.add_channel(sid, "/camera/image", schema.message_encoding, &BTreeMap::new()).unwrap();
    for (k, data) in messages.iter().enumerate() {
        let t = log_time(k);
        let h = mcap::records::MessageHeader { channel_id: ch, sequence: k as u32, log_time: t, publish_time: t };
        w.write_to_known_channel(&h, data).unwrap();
    }
    w.finish().unwrap();
}

fn read(path: &Path) -> Result<Traversal, Box<semseq::Error>> {
    let opts = ReadOptions { every: 1, ..ReadOptions::default() };
    read_traversal(path, &opts, &Params::preset(Preset::Paper).preprocess).map_err(Box::new)
}

/// The reference: the grey frames as mono8 `foxglove.RawImage` (protobuf).
fn reference(dir: &Path) -> Traversal {
    let path = dir.join("reference.mcap");
    let messages: Vec<_> =
        (0..FRAMES).map(|k| foxglove_raw_protobuf(stamp(k), &raw(k, "mono8", false, false))).collect();
    write_mcap(&path, &schema(Kind::FoxgloveProtobuf, false), &messages);
    let t = read(&path).unwrap();
    assert_eq!(t.source_size, (W, H));
    assert_eq!(t.normalised.len(), FRAMES);
    assert!(t.normalised.iter().all(|n| n.len() == 64 * 32));
    t
}

/// `t` holds the reference's frames and header stamps.
fn assert_same(label: &str, t: &Traversal, reference: &Traversal) {
    assert_eq!(t.source_size, (W, H), "{label}");
    assert_eq!(t.header_times, (0..FRAMES).map(|k| Some(stamp(k))).collect::<Vec<_>>(), "{label}");
    assert!(t.images == reference.images, "{label}: resized grey images differ from mono8");
    assert!(t.normalised == reference.normalised, "{label}: normalised images differ from mono8");
}

fn raw_message(kind: Kind, k: usize, r: &Raw) -> Vec<u8> {
    match kind {
        Kind::FoxgloveProtobuf => foxglove_raw_protobuf(stamp(k), r),
        Kind::FoxgloveJson => foxglove_raw_json(stamp(k), r),
        Kind::Ros2 => ros2_image(stamp(k), r, false),
        Kind::Ros1 => ros1_image(k, r),
    }
}

fn compressed_message(kind: Kind, k: usize, bytes: &[u8], format: &str) -> Vec<u8> {
    match kind {
        Kind::FoxgloveProtobuf => foxglove_compressed_protobuf(stamp(k), bytes, format),
        Kind::FoxgloveJson => foxglove_compressed_json(stamp(k), bytes, format),
        Kind::Ros2 => ros2_compressed(stamp(k), bytes, format),
        Kind::Ros1 => ros1_compressed(k, bytes, format),
    }
}

fn file(dir: &Path, parts: &[&str]) -> PathBuf {
    dir.join(format!("{}.mcap", parts.join("-")))
}

#[test]
fn every_raw_encoding_in_every_schema_matches_mono8() {
    let dir = common::temp_dir("raw-encodings");
    let reference = reference(&dir);
    let mut cases = 0;
    for &kind in &KINDS {
        // foxglove.RawImage has no endianness flag: little endian only.
        let orders: &[bool] = if matches!(kind, Kind::Ros2 | Kind::Ros1) { &[false, true] } else { &[false] };
        for &encoding in ENCODINGS {
            for &big_endian in orders {
                for padded in [false, true] {
                    let label = format!("{kind:?} {encoding} big_endian={big_endian} padded={padded}");
                    let messages: Vec<_> =
                        (0..FRAMES).map(|k| raw_message(kind, k, &raw(k, encoding, big_endian, padded))).collect();
                    let path =
                        file(&dir, &[&format!("{kind:?}"), encoding, &big_endian.to_string(), &padded.to_string()]);
                    write_mcap(&path, &schema(kind, false), &messages);
                    let t = read(&path).unwrap_or_else(|e| panic!("{label}: {e}"));
                    assert_same(&label, &t, &reference);
                    cases += 1;
                }
            }
        }
    }
    assert_eq!(cases, ENCODINGS.len() * 2 * (2 + 2 * 2));
}

#[test]
fn ros2_big_endian_cdr_matches_mono8() {
    let dir = common::temp_dir("ros2-cdr-be");
    let reference = reference(&dir);
    for encoding in ["mono8", "rgb8", "mono16", "32FC1", "bayer_gbrg16"] {
        for data_big_endian in [false, true] {
            let messages: Vec<_> =
                (0..FRAMES).map(|k| ros2_image(stamp(k), &raw(k, encoding, data_big_endian, true), true)).collect();
            assert_eq!(&messages[0][..4], &[0, 0, 0, 0], "CdrBe encapsulation header");
            let path = file(&dir, &[encoding, &data_big_endian.to_string()]);
            write_mcap(&path, &schema(Kind::Ros2, false), &messages);
            assert_same(&format!("CDR BE {encoding} {data_big_endian}"), &read(&path).unwrap(), &reference);
        }
    }
}

#[test]
fn big_endian_mono16_needs_the_flag() {
    let dir = common::temp_dir("mono16-be");
    let reference = reference(&dir);
    for kind in [Kind::Ros2, Kind::Ros1] {
        let path = file(&dir, &[&format!("{kind:?}"), "be"]);
        let messages: Vec<_> = (0..FRAMES).map(|k| raw_message(kind, k, &raw(k, "mono16", true, false))).collect();
        write_mcap(&path, &schema(kind, false), &messages);
        assert_same(&format!("{kind:?} mono16 BE"), &read(&path).unwrap(), &reference);
        // The same bytes with is_bigendian = 0 take the noise bytes as the high bytes.
        let path = file(&dir, &[&format!("{kind:?}"), "be-unflagged"]);
        let messages: Vec<_> = (0..FRAMES)
            .map(|k| {
                let mut r = raw(k, "mono16", true, false);
                r.big_endian = false;
                raw_message(kind, k, &r)
            })
            .collect();
        write_mcap(&path, &schema(kind, false), &messages);
        assert!(read(&path).unwrap().images != reference.images, "{kind:?}: is_bigendian was ignored");
    }
}

fn encode(img: image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), format).unwrap();
    out
}

fn grey_png(k: usize) -> Vec<u8> {
    let img = image::GrayImage::from_raw(W as u32, H as u32, grey(k)).unwrap();
    encode(image::DynamicImage::ImageLuma8(img), image::ImageFormat::Png)
}

fn rgb_image(k: usize) -> image::DynamicImage {
    let px: Vec<u8> = colour(k).concat();
    image::DynamicImage::ImageRgb8(image::RgbImage::from_raw(W as u32, H as u32, px).unwrap())
}

#[test]
fn compressed_in_every_schema_matches_mono8() {
    let dir = common::temp_dir("compressed");
    let reference = reference(&dir);
    // Lossless codecs, grey and colour; `format` strings that lie or say too much do not matter.
    type Encoder = fn(usize) -> Vec<u8>;
    let codecs: [(&str, Encoder, &str); 4] = [
        ("grey-png", grey_png, "png"),
        ("rgb-png", |k| encode(rgb_image(k), image::ImageFormat::Png), "bgr8; jpeg compressed bgr8"),
        ("rgb-webp", |k| encode(rgb_image(k), image::ImageFormat::WebP), "jpeg"),
        ("grey-png-noformat", grey_png, ""),
    ];
    for &kind in &KINDS {
        for (name, bytes, format) in codecs {
            let label = format!("{kind:?} {name}");
            let messages: Vec<_> = (0..FRAMES).map(|k| compressed_message(kind, k, &bytes(k), format)).collect();
            let path = file(&dir, &[&format!("{kind:?}"), name]);
            write_mcap(&path, &schema(kind, true), &messages);
            let t = read(&path).unwrap_or_else(|e| panic!("{label}: {e}"));
            assert_same(&label, &t, &reference);
        }
        // JPEG is lossy: the frames decode at their size with the stamps, close to the originals.
        let messages: Vec<_> = (0..FRAMES)
            .map(|k| compressed_message(kind, k, &encode(rgb_image(k), image::ImageFormat::Jpeg), "png"))
            .collect();
        let path = file(&dir, &[&format!("{kind:?}"), "jpeg"]);
        write_mcap(&path, &schema(kind, true), &messages);
        let t = read(&path).unwrap();
        assert_eq!(t.source_size, (W, H));
        assert_eq!(t.header_times[1], Some(stamp(1)));
        let mean_err = t.images[0].pixels.iter().zip(&reference.images[0].pixels).map(|(a, b)| a.abs_diff(*b) as f64);
        assert!(mean_err.sum::<f64>() / (64.0 * 32.0) < 12.0, "{kind:?} jpeg far from the original");
    }
}

fn bad_frame_message(path: &Path) -> String {
    match read(path) {
        Err(e) if matches!(*e, semseq::Error::BadFrame { .. }) => e.to_string(),
        other => panic!("expected a BadFrame error, got {:?}", other.map(|t| t.source_size)),
    }
}

#[test]
fn unknown_encoding_is_an_error_naming_it() {
    let dir = common::temp_dir("unknown-encoding");
    for kind in KINDS {
        let mut r = raw(0, "mono8", false, false);
        r.encoding = "yuv444_weird".into();
        let path = file(&dir, &[&format!("{kind:?}")]);
        write_mcap(&path, &schema(kind, false), &[raw_message(kind, 0, &r)]);
        let e = bad_frame_message(&path);
        assert!(e.contains("\"yuv444_weird\"") && e.contains("/camera/image") && e.contains("bayer_rggb8"), "{e}");
    }
}

#[test]
fn broken_ros_messages_are_errors_not_panics() {
    let dir = common::temp_dir("broken");
    let good = ros2_image(stamp(0), &raw(0, "rgb8", false, false), false);

    // An encapsulation header that is not plain CDR.
    let mut bad = good.clone();
    bad[1] = 0x07;
    let path = file(&dir, &["ros2-bad-header"]);
    write_mcap(&path, &schema(Kind::Ros2, false), &[bad]);
    let e = bad_frame_message(&path);
    assert!(e.contains("encapsulation") && e.contains("sensor_msgs/msg/Image"), "{e}");

    // Shorter than the encapsulation header, and cut in the middle of the data.
    for (name, msg) in [("ros2-tiny", good[..3].to_vec()), ("ros2-cut", good[..good.len() / 2].to_vec())] {
        let path = file(&dir, &[name]);
        write_mcap(&path, &schema(Kind::Ros2, false), &[msg]);
        bad_frame_message(&path);
    }
    let compressed = ros2_compressed(stamp(0), &grey_png(0), "png");
    let path = file(&dir, &["ros2-compressed-cut"]);
    write_mcap(&path, &schema(Kind::Ros2, true), &[compressed[..40].to_vec()]);
    bad_frame_message(&path);

    // ROS 1: cut, and a data length larger than the message.
    let good = ros1_image(0, &raw(0, "mono8", false, false));
    let mut huge = good.clone();
    let at = good.len() - W * H - 4;
    huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    for (name, msg) in [("ros1-cut", good[..good.len() - 1].to_vec()), ("ros1-huge", huge)] {
        let path = file(&dir, &[name]);
        write_mcap(&path, &schema(Kind::Ros1, false), &[msg]);
        let e = bad_frame_message(&path);
        assert!(e.contains("truncated"), "{e}");
    }

    // A ROS 1 image whose data is shorter than height x step.
    let mut r = raw(0, "mono8", false, false);
    r.data.truncate(W * H - 1);
    let path = file(&dir, &["ros1-short-data"]);
    write_mcap(&path, &schema(Kind::Ros1, false), &[ros1_image(0, &r)]);
    assert!(bad_frame_message(&path).contains("needs"));
}
