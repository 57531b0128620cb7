//! Scene-attribute models (`semseq attributes`, `--attributes model:M.onnx`): semseq's
//! preprocessing and tract's inference against an independent pipeline (Pillow + onnxruntime,
//! `tools/onnx_oracle.py`) on the small models of `fixtures/models` (made by
//! `tools/make_test_models.py`), determinism, and the errors a user meets.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use semseq::model::ImageModel;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_semseq"))
}

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/models")
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A deterministic colour texture: gradients, stripes and a few blocks, different per frame.
fn frame(k: usize, w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        let (x, y, k) = (x as usize, y as usize, k);
        let r = (x * 255 / w as usize + k * 37) % 256;
        let g = (y * 255 / h as usize + (x / 3 + k) % 5 * 40) % 256;
        let b = if ((x / 4) + (y / 4) + k) % 3 == 0 { 230 } else { (k * 53 + x * y) % 200 };
        image::Rgb([r as u8, g as u8, b as u8])
    })
}

/// `count` PNG frames of `w x h` in `dir/frames`, packed into `dir/rec.mcap` (1 s apart).
fn recording(dir: &Path, count: usize, w: u32, h: u32) -> (PathBuf, PathBuf) {
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let files: Vec<PathBuf> = (0..count)
        .map(|k| {
            let f = frames.join(format!("frame{k:03}.png"));
            frame(k, w, h).save(&f).unwrap();
            f
        })
        .collect();
    let rec = dir.join("rec.mcap");
    common::pack_images(&files, &rec, 1_700_000_000_000_000_000);
    (frames, rec)
}

fn run_ok(cmd: &mut Command) -> String {
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{cmd:?}: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The vectors of an attribute recording, in message order.
fn vectors(path: &Path) -> Vec<Vec<f64>> {
    let rec = semseq::input::Recording::open(path).unwrap();
    let channels = rec.channels().unwrap();
    let ids: Vec<u16> = channels.keys().cloned().collect();
    let (messages, _) = rec.messages(&ids).unwrap();
    messages
        .iter()
        .map(|m| {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            v["probabilities"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
        })
        .collect()
}

fn max_abs_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| {
            assert_eq!(x.len(), y.len());
            x.iter().zip(y).map(|(p, q)| (p - q).abs())
        })
        .fold(0.0, f64::max)
}

/// A float32 `.npy` array (little endian, C order): its shape and values.
fn read_npy(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..6], b"\x93NUMPY");
    let (len, start) = if b[6] == 1 {
        (u16::from_le_bytes([b[8], b[9]]) as usize, 10)
    } else {
        (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12)
    };
    let header = std::str::from_utf8(&b[start..start + len]).unwrap();
    assert!(header.contains("'descr': '<f4'") && header.contains("'fortran_order': False"), "{header}");
    let shape_text = header.split("'shape': (").nth(1).unwrap().split(')').next().unwrap();
    let shape = shape_text.split(',').filter(|s| !s.trim().is_empty()).map(|s| s.trim().parse().unwrap()).collect();
    let data = b[start + len..].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    (shape, data)
}

#[test]
fn resize_equals_pillow_bilinear_bit_for_bit() {
    let Some(mut python) = common::python_with("PIL, numpy") else { return };
    let dir = common::temp_dir("resize-pillow");
    let src = frame(3, 97, 61);
    src.save(dir.join("src.png")).unwrap();
    // Down, up, one axis only, and odd ratios.
    let sizes = [(32, 24), (224, 224), (50, 61), (97, 30), (200, 150), (7, 5), (96, 60)];
    let script = format!(
        "from PIL import Image\nim = Image.open({:?}).convert('RGB')\nfor w, h in {:?}:\n    im.resize((w, h), Image.BILINEAR).save({:?} + f'/pil_{{w}}x{{h}}.png')\n",
        dir.join("src.png").display().to_string(),
        sizes,
        dir.display().to_string()
    );
    run_ok(python.args(["-c", &script]));
    for (w, h) in sizes {
        let ours = semseq::model::resize::resize_rgb_bilinear(src.as_raw(), 97, 61, w, h);
        let pil = image::open(dir.join(format!("pil_{w}x{h}.png"))).unwrap().into_rgb8();
        let differing = ours.iter().zip(pil.as_raw()).filter(|(a, b)| a != b).count();
        assert_eq!(differing, 0, "{w}x{h}: {differing} of {} samples differ from Pillow", ours.len());
    }
}

