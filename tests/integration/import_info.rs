//! `semseq import` and `semseq info` at the process boundary: image folders made here with the
//! `image` crate, the committed fixtures, and the Corridor data set in `../shared`.

use crate::common;

use std::collections::BTreeMap;
use std::path::Path;

use foxglove::Decode;
use semseq::input::ground_truth::GroundTruthRows;

use common::{arg as s, semseq, semseq_ok as ok};

/// Run semseq and require exit code 2; returns stderr.
fn fails(args: &[&str]) -> String {
    let o = semseq(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "semseq {args:?}: expected exit 2, stderr:\n{err}");
    err
}

fn png(k: usize, w: u32, h: u32) -> Vec<u8> {
    let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([(k * 23 + x as usize * 3 + y as usize * 7) as u8]));
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png).unwrap();
    out
}

fn jpeg(k: usize) -> Vec<u8> {
    let img = image::RgbImage::from_fn(8, 6, |x, y| image::Rgb([(k * 30) as u8, (x * 20) as u8, (y * 30) as u8]));
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Jpeg).unwrap();
    out
}

/// A folder of `names`, each a distinct 8x6 PNG; returns the bytes by name.
fn png_folder(dir: &Path, names: &[&str]) -> BTreeMap<String, Vec<u8>> {
    std::fs::create_dir_all(dir).unwrap();
    names
        .iter()
        .enumerate()
        .map(|(k, n)| {
            let bytes = png(k, 8, 6);
            std::fs::write(dir.join(n), &bytes).unwrap();
            (n.to_string(), bytes)
        })
        .collect()
}

/// One message as read back.
struct Msg {
    log_time: u64,
    data: Vec<u8>,
}

/// Messages by topic, channel metadata by topic and metadata records of an MCAP file.
struct Read {
    topics: BTreeMap<String, Vec<Msg>>,
    channel_meta: BTreeMap<String, BTreeMap<String, String>>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
}

fn read(path: &Path) -> Read {
    let bytes = std::fs::read(path).unwrap();
    let mut topics: BTreeMap<String, Vec<Msg>> = BTreeMap::new();
    let mut channel_meta = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        channel_meta.insert(m.channel.topic.clone(), m.channel.metadata.clone());
        topics
            .entry(m.channel.topic.clone())
            .or_default()
            .push(Msg { log_time: m.log_time, data: m.data.into_owned() });
    }
    let summary = mcap::Summary::read(&bytes).unwrap().expect("summary");
    let metadata = summary
        .metadata_indexes
        .iter()
        .map(|i| {
            let m = mcap::read::metadata(&bytes, i).unwrap();
            (m.name, m.metadata)
        })
        .collect();
    Read { topics, channel_meta, metadata }
}

/// The image data of the default topic, with log time and header time.
fn images(r: &Read) -> Vec<(u64, u64, Vec<u8>, String)> {
    r.topics["/camera/image/compressed"]
        .iter()
        .map(|m| {
            let c = foxglove::messages::CompressedImage::decode(m.data.as_slice()).unwrap();
            (m.log_time, c.timestamp.unwrap().total_nanos(), c.data.to_vec(), c.format)
        })
        .collect()
}

fn json(m: &Msg) -> serde_json::Value {
    serde_json::from_slice(&m.data).unwrap()
}

