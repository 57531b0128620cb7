//! `semseq diff GOLDEN ACTUAL`: compare two semseq outputs semantically, for regression tests.
//!
//! Either side is an OUT_DIR (its `reference.semseq.mcap` and `query.semseq.mcap`) or a single
//! sidecar. What is compared, section by section:
//! - the `semseq.run` metadata: every entry, `parameters` field by field; the semseq version
//!   is reported but only counted as a difference with `strict_version` (a new version that
//!   changes nothing else is what a regression test wants to pass);
//! - per method, the match of every query: reference index and acceptance exactly, the score
//!   within `score_tolerance` (absolute), the log times exactly;
//! - per method, the sequence candidates of every query (`/semseq/<method>/candidates`): their
//!   number and reference indices exactly, each sequence score within `score_tolerance`
//!   (absolute), the log times exactly. A channel only in ACTUAL, where GOLDEN has no candidates
//!   channel at all (goldens written before semseq kept candidates), is reported and not
//!   counted; one only in GOLDEN is a difference;
//! - the segment label of every reference frame and the segment boundaries exactly (the
//!   posterior within `score_tolerance`);
//! - the difference matrix and every enhanced matrix (what both sides have: full rows against
//!   full rows, pooled against pooled by the same factor, or full rows pooled to compare with the
//!   other side's pooled ones, [`crate::output::rows`]; a side that wrote no rows,
//!   `--difference-rows none`, is reported and not counted): shape exactly, values within
//!   `matrix_tolerance`, relative: `|a - b| <= tol * max(1, |a|, |b|)`; NaN equals NaN. The
//!   matrices are rebuilt from the per-query row channels (protobuf `semseq.DifferenceRow`,
//!   or JSON as semseq 0.1 wrote them, so goldens of either version compare); a
//!   `foxglove.RawImage` of the same matrix (`--matrix-images`, and 0.1's default) must equal
//!   the rows bit for bit, and is read only where a file has no rows.
//!
//! Reading happens at the input edge ([`crate::input::outdir::read_output`]); [`compare`]
//! works on plain [`Output`] values.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::PathBuf;

use serde::Serialize;

use crate::display::Escaped;
use crate::error::{Error, Result};
use crate::format::{run_keys, PlaceCandidates, PlaceMatch, SegmentBoundary, SegmentLabel};
use crate::input::outdir::{read_output, MatrixRecord, Output, Role};
use crate::output::rows::RowShape;

/// A `semseq diff` request.
#[derive(Debug, Clone)]
pub struct DiffConfig {
    /// The expected output: an OUT_DIR or one of its sidecars (GOLDEN).
    pub golden: PathBuf,
    /// The output compared with it (ACTUAL).
    pub actual: PathBuf,
    /// Largest accepted absolute difference of a score (uniqueness ratio) or posterior.
    pub score_tolerance: f64,
    /// Largest accepted relative difference of a matrix element (see the module docs).
    pub matrix_tolerance: f64,
    /// Count a different semseq version as a difference.
    pub strict_version: bool,
    /// Metadata entries not to compare (e.g. `reference_file`).
    pub ignore_metadata: Vec<String>,
    /// How many differing queries, frames or entries to list per section.
    pub examples: usize,
}

impl DiffConfig {
    /// Compare `actual` with `golden` at the default tolerances, every metadata entry counted,
    /// five examples per section.
    pub fn new(golden: PathBuf, actual: PathBuf) -> Self {
        DiffConfig {
            golden,
            actual,
            score_tolerance: DEFAULT_SCORE_TOLERANCE,
            matrix_tolerance: DEFAULT_MATRIX_TOLERANCE,
            strict_version: false,
            ignore_metadata: Vec::new(),
            examples: 5,
        }
    }
}

/// Default [`DiffConfig::score_tolerance`]: scores and posteriors are written as f64.
pub const DEFAULT_SCORE_TOLERANCE: f64 = 1e-6;
/// Default [`DiffConfig::matrix_tolerance`]: matrix rows are f32.
pub const DEFAULT_MATRIX_TOLERANCE: f64 = 1e-5;

/// Largest differences found in a matrix.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MatrixStats {
    /// Reference frames (columns) of the larger of the two matrices.
    pub width: usize,
    /// Query frames (rows) of the larger of the two matrices.
    pub height: usize,
    /// Elements beyond the tolerance.
    pub differing: usize,
    /// The largest absolute difference of an element.
    pub max_abs_error: f64,
    /// The largest relative difference of an element (see the module docs).
    pub max_rel_error: f64,
    /// Where the largest relative error is: (query row, reference column).
    pub worst: Option<(usize, usize)>,
}

