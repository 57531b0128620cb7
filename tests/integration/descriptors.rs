//! Learned descriptors (`--descriptor`, `semseq descriptors`): the difference rows against
//! onnxruntime's descriptors (Pillow + onnxruntime, `tools/onnx_oracle.py`) on the test-built
//! descriptor model `fixtures/models/tiny_descriptor.onnx`, the three sources giving one result,
//! streaming and thread counts, and the errors a user meets.

use crate::common::{self, arg, semseq, semseq_ok};

use std::path::{Path, PathBuf};

use semseq::input::outdir::read_output;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn model() -> PathBuf {
    root().join("fixtures/models/tiny_descriptor.onnx")
}

fn fixture(name: &str) -> PathBuf {
    root().join("fixtures").join(name)
}

/// `semseq run` on the fixtures with `extra`, `--no-rrd`, into `out`.
fn run(out: &Path, extra: &[&str]) -> String {
    let (r, q) = (fixture("reference.mcap"), fixture("query.mcap"));
    let mut args = vec!["run", "--reference", arg(&r), "--query", arg(&q), "--out", arg(out), "--no-rrd"];
    args.extend_from_slice(extra);
    semseq_ok(&args)
}

/// A failing `semseq` call: its exit code and stderr; `out`, when given, must not exist.
fn fails(args: &[&str], out: Option<&Path>) -> (i32, String) {
    let o = semseq(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "semseq {args:?} succeeded");
    if let Some(out) = out {
        assert!(!out.exists(), "{} written by a failed run", out.display());
    }
    (o.status.code().unwrap_or(-1), err)
}

/// A `semseq run` with `extra` that must fail with exit code 2 and write nothing: its stderr.
fn run_fails(dir: &Path, extra: &[&str]) -> String {
    let (r, q, out) = (fixture("reference.mcap"), fixture("query.mcap"), dir.join("refused"));
    let mut args = vec!["run", "--reference", arg(&r), "--query", arg(&q), "--out", arg(&out), "--no-rrd"];
    args.extend_from_slice(extra);
    let (code, err) = fails(&args, Some(&out));
    assert_eq!(code, 2, "{err}");
    err
}

/// An N x D float32 `.npy`.
fn write_npy(path: &Path, rows: usize, cols: usize, values: &[f32]) {
    std::fs::write(path, semseq::input::descriptors::npy_bytes(rows, cols, values)).unwrap();
}

/// Reads a float32 `.npy` (as semseq writes it): rows, cols, values.
fn read_npy(path: &Path) -> (usize, usize, Vec<f32>) {
    let a = semseq::input::descriptors::read_npy(path).unwrap();
    (a.rows, a.cols, a.values)
}

/// The corridor frames of `side` as PNG files in `dir/side` (the same pixels for semseq and
/// Pillow: no JPEG decoder in between), packed into `dir/side.mcap`.
fn corridor_pngs(corridor: &Path, side: &str, dir: &Path) -> (PathBuf, PathBuf) {
    let frames = dir.join(side);
    std::fs::create_dir_all(&frames).unwrap();
    let mut sources: Vec<PathBuf> =
        std::fs::read_dir(corridor.join(side)).unwrap().map(|e| e.unwrap().path()).collect();
    sources.sort();
    let files: Vec<PathBuf> = sources
        .iter()
        .map(|f| {
            let png = frames.join(f.file_stem().unwrap()).with_extension("png");
            image::open(f).unwrap().to_rgb8().save(&png).unwrap();
            png
        })
        .collect();
    let rec = dir.join(format!("{side}.mcap"));
    common::pack_images(&files, &rec, 1_700_000_000_000_000_000);
    (frames, rec)
}

