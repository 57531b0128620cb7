//! `semseq sweep`: vanilla and semantic over a grid of window R and patch side P, the paper's
//! Fig. 6 (max F1 against R, one line per P and method).
//!
//! The work is shared: the frames are decoded, resized and cropped once and only patch-normalised
//! again per P; the difference matrix is computed once per P (it depends on neither R nor the
//! method); the reference is segmented once (the HMM sees attributes, not images); the semantic
//! method is enhanced and searched once per P (its window is the segment, not R); only vanilla's
//! contrast enhancement and search run per (P, R).

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use rayon::prelude::*;
use serde::Serialize;

use super::request::{read_inputs, reference_segmentation, RunConfig};
use crate::difference::difference_matrix_offset;
use crate::enhance::Window;
use crate::error::{Error, Result};
use crate::evaluate::GroundTruth;
use crate::evaluate::{evaluate, recall_at_k, Evaluation, RECALL_KS};
use crate::format::{SWEEP_JSON, SWEEP_PNG};
use crate::input::ground_truth::GroundTruthSource;
use crate::output::commit::Target;
use crate::output::json::write_json;
use crate::output::plot::{self, Figure, Series};
use crate::pipeline::SegmentationResult;
use crate::preprocess::patch_normalise;
use crate::search::Searched;
use crate::setting::Setting;
use crate::types::{GreyImage, Method};

/// The default windows R (those below n are used, then n itself).
pub const DEFAULT_R: [usize; 8] = [5, 10, 20, 40, 80, 160, 320, 640];
/// The default patch-normalisation sizes P (the paper's Fig. 6 sweeps P and R).
pub const DEFAULT_P: [usize; 4] = [2, 4, 8, 16];

/// One value of `--r-values`: a number of frames, or `n` (the reference length).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RValue {
    /// The reference length n: the whole reference as the window.
    N,
    /// A window of this many frames.
    Frames(usize),
}

impl FromStr for RValue {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim() {
            "n" | "N" => Ok(RValue::N),
            t => t.parse().map(RValue::Frames).map_err(|_| format!("{s:?}: expected a number of frames or `n`")),
        }
    }
}

/// A `semseq sweep` request: the run's inputs and options (`out` = the report directory).
#[derive(Debug, Clone)]
pub struct SweepConfig {
    /// The run's inputs, methods and parameters; its `out` is the report directory.
    pub run: RunConfig,
    /// `None`: [`DEFAULT_R`] below n, then n.
    pub r_values: Option<Vec<RValue>>,
    /// The patch sizes P (sorted and made distinct when the sweep starts).
    pub p_values: Vec<usize>,
}

/// One point of the grid.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SweepPoint {
    /// The method's name (`vanilla`, `semantic`).
    pub method: String,
    /// The patch size P.
    pub p: usize,
    /// The window (vanilla); `null` for semantic, which does not depend on R.
    pub r: Option<usize>,
    /// Precision, recall, F1 and max F1 at this point (without the PR curve).
    #[serde(flatten)]
    pub evaluation: Evaluation,
}

/// `sweep.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SweepReport {
    /// The semseq version that swept.
    pub semseq_version: String,
    /// The parameter preset the sweep started from (`paper`, `openseqslam`).
    pub preset: String,
    /// The ground-truth source, as given.
    pub ground_truth: String,
    /// How many frames a match may be off its true reference and count as correct.
    pub tolerance: usize,
    /// The acceptance threshold of the uniqueness ratio.
    pub threshold: f64,
    /// Reference frames kept.
    pub reference_frames: usize,
    /// Query frames kept.
    pub query_frames: usize,
    /// The methods swept.
    pub methods: Vec<String>,
    /// The windows R swept (vanilla).
    pub r_values: Vec<usize>,
    /// The patch sizes P swept.
    pub p_values: Vec<usize>,
    /// Number of segments (semantic).
    pub segments: Option<usize>,
    /// Where they came from: `hmm` or `file NAME` (`--segments`); empty without semantic.
    pub segmentation: String,
    /// Image-offset matching, in pixels, when on (`--offset-search`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub offset_search: Option<usize>,
    /// The source crop of each side (`x0,y0,x1,y1`), when one applied.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference_source_crop: Option<[usize; 4]>,
    /// As `reference_source_crop`, for the query.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub query_source_crop: Option<[usize; 4]>,
    /// Every point of the grid: per P, vanilla at each R, then semantic.
    pub points: Vec<SweepPoint>,
}