/// Differences in the matches of one method.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MatchStats {
    /// Queries on either side.
    pub queries: usize,
    /// Queries whose match differs in any way (or that only one side has).
    pub differing: usize,
    /// Queries whose matched reference frame differs.
    pub reference_index_differs: usize,
    /// Queries accepted on one side only.
    pub accepted_differs: usize,
    /// Queries whose score differs beyond the tolerance (or is defined on one side only).
    pub score_differs: usize,
    /// The largest finite score difference.
    pub max_score_error: f64,
}

/// One compared item (metadata, a method's matches, the segments, a matrix).
#[derive(Debug, Clone, Serialize)]
pub struct Section {
    /// What was compared (`metadata`, `vanilla matches`, `segment labels`, a matrix's name).
    pub name: String,
    /// Equal within the tolerances.
    pub equal: bool,
    /// One line: what was compared and what was found.
    pub summary: String,
    /// The first differences, one line each.
    pub examples: Vec<String>,
    /// The counts, for a section of matches.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub matches: Option<MatchStats>,
    /// The largest differences, for a section of a matrix.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub matrix: Option<MatrixStats>,
}

impl Section {
    fn new(name: impl Into<String>, equal: bool, summary: String, examples: Vec<String>) -> Self {
        Section { name: name.into(), equal, summary, examples, matches: None, matrix: None }
    }
}

/// The outcome of `semseq diff`.
#[derive(Debug, Clone, Serialize)]
pub struct DiffReport {
    /// GOLDEN as given.
    pub golden: String,
    /// ACTUAL as given.
    pub actual: String,
    /// No section differs.
    pub equal: bool,
    /// Sections that differ.
    pub differences: usize,
    /// The tolerance scores were compared at.
    pub score_tolerance: f64,
    /// The tolerance matrices were compared at.
    pub matrix_tolerance: f64,
    /// The semseq version that wrote GOLDEN, from its run metadata.
    pub golden_version: Option<String>,
    /// The semseq version that wrote ACTUAL.
    pub actual_version: Option<String>,
    /// Every comparison, in the order of the report.
    pub sections: Vec<Section>,
}

impl DiffReport {
    /// The report as pretty JSON (`semseq diff --json`).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("the report serialises")
    }
}

/// Read both sides and compare them.
pub fn execute(cfg: &DiffConfig) -> Result<DiffReport> {
    for tol in [cfg.score_tolerance, cfg.matrix_tolerance] {
        if !(tol >= 0.0 && tol.is_finite()) {
            return Err(Error::InvalidParameter(format!("tolerances must be finite and >= 0, got {tol}")));
        }
    }
    let golden = read_output(&cfg.golden)?;
    let actual = read_output(&cfg.actual)?;
    if golden.role != actual.role {
        let side = |role: Option<Role>| role.map_or("an OUT_DIR (both sidecars)", Role::describe);
        return Err(Error::NotComparable {
            golden: cfg.golden.clone(),
            actual: cfg.actual.clone(),
            reason: format!(
                "GOLDEN is {}, ACTUAL is {}; compare two OUT_DIRs or two sidecars of the same role",
                side(golden.role),
                side(actual.role)
            ),
        });
    }
    let mut report = compare(&golden, &actual, cfg);
    report.golden = cfg.golden.display().to_string();
    report.actual = cfg.actual.display().to_string();
    Ok(report)
}