#[test]
fn natural_order_rate_and_bytes_copied() {
    let dir = common::temp_dir("import-order");
    let folder = dir.join("imgs");
    // Written in an order that is neither natural nor lexicographic.
    let names = ["Image10.png", "Image2.png", "Image1.png", "Image100.png", "Image3.png"];
    let bytes = png_folder(&folder, &names);
    let out = dir.join("t.mcap");
    let stdout = ok(&["import", s(&folder), "-o", s(&out), "--rate", "4", "--start", "1700000000.5"]);
    assert!(stdout.contains("5 imported: Image1.png .. Image100.png"), "{stdout}");
    let r = read(&out);
    let got = images(&r);
    let order = ["Image1.png", "Image2.png", "Image3.png", "Image10.png", "Image100.png"];
    assert_eq!(got.len(), 5);
    for (k, (log_time, stamp, data, format)) in got.iter().enumerate() {
        assert_eq!(data, &bytes[order[k]], "message {k} is not the bytes of {}", order[k]);
        assert_eq!(format, "png");
        let t = 1_700_000_000_500_000_000 + k as u64 * 250_000_000;
        assert_eq!((*log_time, *stamp), (t, t), "message {k}");
    }
    let import = &r.metadata["semseq.import"];
    assert_eq!((import["folder"].as_str(), import["frames"].as_str(), import["rate_hz"].as_str()), ("imgs", "5", "4"));
    assert!(!import.values().any(|v| v.contains(s(&dir))), "metadata names an absolute path: {import:?}");

    // An existing output is refused without --force and replaced with it.
    let err = fails(&["import", s(&folder), "-o", s(&out)]);
    assert!(err.contains("already exists") && err.contains("--force"), "{err}");
    ok(&["import", s(&folder), "-o", s(&out), "--force"]);
    assert_eq!(images(&read(&out))[0].0, 0, "default: 1 Hz from log time 0");
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers.len(), 2, "only imgs/ and t.mcap: {leftovers:?}");
}

#[test]
fn times_csv_every_and_glob() {
    let dir = common::temp_dir("import-select");
    let folder = dir.join("mixed");
    let names: Vec<String> = (0..7).map(|k| format!("f{k}.png")).collect();
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let bytes = png_folder(&folder, &name_refs);
    let jpegs: Vec<Vec<u8>> = (0..2).map(jpeg).collect();
    std::fs::write(folder.join("f7.jpg"), &jpegs[0]).unwrap();
    std::fs::write(folder.join("f8.jpg"), &jpegs[1]).unwrap();
    std::fs::write(folder.join("notes.txt"), "not an image").unwrap();
    std::fs::write(folder.join(".hidden.png"), png(99, 8, 6)).unwrap();

    // Times CSV (header, decimal seconds) for the 7 PNGs; every 3rd kept.
    let times = dir.join("times.csv");
    let secs = ["10", "10.5", "11.000000001", "12", "13.25", "14", "100"];
    std::fs::write(&times, format!("time\n{}\n", secs.join("\n"))).unwrap();
    let out = dir.join("every.mcap");
    let stdout = ok(&["import", s(&folder), "-o", s(&out), "--glob", "*.png", "--times", s(&times), "--every", "3"]);
    assert!(stdout.contains("7 in") && stdout.contains("3 imported"), "{stdout}");
    let got = images(&read(&out));
    let kept = [0, 3, 6];
    assert_eq!(got.len(), 3);
    for (j, &k) in kept.iter().enumerate() {
        assert_eq!(got[j].2, bytes[&names[k]]);
        assert_eq!(got[j].0, semseq::command::import::parse_seconds(secs[k]).unwrap());
    }
    assert_eq!(got[0].0, 10_000_000_000);

    // Without --glob: the text file is skipped with a warning, hidden files are not matched,
    // JPEG and PNG are both imported (codec from the bytes).
    let out = dir.join("all.mcap");
    let o = semseq(&["import", s(&folder), "-o", s(&out)]);
    assert!(o.status.success());
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(stderr.contains("skipping") && stderr.contains("notes.txt"), "{stderr}");
    assert!(stdout.contains("skipped:") && stdout.contains("notes.txt"), "{stdout}");
    let got = images(&read(&out));
    assert_eq!(got.len(), 9);
    assert_eq!((got[7].2.clone(), got[7].3.as_str()), (jpegs[0].clone(), "jpeg"));

    // The times CSV must have one row per selected image.
    let err = fails(&["import", s(&folder), "-o", s(&dir.join("x.mcap")), "--times", s(&times)]);
    assert!(err.contains("--times") && err.contains("7 times") && err.contains("9 images"), "{err}");
    // Frames of another size are refused (semseq run needs one size).
    std::fs::write(folder.join("f9.png"), png(9, 16, 6)).unwrap();
    let err = fails(&["import", s(&folder), "-o", s(&dir.join("x.mcap"))]);
    assert!(err.contains("f9.png") && err.contains("16x6") && err.contains("8x6"), "{err}");
    assert!(!dir.join("x.mcap").exists());
}

