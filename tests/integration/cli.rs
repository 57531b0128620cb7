//! The `semseq` binary at the process boundary, on the committed fixtures.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

fn semseq(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semseq")).args(args).output().expect("run semseq")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// (topic -> message count) and the metadata records of an MCAP file, read with the mcap crate.
fn read_mcap(path: &Path) -> (std::collections::BTreeMap<String, usize>, Vec<mcap::records::Metadata>) {
    let bytes = std::fs::read(path).unwrap();
    let mut counts = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_insert(0) += 1;
    }
    let summary = mcap::Summary::read(&bytes).unwrap().expect("summary");
    let meta = summary.metadata_indexes.iter().map(|i| mcap::read::metadata(&bytes, i).unwrap()).collect();
    (counts, meta)
}

/// `semseq run` on the committed fixtures into `out`, `--no-rrd`, with `extra` arguments and
/// `RAYON_NUM_THREADS` set to `threads` (or removed); asserts success.
fn run_fixtures(out: &Path, extra: &[&str], threads: Option<&str>) {
    let fx = fixtures();
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_semseq"));
    cmd.args(["run", "--reference", s(&r), "--query", s(&q), "--out", s(out), "--no-rrd"]).args(extra);
    match threads {
        Some(t) => cmd.env("RAYON_NUM_THREADS", t),
        None => cmd.env_remove("RAYON_NUM_THREADS"),
    };
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "semseq run {extra:?}: {}", String::from_utf8_lossy(&o.stderr));
}

const MATRIX_TOPICS: [&str; 3] =
    ["/semseq/difference_matrix", "/semseq/vanilla/enhanced_matrix", "/semseq/semantic/enhanced_matrix"];

#[test]
fn run_on_fixtures_writes_sidecars_and_summary() {
    let dir = common::temp_dir("cli-run");
    let out = dir.join("out");
    let fx = fixtures();
    let (r, q, gt) = (fx.join("reference.mcap"), fx.join("query.mcap"), fx.join("ground_truth.csv"));
    let mut args = vec!["run", "--reference", s(&r), "--query", s(&q), "--out", s(&out), "--ground-truth", s(&gt)];
    if !cfg!(feature = "rerun") {
        args.push("--no-rrd");
    }
    let o = semseq(&args);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "semseq failed: {}\n{}", stdout, String::from_utf8_lossy(&o.stderr));
    for needle in ["reference:", "query:", "segments:", "vanilla:", "semantic:", "max F1"] {
        assert!(stdout.contains(needle), "summary lacks {needle:?}:\n{stdout}");
    }
    if cfg!(feature = "rerun") {
        let rrd = std::fs::metadata(out.join("semseq.rrd")).expect("semseq.rrd written");
        assert!(rrd.len() > 1000);
    }

    let (q, qmeta) = read_mcap(&out.join("query.semseq.mcap"));
    let n_query = q["/semseq/vanilla/match"];
    assert!(n_query > 200);
    for topic in [
        "/semseq/semantic/match",
        "/semseq/difference_row",
        "/semseq/vanilla/enhanced_row",
        "/semseq/semantic/enhanced_row",
    ] {
        assert_eq!(q[topic], n_query, "{topic}");
    }
    // The rows hold every value once; the whole-matrix images only with --matrix-images.
    for topic in MATRIX_TOPICS {
        assert!(!q.contains_key(topic), "{topic} written without --matrix-images");
    }
    let (r, rmeta) = read_mcap(&out.join("reference.semseq.mcap"));
    assert!(r["/semseq/segment"] > 200);
    assert!(r["/semseq/segment_boundary"] >= 2);
    for meta in [&qmeta, &rmeta] {
        let run = meta.iter().find(|m| m.name == "semseq.run").expect("semseq.run metadata");
        assert_eq!(run.metadata["preset"], "paper");
        assert_eq!(run.metadata["reference_file"], "reference.mcap");
        let all: String = run.metadata.values().cloned().collect();
        assert!(!all.contains(s(&fx)), "metadata names an absolute path");
    }
    // The output directory holds only finished files.
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, vec![std::ffi::OsString::from("out")]);

    // An existing OUT_DIR is refused without --force, and replaced with it.
    let again = semseq(&args);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    let mut forced = args.clone();
    forced.push("--force");
    assert!(semseq(&forced).status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

fn assert_fails_cleanly(args: &[&str], out: &Path, needles: &[&str]) {
    let o = semseq(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "expected exit 2, stderr: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "stderr lacks {n:?}: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.exists(), "output left behind after a failure");
    let parent = out.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(parent).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(leftovers.iter().all(|n| !n.to_string_lossy().contains("partial")), "{leftovers:?}");
}

#[test]
fn wrong_topic_missing_file_and_non_mcap_fail_with_a_clear_message() {
    let dir = common::temp_dir("cli-errors");
    let out = dir.join("out");
    let fx = fixtures();
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let base = |rr: &str, qq: &str| -> Vec<String> {
        ["run", "--reference", rr, "--query", qq, "--out", s(&out), "--no-rrd"].iter().map(|x| x.to_string()).collect()
    };
    // A wrong topic: the message lists the image channels that exist.
    let mut a = base(s(&r), s(&q));
    a.extend(["--query-image-topic".to_string(), "/nope".to_string()]);
    let a: Vec<&str> = a.iter().map(|x| x.as_str()).collect();
    assert_fails_cleanly(&a, &out, &["/nope", "/camera/image_raw", "--query-image-topic"]);
    // A missing file.
    let missing = dir.join("missing.mcap");
    let a = base(s(&r), s(&missing));
    let a: Vec<&str> = a.iter().map(|x| x.as_str()).collect();
    assert_fails_cleanly(&a, &out, &["missing.mcap"]);
    // Not an MCAP file.
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "hello, not an mcap").unwrap();
    let a = base(s(&text), s(&q));
    let a: Vec<&str> = a.iter().map(|x| x.as_str()).collect();
    assert_fails_cleanly(&a, &out, &["notes.mcap", "not an MCAP file"]);
    // The semantic method on a recording without attributes.
    let a = base(s(&q), s(&q));
    let a: Vec<&str> = a.iter().map(|x| x.as_str()).collect();
    assert_fails_cleanly(&a, &out, &["semseq.SceneAttributes", "--method vanilla"]);
    // Inputs are untouched.
    assert!(std::fs::read(&r).unwrap().starts_with(semseq::input::MCAP_MAGIC));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_and_usage_errors() {
    let o = semseq(&["run", "--help"]);
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout);
    for flag in
        ["--reference", "--query", "--out", "--method", "--preset", "--states", "--ground-truth", "--embed", "--no-rrd"]
    {
        assert!(help.contains(flag), "help lacks {flag}");
    }
    assert_eq!(semseq(&["run", "--reference", "a.mcap"]).status.code(), Some(2));
    assert_eq!(
        semseq(&["run", "--reference", "a", "--query", "b", "--out", "c", "--vmin", "0"]).status.code(),
        Some(2)
    );
}