/// Compare two outputs (plain data).
pub fn compare(golden: &Output, actual: &Output, cfg: &DiffConfig) -> DiffReport {
    let version = |o: &Output| o.metadata.as_ref().and_then(|m| m.get(run_keys::SEMSEQ_VERSION).cloned());
    let (gv, av) = (version(golden), version(actual));
    let mut sections = Vec::new();
    if cfg.strict_version || gv != av {
        let equal = gv == av || !cfg.strict_version;
        let show = |v: &Option<String>| v.clone().unwrap_or_else(|| "(none)".into());
        let note = if gv == av {
            String::new()
        } else {
            crate::msg![" (not counted: ", crate::setting::Setting::StrictVersion, " counts it)"].worded()
        };
        let summary = if gv == av {
            format!("semseq {}", show(&gv))
        } else {
            format!("semseq {} -> {}{}", show(&gv), show(&av), if cfg.strict_version { "" } else { &note })
        };
        sections.push(Section::new("version", equal, summary, Vec::new()));
    }
    sections.push(compare_metadata(golden, actual, cfg));
    let methods: BTreeSet<&String> = golden.matches.keys().chain(actual.matches.keys()).collect();
    for m in methods {
        sections.push(compare_matches(m, golden.matches.get(m), actual.matches.get(m), cfg));
    }
    let with_candidates: BTreeSet<&String> = golden.candidates.keys().chain(actual.candidates.keys()).collect();
    for m in with_candidates {
        let older_golden = golden.candidates.is_empty();
        sections.push(compare_candidates(m, golden.candidates.get(m), actual.candidates.get(m), older_golden, cfg));
    }
    if golden.segments.is_some() || actual.segments.is_some() {
        sections.push(compare_segments(golden.segments.as_deref(), actual.segments.as_deref(), cfg));
    }
    if golden.boundaries.is_some() || actual.boundaries.is_some() {
        sections.push(compare_boundaries(golden.boundaries.as_deref(), actual.boundaries.as_deref(), cfg));
    }
    let (gs, as_) = (row_shape(golden), row_shape(actual));
    let names: BTreeSet<&String> = golden.matrices.keys().chain(actual.matrices.keys()).collect();
    for n in names {
        sections.push(compare_rows(n, (golden.matrices.get(n), gs), (actual.matrices.get(n), as_), cfg));
    }
    let differences = sections.iter().filter(|s| !s.equal).count();
    DiffReport {
        golden: String::new(),
        actual: String::new(),
        equal: differences == 0,
        differences,
        score_tolerance: cfg.score_tolerance,
        matrix_tolerance: cfg.matrix_tolerance,
        golden_version: gv,
        actual_version: av,
        sections,
    }
}

/// `{"a":{"b":1}}` -> `a.b = 1`, for a field-by-field diff of the parameters.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut BTreeMap<String, String>) {
    match v {
        serde_json::Value::Object(map) => {
            for (k, v) in map {
                flatten(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, v, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.to_string());
        }
    }
}

fn metadata_entries(o: &Output, ignore: &[String]) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for (k, v) in o.metadata.iter().flatten() {
        if k == run_keys::SEMSEQ_VERSION || ignore.contains(k) {
            continue;
        }
        match (k.as_str(), serde_json::from_str::<serde_json::Value>(v)) {
            (run_keys::PARAMETERS, Ok(json)) => flatten(run_keys::PARAMETERS, &json, &mut out),
            _ => {
                out.insert(k.clone(), v.clone());
            }
        }
    }
    out
}

fn compare_metadata(golden: &Output, actual: &Output, cfg: &DiffConfig) -> Section {
    let (g, a) = (metadata_entries(golden, &cfg.ignore_metadata), metadata_entries(actual, &cfg.ignore_metadata));
    let keys: BTreeSet<&String> = g.keys().chain(a.keys()).collect();
    let absent = "(absent)".to_string();
    let show = |k: &String| format!("{k}: {} -> {}", g.get(k).unwrap_or(&absent), a.get(k).unwrap_or(&absent));
    let differing: Vec<String> =
        keys.iter().filter(|k| g.get(**k) != a.get(**k) && !ROW_KEYS.contains(&k.as_str())).map(|k| show(k)).collect();
    let shaping: Vec<String> = keys
        .iter()
        .filter(|k| g.get(**k) != a.get(**k) && ROW_KEYS.contains(&k.as_str()))
        .map(|k| format!("{} (how rows are written: not counted)", show(k)))
        .collect();
    let summary = if differing.is_empty() {
        format!("{} entries equal (parameters field by field)", keys.len())
    } else {
        format!("{} of {} entries differ", differing.len(), keys.len())
    };
    let equal = differing.is_empty();
    Section::new(
        "metadata",
        equal,
        summary,
        differing.into_iter().take(cfg.examples.max(1) * 4).chain(shaping).collect(),
    )
}

fn show_opt<T: fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "none".into(), |v| v.to_string())
}

fn missing_section(name: String, golden: bool) -> Section {
    let side = if golden { "only in ACTUAL" } else { "only in GOLDEN" };
    Section::new(name, false, side.to_string(), Vec::new())
}