#[test]
fn attributes_with_and_without_header_ground_truth_and_crop() {
    let dir = common::temp_dir("import-attrs");
    let folder = dir.join("imgs");
    let names: Vec<String> = (1..=4).map(|k| format!("{k}.png")).collect();
    png_folder(&folder, &names.iter().map(String::as_str).collect::<Vec<_>>());
    let rows = ["0.1,0.9,0.5", "0.2,0.8,0.5", "0.3,0.7,0.5", "0.4,0.6,0.5"];
    let with_header = dir.join("attrs_h.csv");
    std::fs::write(&with_header, format!("indoor,outdoor,dark\n{}\n", rows.join("\n"))).unwrap();
    let without = dir.join("attrs.csv");
    std::fs::write(&without, format!("{}\n", rows.join("\n"))).unwrap();
    let gt = dir.join("gt.csv");
    std::fs::write(&gt, "query_index,reference_index\n0,0 1\n1,1\n3,2 3 4\n").unwrap();

    let out = dir.join("h.mcap");
    ok(&[
        "import",
        s(&folder),
        "-o",
        s(&out),
        "--attributes",
        s(&with_header),
        "--ground-truth",
        s(&gt),
        "--crop",
        "1,0,6,5",
    ]);
    let r = read(&out);
    let attrs = &r.topics["/scene_attributes"];
    assert_eq!(attrs.len(), 4);
    let images = images(&r);
    for (k, m) in attrs.iter().enumerate() {
        let v = json(m);
        let want: Vec<f64> = rows[k].split(',').map(|x| x.parse().unwrap()).collect();
        let got: Vec<f64> = v["probabilities"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(got, want);
        assert_eq!(m.log_time, images[k].0, "attributes at the image's log time");
    }
    assert_eq!(r.channel_meta["/scene_attributes"]["labels"], r#"["indoor","outdoor","dark"]"#);
    assert_eq!(r.channel_meta["/camera/image/compressed"]["semseq.crop"], "1,0,6,5");

    // Ground truth: rows 0, 1 and 3 (2 has none), at the images' log times.
    let truth = &r.topics["/semseq/ground_truth"];
    let got: Vec<(u64, serde_json::Value)> = truth.iter().map(|m| (m.log_time, json(m))).collect();
    assert_eq!(got.len(), 3);
    assert_eq!(got[2].1["query_index"], 3);
    assert_eq!(got[2].1["reference_index"], serde_json::json!([2, 3, 4]));
    assert_eq!(got[2].0, images[3].0);
    assert_eq!(got[2].1["timestamp"], serde_json::json!({"sec": images[3].0 / 1_000_000_000, "nsec": 0}));
    let back = semseq::input::ground_truth::query_channel(&out).unwrap().expect("ground truth channel");
    assert_eq!(
        back.within(usize::MAX, None).unwrap(),
        GroundTruthRows::read(&gt).unwrap().within(usize::MAX, None).unwrap()
    );

    // semseq run reads the imported attributes (labels included) as it reads any recording.
    let pre = semseq::params::Params::preset(semseq::params::Preset::Paper).preprocess;
    let opts = semseq::input::ReadOptions { need_attributes: true, every: 1, ..Default::default() };
    let t = semseq::input::read_traversal(&out, &opts, &pre).unwrap();
    let a = t.attributes.unwrap();
    assert_eq!((a.dims, a.labels.unwrap()[2].as_str(), a.values[3]), (3, "dark", 0.2));

    // Without a header: the same values, no labels metadata.
    let out = dir.join("n.mcap");
    ok(&["import", s(&folder), "-o", s(&out), "--attributes", s(&without)]);
    let r = read(&out);
    assert_eq!(r.topics["/scene_attributes"].len(), 4);
    assert!(!r.channel_meta["/scene_attributes"].contains_key("labels"));
    assert!(!r.topics.contains_key("/semseq/ground_truth"));

    // Bad inputs name the flag and the file.
    let err = fails(&["import", s(&folder), "-o", s(&dir.join("x.mcap")), "--crop", "0,0,8,5"]);
    assert!(err.contains("--crop") && err.contains("8x6"), "{err}");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "0.1,0.2\n0.1\n0.1,0.2\n0.3,0.4\n").unwrap();
    let err = fails(&["import", s(&folder), "-o", s(&dir.join("x.mcap")), "--attributes", s(&bad)]);
    assert!(err.contains("--attributes") && err.contains("bad.csv") && err.contains("line 2"), "{err}");
    std::fs::write(&bad, "0.1\n0.2\n1.5\n0.3\n").unwrap();
    let err = fails(&["import", s(&folder), "-o", s(&dir.join("x.mcap")), "--attributes", s(&bad)]);
    assert!(err.contains("line 3") && err.contains("[0, 1]"), "{err}");
    std::fs::write(&bad, "0,0\n4,1\n").unwrap();
    let err = fails(&["import", s(&folder), "-o", s(&dir.join("x.mcap")), "--ground-truth", s(&bad)]);
    assert!(err.contains("ground truth") && err.contains("line 2: query index 4") && err.contains("4 frames"), "{err}");
    let err = fails(&["import", s(&folder), "-o", s(&dir.join("x.mcap")), "--glob", "[a-"]);
    assert!(err.contains("--glob"), "{err}");
    let err = fails(&["import", s(&folder), "-o", s(&dir.join("x.mcap")), "--every", "0"]);
    assert!(err.contains("--every"), "{err}");
    assert!(!dir.join("x.mcap").exists());
}

#[test]
fn empty_selection_is_a_clear_error() {
    let dir = common::temp_dir("import-empty");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = dir.join("t.mcap");
    let err = fails(&["import", s(&empty), "-o", s(&out)]);
    assert!(err.contains("no JPEG, PNG or WebP image") && err.contains("0 files match"), "{err}");
    // Only files that are not images, or a glob that matches nothing.
    std::fs::write(empty.join("readme.txt"), "hello").unwrap();
    let err = fails(&["import", s(&empty), "-o", s(&out)]);
    assert!(err.contains("1 files match") && err.contains("readme.txt"), "{err}");
    png_folder(&empty, &["a.png"]);
    let err = fails(&["import", s(&empty), "-o", s(&out), "--glob", "*.jpg"]);
    assert!(err.contains("--glob \"*.jpg\""), "{err}");
    let err = fails(&["import", s(&dir.join("missing")), "-o", s(&out)]);
    assert!(err.contains("missing"), "{err}");
    assert!(!out.exists());
}

#[test]
fn info_describes_an_imported_recording() {
    let dir = common::temp_dir("info-import");
    let folder = dir.join("imgs");
    let names: Vec<String> = (0..6).map(|k| format!("img{k}.png")).collect();
    png_folder(&folder, &names.iter().map(String::as_str).collect::<Vec<_>>());
    let attrs = dir.join("a.csv");
    std::fs::write(&attrs, "a,b\n0,1\n0,1\n0,1\n1,0\n1,0\n1,0\n").unwrap();
    let out = dir.join("t.mcap");
    ok(&["import", s(&folder), "-o", s(&out), "--attributes", s(&attrs), "--rate", "2"]);

    let text = ok(&["info", s(&out)]);
    for needle in [
        "summary:     present (statistics",
        "messages:    12 on 2 channels",
        "duration 2.500 s",
        "/camera/image/compressed  foxglove.CompressedImage (protobuf)",
        "6 frames, foxglove.CompressedImage (protobuf), first frame 8x6 png",
        "6 vectors, D = 2, labels a, b",
        "metadata semseq.import",
    ] {
        assert!(text.contains(needle), "info lacks {needle:?}:\n{text}");
    }
    let j: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&out)])).unwrap();
    assert_eq!(j["messages"], 12);
    assert_eq!(j["summary"]["present"], true);
    assert_eq!(j["duration_s"], 2.5);
    assert_eq!(j["channels"][0]["messages"], 6);
    assert_eq!(j["images"][0]["topic"], "/camera/image/compressed");
    assert_eq!(
        j["images"][0]["first_frame"],
        serde_json::json!({"width": 8, "height": 6, "encoding": "png", "format": "png"})
    );
    assert_eq!(j["attributes"][0]["dims"], 2);
    assert_eq!(j["attributes"][0]["labels"], serde_json::json!(["a", "b"]));
    assert_eq!(j["run"], serde_json::Value::Null);
    // Stable key order: the JSON text itself is what scripts diff.
    let keys: Vec<&str> = j.as_object().unwrap().keys().map(String::as_str).collect();
    assert!(keys.contains(&"semseq_channels") && keys.contains(&"warnings"));
    assert_eq!(ok(&["info", "--json", s(&out)]), ok(&["info", "--json", s(&out)]));

    // The same through the library.
    let info = semseq::command::info::describe(&out).unwrap();
    assert_eq!((info.images[0].frames, info.attributes[0].dims), (6, Some(2)));

    // Cut off before its summary: still described, by streaming.
    let bytes = std::fs::read(&out).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() - 200]).unwrap();
    let info = semseq::command::info::describe(&cut).unwrap();
    assert!(!info.summary.present);
    assert_eq!(info.summary.counted_by, "stream");
    assert_eq!(info.messages, 12);
    assert_eq!(info.images[0].first_frame.as_ref().unwrap().width, 8);
    assert!(!info.warnings.is_empty());
    assert!(ok(&["info", s(&cut)]).contains("summary:     absent"));

    // Not MCAP / missing: input errors.
    let err = fails(&["info", s(&attrs)]);
    assert!(err.contains("not an MCAP file"), "{err}");
    fails(&["info", s(&dir.join("missing.mcap"))]);
}