#[test]
fn embed_copies_the_inputs_with_ids_metadata_and_attachments() {
    let dir = common::temp_dir("cli-embed");
    let fx = fixtures();
    // A reference with an extra metadata record, an attachment and a channel without messages.
    let src = std::fs::read(fx.join("reference.mcap")).unwrap();
    let reference = dir.join("reference.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&reference).unwrap())).unwrap();
        let summary = mcap::Summary::read(&src).unwrap().unwrap();
        for m in mcap::MessageStream::new(&src).unwrap() {
            w.write(&m.unwrap()).unwrap();
        }
        let sid = w.add_schema("notes", "jsonschema", b"{}").unwrap();
        w.add_channel(sid, "/silent", "json", &Default::default()).unwrap();
        let meta = std::collections::BTreeMap::from([("driver".to_string(), "ada".to_string())]);
        w.write_metadata(&mcap::records::Metadata { name: "drive".into(), metadata: meta }).unwrap();
        w.attach(&mcap::Attachment {
            log_time: 1,
            create_time: 2,
            name: "calib.yaml".into(),
            media_type: "text/yaml".into(),
            data: std::borrow::Cow::Borrowed(b"fx: 1"),
        })
        .unwrap();
        w.finish().unwrap();
        assert!(summary.channels.len() >= 2);
    }
    let out = dir.join("out");
    let q = fx.join("query.mcap");
    let o = semseq(&["run", "--reference", s(&reference), "--query", s(&q), "--out", s(&out), "--embed", "--no-rrd"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let read_summary = |p: &Path| {
        let b = std::fs::read(p).unwrap();
        (mcap::Summary::read(&b).unwrap().unwrap(), b)
    };
    let (before, _) = read_summary(&reference);
    let (after, bytes) = read_summary(&out.join("reference.semseq.mcap"));
    for (id, ch) in &before.channels {
        let copy = &after.channels[id];
        assert_eq!(
            (&copy.topic, &copy.message_encoding, &copy.metadata),
            (&ch.topic, &ch.message_encoding, &ch.metadata)
        );
        assert_eq!(copy.schema.as_ref().map(|s| (&s.name, s.id)), ch.schema.as_ref().map(|s| (&s.name, s.id)));
    }
    let (counts, meta) = read_mcap(&out.join("reference.semseq.mcap"));
    let (src_counts, _) = read_mcap(&reference);
    for (topic, n) in &src_counts {
        assert_eq!(counts[topic], *n, "{topic}");
    }
    assert!(counts["/semseq/segment"] > 0);
    assert!(meta.iter().any(|m| m.name == "drive" && m.metadata["driver"] == "ada"));
    assert!(meta.iter().any(|m| m.name == "semseq.run"));
    // --compression auto: embedded copies of the inputs are zstd-compressed.
    assert!(!after.chunk_indexes.is_empty() && after.chunk_indexes.iter().all(|c| c.compression == "zstd"));
    let att: Vec<_> = after.attachment_indexes.iter().map(|i| mcap::read::attachment(&bytes, i).unwrap()).collect();
    assert_eq!(att.len(), 1);
    assert_eq!((att[0].name.as_str(), &att[0].data[..]), ("calib.yaml", &b"fx: 1"[..]));
    // The query copy holds the query images and the matches.
    let (qc, _) = read_mcap(&out.join("query.semseq.mcap"));
    assert!(qc["/camera/image_raw"] > 200 && qc["/semseq/semantic/match"] == qc["/camera/image_raw"]);
    // The input was not modified.
    let (again, _) = read_summary(&reference);
    assert_eq!(again.channels.len(), before.channels.len());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sidecars_are_byte_identical_whatever_the_thread_count() {
    let dir = common::temp_dir("cli-determinism");
    let mut outputs = Vec::new();
    let zstd: &[&str] = &["--compression", "zstd"];
    for (name, threads, extra) in [
        ("one", Some("1"), &[][..]),
        ("default", None, &[]),
        ("again", None, &[]),
        ("zstd-one", Some("1"), zstd),
        ("zstd-default", None, zstd),
    ] {
        let out = dir.join(name);
        run_fixtures(&out, extra, threads);
        outputs.push(["query.semseq.mcap", "reference.semseq.mcap"].map(|f| std::fs::read(out.join(f)).unwrap()));
    }
    assert!(outputs[1] == outputs[0], "RAYON_NUM_THREADS=1 and the default give different bytes");
    assert!(outputs[2] == outputs[1], "two runs give different bytes");
    // zstd's two workers: the same bytes whatever the thread count (and not the uncompressed ones).
    assert!(outputs[3] == outputs[4], "--compression zstd: 1 thread and the default give different bytes");
    assert!(outputs[3] != outputs[0]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--compression`: the same contents whatever the chunk compression, and the chunks say which.
#[test]
fn every_compression_gives_the_same_run() {
    let dir = common::temp_dir("cli-compression");
    let mut sizes = Vec::new();
    // auto: none for sidecars (with --embed: zstd, see embed_copies_the_inputs...).
    for (name, want) in [("zstd", "zstd"), ("lz4", "lz4"), ("none", ""), ("auto", "")] {
        let out = dir.join(name);
        run_fixtures(&out, &["--compression", name], None);
        for f in ["query.semseq.mcap", "reference.semseq.mcap"] {
            let bytes = std::fs::read(out.join(f)).unwrap();
            let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
            assert!(!summary.chunk_indexes.is_empty());
            assert!(summary.chunk_indexes.iter().all(|c| c.compression == want), "{name}: {f}");
            if f == "query.semseq.mcap" {
                sizes.push(bytes.len());
            }
        }
        let d = semseq(&["diff", s(&dir.join("zstd")), s(&out)]);
        assert_eq!(d.status.code(), Some(0), "{}", String::from_utf8_lossy(&d.stdout));
    }
    println!("query sidecar bytes: zstd {}, lz4 {}, none {}", sizes[0], sizes[1], sizes[2]);
    assert_eq!(sizes[3], sizes[2], "auto is none for sidecars");
    assert!(sizes[0] < sizes[1] && sizes[1] < sizes[2], "{sizes:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--matrix-images`: one 32FC1 image per matrix, holding exactly the rows' values; the rest of
/// the sidecar is as without it, and the bytes are independent of the thread count.
#[test]
fn matrix_images_hold_exactly_the_rows_values() {
    use prost::Message;
    let dir = common::temp_dir("cli-matrix-images");
    let mut bytes = Vec::new();
    for (name, threads, extra) in
        [("rows", None, None), ("one", Some("1"), Some("--matrix-images")), ("two", Some("2"), Some("--matrix-images"))]
    {
        let out = dir.join(name);
        run_fixtures(&out, extra.as_slice(), threads);
        bytes.push(std::fs::read(out.join("query.semseq.mcap")).unwrap());
    }
    assert!(bytes[1] == bytes[2], "--matrix-images: 1 and 2 threads give different bytes");

    let (counts, meta) = read_mcap(&dir.join("one/query.semseq.mcap"));
    for topic in MATRIX_TOPICS {
        assert_eq!(counts[topic], 1, "{topic}");
    }
    let run = meta.iter().find(|m| m.name == "semseq.run").unwrap();
    assert_eq!(run.metadata["matrix_images"], "true");
    // Every image row is the row message of that query, bit for bit.
    let mut images = std::collections::BTreeMap::new();
    let mut rows: std::collections::BTreeMap<String, Vec<Vec<u32>>> = Default::default();
    for m in mcap::MessageStream::new(&bytes[1]).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        if let Some(stem) = topic.strip_suffix("_matrix") {
            let img = <foxglove::messages::RawImage as foxglove::Decode>::decode(&m.data[..]).unwrap();
            assert_eq!((img.encoding.as_str(), img.step), ("32FC1", img.width * 4));
            let bits: Vec<u32> =
                img.data.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            images.insert(stem.to_string(), (img.width as usize, bits));
        } else if let Some(stem) = topic.strip_suffix("_row") {
            assert_eq!(m.channel.schema.as_ref().unwrap().name, "semseq.DifferenceRow");
            let row = semseq::format::DifferenceRowProto::decode(&m.data[..]).unwrap();
            let list = rows.entry(stem.to_string()).or_default();
            assert_eq!(row.query_index as usize, list.len(), "{topic}: rows in query order");
            list.push(row.values.iter().map(|v| v.to_bits()).collect());
        }
    }
    assert_eq!(images.len(), 3);
    for (stem, (width, bits)) in &images {
        let list = &rows[stem];
        assert!(list.iter().all(|r| r.len() == *width), "{stem}");
        assert_eq!(&list.concat(), bits, "{stem}: image and rows differ");
    }
    // `semseq diff` sees the same run, but for the metadata entry.
    let (rows_dir, images_dir) = (dir.join("rows"), dir.join("one"));
    let diff = |extra: &[&str]| {
        let mut a = vec!["diff", s(&rows_dir), s(&images_dir)];
        a.extend(extra);
        semseq(&a).status.code()
    };
    assert_eq!(diff(&[]), Some(1));
    assert_eq!(diff(&["--ignore-metadata", "matrix_images"]), Some(0));
    // A file whose image disagrees with its rows is refused, not silently read either way.
    let tampered = dir.join("tampered.semseq.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&tampered).unwrap())).unwrap();
        for m in mcap::MessageStream::new(&bytes[1]).unwrap() {
            let mut m = m.unwrap();
            if m.channel.topic == "/semseq/difference_matrix" {
                let mut img = <foxglove::messages::RawImage as foxglove::Decode>::decode(&m.data[..]).unwrap();
                let mut data = img.data.to_vec();
                data[0] ^= 1;
                img.data = data.into();
                let mut buf = Vec::new();
                foxglove::Encode::encode(&img, &mut buf).unwrap();
                m.data = buf.into();
            }
            w.write(&m).unwrap();
        }
        let meta = meta.iter().find(|m| m.name == "semseq.run").unwrap();
        w.write_metadata(meta).unwrap();
        w.finish().unwrap();
    }
    let o = semseq(&["diff", s(&dir.join("one/query.semseq.mcap")), s(&tampered)]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stdout));
    assert!(String::from_utf8_lossy(&o.stderr).contains("differs from its row messages"));
    // Streaming holds no whole matrix.
    let fx = fixtures();
    let (r, q, streamed) = (fx.join("reference.mcap"), fx.join("query.mcap"), dir.join("s"));
    let o = semseq(&[
        "run",
        "--reference",
        s(&r),
        "--query",
        s(&q),
        "--out",
        s(&streamed),
        "--no-rrd",
        "--block-queries",
        "8",
        "--matrix-images",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--matrix-images"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn image_statistics_run_the_semantic_method_on_a_recording_without_attributes() {
    let dir = common::temp_dir("cli-image-statistics");
    let q = fixtures().join("query.mcap");
    for states in ["4", "auto"] {
        let out = dir.join(format!("out-{states}"));
        let o = semseq(&[
            "run",
            "--reference",
            s(&q),
            "--query",
            s(&q),
            "--out",
            s(&out),
            "--attributes",
            "image-statistics",
            "--states",
            states,
            "--no-rrd",
        ]);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
        assert!(
            stdout.contains("segments:") && stdout.contains("semantic:") && stdout.contains("vanilla:"),
            "{stdout}"
        );
        let (_, meta) = read_mcap(&out.join("reference.semseq.mcap"));
        let run = meta.iter().find(|m| m.name == "semseq.run").unwrap();
        assert_eq!(run.metadata["attribute_source"], "image-statistics");
        assert!(!run.metadata.contains_key("attribute_topic"));
    }
    // Without --attributes the same recording has no attribute channel: a clear error.
    let o = semseq(&["run", "--reference", s(&q), "--query", s(&q), "--out", s(&dir.join("x")), "--no-rrd"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no attribute channel"));
}