fn compare_matches(
    method: &str,
    golden: Option<&Vec<PlaceMatch>>,
    actual: Option<&Vec<PlaceMatch>>,
    cfg: &DiffConfig,
) -> Section {
    let name = format!("{method} matches");
    let (g, a) = match (golden, actual) {
        (Some(g), Some(a)) => (g, a),
        (g, _) => return missing_section(name, g.is_none()),
    };
    let mut stats = MatchStats {
        queries: g.len().max(a.len()),
        differing: 0,
        reference_index_differs: 0,
        accepted_differs: 0,
        score_differs: 0,
        max_score_error: 0.0,
    };
    let mut examples = Vec::new();
    let ga: BTreeMap<usize, &PlaceMatch> = g.iter().map(|m| (m.query_index, m)).collect();
    let aa: BTreeMap<usize, &PlaceMatch> = a.iter().map(|m| (m.query_index, m)).collect();
    let queries: BTreeSet<usize> = ga.keys().chain(aa.keys()).copied().collect();
    stats.queries = queries.len();
    for q in queries {
        let (gm, am) = match (ga.get(&q), aa.get(&q)) {
            (Some(gm), Some(am)) => (gm, am),
            (gm, _) => {
                stats.differing += 1;
                if examples.len() < cfg.examples {
                    examples.push(format!("query {q}: only in {}", if gm.is_some() { "GOLDEN" } else { "ACTUAL" }));
                }
                continue;
            }
        };
        let what = query_differences(gm, am, cfg.score_tolerance, &mut stats);
        if !what.is_empty() {
            stats.differing += 1;
            if examples.len() < cfg.examples {
                examples.push(format!("query {q}: {}", what.join(", ")));
            }
        }
    }
    let summary = match_summary(&stats, cfg.score_tolerance);
    let mut s = Section::new(name, stats.differing == 0, summary, examples);
    s.matches = Some(stats);
    s
}

/// The candidates of one method: per query the reference indices exactly, the scores within
/// `score_tolerance`, the log times exactly. `older_golden`: GOLDEN has no candidates channel at
/// all, so one only in ACTUAL is not counted.
fn compare_candidates(
    method: &str,
    golden: Option<&Vec<PlaceCandidates>>,
    actual: Option<&Vec<PlaceCandidates>>,
    older_golden: bool,
    cfg: &DiffConfig,
) -> Section {
    let name = format!("{method} candidates");
    let (g, a) = match (golden, actual) {
        (Some(g), Some(a)) => (g, a),
        (None, Some(a)) if older_golden => {
            let summary = format!(
                "only in ACTUAL ({} queries; not counted: GOLDEN has no candidates channel, written before semseq kept them)",
                a.len()
            );
            return Section::new(name, true, summary, Vec::new());
        }
        (g, _) => return missing_section(name, g.is_none()),
    };
    let ga: BTreeMap<usize, &PlaceCandidates> = g.iter().map(|m| (m.query_index, m)).collect();
    let aa: BTreeMap<usize, &PlaceCandidates> = a.iter().map(|m| (m.query_index, m)).collect();
    let queries: BTreeSet<usize> = ga.keys().chain(aa.keys()).copied().collect();
    let (mut differing, mut max_error, mut examples) = (0, 0.0f64, Vec::new());
    for &q in &queries {
        let what = match (ga.get(&q), aa.get(&q)) {
            (Some(x), Some(y)) => {
                let refs = |c: &PlaceCandidates| c.candidates.iter().map(|e| e.reference_index).collect::<Vec<_>>();
                let mut what = Vec::new();
                if refs(x) != refs(y) {
                    what.push(format!("reference indices {:?} -> {:?}", refs(x), refs(y)));
                }
                let scores_ok = x.candidates.iter().zip(&y.candidates).all(|(u, v)| match (u.score, v.score) {
                    (Some(s), Some(t)) => {
                        let e = (s - t).abs();
                        if e.is_finite() {
                            max_error = max_error.max(e);
                        }
                        e <= cfg.score_tolerance
                    }
                    (s, t) => s.is_none() && t.is_none(),
                });
                if !scores_ok {
                    what.push("scores".to_string());
                }
                if x.timestamp != y.timestamp {
                    what.push("log time".to_string());
                }
                what.join(", ")
            }
            (x, _) => format!("only in {}", if x.is_some() { "GOLDEN" } else { "ACTUAL" }),
        };
        if !what.is_empty() {
            differing += 1;
            if examples.len() < cfg.examples {
                examples.push(format!("query {q}: {what}"));
            }
        }
    }
    let summary = if differing == 0 {
        format!(
            "{} queries equal (max score difference {max_error:.3e}, tolerance {:.1e})",
            queries.len(),
            cfg.score_tolerance
        )
    } else {
        format!(
            "{differing} of {} queries differ (beyond {:.1e}; max score difference {max_error:.3e})",
            queries.len(),
            cfg.score_tolerance
        )
    };
    Section::new(name, differing == 0, summary, examples)
}