#[test]
fn difference_rows_are_one_minus_cos_of_onnxruntime_descriptors() {
    let Some(corridor) = common::shared("data/corridor") else { return };
    let Some(python) = common::python_with("onnxruntime, numpy, PIL") else { return };
    let dir = common::temp_dir("descriptors-oracle");
    let (ref_frames, ref_rec) = corridor_pngs(&corridor, "ref", &dir);
    let (query_frames, query_rec) = corridor_pngs(&corridor, "query", &dir);
    let out = dir.join("out");
    let m = format!("model:{}", model().display());
    let args = ["run", "--reference", arg(&ref_rec), "--query", arg(&query_rec), "--out", arg(&out)];
    semseq_ok(&[&args[..], &["--no-rrd", "--method", "vanilla", "--ds", "10", "--descriptor", &m]].concat());
    let r = common::onnx_oracle(python, &model(), &ref_frames, &dir.join("ref.json"), None);
    let q = common::onnx_oracle(
        common::python_with("onnxruntime").unwrap(),
        &model(),
        &query_frames,
        &dir.join("query.json"),
        None,
    );
    assert_eq!((r.len(), q.len(), r[0].len()), (111, 111, 16));
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let d = &read_output(&out.join("query.semseq.mcap")).unwrap().matrices["difference"];
    assert_eq!((d.width, d.height), (111, 111));
    let mut worst = 0f64;
    for (qi, qv) in q.iter().enumerate() {
        for (ri, rv) in r.iter().enumerate() {
            let cos = qv.iter().zip(rv).map(|(a, b)| a * b).sum::<f64>() / (norm(qv) * norm(rv));
            let ours = f64::from(d.data[qi * 111 + ri]);
            worst = worst.max((ours - (1.0 - cos).max(0.0)).abs());
        }
    }
    eprintln!("difference rows vs 1 - cos of onnxruntime's descriptors: max abs {worst:e}");
    assert!(worst <= 1e-4, "difference rows differ from 1 - cos of onnxruntime's descriptors by up to {worst:e}");
    // The exported descriptors are onnxruntime's too.
    let npy = dir.join("ref.npy");
    semseq_ok(&["descriptors", arg(&ref_rec), "--model", arg(&model()), "-o", arg(&npy)]);
    let (rows, cols, values) = read_npy(&npy);
    assert_eq!((rows, cols), (111, 16));
    let diff = values.iter().zip(r.concat()).map(|(&a, b)| (f64::from(a) - b).abs()).fold(0.0, f64::max);
    assert!(diff <= 1e-4, "semseq descriptors vs onnxruntime: {diff:e}");
}