#[test]
fn info_lists_derived_channels_and_run_parameters() {
    let dir = common::temp_dir("info-run");
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let out = dir.join("out");
    ok(&[
        "run",
        "--reference",
        s(&fx.join("reference.mcap")),
        "--query",
        s(&fx.join("query.mcap")),
        "--out",
        s(&out),
        "--no-rrd",
        "--window",
        "12",
    ]);
    let q = out.join("query.semseq.mcap");
    let text = ok(&["info", s(&q)]);
    for needle in [
        "semseq channels: /semseq/vanilla/match",
        "/semseq/semantic/match",
        "/semseq/difference_row",
        "run (semseq.run):",
        "preset                 paper",
        "methods                vanilla,semantic",
        "enhance.window           12",
        "search.ds",
        "images:      none that semseq can read",
    ] {
        assert!(text.contains(needle), "info lacks {needle:?}:\n{text}");
    }
    let j: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&q)])).unwrap();
    let derived: Vec<&str> = j["semseq_channels"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert!(derived.contains(&"/semseq/vanilla/enhanced_row") && derived.contains(&"/semseq/semantic/enhanced_row"));
    assert_eq!(j["run"]["parameters"]["enhance"]["window"], 12);
    assert_eq!(j["run"]["reference_file"], "reference.mcap");
    assert_eq!(j["images"], serde_json::json!([]));
    let r = ok(&["info", s(&out.join("reference.semseq.mcap"))]);
    assert!(r.contains("/semseq/segment") && r.contains("segments "), "{r}");
}