impl SweepReport {
    /// The point of `method` at (P, R); R is ignored for semantic.
    pub fn point(&self, method: Method, p: usize, r: usize) -> Option<&SweepPoint> {
        self.points
            .iter()
            .find(|x| x.method == method.name() && x.p == p && (method == Method::Semantic || x.r == Some(r)))
    }
}

/// What `semseq sweep` did.
#[derive(Debug, Clone)]
pub struct SweepOutcome {
    /// What `sweep.json` holds.
    pub report: SweepReport,
    /// The report directory written.
    pub dir: PathBuf,
    /// The files written, relative to `dir`.
    pub files: Vec<String>,
    /// Whether the plot carries text (a font was found).
    pub text: bool,
}

/// The windows R a sweep uses for a reference of `n` frames.
pub fn resolve_r(values: Option<&[RValue]>, n: usize) -> Result<Vec<usize>> {
    let mut rs: Vec<usize> = match values {
        None => DEFAULT_R.iter().copied().filter(|&r| r < n).chain([n]).collect(),
        Some(v) => v.iter().map(|r| if let RValue::Frames(r) = r { *r } else { n }).collect(),
    };
    rs.sort_unstable();
    rs.dedup();
    if let Some(bad) = rs.iter().find(|&&r| r < 2) {
        return Err(Error::InvalidSetting(crate::msg![
            Setting::SweepWindows,
            format!(": window {bad} must be at least 2")
        ]));
    }
    if rs.is_empty() {
        return Err(Error::InvalidSetting(crate::msg![Setting::SweepWindows, " is empty"]));
    }
    Ok(rs)
}

fn normalise(images: &[GreyImage], p: usize, cfg: &RunConfig) -> Vec<Vec<u8>> {
    images.par_iter().map(|img| patch_normalise(img, p, cfg.params.preprocess.norm_mode)).collect()
}

/// Run the sweep and write `sweep.json` and `sweep.png` into `cfg.run.out`.
pub fn execute(cfg: &SweepConfig) -> Result<SweepOutcome> {
    let run = &cfg.run;
    run.params.validate()?;
    if run.descriptors.is_some() {
        // The sweep varies SeqSLAM's patch side P, which descriptors do not have.
        return Err(Error::InvalidSetting(crate::msg![
            "semseq sweep computes SeqSLAM's pixel differences: ",
            Setting::Descriptor,
            " is for semseq run"
        ]));
    }
    let source = run.ground_truth.as_ref().ok_or_else(|| {
        Error::InvalidSetting(crate::msg![
            "semseq sweep needs ",
            Setting::GroundTruth,
            " (CSV, MCAP, query, identity, gps:RADIUS or pose:RADIUS)"
        ])
    })?;
    if run.position_topic.is_some() && !matches!(source, GroundTruthSource::Positions { .. }) {
        return Err(crate::command::request::position_topic_without_positions());
    }
    let ps = patch_sizes(cfg)?;
    // The report directory is checked (and its staging directory made) before the heavy work.
    let target = prepare_out(run)?;
    let (reference, query) = read_inputs(run)?;
    // Ground truth indexes the recorded frames (checked against their counts); the sweep sees the kept ones.
    let truth =
        crate::input::ground_truth::resolve(Some(source), None, run.position_topic.as_deref(), &query, &reference)?
            .expect("a ground-truth source always gives ground truth");
    let n = reference.log_times.len();
    let rs = resolve_r(cfg.r_values.as_deref(), n)?;
    let segmentation = reference_segmentation(run, &reference, &mut Default::default())?;
    let grid = Grid { run, reference: &reference.images, query: &query.images, truth: &truth };
    let points = grid.points(&ps, &rs, segmentation.as_ref());
    let report = SweepReport {
        semseq_version: env!("CARGO_PKG_VERSION").into(),
        preset: run.params.preset.name().into(),
        ground_truth: source.to_string(),
        tolerance: run.params.tolerance,
        threshold: run.params.search.threshold,
        reference_frames: n,
        query_frames: query.log_times.len(),
        methods: run.methods.iter().map(|m| m.name().to_string()).collect(),
        r_values: rs,
        p_values: ps,
        segments: segmentation.as_ref().map(|s| s.segments.len()),
        segmentation: segmentation.as_ref().map_or_else(String::new, |s| s.source.describe()),
        offset_search: Some(run.params.difference.offset).filter(|&k| k > 0),
        reference_source_crop: reference.source_crop,
        query_source_crop: query.source_crop,
        points,
    };
    let staging = target.staging();
    write_json(&staging.join(SWEEP_JSON), &report)?;
    let text = plot::write_png(&staging.join(SWEEP_PNG), &figure(&report))?;
    let files = vec![SWEEP_JSON.to_string(), SWEEP_PNG.to_string()];
    target.commit(&files)?;
    Ok(SweepOutcome { report, dir: run.out.clone(), files, text })
}