#[test]
fn model_mcap_and_npy_sources_give_one_result_streaming_and_threads_included() {
    let dir = common::temp_dir("descriptors-sources");
    let m = format!("model:{}", model().display());
    let mut files = Vec::new();
    for side in ["reference", "query"] {
        for ext in ["mcap", "npy"] {
            let f = dir.join(format!("{side}.{ext}"));
            let text = semseq_ok(&[
                "descriptors",
                arg(&fixture(&format!("{side}.mcap"))),
                "--model",
                arg(&model()),
                "-o",
                arg(&f),
            ]);
            assert!(text.contains("D = 16") && text.contains("frames/s"), "{text}");
            files.push(f);
        }
    }
    let [rm, rn, qm, qn] = [&files[0], &files[1], &files[2], &files[3]];
    let gt = fixture("ground_truth.csv");
    let common_args = ["--ground-truth", arg(&gt)];
    let outs = [dir.join("model"), dir.join("mcap"), dir.join("npy"), dir.join("stream"), dir.join("one-thread")];
    let text = run(&outs[0], &[&common_args[..], &["--descriptor", &m]].concat());
    assert!(text.contains("difference: D = 1 - cos of model:tiny_descriptor.onnx descriptors (16 values)"), "{text}");
    run(&outs[1], &[&common_args[..], &["--descriptor", arg(rm), "--query-descriptor", arg(qm)]].concat());
    run(&outs[2], &[&common_args[..], &["--descriptor", arg(rn), "--query-descriptor", arg(qn)]].concat());
    run(&outs[3], &[&common_args[..], &["--descriptor", &m, "--block-queries", "37"]].concat());
    let one = std::process::Command::new(env!("CARGO_BIN_EXE_semseq"))
        .env("RAYON_NUM_THREADS", "1")
        .args(["run", "--reference", arg(&fixture("reference.mcap")), "--query", arg(&fixture("query.mcap"))])
        .args(["--out", arg(&outs[4]), "--no-rrd", "--descriptor", &m, "--ground-truth", arg(&gt)])
        .output()
        .unwrap();
    assert!(one.status.success(), "{}", String::from_utf8_lossy(&one.stderr));
    // Byte-identical whatever the thread count.
    for f in ["query.semseq.mcap", "reference.semseq.mcap"] {
        assert_eq!(std::fs::read(outs[0].join(f)).unwrap(), std::fs::read(outs[4].join(f)).unwrap(), "{f}");
    }
    let base = read_output(&outs[0].join("query.semseq.mcap")).unwrap();
    assert!(base.matrices["difference"].data.iter().all(|v| (0.0..=2.0).contains(v)));
    let meta = base.metadata.clone().unwrap();
    assert_eq!(meta["descriptor_distance"], "cosine");
    assert_eq!(meta["reference_descriptor_source"], "model:tiny_descriptor.onnx");
    assert_eq!(meta["descriptor_dims"], "16");
    for out in &outs[1..4] {
        let other = read_output(&out.join("query.semseq.mcap")).unwrap();
        for (k, mat) in &base.matrices {
            let bits = |m: &semseq::input::outdir::MatrixRecord| m.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(mat), bits(&other.matrices[k]), "{}: {k}", out.display());
        }
        assert_eq!(base.matches, other.matches, "{}", out.display());
        // The metadata differs only in where the descriptors came from (and the streaming block).
        let strip = |m: &std::collections::BTreeMap<String, String>| {
            let mut m = m.clone();
            m.retain(|k, _| {
                !k.contains("descriptor_source") && !k.contains("descriptor_model") && k != "block_queries"
            });
            m
        };
        assert_eq!(strip(&meta), strip(other.metadata.as_ref().unwrap()), "{}", out.display());
    }
}

#[test]
fn l2_rows_are_the_euclidean_distances_of_the_npy_rows() {
    let dir = common::temp_dir("descriptors-l2");
    let (n, m, d) = (280, 276, 24);
    let value = |k: usize, j: usize, side: usize| ((k * 7 + j * 13 + side * 5) % 17) as f32 / 4.0 - 2.0;
    let r: Vec<f32> = (0..n * d).map(|i| value(i / d, i % d, 0)).collect();
    let q: Vec<f32> = (0..m * d).map(|i| value(i / d + 3, i % d, 1)).collect();
    write_npy(&dir.join("r.npy"), n, d, &r);
    write_npy(&dir.join("q.npy"), m, d, &q);
    let out = dir.join("out");
    let (rp, qp) = (dir.join("r.npy"), dir.join("q.npy"));
    run(&out, &["--descriptor", arg(&rp), "--query-descriptor", arg(&qp), "--distance", "l2", "--method", "vanilla"]);
    let got = &read_output(&out.join("query.semseq.mcap")).unwrap().matrices["difference"];
    for qi in 0..m {
        for ri in 0..n {
            let want: f64 =
                (0..d).map(|j| f64::from(q[qi * d + j]) - f64::from(r[ri * d + j])).map(|x| x * x).sum::<f64>().sqrt();
            let ours = f64::from(got.data[qi * n + ri]);
            assert!((ours - want).abs() <= 1e-5 * want.max(1.0), "q {qi} r {ri}: {ours} vs {want}");
        }
    }
}