/// The one-line summary of a method's match comparison.
fn match_summary(stats: &MatchStats, score_tolerance: f64) -> String {
    if stats.differing == 0 {
        format!(
            "{} queries equal (max score difference {:.3e}, tolerance {:.1e})",
            stats.queries, stats.max_score_error, score_tolerance
        )
    } else {
        format!(
            "{} of {} queries differ: reference index in {}, accepted in {}, score in {} (beyond {:.1e}; max score difference {:.3e})",
            stats.differing,
            stats.queries,
            stats.reference_index_differs,
            stats.accepted_differs,
            stats.score_differs,
            score_tolerance,
            stats.max_score_error
        )
    }
}

/// How the match of one query differs between GOLDEN and ACTUAL (empty: equal within
/// `score_tolerance`), counted into `stats`.
fn query_differences(gm: &PlaceMatch, am: &PlaceMatch, score_tolerance: f64, stats: &mut MatchStats) -> Vec<String> {
    let mut what = Vec::new();
    if gm.reference_index != am.reference_index {
        stats.reference_index_differs += 1;
        what.push(format!("reference {} -> {}", show_opt(gm.reference_index), show_opt(am.reference_index)));
    }
    if gm.accepted != am.accepted {
        stats.accepted_differs += 1;
        what.push(format!("accepted {} -> {}", gm.accepted, am.accepted));
    }
    let score_ok = match (gm.score, am.score) {
        (Some(x), Some(y)) => {
            let e = (x - y).abs();
            if e.is_finite() {
                stats.max_score_error = stats.max_score_error.max(e);
            }
            e <= score_tolerance
        }
        (None, None) => true,
        _ => false,
    };
    if !score_ok {
        stats.score_differs += 1;
        what.push(format!("score {} -> {}", show_opt(gm.score), show_opt(am.score)));
    }
    if gm.timestamp != am.timestamp {
        what.push(format!(
            "log time {}.{:09} -> {}.{:09}",
            gm.timestamp.sec, gm.timestamp.nsec, am.timestamp.sec, am.timestamp.nsec
        ));
    }
    what
}

fn compare_segments(golden: Option<&[SegmentLabel]>, actual: Option<&[SegmentLabel]>, cfg: &DiffConfig) -> Section {
    let name = "segment labels".to_string();
    let (g, a) = match (golden, actual) {
        (Some(g), Some(a)) => (g, a),
        (g, _) => return missing_section(name, g.is_none()),
    };
    let mut differing = 0;
    let mut examples = Vec::new();
    let n = g.len().max(a.len());
    for i in 0..n {
        let line = match (g.get(i), a.get(i)) {
            (Some(x), Some(y)) => {
                let post_ok = match (x.posterior, y.posterior) {
                    (Some(p), Some(q)) => (p - q).abs() <= cfg.score_tolerance,
                    (p, q) => p.is_none() && q.is_none(),
                };
                let same = x.timestamp == y.timestamp
                    && (x.reference_index, x.label, x.segment_id, x.segment_start, x.segment_end)
                        == (y.reference_index, y.label, y.segment_id, y.segment_start, y.segment_end)
                    && post_ok;
                (!same).then(|| {
                    format!(
                        "frame {}: label {} (segment {} {}..={}, posterior {}) -> label {} (segment {} {}..={}, posterior {})",
                        x.reference_index,
                        x.label,
                        x.segment_id,
                        x.segment_start,
                        x.segment_end,
                        show_opt(x.posterior),
                        y.label,
                        y.segment_id,
                        y.segment_start,
                        y.segment_end,
                        show_opt(y.posterior)
                    )
                })
            }
            (x, _) => Some(format!("frame {i}: only in {}", if x.is_some() { "GOLDEN" } else { "ACTUAL" })),
        };
        if let Some(l) = line {
            differing += 1;
            if examples.len() < cfg.examples {
                examples.push(l);
            }
        }
    }
    let summary = if differing == 0 {
        format!("{n} reference frames equal")
    } else {
        format!("{differing} of {n} reference frames differ")
    };
    Section::new(name, differing == 0, summary, examples)
}

fn compare_boundaries(
    golden: Option<&[SegmentBoundary]>,
    actual: Option<&[SegmentBoundary]>,
    cfg: &DiffConfig,
) -> Section {
    let name = "segment boundaries".to_string();
    let (g, a) = match (golden, actual) {
        (Some(g), Some(a)) => (g, a),
        (g, _) => return missing_section(name, g.is_none()),
    };
    let span = |b: &[SegmentBoundary]| {
        b.iter().map(|b| format!("{}..={} (label {})", b.segment_start, b.segment_end, b.label)).collect::<Vec<_>>()
    };
    if g == a {
        let starts: Vec<String> = g.iter().skip(1).map(|b| b.segment_start.to_string()).collect();
        return Section::new(
            name,
            true,
            format!("{} segments equal, boundaries at [{}]", g.len(), starts.join(", ")),
            Vec::new(),
        );
    }
    let (gs, as_) = (span(g), span(a));
    let mut examples = Vec::new();
    for i in 0..gs.len().max(as_.len()) {
        let (x, y) = (gs.get(i), as_.get(i));
        if x != y || g.get(i) != a.get(i) {
            examples.push(format!(
                "segment {i}: {} -> {}",
                x.map_or("(absent)", String::as_str),
                y.map_or("(absent)", String::as_str)
            ));
            if examples.len() >= cfg.examples {
                break;
            }
        }
    }
    Section::new(name, false, format!("{} segments -> {}", g.len(), a.len()), examples)
}