/// The patch sizes P of the sweep, sorted and distinct, each valid with the run's other
/// parameters.
fn patch_sizes(cfg: &SweepConfig) -> Result<Vec<usize>> {
    let mut ps = cfg.p_values.clone();
    ps.sort_unstable();
    ps.dedup();
    if ps.is_empty() {
        return Err(Error::InvalidSetting(crate::msg![Setting::SweepPatchSizes, " is empty"]));
    }
    for &p in &ps {
        let mut params = cfg.run.params.clone();
        params.preprocess.patch_size = p;
        params.validate().map_err(|e| match e {
            // The setting stays a setting, for the front end to word.
            Error::InvalidSetting(m) => Error::InvalidSetting(
                crate::msg![Setting::SweepPatchSizes, format!(" {p}: invalid parameter: ")].then(m),
            ),
            e => Error::InvalidSetting(crate::msg![Setting::SweepPatchSizes, format!(" {p}: {e}")]),
        })?;
    }
    Ok(ps)
}

/// What every point of the sweep shares: the run's parameters, the frames, the ground truth.
struct Grid<'a> {
    run: &'a RunConfig,
    reference: &'a [GreyImage],
    query: &'a [GreyImage],
    truth: &'a GroundTruth,
}

impl Grid<'_> {
    /// Every point: per P, vanilla at each R and semantic once (it does not depend on R).
    fn points(&self, ps: &[usize], rs: &[usize], segmentation: Option<&SegmentationResult>) -> Vec<SweepPoint> {
        let vanilla = self.run.methods.contains(&Method::Vanilla);
        let steps = ps.len() * (if vanilla { rs.len() } else { 0 } + segmentation.is_some() as usize);
        let progress = crate::progress::bar(steps as u64, "sweep");
        let mut points = Vec::new();
        for &p in ps {
            let run = self.run;
            let d = difference_matrix_offset(
                &normalise(self.reference, p, run),
                &normalise(self.query, p, run),
                run.params.preprocess.output_size().0,
                run.params.difference.offset,
                run.params.difference.scale,
            );
            if vanilla {
                for &r in rs {
                    progress.set_message(format!("sweep: vanilla P = {p}, R = {r}"));
                    let evaluation = self.evaluate(&d, Window::Fixed(r));
                    points.push(SweepPoint { method: "vanilla".into(), p, r: Some(r), evaluation });
                    progress.inc(1);
                }
            }
            if let Some(s) = segmentation {
                progress.set_message(format!("sweep: semantic P = {p}"));
                let evaluation = self.evaluate(&d, Window::Segments(&s.segments));
                points.push(SweepPoint { method: "semantic".into(), p, r: None, evaluation });
                progress.inc(1);
            }
        }
        progress.finish_and_clear();
        points
    }

    /// Enhance D over `window`, search, and evaluate the matches (without the PR curve) and,
    /// when candidates are kept, their Recall@K (as `semseq run` does).
    fn evaluate(&self, d: &crate::types::Matrix, window: Window) -> Evaluation {
        let params = &self.run.params;
        // As `semseq run` computes them ([`crate::pipeline::enhance_and_search_one`]).
        let (_, _, Searched { matches, candidates }) =
            crate::pipeline::enhance_and_search_one(d, window, params, &mut crate::timing::StageTimes::default());
        let mut e = evaluate(&matches, self.truth, params.tolerance, params.search.threshold).without_curve();
        let kept = params.search.candidates;
        if kept > 0 {
            e.recall_at_k = Some(recall_at_k(&candidates, self.truth, params.tolerance, &RECALL_KS, kept));
        }
        e
    }
}

/// `--out` of a sweep: a new directory, or with `--force` one semseq wrote (the rules of `semseq
/// run`'s OUT_DIR, [`crate::output::commit`]).
fn prepare_out(run: &RunConfig) -> Result<Target> {
    Target::prepare_dir(&run.out, crate::setting::Setting::OutDir, "sweep", run.force, run.inputs())
}