/// Import `../shared/data/corridor`, run vanilla SeqSLAM on it with each preset, report max F1.
#[test]
fn corridor_import_then_run() {
    let Some(corridor) = common::shared("data/corridor") else { return };
    let dir = common::temp_dir("corridor");
    let (reference, query) = (dir.join("ref.mcap"), dir.join("query.mcap"));
    let gt = corridor.join("ground_truth.csv");
    ok(&["import", s(&corridor.join("ref")), "-o", s(&reference), "--rate", "10"]);
    ok(&["import", s(&corridor.join("query")), "-o", s(&query), "--rate", "10", "--ground-truth", s(&gt)]);
    let info = semseq::command::info::describe(&reference).unwrap();
    let frame = info.images[0].first_frame.clone().unwrap();
    assert_eq!(
        (info.images[0].frames, frame.width, frame.height, frame.encoding.as_deref()),
        (111, 160, 120, Some("jpeg"))
    );
    // Bytes copied: the first message is the first file.
    let first = std::fs::read(corridor.join("ref").join("0000000.jpg")).unwrap();
    assert_eq!(images(&read(&reference))[0].2, first);
    let carried = semseq::input::ground_truth::query_channel(&query).unwrap().unwrap();
    assert_eq!(
        carried.within(usize::MAX, None).unwrap(),
        GroundTruthRows::read(&gt).unwrap().within(usize::MAX, None).unwrap()
    );

    let evaluation = |stdout: &str| -> String {
        stdout
            .lines()
            .find(|l| l.starts_with("vanilla:") && l.contains("max F1"))
            .expect("an evaluation line")
            .to_string()
    };
    // Max F1 as docs/fidelity.md's Corridor table states it (a regression golden: measured with
    // this code), and the ground truth import carried into the query evaluating exactly as the
    // CSV it came from.
    for (preset, want) in [
        ("paper", ["precision 1.000  recall 0.477", "max F1 0.788"]),
        ("openseqslam", ["precision 0.886  recall 0.279", "max F1 0.716"]),
    ] {
        let run = |name: &str, csv: bool| {
            let out = dir.join(format!("out-{preset}-{name}"));
            let mut args =
                vec!["run", "--reference", s(&reference), "--query", s(&query), "--out", s(&out), "--no-rrd"];
            args.extend(["--method", "vanilla", "--preset", preset]);
            if csv {
                args.extend(["--ground-truth", s(&gt)]);
            }
            evaluation(&ok(&args))
        };
        let (with_csv, carried) = (run("csv", true), run("carried", false));
        println!("corridor, vanilla, preset {preset}: {with_csv}");
        assert!(want.iter().all(|w| with_csv.contains(w)), "preset {preset}: {with_csv}");
        assert_eq!(carried, with_csv, "preset {preset}: the carried ground truth evaluates differently");
    }
}