/// Whether two matrix elements agree within the relative tolerance (NaN equals NaN).
pub fn element_equal(a: f32, b: f32, tol: f64) -> bool {
    let (a, b) = (a as f64, b as f64);
    if a.is_nan() || b.is_nan() {
        return a.is_nan() && b.is_nan();
    }
    if a == b {
        return true; // also equal infinities
    }
    (a - b).abs() <= tol * 1f64.max(a.abs()).max(b.abs())
}

/// The rows a side wrote, from its metadata (full rows when it says nothing); `None` when its
/// metadata names a shape semseq does not know.
fn row_shape(o: &Output) -> Option<RowShape> {
    match &o.metadata {
        Some(m) => RowShape::from_metadata(m),
        None => Some(RowShape::Full),
    }
}

/// The metadata entries that shape the rows, not the results: reported, not counted.
const ROW_KEYS: [&str; 4] = ["difference_rows", "difference_row_pool", "block_queries", "streaming"];

/// [`compare_matrix`] on what both sides have (see the module docs).
fn compare_rows(
    name: &str,
    (golden, gs): (Option<&MatrixRecord>, Option<RowShape>),
    (actual, as_): (Option<&MatrixRecord>, Option<RowShape>),
    cfg: &DiffConfig,
) -> Section {
    let title = format!("{name} matrix");
    let (Some(gs), Some(as_)) = (gs, as_) else {
        let side = if gs.is_none() { "GOLDEN" } else { "ACTUAL" };
        return Section::new(
            title,
            false,
            format!("not comparable: {side}'s metadata names rows semseq does not know (difference_rows)"),
            Vec::new(),
        );
    };
    let pooled = |m: &MatrixRecord, factor: usize| {
        let data: Vec<f32> =
            m.data.chunks(m.width.max(1)).flat_map(|row| crate::output::rows::min_pool(row, factor)).collect();
        MatrixRecord { width: m.width.div_ceil(factor), height: m.height, data }
    };
    match (gs, as_) {
        (RowShape::None, _) | (_, RowShape::None) => {
            let side = if gs == RowShape::None { "GOLDEN" } else { "ACTUAL" };
            Section::new(title, true, format!("not compared: {side} wrote no rows (not counted)"), Vec::new())
        }
        (RowShape::Full, RowShape::Pooled { factor }) => match golden {
            Some(g) => {
                let mut s = compare_matrix(name, Some(&pooled(g, factor)), actual, cfg);
                s.summary = format!("{} (GOLDEN's full rows pooled by {factor})", s.summary);
                s
            }
            None => compare_matrix(name, None, actual, cfg),
        },
        (RowShape::Pooled { factor }, RowShape::Full) => match actual {
            Some(a) => {
                let mut s = compare_matrix(name, golden, Some(&pooled(a, factor)), cfg);
                s.summary = format!("{} (ACTUAL's full rows pooled by {factor})", s.summary);
                s
            }
            None => compare_matrix(name, golden, None, cfg),
        },
        (RowShape::Pooled { factor: f }, RowShape::Pooled { factor: g }) if f != g => Section::new(
            title,
            true,
            format!("not compared: rows pooled by {f} in GOLDEN, by {g} in ACTUAL (not counted)"),
            Vec::new(),
        ),
        _ => compare_matrix(name, golden, actual, cfg),
    }
}