/// Fig. 6: max F1 against log2 R, a line per P and method (semantic dashed and flat).
pub fn figure(report: &SweepReport) -> Figure {
    let lx = |r: usize| (r as f64).log2();
    let (lo, hi) = (report.r_values.first().map_or(1.0, |&r| lx(r)), report.r_values.last().map_or(2.0, |&r| lx(r)));
    let (lo, hi) = if hi > lo { (lo - 0.2, hi + 0.2) } else { (lo - 1.0, hi + 1.0) };
    let mut series = Vec::new();
    for (k, &p) in report.p_values.iter().enumerate() {
        for method in &report.methods {
            let pts: Vec<_> = report.points.iter().filter(|x| &x.method == method && x.p == p).collect();
            let points = if method == "semantic" {
                pts.first()
                    .map_or(Vec::new(), |x| report.r_values.iter().map(|&r| (lx(r), x.evaluation.max_f1)).collect())
            } else {
                pts.iter().filter_map(|x| Some((lx(x.r?), x.evaluation.max_f1))).collect()
            };
            series.push(Series {
                label: format!("{method}, P = {p}"),
                points,
                colour: k,
                dashed: method == "semantic",
            });
        }
    }
    Figure {
        title: format!("max F1 against the window R ({} reference frames; semantic dashed)", report.reference_frames),
        x_label: "R (reference frames, log scale)".into(),
        y_label: "max F1".into(),
        x_range: lo..hi,
        y_range: 0.0..1.02,
        x_format: |x| format!("{:.0}", 2f64.powf(*x)),
        series,
    }
}

impl fmt::Display for SweepOutcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.report;
        writeln!(
            f,
            "max F1 ({} reference, {} query frames; ground truth {}, tolerance +-{}; recall over queries with ground truth)",
            r.reference_frames,
            r.query_frames,
            crate::display::display_name(&r.ground_truth),
            r.tolerance
        )?;
        let table = |f: &mut fmt::Formatter<'_>, value: &dyn Fn(&Evaluation) -> Option<f64>| -> fmt::Result {
            write!(f, "{:<16}", "method")?;
            for &x in &r.r_values {
                let label = if x == r.reference_frames { format!("R={x}(n)") } else { format!("R={x}") };
                write!(f, " {label:>9}")?;
            }
            writeln!(f)?;
            for &p in &r.p_values {
                for method in &r.methods {
                    write!(f, "{:<16}", format!("{method} P={p}"))?;
                    for &x in &r.r_values {
                        let m = if method == "semantic" { Method::Semantic } else { Method::Vanilla };
                        match r.point(m, p, x).and_then(|pt| value(&pt.evaluation)) {
                            Some(v) => write!(f, " {v:>9.3}")?,
                            None => write!(f, " {:>9}", "-")?,
                        }
                    }
                    writeln!(f)?;
                }
            }
            Ok(())
        };
        table(f, &|e| Some(e.max_f1))?;
        let r_at_1 = |e: &Evaluation| e.recall_at_k.as_ref().and_then(|k| k.get(1));
        if r.points.iter().any(|pt| r_at_1(&pt.evaluation).is_some()) {
            writeln!(
                f,
                "R@1 (the best sequence candidate correct, whatever its score; over queries with ground truth)"
            )?;
            table(f, &r_at_1)?;
        }
        if let Some(s) = r.segments {
            writeln!(f, "semantic: {s} segments ({}; computed once; its value does not depend on R)", r.segmentation)?;
        }
        if !self.text {
            writeln!(f, "(no TrueType font found: the plot has no text; set SEMSEQ_FONT)")?;
        }
        write!(f, "wrote {}: {}", crate::display::display_path(&self.dir), self.files.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn r_values() {
        assert_eq!(resolve_r(None, 280).unwrap(), vec![5, 10, 20, 40, 80, 160, 280]);
        assert_eq!(resolve_r(None, 3576).unwrap(), vec![5, 10, 20, 40, 80, 160, 320, 640, 3576]);
        let v: Vec<RValue> = ["n", "10", "10", "4"].iter().map(|s| s.parse().unwrap()).collect();
        assert_eq!(resolve_r(Some(&v), 50).unwrap(), vec![4, 10, 50]);
        assert!(resolve_r(Some(&[RValue::Frames(1)]), 50).is_err());
        assert!("x".parse::<RValue>().is_err());
    }
}