#[test]
fn bad_descriptors_are_clear_errors_and_nothing_is_written() {
    let dir = common::temp_dir("descriptors-bad");
    let good_q = dir.join("q.npy");
    write_npy(&good_q, 276, 4, &vec![1.0; 276 * 4]);
    let q = arg(&good_q);
    // A count that is not the frame count names both.
    let short = dir.join("short.npy");
    write_npy(&short, 279, 4, &vec![1.0; 279 * 4]);
    let e = run_fails(&dir, &["--descriptor", arg(&short), "--query-descriptor", q]);
    assert!(
        e.contains("short.npy") && e.contains("279 descriptors") && e.contains("reference.mcap has 280 frames"),
        "{e}"
    );
    // NaN, and an all-zero vector (cosine undefined; l2 takes it).
    let mut v = vec![1.0f32; 280 * 4];
    v[5 * 4 + 2] = f32::NAN;
    let nan = dir.join("nan.npy");
    write_npy(&nan, 280, 4, &v);
    let e = run_fails(&dir, &["--descriptor", arg(&nan), "--query-descriptor", q]);
    assert!(e.contains("frame 5") && e.contains("value 2 is NaN"), "{e}");
    let mut v = vec![1.0f32; 280 * 4];
    v[7 * 4..8 * 4].fill(0.0);
    let zero = dir.join("zero.npy");
    write_npy(&zero, 280, 4, &v);
    let e = run_fails(&dir, &["--descriptor", arg(&zero), "--query-descriptor", q]);
    assert!(e.contains("frame 7") && e.contains("all 4 values are zero") && e.contains("--distance l2"), "{e}");
    run(
        &dir.join("l2"),
        &["--descriptor", arg(&zero), "--query-descriptor", q, "--distance", "l2", "--method", "vanilla"],
    );
    // Lengths that differ between the sides.
    let wide = dir.join("wide.npy");
    write_npy(&wide, 280, 5, &vec![1.0; 280 * 5]);
    let e = run_fails(&dir, &["--descriptor", arg(&wide), "--query-descriptor", q]);
    assert!(e.contains("have 4 values, the reference's (npy:wide.npy) 5"), "{e}");
    // Another dtype, another rank.
    let header = |descr: &str, shape: &str| {
        let h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}\n");
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        b
    };
    let ints = dir.join("ints.npy");
    std::fs::write(&ints, [header("<i8", "(280, 4)"), vec![0; 280 * 4 * 8]].concat()).unwrap();
    let e = run_fails(&dir, &["--descriptor", arg(&ints), "--query-descriptor", q]);
    assert!(e.contains("ints.npy") && e.contains("dtype \"<i8\""), "{e}");
    let cube = dir.join("cube.npy");
    std::fs::write(&cube, [header("<f4", "(280, 2, 2)"), vec![0; 280 * 4 * 4]].concat()).unwrap();
    let e = run_fails(&dir, &["--descriptor", arg(&cube), "--query-descriptor", q]);
    assert!(e.contains("rank 3: expected N x D"), "{e}");
    // Mixed lengths in a descriptor recording.
    let mixed = dir.join("mixed.mcap");
    let rows: Vec<(u64, u64, Vec<f32>)> = (0..280u64).map(|k| (k, k, vec![1.0; if k == 9 { 3 } else { 4 }])).collect();
    let rows: Vec<(u64, u64, &[f32])> = rows.iter().map(|(a, b, v)| (*a, *b, v.as_slice())).collect();
    semseq::output::recording::write_descriptor_file(&mixed, "/d", &Default::default(), &rows).unwrap();
    let e = run_fails(&dir, &["--descriptor", arg(&mixed), "--query-descriptor", q]);
    assert!(
        e.contains("message 9") && e.contains("has 3 values, the first has 4: descriptors of mixed lengths"),
        "{e}"
    );
    // A file holds one traversal's descriptors; descriptors are not shifted images.
    let e = run_fails(&dir, &["--descriptor", q]);
    assert!(e.contains("give the query's with --query-descriptor"), "{e}");
    let m = format!("model:{}", model().display());
    let e = run_fails(&dir, &["--descriptor", &m, "--offset-search", "4"]);
    assert!(e.contains("--offset-search") && e.contains("--descriptor"), "{e}");
    // A model whose output is a feature map, not a vector.
    let fm = format!("model:{}", root().join("fixtures/models/tiny_featuremap.onnx").display());
    let e = run_fails(&dir, &["--descriptor", &fm]);
    assert!(
        e.contains("tiny_featuremap.onnx") && e.contains("[1, 8, 10, 14]") && e.contains("one vector per frame"),
        "{e}"
    );
    // `semseq descriptors` writes .mcap or .npy only, and nothing when it fails.
    let txt = dir.join("d.txt");
    let (code, e) =
        fails(&["descriptors", arg(&fixture("reference.mcap")), "--model", arg(&model()), "-o", arg(&txt)], Some(&txt));
    assert!(code == 2 && e.contains("-o") && e.contains("name a .mcap"), "{e}");
    let npy = dir.join("fm.npy");
    let fm_path = root().join("fixtures/models/tiny_featuremap.onnx");
    let (code, e) =
        fails(&["descriptors", arg(&fixture("reference.mcap")), "--model", arg(&fm_path), "-o", arg(&npy)], Some(&npy));
    assert!(code == 2 && e.contains("one vector per frame"), "{e}");
    // An existing .npy is replaced with --force only, and only when it is a .npy.
    let (again, reference, model_path) = (dir.join("again.npy"), fixture("reference.mcap"), model());
    let export = |force: bool| {
        let mut a = vec!["descriptors", arg(&reference), "--model", arg(&model_path), "-o", arg(&again)];
        if force {
            a.push("--force");
        }
        semseq(&a)
    };
    assert!(export(false).status.success());
    let first = std::fs::read(&again).unwrap();
    let o = export(false);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(export(true).status.success());
    assert_eq!(std::fs::read(&again).unwrap(), first, "the same descriptors again");
    std::fs::write(&again, "my notes").unwrap();
    let o = export(true);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(2) && e.contains("not a .npy array"), "{e}");
    assert_eq!(std::fs::read(&again).unwrap(), b"my notes");
    // Only `semseq descriptors` replaces a .npy: another command's --force leaves a user's array.
    let users = dir.join("users.npy");
    write_npy(&users, 2, 2, &[1.0, 2.0, 3.0, 4.0]);
    let before = std::fs::read(&users).unwrap();
    let tiny = root().join("fixtures/models/tiny.onnx");
    let o = semseq(&["attributes", arg(&reference), "--model", arg(&tiny), "-o", arg(&users), "--force"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(2) && e.contains("not a file semseq wrote"), "{e}");
    assert_eq!(std::fs::read(&users).unwrap(), before);
    // The same rule for scene-attribute models.
    let attrs = dir.join("fm-attributes.mcap");
    let (code, e) = fails(
        &["attributes", arg(&fixture("reference.mcap")), "--model", arg(&fm_path), "-o", arg(&attrs)],
        Some(&attrs),
    );
    assert!(code == 2 && e.contains("[1, 8, 10, 14]") && e.contains("one vector per frame"), "{e}");
    // semseq sweep works on SeqSLAM's pixel differences only (the library refuses descriptors).
    let mut run = semseq::RunConfig::new(
        fixture("reference.mcap"),
        fixture("query.mcap"),
        dir.join("sweep"),
        vec![semseq::Method::Vanilla],
        semseq::Params::preset(semseq::Preset::Paper),
    );
    run.descriptors = Some(semseq::command::request::DescriptorConfig {
        reference: semseq::descriptor_source::DescriptorSource::Model(model()),
        query: None,
        distance: Default::default(),
    });
    let cfg = semseq::command::sweep::SweepConfig { run, r_values: None, p_values: vec![8] };
    let e = semseq::command::sweep::execute(&cfg).unwrap_err().to_string();
    assert!(e.contains("descriptors.reference is for semseq run"), "{e}");
    assert!(!dir.join("sweep").exists());
}