fn compare_matrix(
    name: &str,
    golden: Option<&MatrixRecord>,
    actual: Option<&MatrixRecord>,
    cfg: &DiffConfig,
) -> Section {
    let title = format!("{name} matrix");
    let (g, a) = match (golden, actual) {
        (Some(g), Some(a)) => (g, a),
        (g, _) => return missing_section(title, g.is_none()),
    };
    if (g.width, g.height) != (a.width, a.height) {
        return Section::new(
            title,
            false,
            format!("shape {}x{} -> {}x{} (reference x query)", g.width, g.height, a.width, a.height),
            Vec::new(),
        );
    }
    let mut stats = MatrixStats {
        width: g.width,
        height: g.height,
        differing: 0,
        max_abs_error: 0.0,
        max_rel_error: 0.0,
        worst: None,
    };
    let mut examples = Vec::new();
    for (k, (&x, &y)) in g.data.iter().zip(&a.data).enumerate() {
        let (q, r) = (k / g.width.max(1), k % g.width.max(1));
        if !element_equal(x, y, cfg.matrix_tolerance) {
            stats.differing += 1;
            if examples.len() < cfg.examples {
                examples.push(format!("query {q}, reference {r}: {x} -> {y}"));
            }
        }
        let (xf, yf) = (x as f64, y as f64);
        let abs = (xf - yf).abs();
        if abs.is_finite() && abs > 0.0 {
            let rel = abs / 1f64.max(xf.abs()).max(yf.abs());
            stats.max_abs_error = stats.max_abs_error.max(abs);
            if rel > stats.max_rel_error {
                stats.max_rel_error = rel;
                stats.worst = Some((q, r));
            }
        }
    }
    let at = stats.worst.map_or(String::new(), |(q, r)| format!(" at query {q}, reference {r}"));
    let summary = if stats.differing == 0 {
        format!(
            "{}x{} equal within {:.1e} (max abs {:.3e}, max rel {:.3e}{at})",
            g.width, g.height, cfg.matrix_tolerance, stats.max_abs_error, stats.max_rel_error
        )
    } else {
        format!(
            "{} of {} elements differ beyond {:.1e} (max abs {:.3e}, max rel {:.3e}{at})",
            stats.differing,
            g.data.len(),
            cfg.matrix_tolerance,
            stats.max_abs_error,
            stats.max_rel_error
        )
    };
    let mut s = Section::new(title, stats.differing == 0, summary, examples);
    s.matrix = Some(stats);
    s
}

