//! The Rerun view of a fixture run, read back by Rerun itself (`rerun rrd print` from the PyPI
//! package `rerun-sdk==0.36.3`): every entity path and timeline docs/rerun-view.md documents is there,
//! with the expected number of rows; the file verifies, is reproducible, and `--rrd-max-side`
//! shrinks it. Without `rerun` on PATH the test is skipped with a notice (it fails under CI).
#![cfg(feature = "rerun")]

use crate::common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");
const TIMELINES: [&str; 3] = ["query_frame", "reference_frame", "message_log_time"];

/// One temporal chunk: its timelines, data columns (e.g. `Image:buffer Image:format`) and rows.
#[derive(Debug)]
struct Chunk {
    timelines: BTreeSet<String>,
    columns: String,
    rows: usize,
}

/// Rows and timelines of one entity, over its chunks.
#[derive(Debug, Default)]
struct Entity {
    /// Rows of chunks without a timeline (static data).
    static_rows: usize,
    /// Chunks with timelines.
    chunks: Vec<Chunk>,
    timelines: BTreeSet<String>,
}

impl Entity {
    /// Rows with `column`, on any timeline.
    fn rows(&self, column: &str) -> usize {
        self.chunks.iter().filter(|c| c.columns.contains(column)).map(|c| c.rows).sum()
    }

    /// Rows with `column` on `timeline`.
    fn rows_on(&self, timeline: &str, column: &str) -> usize {
        self.chunks
            .iter()
            .filter(|c| c.timelines.contains(timeline) && c.columns.contains(column))
            .map(|c| c.rows)
            .sum()
    }

    /// The timelines of the chunks on `timeline`, which must all be the same.
    fn timelines_with(&self, timeline: &str) -> BTreeSet<String> {
        let mut sets = self.chunks.iter().filter(|c| c.timelines.contains(timeline)).map(|c| c.timelines.clone());
        let first = sets.next().unwrap_or_default();
        assert!(sets.all(|s| s == first), "{:?}", self.chunks);
        first
    }
}

/// `rerun rrd print -vv` prints a header line per chunk (`Chunk(id) with N rows (size) - /path -
/// data columns: [...]`) followed by its schema, where each timeline column says `index_name: X`
/// and each data column `component: Archetype:field`.
fn read_back(rrd: &Path) -> (BTreeMap<String, Entity>, BTreeSet<String>) {
    let out = Command::new("rerun").args(["rrd", "print", "-vv"]).arg(rrd).output().expect("run rerun rrd print");
    assert!(out.status.success(), "rerun rrd print failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let mut entities: BTreeMap<String, Entity> = BTreeMap::new();
    let mut all_timelines = BTreeSet::new();
    // (entity, rows, timelines, data columns) of the chunk being read.
    let mut current: Option<(String, usize, BTreeSet<String>, Vec<String>)> = None;
    let mut finish = |c: Option<(String, usize, BTreeSet<String>, Vec<String>)>, all: &mut BTreeSet<String>| {
        if let Some((path, rows, timelines, columns)) = c {
            // The blueprint's own chunks (views, containers, panels) are on its `blueprint` and
            // `log_time` timelines; they are not part of the recording.
            if timelines.contains("blueprint") {
                return;
            }
            let e = entities.entry(path).or_default();
            if timelines.is_empty() {
                e.static_rows += rows;
            } else {
                e.chunks.push(Chunk { timelines: timelines.clone(), columns: columns.join(" "), rows });
            }
            all.extend(timelines.iter().cloned());
            e.timelines.extend(timelines);
        }
    };
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("Chunk(") {
            finish(current.take(), &mut all_timelines);
            let rows: usize = rest
                .split(" with ")
                .nth(1)
                .and_then(|r| r.split(' ').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("cannot read the row count of {line:?}"));
            let path = rest.split(" - ").nth(1).unwrap_or_else(|| panic!("no entity path in {line:?}")).trim();
            current = Some((path.to_string(), rows, BTreeSet::new(), Vec::new()));
        } else if let Some((_, _, timelines, columns)) = current.as_mut() {
            for cell in line.split(['│', '┆']) {
                let cell = cell.trim();
                if let Some(t) = cell.strip_prefix("index_name: ") {
                    timelines.insert(t.to_string());
                } else if let Some(c) = cell.strip_prefix("component: ") {
                    columns.push(c.to_string());
                }
            }
        }
    }
    finish(current.take(), &mut all_timelines);
    (entities, all_timelines)
}