#[test]
fn the_descriptor_recording_decodes_in_python_mcap_as_the_npy_holds_it() {
    let Some(mut python) = common::python_with("mcap, mcap_protobuf, numpy") else { return };
    let dir = common::temp_dir("descriptors-python");
    let (mcap, npy) = (dir.join("d.mcap"), dir.join("d.npy"));
    for out in [&mcap, &npy] {
        semseq_ok(&["descriptors", arg(&fixture("reference.mcap")), "--model", arg(&model()), "-o", arg(out)]);
    }
    // Python's mcap reader (CRCs checked) with the protobuf decoder of the schema's descriptor
    // set, against numpy's reading of the .npy.
    let script = r#"
import sys, json, numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
with open(sys.argv[1], "rb") as f:
    r = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
    rows, stamps = [], []
    for schema, channel, message, d in r.iter_decoded_messages():
        assert schema.name == "semseq.Descriptor" and channel.message_encoding == "protobuf", schema.name
        rows.append(list(d.values))
        stamps.append(d.timestamp.seconds * 10**9 + d.timestamp.nanos == message.log_time)
a = np.load(sys.argv[2])
assert a.dtype == np.float32 and a.shape == (len(rows), 16), (a.dtype, a.shape)
assert np.array_equal(a, np.array(rows, dtype=np.float32))
print(json.dumps({"rows": len(rows), "stamps_are_log_times": all(stamps)}))
"#;
    let o = python.args(["-c", script, arg(&mcap), arg(&npy)]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["rows"], 280);
    // The fixture's frames carry their log time as header stamp.
    assert_eq!(j["stamps_are_log_times"], true);
}