impl fmt::Display for DiffReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.equal {
            writeln!(
                f,
                "semseq diff: {} and {} are equal within tolerance",
                Escaped(&self.golden),
                Escaped(&self.actual)
            )?;
        } else {
            let s = if self.differences == 1 { "" } else { "s" };
            writeln!(
                f,
                "semseq diff: {} and {} differ in {} section{s}",
                Escaped(&self.golden),
                Escaped(&self.actual),
                self.differences
            )?;
        }
        for s in &self.sections {
            writeln!(f, "  {:<4} {:<28} {}", if s.equal { "ok" } else { "DIFF" }, s.name, s.summary)?;
            for e in &s.examples {
                writeln!(f, "         {}", Escaped(e))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(sec: u64) -> crate::format::Time {
        crate::format::Time { sec, nsec: 0 }
    }

    fn output() -> Output {
        let mut meta = BTreeMap::new();
        meta.insert("semseq_version".into(), "0.1.0".into());
        meta.insert("parameters".into(), r#"{"search":{"ds":10,"threshold":0.9},"tolerance":3}"#.into());
        meta.insert("reference_frames".into(), "3".into());
        let matches = (0..4)
            .map(|q| PlaceMatch {
                timestamp: t(q as u64),
                query_index: q,
                reference_index: q.checked_sub(1),
                reference_timestamp: None,
                score: (q > 0).then_some(0.5 + q as f64 / 10.0),
                accepted: q == 1,
            })
            .collect();
        let mut out = Output { metadata: Some(meta), ..Default::default() };
        out.matches.insert("vanilla".into(), matches);
        out.matrices.insert(
            "difference".into(),
            MatrixRecord { width: 3, height: 4, data: (0..12).map(|v| v as f32 * 10.0).collect() },
        );
        out
    }

    fn cfg() -> DiffConfig {
        DiffConfig::new("g".into(), "a".into())
    }

    #[test]
    fn an_output_equals_itself() {
        let r = compare(&output(), &output(), &cfg());
        assert!(r.equal, "{r}");
        assert_eq!(r.differences, 0);
    }

    #[test]
    fn scores_within_tolerance_are_equal_beyond_are_not() {
        let mut a = output();
        a.matches.get_mut("vanilla").unwrap()[2].score = Some(0.7 + 5e-7);
        assert!(compare(&output(), &a, &cfg()).equal);
        a.matches.get_mut("vanilla").unwrap()[2].score = Some(0.7 + 5e-6);
        let r = compare(&output(), &a, &cfg());
        assert!(!r.equal);
        let s = r.sections.iter().find(|s| s.name == "vanilla matches").unwrap();
        assert_eq!(s.matches.as_ref().unwrap().score_differs, 1);
        assert!(s.examples[0].starts_with("query 2: score"), "{:?}", s.examples);
    }

    #[test]
    fn index_and_acceptance_are_exact() {
        let mut a = output();
        a.matches.get_mut("vanilla").unwrap()[3].reference_index = Some(0);
        a.matches.get_mut("vanilla").unwrap()[1].accepted = false;
        let r = compare(&output(), &a, &cfg());
        let st = r.sections.iter().find_map(|s| s.matches.clone()).unwrap();
        assert_eq!((st.differing, st.reference_index_differs, st.accepted_differs), (2, 1, 1));
    }

    #[test]
    fn matrix_tolerance_is_relative_and_nan_equals_nan() {
        assert!(element_equal(f32::NAN, f32::NAN, 0.0));
        assert!(!element_equal(f32::NAN, 1.0, 1.0));
        assert!(element_equal(1000.0, 1000.001, 1e-5));
        assert!(!element_equal(1000.0, 1000.1, 1e-5));
        assert!(element_equal(0.0, 1e-6, 1e-5), "near zero the tolerance is absolute");
        let mut a = output();
        a.matrices.get_mut("difference").unwrap().data[7] = 70.5;
        let r = compare(&output(), &a, &cfg());
        let m = r.sections.iter().find_map(|s| s.matrix.clone()).unwrap();
        assert_eq!((m.differing, m.worst), (1, Some((2, 1))));
        assert!((m.max_abs_error - 0.5).abs() < 1e-12);
    }

    #[test]
    fn parameters_are_compared_field_by_field_and_version_only_when_strict() {
        let mut a = output();
        let meta = a.metadata.as_mut().unwrap();
        meta.insert("parameters".into(), r#"{"search":{"ds":10,"threshold":0.8},"tolerance":3}"#.into());
        meta.insert("semseq_version".into(), "0.2.0".into());
        let r = compare(&output(), &a, &cfg());
        let md = r.sections.iter().find(|s| s.name == "metadata").unwrap();
        assert_eq!(md.examples, vec!["parameters.search.threshold: 0.9 -> 0.8".to_string()]);
        assert!(r.sections.iter().find(|s| s.name == "version").unwrap().equal);
        let mut strict = cfg();
        strict.strict_version = true;
        let r = compare(&output(), &a, &strict);
        assert_eq!(r.differences, 2);
    }

    #[test]
    fn missing_method_or_matrix_is_a_difference() {
        let mut a = output();
        a.matches.insert("semantic".into(), Vec::new());
        a.matrices.clear();
        let r = compare(&output(), &a, &cfg());
        let names: Vec<&str> = r.sections.iter().filter(|s| !s.equal).map(|s| s.name.as_str()).collect();
        assert_eq!(names, vec!["semantic matches", "difference matrix"]);
    }

    #[test]
    fn full_rows_are_pooled_to_compare_with_pooled_ones() {
        let golden = output();
        let mut actual = output();
        let meta = actual.metadata.as_mut().unwrap();
        meta.insert("difference_rows".into(), "pooled".into());
        meta.insert("difference_row_pool".into(), "2".into());
        // Rows of 3 values pooled by 2 (a factor RowShape::new gives only past 2048 values: this
        // tests compare_rows alone): the smallest of (0, 1), then 2 alone.
        let data = (0..4).flat_map(|q| [(3 * q) as f32 * 10.0, (3 * q + 2) as f32 * 10.0]).collect();
        actual.matrices.insert("difference".into(), MatrixRecord { width: 2, height: 4, data });
        let r = compare(&golden, &actual, &cfg());
        assert!(r.equal, "{r}");
        let m = r.sections.iter().find(|s| s.name == "difference matrix").unwrap();
        assert!(m.summary.contains("GOLDEN's full rows pooled by 2"), "{}", m.summary);
        let meta = r.sections.iter().find(|s| s.name == "metadata").unwrap();
        assert!(meta.examples.iter().any(|e| e.contains("difference_rows") && e.contains("not counted")));
        // A pooled value that differs is found.
        actual.matrices.get_mut("difference").unwrap().data[3] = 1.0;
        assert!(!compare(&golden, &actual, &cfg()).equal);
        // No rows on one side: not compared, not counted.
        let mut none = output();
        none.metadata.as_mut().unwrap().insert("difference_rows".into(), "none".into());
        none.matrices.clear();
        let r = compare(&golden, &none, &cfg());
        assert!(r.equal, "{r}");
        assert!(r.sections.iter().any(|s| s.summary.contains("ACTUAL wrote no rows")), "{r}");
    }
}
