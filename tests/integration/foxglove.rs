//! Foxglove beside Rerun: `semseq run --matched-images` read back by Python `mcap` +
//! `mcap-protobuf-support` + Pillow (`tools/check_matched_images.py`), and `semseq layout`
//! validated against the JSON Schema written from Foxglove's / Lichtblick's layout types and
//! cross-checked against the topics and fields a run writes (`tools/check_layout.py`).

use std::path::{Path, PathBuf};

use crate::common::{self, arg, semseq, semseq_ok};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn fixture(name: &str) -> PathBuf {
    root().join("fixtures").join(name)
}

/// `semseq run` on the fixtures into `out` (`--no-rrd`), `RAYON_NUM_THREADS=threads`.
fn run_fixtures(out: &Path, extra: &[&str], threads: &str) {
    let (r, q) = (fixture("reference.mcap"), fixture("query.mcap"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_semseq"))
        .args(["run", "--reference", arg(&r), "--query", arg(&q), "--out", arg(out), "--no-rrd"])
        .args(extra)
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .unwrap();
    assert!(o.status.success(), "semseq run {extra:?}: {}", String::from_utf8_lossy(&o.stderr));
}

/// `tools/check_matched_images.py OUT REF QUERY --max-side N`: (success, its output).
fn check_images(python: &mut std::process::Command, out: &Path, r: &Path, q: &Path, side: usize) -> (bool, String) {
    let o = python
        .arg(root().join("tools/check_matched_images.py"))
        .args([arg(out), arg(r), arg(q), "--max-side", &side.to_string()])
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    (o.status.success(), text)
}

const PYTHON_MODULES: &str = "mcap, mcap_protobuf, PIL, numpy";

#[test]
fn matched_images_decode_to_the_frames_the_matches_name() {
    let Some(_) = common::python_with(PYTHON_MODULES) else { return };
    let dir = common::temp_dir("foxglove-images");
    let (one, two, stream) = (dir.join("one"), dir.join("two"), dir.join("stream"));
    // 128x64 reference JPEGs and 64x32 mono8 query frames, both made smaller by --matched-image-max-side 48.
    let flags = ["--matched-images", "--matched-image-max-side", "48"];
    run_fixtures(&one, &flags, "1");
    run_fixtures(&two, &flags, "2");
    let q1 = std::fs::read(one.join("query.semseq.mcap")).unwrap();
    assert_eq!(q1, std::fs::read(two.join("query.semseq.mcap")).unwrap(), "1 and 2 threads: the same bytes");
    let (r, q) = (fixture("reference.mcap"), fixture("query.mcap"));
    let (ok, text) = check_images(&mut common::python_with(PYTHON_MODULES).unwrap(), &one, &r, &q, 48);
    assert!(ok, "{text}");
    assert!(text.contains("276 query and 260 semantic, 260 vanilla matched images; first query 48x24"), "{text}");
    // The checker can fail: the size rule of another side, the reference and the query swapped.
    let (ok, text) = check_images(&mut common::python_with(PYTHON_MODULES).unwrap(), &one, &r, &q, 40);
    assert!(!ok && text.contains("sizes differ"), "{text}");
    let (ok, text) = check_images(&mut common::python_with(PYTHON_MODULES).unwrap(), &one, &q, &r, 48);
    assert!(!ok, "{text}");
    // Streaming writes the same image messages (the metadata adds block_queries).
    run_fixtures(&stream, &[&flags[..], &["--block-queries", "37"]].concat(), "2");
    let (ok, text) = check_images(&mut common::python_with(PYTHON_MODULES).unwrap(), &stream, &r, &q, 48);
    assert!(ok, "{text}");
    let a = semseq_ok(&["diff", arg(&one), arg(&stream), "--ignore-metadata", "block_queries"]);
    assert!(a.contains("equal"), "{a}");
    assert_eq!(image_messages(&one), image_messages(&stream));
}

/// Every (topic, log time, bytes) of the image channels of a run's query sidecar.
fn image_messages(out: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(out.join("query.semseq.mcap")).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic.ends_with("_image"))
        .map(|m| (m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        .collect()
}

#[test]
fn without_matched_images_nothing_changes_and_bad_values_are_refused() {
    let dir = common::temp_dir("foxglove-off");
    run_fixtures(&dir.join("off"), &[], "2");
    let topics: Vec<String> = {
        let bytes = std::fs::read(dir.join("off/query.semseq.mcap")).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        summary.channels.values().map(|c| c.topic.clone()).collect()
    };
    assert!(topics.iter().all(|t| !t.ends_with("_image")), "{topics:?}");
    let (r, q) = (fixture("reference.mcap"), fixture("query.mcap"));
    let out = dir.join("bad");
    let base = ["run", "--reference", arg(&r), "--query", arg(&q), "--out", arg(&out), "--no-rrd"];
    for (extra, want) in [
        (&["--matched-images", "--matched-image-quality", "0"][..], "--matched-image-quality"),
        (&["--matched-images", "--matched-image-quality", "101"][..], "--matched-image-quality"),
        (&["--matched-images", "--matched-image-max-side", "0"][..], "--matched-image-max-side"),
        (&["--matched-image-max-side", "64"][..], "--matched-images"),
    ] {
        let o = semseq(&[&base[..], extra].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(want), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?}: nothing written");
    }
}

#[test]
fn the_layout_validates_and_names_only_what_a_run_writes() {
    let Some(_) = common::python_with("mcap, jsonschema, google.protobuf") else { return };
    let dir = common::temp_dir("foxglove-layout");
    let out = dir.join("run");
    run_fixtures(&out, &["--matched-images"], "2");
    let check = |layout: &Path, out: &Path| {
        let o = common::python_with("mcap, jsonschema, google.protobuf")
            .unwrap()
            .arg(root().join("tools/check_layout.py"))
            .args([arg(layout), arg(out)])
            .output()
            .unwrap();
        (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
    };
    let both = dir.join("both.json");
    semseq_ok(&["layout", "-o", arg(&both)]);
    let (ok, text) = check(&both, &out);
    assert!(ok && text.contains("7 panels, 11 topics and message paths"), "{text}");
    // The layout shipped in docs/ is what `semseq layout` writes.
    assert_eq!(std::fs::read(&both).unwrap(), std::fs::read(root().join("docs/foxglove-layout.json")).unwrap());
    // A vanilla run and its layout.
    let vanilla_out = dir.join("vanilla-run");
    run_fixtures(&vanilla_out, &["--matched-images", "--method", "vanilla"], "2");
    let vanilla = dir.join("vanilla.json");
    semseq_ok(&["layout", "-o", arg(&vanilla), "--method", "vanilla"]);
    let (ok, text) = check(&vanilla, &vanilla_out);
    assert!(ok, "{text}");
    // The check fails: the semantic layout against the vanilla run, a run without images, a
    // field no channel has, a panel config the schema does not allow.
    let (ok, text) = check(&both, &vanilla_out);
    assert!(!ok && text.contains("is not a channel"), "{text}");
    let plain = dir.join("plain");
    run_fixtures(&plain, &[], "2");
    let (ok, text) = check(&vanilla, &plain);
    assert!(!ok && text.contains("/semseq/vanilla/matched_image is not a channel"), "{text}");
    let text = std::fs::read_to_string(&both).unwrap();
    let bad = dir.join("bad-field.json");
    std::fs::write(&bad, text.replace("match.score", "match.scor")).unwrap();
    let (ok, msg) = check(&bad, &out);
    assert!(!ok && msg.contains("has no field 'scor'"), "{msg}");
    std::fs::write(&bad, text.replace("\"receiveTime\"", "\"logTime\"")).unwrap();
    let (ok, msg) = check(&bad, &out);
    assert!(!ok && msg.contains("logTime"), "{msg}");
}

#[test]
fn layout_refuses_an_existing_file_unless_it_is_a_semseq_layout() {
    let dir = common::temp_dir("foxglove-layout-force");
    let file = dir.join("l.json");
    semseq_ok(&["layout", "-o", arg(&file)]);
    let o = semseq(&["layout", "-o", arg(&file), "--method", "vanilla"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("already exists (give --force to replace it)"));
    semseq_ok(&["layout", "-o", arg(&file), "--method", "vanilla", "--force"]);
    assert!(std::fs::read_to_string(&file).unwrap().contains("/semseq/vanilla/matched_image"));
    std::fs::write(&file, "{\"configById\": {}}").unwrap();
    let o = semseq(&["layout", "-o", arg(&file), "--force"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("it is not a layout semseq wrote"));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "{\"configById\": {}}", "left as it was");
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers.len(), 1, "{leftovers:?}");
}

/// Corridor (160x120 colour JPEGs), packed as recorded, with the default thumbnail size (320:
/// kept) and a smaller one (100 -> 100x75).
#[test]
fn corridor_matched_images_are_the_named_frames() {
    let Some(corridor) = common::shared("data/corridor") else { return };
    let Some(_) = common::python_with(PYTHON_MODULES) else { return };
    let dir = common::temp_dir("foxglove-corridor");
    let list = |sub: &str| {
        let mut v: Vec<PathBuf> = std::fs::read_dir(corridor.join(sub)).unwrap().map(|e| e.unwrap().path()).collect();
        v.sort();
        v
    };
    let (r, q) = (dir.join("ref.mcap"), dir.join("query.mcap"));
    common::pack_images(&list("ref"), &r, 0);
    common::pack_images(&list("query"), &q, 0);
    for side in [320, 100] {
        let out = dir.join(format!("out{side}"));
        semseq_ok(&[
            "run",
            "--reference",
            arg(&r),
            "--query",
            arg(&q),
            "--out",
            arg(&out),
            "--no-rrd",
            "--method",
            "vanilla",
            "--matched-images",
            "--matched-image-max-side",
            &side.to_string(),
        ]);
        let (ok, text) = check_images(&mut common::python_with(PYTHON_MODULES).unwrap(), &out, &r, &q, side);
        assert!(ok, "{text}");
        let size = if side == 320 { "160x120" } else { "100x75" };
        assert!(text.contains(&format!("first query {size}")), "{text}");
    }
}