/// The README's descriptor table: Corridor imported as in docs/import.md, vanilla, max F1 with
/// pixel differences, with the tiny descriptor model (cosine) and with `--distance l2`; the rows
/// are read from README.md.
#[test]
fn the_readme_descriptor_table_is_what_corridor_gives() {
    let Some(corridor) = common::shared("data/corridor") else { return };
    let dir = common::temp_dir("descriptors-readme");
    let (reference, query, gt) = (dir.join("ref.mcap"), dir.join("query.mcap"), corridor.join("ground_truth.csv"));
    semseq_ok(&["import", arg(&corridor.join("ref")), "-o", arg(&reference), "--rate", "10"]);
    semseq_ok(&["import", arg(&corridor.join("query")), "-o", arg(&query), "--rate", "10", "--ground-truth", arg(&gt)]);
    let m = format!("model:{}", model().display());
    let max_f1 = |name: &str, extra: &[&str]| -> String {
        let out = dir.join(name);
        let args = ["run", "--reference", arg(&reference), "--query", arg(&query), "--out", arg(&out)];
        let text =
            semseq_ok(&[&args[..], &["--method", "vanilla", "--no-rrd", "--ground-truth", arg(&gt)], extra].concat());
        let line = text.lines().find(|l| l.starts_with("vanilla:") && l.contains("max F1")).unwrap().to_string();
        line.split("max F1 ").nth(1).unwrap()[..5].to_string()
    };
    // The same through the two exported .npy files.
    let (rn, qn) = (dir.join("ref.npy"), dir.join("query.npy"));
    for (rec, npy) in [(&reference, &rn), (&query, &qn)] {
        semseq_ok(&["descriptors", arg(rec), "--model", arg(&model()), "-o", arg(npy)]);
    }
    let via_npy = max_f1("npy", &["--descriptor", arg(&rn), "--query-descriptor", arg(&qn)]);
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let rows = [
        ("SeqSLAM's pixel differences (no `--descriptor`)", max_f1("sad", &[])),
        (
            "`--descriptor model:fixtures/models/tiny_descriptor.onnx` (or the two `.npy`)",
            max_f1("cosine", &["--descriptor", &m]),
        ),
        ("the same with `--distance l2`", max_f1("l2", &["--descriptor", &m, "--distance", "l2"])),
    ];
    assert_eq!(via_npy, rows[1].1, "the .npy pair gives what the model gives");
    for (what, f1) in rows {
        let row = format!("| {what} | {f1} |");
        assert!(readme.contains(&row), "README.md has no row {row:?}");
    }
}