/// `rerun rrd print -vvv`: every chunk with its data (long cells cut, the first line kept).
fn print_data(rrd: &Path) -> String {
    let out = Command::new("rerun").args(["rrd", "print", "-vvv"]).arg(rrd).output().expect("run rerun rrd print");
    assert!(out.status.success(), "rerun rrd print failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The attribute series of the reference (`/reference/attributes/<name>`, names unescaped): each
/// one row per reference frame on `reference_frame` and `message_log_time`, no static data.
fn attribute_series(entities: &BTreeMap<String, Entity>, n_ref: usize) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for (path, e) in entities.iter().filter(|(p, _)| p.starts_with("/reference/attributes/")) {
        assert_eq!(e.rows_on("reference_frame", "Scalars:scalars"), n_ref, "{path}");
        assert_eq!(e.static_rows, 0, "{path}: series styles are blueprint overrides");
        assert!(e.timelines.contains("reference_frame") && e.timelines.contains("message_log_time"), "{path}");
        names.insert(path["/reference/attributes/".len()..].replace('\\', ""));
    }
    names
}

/// How many text cells (the segment table and each segment's document) start with `line`.
fn documents_starting_with(data: &str, line: &str) -> usize {
    data.matches(&format!("[{line}")).count()
}

fn run(out: &Path, extra: &[&str]) -> String {
    run_threads(out, extra, None)
}

/// [`run`] with `RAYON_NUM_THREADS` set (`None`: the default thread count).
fn run_threads(out: &Path, extra: &[&str], threads: Option<&str>) -> String {
    let _ = std::fs::remove_dir_all(out);
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_semseq"));
    match threads {
        Some(t) => cmd.env("RAYON_NUM_THREADS", t),
        None => cmd.env_remove("RAYON_NUM_THREADS"),
    };
    let output = cmd
        .args(["run", "--reference", &format!("{FIXTURES}/reference.mcap")])
        .args(["--query", &format!("{FIXTURES}/query.mcap")])
        .args(["--ground-truth", &format!("{FIXTURES}/ground_truth.csv")])
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("run semseq");
    assert!(output.status.success(), "semseq run failed: {}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8(output.stdout).unwrap()
}

/// The number after `key` in the run summary (e.g. `segments:  7 (HMM ...`).
fn number_after(report: &str, key: &str) -> usize {
    let at = report.find(key).unwrap_or_else(|| panic!("{key:?} not in the run report:\n{report}")) + key.len();
    report[at..].split(|c: char| !c.is_ascii_digit()).find(|s| !s.is_empty()).unwrap().parse().unwrap()
}

fn out_dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("rrd_view").join(name)
}

#[test]
fn the_fixture_recording_holds_every_documented_entity() {
    if common::rerun_cli().is_none() {
        return;
    }
    let out = out_dir("a");
    let report = run(&out, &[]);
    let rrd = out.join("semseq.rrd");
    let verify = Command::new("rerun").args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(verify.status.success(), "rerun rrd verify: {}", String::from_utf8_lossy(&verify.stderr));

    let (n_ref, n_query) = (number_after(&report, "reference: "), number_after(&report, "query:     "));
    let segments = number_after(&report, "segments:  ");
    let with_truth = number_after(&report, "recall over ");
    assert!(segments > 1, "the fixture has several segments:\n{report}");
    let (entities, timelines) = read_back(&rrd);

    // No wall clock: the only timelines are ours.
    assert_eq!(timelines, TIMELINES.iter().map(|t| t.to_string()).collect(), "timelines");

    let get = |path: &str| entities.get(path).unwrap_or_else(|| panic!("{path} missing; have {:?}", entities.keys()));
    let on = |path: &str, timeline: &str| {
        let e = get(path);
        assert!(
            e.timelines.contains(timeline) && e.timelines.contains("message_log_time"),
            "{path} on {:?}",
            e.timelines
        );
        e
    };
    let statics = [
        "/",
        "/matrix/difference",
        "/matrix/difference/boundaries",
        "/reference/segments",
        "/reference/segment",
        "/reference/attribute_map",
        "/reference/attribute_map/names",
        "/reference/attribute_map/boundaries",
        "/query/true_segment",
        "/eval/summary",
        "/eval/pr",
    ];
    for path in statics {
        assert_eq!(get(path).static_rows, 1, "{path}");
    }
    let data = print_data(&rrd);
    // The PR figure of `semseq eval` (precision on y), as a PNG.
    assert!(data.contains("image/png"), "eval/pr is a PNG");
    assert!(!entities.keys().any(|p| p.starts_with("/eval/pr/")), "no hand-drawn PR box any more");

    // Reference traversal (Fig. 1, Fig. 2): every frame with its document, the segment starts
    // and transitions, the cursor on the attribute map.
    let on_ref = |path: &str, column: &str| on(path, "reference_frame").rows_on("reference_frame", column);
    assert_eq!(on_ref("/reference/image", "Image:buffer"), n_ref);
    assert_eq!(on_ref("/reference/segment", "StateChange:state"), segments);
    assert_eq!(on_ref("/reference/segment/top_attributes", "TextDocument:text"), n_ref);
    assert_eq!(on_ref("/reference/transitions", "TextLog:text"), segments - 1);
    assert_eq!(on_ref("/reference/transition/before", "Image:buffer"), segments - 1);
    assert_eq!(on_ref("/reference/transition/after", "Image:buffer"), segments - 1);
    assert_eq!(on_ref("/reference/attribute_map/cursor", "LineStrips2D:strips"), n_ref);

    // Query timeline (Fig. 7) and the window on the matrices (Fig. 5).
    assert_eq!(on("/query/image", "query_frame").rows("Image:buffer"), n_query);
    assert_eq!(on("/query/true_reference_image", "query_frame").rows("Image:buffer"), with_truth);
    assert_eq!(on("/matrix/difference/query", "query_frame").rows("LineStrips2D:strips"), n_query);
    let mut defined_by = BTreeMap::new();
    for method in ["vanilla", "semantic"] {
        let defined = number_after(&report[report.find(&format!("{method}:")).unwrap()..], "accepted (");
        defined_by.insert(method, defined);
        let m = |leaf: &str| format!("/matches/{method}/{leaf}");
        let images = on(&m("reference_image"), "query_frame");
        // The fixture's matches are all inside the reference: an image each, cleared between.
        assert_eq!(images.rows("Image:buffer"), defined, "{method}");
        // No match at the first and last ds/2 queries: a label there, cleared where a match is.
        let label = get(&m("reference_image/no_match"));
        assert_eq!(label.rows("Points2D:positions"), 2, "{method}");
        assert_eq!(label.rows("Clear:is_recursive"), 1, "{method}");
        assert_eq!(images.rows("Clear:is_recursive"), 2, "{method}");
        assert_eq!(on(&m("decision"), "query_frame").rows("StateChange:state"), n_query, "{method}");
        assert_eq!(on(&m("segment"), "query_frame").rows("StateChange:state"), defined);
        assert_eq!(on(&m("score"), "query_frame").rows("Scalars:scalars"), defined, "{method}");
        assert_eq!(on(&m("accepted"), "query_frame").rows("Scalars:scalars"), n_query, "{method}");
        assert_eq!(on(&m("reference_index"), "query_frame").rows("Scalars:scalars"), defined, "{method}");
        assert_eq!(on(&m("error"), "query_frame").rows("Scalars:scalars"), defined, "{method}");
        for leaf in ["decision", "segment"] {
            assert_eq!(get(&m(leaf)).static_rows, 1, "{method} {leaf} state configuration");
        }
        // Plot styles are blueprint overrides, not static data (which errs on other timelines).
        for leaf in ["score", "accepted", "reference_index", "error"] {
            assert_eq!(get(&m(leaf)).static_rows, 0, "{method} {leaf}");
        }
        let matrix = format!("/matrix/{method}/enhanced");
        for path in [matrix.clone(), format!("{matrix}/boundaries"), format!("{matrix}/matches")] {
            assert_eq!(get(&path).static_rows, 1, "{path}");
        }
        assert_eq!(on(&format!("{matrix}/window"), "query_frame").rows("LineStrips2D:strips"), n_query);
    }

    // The segments tab on the query timeline (the time panel opens there): the same reference
    // entities for the frame the semantic match points at, on query_frame alone.
    let matched = defined_by["semantic"];
    let q_only: BTreeSet<String> = ["query_frame".to_string()].into();
    let on_query = |path: &str, column: &str| {
        let e = get(path);
        assert_eq!(e.timelines_with("query_frame"), q_only, "{path}: query_frame only, no message_log_time");
        e.rows_on("query_frame", column)
    };
    assert_eq!(on_query("/reference/image", "Image:buffer"), matched);
    assert_eq!(on_query("/reference/image/no_match", "Points2D:positions"), 2);
    assert_eq!(on_query("/reference/segment/top_attributes", "TextDocument:text"), n_query);
    assert_eq!(on_query("/reference/attribute_map/cursor", "LineStrips2D:strips"), matched);
    assert_eq!(on_query("/reference/attribute_map/cursor", "Clear:is_recursive"), n_query - matched);
    // Logged where they change: the matched segment (and `no match` at both ends), the frames
    // around the nearest transition, a log line where the match moves to another segment, and
    // the true reference's segment.
    let changes = on_query("/reference/segment", "StateChange:state");
    assert!((3..=matched + 1).contains(&changes), "{changes}");
    for path in ["/reference/transition/before", "/reference/transition/after"] {
        assert!((1..=matched).contains(&on_query(path, "Image:buffer")), "{path}");
    }
    assert!((1..matched).contains(&on_query("/reference/transitions", "TextLog:text")));
    assert!(on_query("/query/true_segment", "StateChange:state") >= segments - 1);
    for (path, e) in entities.iter().filter(|(p, _)| p.starts_with("/reference/attributes/")) {
        assert_eq!(e.timelines_with("query_frame"), q_only, "{path}");
        assert_eq!(e.rows_on("query_frame", "Scalars:scalars"), matched, "{path}");
    }
    // `rrd print` shows a document's first three lines: the source line, a blank, the heading.
    let headings = |start: &str| data.lines().filter(|l| l.contains(&format!("┆ ### {start}"))).count();
    assert_eq!(headings("Query "), n_query, "a document per query");
    assert_eq!(headings("Reference frame "), n_ref, "a document per reference frame");

    // What every tab shows when the viewer opens (time panel on query_frame): each of its
    // entities is static or has rows on query_frame.
    let shown = [
        "/query/image",
        "/matches/vanilla/reference_image",
        "/matches/semantic/reference_image",
        "/query/true_reference_image",
        "/matrix/difference/query",
        "/matches/vanilla/score",
        "/matches/semantic/error",
        "/matches/semantic/decision",
        "/reference/image",
        "/reference/transition/before",
        "/reference/transition/after",
        "/reference/segment/top_attributes",
        "/reference/attribute_map",
        "/reference/attribute_map/cursor",
        "/reference/segment",
        "/query/true_segment",
        "/reference/transitions",
        "/reference/segments",
        "/eval/pr",
        "/eval/summary",
    ];
    for path in shown {
        let e = get(path);
        assert!(e.static_rows > 0 || e.rows_on("query_frame", "") > 0, "{path} is empty on query_frame");
    }
    // The time panel: query_frame, playing in a loop over everything ([3] = LoopMode::All,
    // [2] = PlayState::Playing) at 8 frames per second.
    let lines: Vec<&str> = data.lines().collect();
    let header = lines
        .iter()
        .position(|l| l.contains("component: TimePanelBlueprint:fps"))
        .unwrap_or_else(|| panic!("no time panel in the blueprint"));
    let cells = |l: &str| {
        l.split('┆').map(|c| c.trim_matches(|ch: char| ch == '│' || ch.is_whitespace()).to_string()).collect::<Vec<_>>()
    };
    let names = cells(lines[header]);
    let row = lines[header..].iter().find(|l| l.contains("row_")).map(|l| cells(l)).expect("a time panel row");
    let value = |field: &str| {
        let at = names.iter().position(|n| n.ends_with(&format!("TimePanelBlueprint:{field}"))).expect(field);
        row[at].clone()
    };
    assert_eq!(value("timeline"), "[query_frame]");
    assert_eq!(value("play_state"), "[2]", "PlayState::Playing");
    assert_eq!(value("loop_mode"), "[3]", "LoopMode::All");
    assert_eq!(value("fps"), "[8.0]");

    // The attributes that vary most (6 of the fixture's 12) along the reference, and where they
    // came from on top of the segment table and of every frame's document.
    let names = attribute_series(&entities, n_ref);
    assert_eq!(names.len(), 6, "{names:?}");
    assert!(names.contains("indoor lighting") && names.contains("sky"), "{names:?}");
    assert_eq!(documents_starting_with(&data, "attributes: recorded (/scene_attributes, D = 12)"), 1 + n_ref + n_query);

    // Reproducible: the same inputs give the same content, whatever the thread count.
    let again = out_dir("b");
    run_threads(&again, &[], Some("1"));
    let compare = Command::new("rerun")
        .args(["rrd", "compare", "--unordered"])
        .arg(&rrd)
        .arg(again.join("semseq.rrd"))
        .output()
        .unwrap();
    assert!(
        compare.status.success(),
        "rerun rrd compare: {}{}",
        String::from_utf8_lossy(&compare.stdout),
        String::from_utf8_lossy(&compare.stderr)
    );

    // --rrd-max-side downsamples the matrices (280 x 276 here) and any larger image.
    let small = out_dir("small");
    run(&small, &["--rrd-max-side", "64"]);
    let size = |p: &Path| std::fs::metadata(p.join("semseq.rrd")).unwrap().len();
    assert!(size(&small) < size(&out), "{} >= {}", size(&small), size(&out));
}

#[test]
fn a_model_run_plots_its_attributes_and_names_the_model() {
    if common::rerun_cli().is_none() {
        return;
    }
    let out = out_dir("model");
    let model = format!("model:{FIXTURES}/models/tiny.onnx");
    let report = run(&out, &["--attributes", &model, "--states", "4"]);
    let rrd = out.join("semseq.rrd");
    let n_ref = number_after(&report, "reference: ");
    let (entities, timelines) = read_back(&rrd);
    assert_eq!(timelines, TIMELINES.iter().map(|t| t.to_string()).collect(), "timelines");
    // D = 6: every attribute of the model's manifest is plotted, by its name.
    let names = attribute_series(&entities, n_ref);
    let labels = ["buildings", "indoor lighting", "road", "sky", "trees", "water"];
    assert_eq!(names, labels.iter().map(|l| l.to_string()).collect(), "attribute series");
    let data = print_data(&rrd);
    let n_query = number_after(&report, "query:     ");
    assert_eq!(
        documents_starting_with(&data, "attributes: model tiny.onnx (sha256 4ed2718b…, D = 6)"),
        1 + n_ref + n_query
    );
}

#[test]
fn a_descriptor_run_titles_the_difference_matrix_with_its_source() {
    let Some(mut rerun) = common::rerun_cli() else { return };
    let out = out_dir("descriptor");
    let model = format!("model:{FIXTURES}/models/tiny_descriptor.onnx");
    let report = run(&out, &["--descriptor", &model]);
    let title = "D = 1 - cos of model:tiny_descriptor.onnx descriptors (16 values)";
    assert!(report.contains(&format!("difference: {title}")), "{report}");
    let rrd = out.join("semseq.rrd");
    let verify = rerun.args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(verify.status.success(), "{}", String::from_utf8_lossy(&verify.stderr));
    // The blueprint's view of /matrix/difference carries the title (the plain run's is
    // "difference matrix D").
    let data = print_data(&rrd);
    let line =
        data.lines().find(|l| l.contains(&format!("[{title}]"))).unwrap_or_else(|| panic!("no view titled {title:?}"));
    assert!(line.contains("[/matrix/difference]"), "{line}");
    assert!(!data.contains("[difference matrix D]"));
    let (entities, _) = read_back(&rrd);
    assert!(entities.contains_key("/matrix/difference"), "the matrix is logged as before");
}

/// A run on H.264 streams (`tools/write_video.py`) has the view of the run on the JPEG frames
/// they were encoded from (with its segments): the same entities, each with the same rows on the
/// same timelines (the frames are the decoded ones), and `rerun rrd verify` accepts it.
#[test]
fn a_run_on_video_streams_has_the_view_of_a_run_on_images() {
    video_view_is_the_image_view("video", &["--crf", "12"]);
}

/// [`a_run_on_video_streams_has_the_view_of_a_run_on_images`] with AV1 streams (SVT-AV1, decoded
/// by rav1d).
#[test]
fn a_run_on_av1_streams_has_the_view_of_a_run_on_images() {
    video_view_is_the_image_view("video-av1", &["--codec", "av1", "--crf", "14"]);
}

/// The view of a run on the Corridor frames encoded by `tools/write_video.py` with `encode`
/// against the view of the run on the frames themselves, in the output directory `name`.
fn video_view_is_the_image_view(name: &str, encode: &[&str]) {
    if common::rerun_cli().is_none() {
        return;
    }
    let Some(corridor) = common::shared("data/corridor") else { return };
    let dir = out_dir(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut sides = Vec::new();
    for side in ["ref", "query"] {
        let Some((video, _)) = crate::video::stream(&format!("rrd-{name}-{side}"), &corridor.join(side), encode) else {
            return;
        };
        let jpeg = dir.join(format!("{side}.mcap"));
        common::semseq_ok(&["import", common::arg(&corridor.join(side)), "-o", common::arg(&jpeg), "--rate", "10"]);
        sides.push((video, jpeg));
    }
    let view = |reference: &Path, query: &Path, out: &Path, extra: &[&str]| {
        let args = ["run", "--reference", common::arg(reference), "--query", common::arg(query), "--out"];
        common::semseq_ok(&[&args[..], &[common::arg(out), "--attributes", "image-statistics"], extra].concat());
        let rrd = out.join("semseq.rrd");
        if !rrd.exists() {
            return Default::default();
        }
        let verify = Command::new("rerun").args(["rrd", "verify"]).arg(&rrd).output().expect("rerun rrd verify");
        assert!(verify.status.success(), "rerun rrd verify: {}", String::from_utf8_lossy(&verify.stderr));
        read_back(&rrd)
    };
    // Both with the segments of a JPEG run (stand-in attributes from slightly different pixels
    // would move them).
    view(&sides[0].1, &sides[1].1, &dir.join("out-segments"), &["--no-rrd"]);
    let segments = dir.join("out-segments/reference.semseq.mcap");
    let given = ["--segments", common::arg(&segments)];
    let (jpeg, jpeg_timelines) = view(&sides[0].1, &sides[1].1, &dir.join("out-jpeg"), &given);
    let (video, video_timelines) = view(&sides[0].0, &sides[1].0, &dir.join("out-video"), &given);
    assert_eq!(video_timelines, jpeg_timelines);
    assert_eq!(video.keys().collect::<Vec<_>>(), jpeg.keys().collect::<Vec<_>>(), "entities");
    // Rows per (timelines, column), however the SDK cut them into chunks.
    let shape = |e: &Entity| -> BTreeMap<(BTreeSet<String>, String), usize> {
        let mut rows = BTreeMap::new();
        for c in &e.chunks {
            for column in c.columns.split(' ') {
                *rows.entry((c.timelines.clone(), column.to_string())).or_insert(0) += c.rows;
            }
        }
        rows
    };
    // What follows the frames is the same; what follows the matches (on query_frame) may
    // differ where a query matched another frame.
    let by_frames = |e: &Entity| {
        let mut rows = shape(e);
        rows.retain(|(timelines, _), _| !timelines.contains("query_frame"));
        (e.static_rows, rows)
    };
    for (path, v) in &video {
        assert_eq!(by_frames(v), by_frames(&jpeg[path]), "{path}");
    }
    for path in ["/reference/image", "/query/image"] {
        assert_eq!(shape(&video[path]), shape(&jpeg[path]), "{path}");
    }
    assert_eq!(video["/reference/image"].rows_on("reference_frame", "Image:buffer"), 111);
    assert_eq!(video["/query/image"].rows_on("query_frame", "Image:buffer"), 111);
}