#[test]
fn attributes_equal_onnxruntime_on_the_same_frames() {
    let Some(_) = common::python_with("onnxruntime, PIL, numpy") else { return };
    let dir = common::temp_dir("attrs-oracle");
    // A size that needs resizing (80x60 -> the models' 32x24) and one that does not.
    for (tag, w, h) in [("resized", 80, 60), ("exact", 32, 24)] {
        let case = dir.join(tag);
        let (frames, rec) = recording(&case, 11, w, h);
        for model in ["tiny", "tiny_raw", "tiny_softmax"] {
            let onnx = models().join(format!("{model}.onnx"));
            let out = case.join(format!("{model}.mcap"));
            run_ok(bin().arg("attributes").arg(&rec).arg("--model").arg(&onnx).arg("-o").arg(&out));
            let tensor = case.join(format!("{model}.npy"));
            let expected = common::onnx_oracle(
                common::python_with("onnxruntime").unwrap(),
                &onnx,
                &frames,
                &case.join(format!("{model}.json")),
                Some(&tensor),
            );
            let ours = vectors(&out);
            let err = max_abs_diff(&ours, &expected);
            assert!(err <= 1e-4, "{tag} {model}: max |semseq - onnxruntime| = {err:e}");
            assert!(ours.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
            // The model's input tensor itself: decode, resize and normalise exactly as Pillow and
            // numpy do (float32, bit for bit).
            let m = ImageModel::load(&onnx, None).unwrap();
            let (shape, data) = read_npy(&tensor);
            assert_eq!(shape, vec![11, 3, 24, 32]);
            for k in 0..11 {
                let ours = m.input_tensor(frame(k, w, h).as_raw(), w as usize, h as usize);
                let theirs = &data[k * ours.len()..(k + 1) * ours.len()];
                let differing = ours.iter().zip(theirs).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
                assert_eq!(differing, 0, "{tag} {model} frame {k}: {differing} input values differ");
            }
            eprintln!("{tag} {model}: max |semseq - onnxruntime| = {err:.2e}");
        }
    }
}

/// The ONNX Runtime library that pip's onnxruntime ships (for `--model-backend onnxruntime`).
fn onnxruntime_lib() -> Option<PathBuf> {
    let mut python = common::python_with("onnxruntime")?;
    let out = run_ok(python.args([
        "-c",
        "import onnxruntime, os, glob; print(sorted(glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi', 'libonnxruntime.so*')))[0])",
    ]));
    Some(PathBuf::from(out.trim()))
}

#[test]
fn the_onnxruntime_backend_matches_the_oracle_and_is_deterministic() {
    let Some(lib) = onnxruntime_lib() else { return };
    let dir = common::temp_dir("attrs-ort-backend");
    let (frames, rec) = recording(&dir, 19, 80, 60);
    for model in ["tiny", "tiny_softmax"] {
        let onnx = models().join(format!("{model}.onnx"));
        let mut outs = Vec::new();
        for threads in ["1", "2"] {
            let out = dir.join(format!("{model}-{threads}.mcap"));
            run_ok(
                bin()
                    .env("RAYON_NUM_THREADS", threads)
                    .arg("attributes")
                    .arg(&rec)
                    .arg("--model")
                    .arg(&onnx)
                    .arg("-o")
                    .arg(&out)
                    .args(["--model-backend", "onnxruntime", "--onnxruntime-lib"])
                    .arg(&lib),
            );
            outs.push(out);
        }
        assert_eq!(std::fs::read(&outs[0]).unwrap(), std::fs::read(&outs[1]).unwrap(), "{model}: 1 vs 2 threads");
        let expected = common::onnx_oracle(
            common::python_with("onnxruntime").unwrap(),
            &onnx,
            &frames,
            &dir.join(format!("{model}.json")),
            None,
        );
        let err = max_abs_diff(&vectors(&outs[0]), &expected);
        assert!(err <= 1e-4, "{model}: max |semseq onnxruntime backend - oracle| = {err:e}");
        // And tract agrees with it.
        let tract = dir.join(format!("{model}-tract.mcap"));
        run_ok(bin().arg("attributes").arg(&rec).arg("--model").arg(&onnx).arg("-o").arg(&tract));
        let err = max_abs_diff(&vectors(&outs[0]), &vectors(&tract));
        assert!(err <= 1e-4, "{model}: max |onnxruntime - tract| = {err:e}");
    }
    // Without a library: a clear error.
    let o = bin()
        .env_remove("ORT_DYLIB_PATH")
        .arg("attributes")
        .arg(&rec)
        .arg("--model")
        .arg(models().join("tiny.onnx"))
        .arg("-o")
        .arg(dir.join("none.mcap"))
        .args(["--model-backend", "onnxruntime"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--onnxruntime-lib") && e.contains("ORT_DYLIB_PATH"), "{e}");
}

#[test]
fn a_dynamic_model_takes_its_size_from_the_manifest_and_still_matches_onnxruntime() {
    let Some(_) = common::python_with("onnxruntime, PIL, numpy") else { return };
    let dir = common::temp_dir("attrs-dynamic");
    let (frames, rec) = recording(&dir, 5, 48, 40);
    // Without a manifest: refused, naming input_size.
    let bare = dir.join("dyn.onnx");
    std::fs::copy(models().join("tiny_dynamic.onnx"), &bare).unwrap();
    let o =
        bin().arg("attributes").arg(&rec).arg("--model").arg(&bare).arg("-o").arg(dir.join("x.mcap")).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("dyn.onnx") && e.contains("dynamic height and width") && e.contains("\"input_size\""), "{e}");
    assert!(!dir.join("x.mcap").exists());
    // With one beside it.
    std::fs::copy(models().join("tiny_dynamic_sized.json"), dir.join("dyn.json")).unwrap();
    let out = dir.join("dyn.mcap");
    run_ok(bin().arg("attributes").arg(&rec).arg("--model").arg(&bare).arg("-o").arg(&out));
    let expected = common::onnx_oracle(
        common::python_with("onnxruntime").unwrap(),
        &bare,
        &frames,
        &dir.join("dyn.json.out"),
        None,
    );
    let err = max_abs_diff(&vectors(&out), &expected);
    assert!(err <= 1e-4, "max |semseq - onnxruntime| = {err:e}");
}

#[test]
fn one_and_two_threads_write_the_same_bytes() {
    let dir = common::temp_dir("attrs-threads");
    let (_, rec) = recording(&dir, 21, 64, 48);
    let onnx = models().join("tiny.onnx");
    let mut outs = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.join(format!("t{threads}.mcap"));
        run_ok(
            bin()
                .env("RAYON_NUM_THREADS", threads)
                .arg("attributes")
                .arg(&rec)
                .arg("--model")
                .arg(&onnx)
                .arg("-o")
                .arg(&out),
        );
        outs.push(std::fs::read(&out).unwrap());
    }
    assert_eq!(outs[0], outs[1]);
    // Channel metadata: the labels, the model and its sha256, the preprocessing.
    let rec = semseq::input::Recording::open(&dir.join("t1.mcap")).unwrap();
    let channels = rec.channels().unwrap();
    let ch = channels.values().next().unwrap();
    assert_eq!(ch.topic, "/scene_attributes");
    assert_eq!(ch.schema.as_ref().unwrap().name, "semseq.SceneAttributes");
    let md = &ch.metadata;
    assert_eq!(md["model"], "tiny.onnx");
    let sha = {
        use sha2::Digest;
        sha2::Sha256::digest(std::fs::read(&onnx).unwrap()).iter().map(|b| format!("{b:02x}")).collect::<String>()
    };
    assert_eq!(md["model_sha256"], sha);
    let labels: Vec<String> = serde_json::from_str(&md["labels"]).unwrap();
    assert_eq!(labels.len(), 6);
    let pre: serde_json::Value = serde_json::from_str(&md["preprocessing"]).unwrap();
    assert_eq!(pre["input_size"], serde_json::json!([24, 32]));
    assert_eq!(pre["transform"], "none");
    // One message per frame at its log time, the header time kept in `timestamp`.
    let (messages, _) = rec.messages(&[ch.id]).unwrap();
    assert_eq!(messages.len(), 21);
    for (k, m) in messages.iter().enumerate() {
        let t = 1_700_000_000_000_000_000 + k as u64 * 1_000_000_000;
        assert_eq!(m.log_time, t);
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(v["timestamp"]["sec"], t / 1_000_000_000);
    }
}

#[test]
fn model_inline_and_attribute_file_give_identical_runs() {
    let dir = common::temp_dir("attrs-inline-file");
    let fixtures = root().join("fixtures");
    let onnx = models().join("tiny_raw.onnx");
    let attrs = dir.join("attrs.mcap");
    run_ok(
        bin().arg("attributes").arg(fixtures.join("reference.mcap")).arg("--model").arg(&onnx).arg("-o").arg(&attrs),
    );
    let mut outs = Vec::new();
    for (tag, source, line) in [
        ("inline", format!("model:{}", onnx.display()), "attributes: model:tiny_raw.onnx, D = 6"),
        ("file", attrs.display().to_string(), "attributes: file:attrs.mcap, D = 6"),
    ] {
        let out = dir.join(tag);
        let stdout = run_ok(
            bin()
                .arg("run")
                .arg("--reference")
                .arg(fixtures.join("reference.mcap"))
                .arg("--query")
                .arg(fixtures.join("query.mcap"))
                .args(["--method", "semantic", "--no-rrd", "--states", "3", "--attributes", &source])
                .arg("--out")
                .arg(&out),
        );
        assert!(stdout.contains("segments:") && stdout.contains(line), "{stdout}");
        outs.push(out);
    }
    // Everything equal but the name of the source.
    let o = bin()
        .arg("diff")
        .arg(&outs[0])
        .arg(&outs[1])
        .args(["--ignore-metadata", "attribute_source", "--score-tolerance", "0", "--matrix-tolerance", "0"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    // The run records which model made the attributes, either way.
    for out in &outs {
        let rec = semseq::input::Recording::open(&out.join("query.semseq.mcap")).unwrap();
        let md = rec.last_metadata("semseq.run").unwrap().unwrap();
        assert_eq!(md["attribute_model"], "tiny_raw.onnx");
        assert_eq!(md["attribute_dims"], "6");
    }
}

#[test]
fn bad_models_and_manifests_are_clear_errors() {
    let dir = common::temp_dir("attrs-bad");
    let (_, rec) = recording(&dir, 4, 40, 30);
    let attempt = |model: &Path, extra: &[&str]| {
        let out = dir.join("out.mcap");
        let o = bin()
            .arg("attributes")
            .arg(&rec)
            .arg("--model")
            .arg(model)
            .arg("-o")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(!out.exists(), "a failed run left {}", out.display());
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    // Not an ONNX file.
    let junk = dir.join("junk.onnx");
    std::fs::write(&junk, b"this is not a protobuf model").unwrap();
    let (code, e) = attempt(&junk, &[]);
    assert_eq!(code, Some(2));
    assert!(e.contains("junk.onnx") && e.contains("not an ONNX model"), "{e}");
    // Raw outputs with transform none: the flag is named; with the flag it works.
    let raw = dir.join("raw.onnx");
    std::fs::copy(models().join("tiny_raw.onnx"), &raw).unwrap();
    let (code, e) = attempt(&raw, &["--attribute-transform", "none"]);
    assert_eq!(code, Some(2));
    assert!(e.contains("outside [0, 1]") && e.contains("--attribute-transform") && e.contains("frame 0"), "{e}");
    run_ok(
        bin()
            .arg("attributes")
            .arg(&rec)
            .arg("--model")
            .arg(&raw)
            .arg("-o")
            .arg(dir.join("ok.mcap"))
            .args(["--attribute-transform", "sigmoid"]),
    );
    // A manifest with an unknown key.
    let m = dir.join("keyed.onnx");
    std::fs::copy(models().join("tiny.onnx"), &m).unwrap();
    std::fs::write(dir.join("keyed.json"), r#"{"transform": "none", "normalise": true}"#).unwrap();
    let (code, e) = attempt(&m, &[]);
    assert_eq!(code, Some(2));
    assert!(e.contains("keyed.json") && e.contains("unknown field `normalise`"), "{e}");
    // A manifest whose labels do not match the outputs.
    std::fs::write(dir.join("keyed.json"), r#"{"labels": ["a", "b"]}"#).unwrap();
    let (code, e) = attempt(&m, &[]);
    assert_eq!(code, Some(2));
    assert!(e.contains("2 labels for a model with 6 outputs"), "{e}");
    // A missing model file.
    let (code, e) = attempt(&dir.join("missing.onnx"), &[]);
    assert_eq!(code, Some(2));
    assert!(e.contains("missing.onnx"), "{e}");
}

#[test]
fn an_output_length_that_changes_between_frames_is_an_error() {
    let Some(mut python) = common::python_with("onnx") else { return };
    let dir = common::temp_dir("attrs-variable");
    // NonZero of (x > 0.5): as many outputs as bright samples, so frames differ (one vector per
    // frame, [1, k]).
    let model = dir.join("variable.onnx");
    let script = format!(
        r#"
import onnx
from onnx import helper, TensorProto
x = helper.make_tensor_value_info('image', TensorProto.FLOAT, [1, 3, 24, 32])
y = helper.make_tensor_value_info('attributes', TensorProto.FLOAT, None)
t = helper.make_node('Constant', [], ['t'], value=helper.make_tensor('tv', TensorProto.FLOAT, [], [0.5]))
g = helper.make_node('Greater', ['image', 't'], ['g'])
nz = helper.make_node('NonZero', ['g'], ['nz'])
c = helper.make_node('Cast', ['nz'], ['c'], to=TensorProto.FLOAT)
# Row 3 of NonZero's [4, k] (the column indices), as one vector per frame: [1, k].
i = helper.make_node('Constant', [], ['i'], value=helper.make_tensor('iv', TensorProto.INT64, [], [3]))
r = helper.make_node('Gather', ['c', 'i'], ['r'], axis=0)
a = helper.make_node('Constant', [], ['a'], value=helper.make_tensor('av', TensorProto.INT64, [1], [0]))
u = helper.make_node('Unsqueeze', ['r', 'a'], ['u'])
s = helper.make_node('Sigmoid', ['u'], ['attributes'])
graph = helper.make_graph([t, g, nz, c, i, r, a, u, s], 'variable', [x], [y])
m = helper.make_model(graph, opset_imports=[helper.make_opsetid('', 13)])
m.ir_version = 8
onnx.save(m, {:?})
"#,
        model.display().to_string()
    );
    run_ok(python.args(["-c", &script]));
    let (_, rec) = recording(&dir, 4, 32, 24);
    let o = bin()
        .arg("attributes")
        .arg(&rec)
        .arg("--model")
        .arg(&model)
        .arg("-o")
        .arg(dir.join("o.mcap"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("values for this frame") && e.contains("for the first") && e.contains("frame 1"), "{e}");
}

#[test]
fn recorded_raw_responses_need_a_transform() {
    // A reference whose attribute channel holds raw responses (outside [0, 1]).
    let dir = common::temp_dir("attrs-recorded-raw");
    let fixtures = root().join("fixtures");
    let rec = semseq::input::Recording::open(&fixtures.join("reference.mcap")).unwrap();
    let images = semseq::input::image_messages(&rec, &Default::default()).unwrap();
    let raw: Vec<Vec<f64>> =
        (0..images.messages.len()).map(|k| (0..5).map(|d| ((k / 40 + d) % 4) as f64 * 3.0 - 4.0).collect()).collect();
    let rows: Vec<(u64, u64, &[f64])> =
        images.messages.iter().zip(&raw).map(|(m, v)| (m.log_time, m.log_time, v.as_slice())).collect();
    let attrs = dir.join("raw.mcap");
    semseq::output::recording::write_attribute_recording(&attrs, "/raw", &[], &Default::default(), &rows, false)
        .unwrap();
    let run = |extra: &[&str]| {
        bin()
            .arg("run")
            .arg("--reference")
            .arg(fixtures.join("reference.mcap"))
            .arg("--query")
            .arg(fixtures.join("query.mcap"))
            .args(["--method", "semantic", "--no-rrd", "--force", "--attributes"])
            .arg(&attrs)
            .arg("--out")
            .arg(dir.join("out"))
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("raw.mcap") && e.contains("outside [0, 1]") && e.contains("--attribute-transform"), "{e}");
    let o = run(&["--attribute-transform", "minmax"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