/// With `--every 3` (and so rows of the `.npy` skipped): the three sources still agree.
#[test]
fn every_nth_frame_takes_the_matching_rows_of_each_source() {
    let dir = common::temp_dir("descriptors-every");
    let m = format!("model:{}", model().display());
    let (rn, qn, rm, qm) = (dir.join("r.npy"), dir.join("q.npy"), dir.join("r.mcap"), dir.join("q.mcap"));
    for (side, out) in [("reference", &rn), ("query", &qn), ("reference", &rm), ("query", &qm)] {
        semseq_ok(&["descriptors", arg(&fixture(&format!("{side}.mcap"))), "--model", arg(&model()), "-o", arg(out)]);
    }
    let every = ["--every", "3", "--ds", "8", "--method", "vanilla"];
    let outs = [dir.join("model"), dir.join("npy"), dir.join("mcap")];
    run(&outs[0], &[&every[..], &["--descriptor", &m]].concat());
    run(&outs[1], &[&every[..], &["--descriptor", arg(&rn), "--query-descriptor", arg(&qn)]].concat());
    run(&outs[2], &[&every[..], &["--descriptor", arg(&rm), "--query-descriptor", arg(&qm)]].concat());
    let read = |o: &Path| read_output(&o.join("query.semseq.mcap")).unwrap();
    let base = read(&outs[0]);
    let d = &base.matrices["difference"];
    assert_eq!((d.width, d.height), (94, 92), "every third of 280 and 276 frames");
    for o in &outs[1..] {
        let other = read(o);
        assert_eq!(
            d.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            other.matrices["difference"].data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            "{}",
            o.display()
        );
        assert_eq!(base.matches, other.matches);
    }
}

/// A descriptor recording that misses a frame, and a model whose descriptors are all zero.
#[test]
fn a_short_descriptor_recording_and_zero_model_outputs_are_refused() {
    let dir = common::temp_dir("descriptors-short");
    let reference = semseq::read_traversal(
        fixture("reference.mcap"),
        &semseq::ReadOptions::default(),
        &semseq::Params::preset(semseq::Preset::Paper).preprocess,
    )
    .unwrap();
    let rows: Vec<(u64, u64, Vec<f32>)> = reference
        .log_times
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != 10)
        .map(|(_, &t)| (t, t, vec![1.0, 2.0]))
        .collect();
    let rows: Vec<(u64, u64, &[f32])> = rows.iter().map(|(a, b, v)| (*a, *b, v.as_slice())).collect();
    let short = dir.join("short.mcap");
    semseq::output::recording::write_descriptor_file(&short, "/d", &Default::default(), &rows).unwrap();
    let q = dir.join("q.npy");
    write_npy(&q, 276, 2, &vec![1.0; 276 * 2]);
    let e = run_fails(&dir, &["--descriptor", arg(&short), "--query-descriptor", arg(&q)]);
    assert!(
        e.contains("short.mcap")
            && e.contains("279 descriptors on \"/d\", and 1 of the 280 frames of")
            && e.contains("reference.mcap"),
        "{e}"
    );
    let Some(mut python) = common::python_with("onnx") else { return };
    let zero = dir.join("zero.onnx");
    let script = format!(
        r#"
import onnx
from onnx import helper, TensorProto
x = helper.make_tensor_value_info('image', TensorProto.FLOAT, ['N', 3, 24, 32])
y = helper.make_tensor_value_info('descriptor', TensorProto.FLOAT, ['N', 3])
s = helper.make_node('ReduceSum', ['image', 'axes'], ['s'], keepdims=0)
axes = helper.make_tensor('axes', TensorProto.INT64, [2], [2, 3])
z = helper.make_tensor('z', TensorProto.FLOAT, [], [0.0])
m = helper.make_node('Mul', ['s', 'z'], ['descriptor'])
graph = helper.make_graph([s, m], 'zero', [x], [y], initializer=[axes, z])
model = helper.make_model(graph, opset_imports=[helper.make_opsetid('', 13)])
model.ir_version = 8
onnx.save(model, {:?})
"#,
        zero.display().to_string()
    );
    let o = python.args(["-c", &script]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = run_fails(&dir, &["--descriptor", &format!("model:{}", zero.display())]);
    assert!(e.contains("zero.onnx") && e.contains("frame 0") && e.contains("all 3 values are zero"), "{e}");
}