#[test]
fn info_describes_the_model_of_an_attribute_recording() {
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let dir = common::temp_dir("info-model");
    let out = dir.join("attrs.mcap");
    let (reference, model) = (fx.join("reference.mcap"), fx.join("models").join("tiny.onnx"));
    ok(&["attributes", s(&reference), "--model", s(&model), "-o", s(&out)]);
    let reference_info: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&reference)])).unwrap();
    let image_topic = reference_info["images"][0]["topic"].as_str().unwrap().to_string();

    let text = ok(&["info", s(&out)]);
    let made_from = format!("    made from:  reference.mcap, image topic {image_topic} (semseq ");
    for needle in [
        "D = 6, labels sky, road, trees, buildings, water, indoor lighting",
        "\n    model:      tiny.onnx (sha256 4ed2718b2156...)\n",
        "\n    input:      32 x 24 pixels (width x height), transform none\n",
        "\n    normalise:  mean [0.485, 0.456, 0.406], std [0.229, 0.224, 0.225]\n",
        made_from.as_str(),
    ] {
        assert!(text.contains(needle), "info lacks {needle:?}:\n{text}");
    }
    // The model lines follow their channel's line, under `attributes:`.
    let attributes = text.find("\nattributes:\n").expect("an attributes section");
    assert!(text[attributes..].find("    model:").is_some());

    let j: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", s(&out)])).unwrap();
    let a = &j["attributes"][0];
    // The existing keys unchanged; `model` is new (serde_json::Value sorts keys).
    let keys: Vec<&str> = a.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(keys, ["dims", "labels", "model", "topic", "vectors"]);
    assert_eq!(a["dims"], 6);
    let m = &a["model"];
    assert_eq!(m["file"], "tiny.onnx");
    assert_eq!(m["sha256"], "4ed2718b2156f98865723f0cedae410007d908161fc631e7b8cd0747a44f6d71");
    assert_eq!((m["input_width"].as_u64(), m["input_height"].as_u64()), (Some(32), Some(24)));
    assert_eq!(m["transform"], "none");
    // As recorded (the manifest's values as f32, widened).
    let close = |key: &str, want: [f64; 3]| {
        let got: Vec<f64> = m[key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(got.len() == 3 && got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-6), "{key}: {got:?}");
    };
    close("mean", [0.485, 0.456, 0.406]);
    close("std", [0.229, 0.224, 0.225]);
    assert_eq!(m["source_recording"], "reference.mcap");
    assert_eq!(m["image_topic"], image_topic.as_str());
    assert_eq!(m["semseq_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(m["preprocessing"]["input_size"], serde_json::json!([24, 32]));

    // A channel without the metadata `model` (the fixture's recorded attributes): no model.
    assert!(reference_info["attributes"][0]["model"].is_null());
    assert!(!ok(&["info", s(&reference)]).contains("    model:"));
}
