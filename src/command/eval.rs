//! `semseq eval`: precision-recall of a finished OUT_DIR, without rerunning the pipeline.
//!
//! Reads the `/semseq/<method>/match` and `/semseq/<method>/candidates` messages of
//! `OUT_DIR/query.semseq.mcap` and the `semseq.run` metadata record (threshold, tolerance, frame
//! counts), evaluates every method against the ground truth, and writes `eval.json`, `pr.png`
//! (precision against recall over all queries with ground truth), `pr_lab.png` (against the
//! lab's recall TP / (TP + FN)) and, beside them, `recall_at_k.png` (Recall@K against K). A run
//! without the candidates channel (made with `search.candidates` 0, or by a semseq before it) is
//! evaluated without Recall@K, with a note.

use std::fmt;
use std::path::PathBuf;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::evaluate::{evaluate, recall_at_k, Evaluation, RecallAtK, RECALL_KS};
use crate::format::{run_keys, EVAL_JSON, PR_LAB_PNG, PR_PNG, QUERY_SIDECAR, RECALL_AT_K_PNG, REFERENCE_SIDECAR};
use crate::input::ground_truth::{self, FrameStamps, GroundTruthSource};
use crate::input::outdir::read_run;
use crate::input::{InputSpec, TimeWindow};
use crate::output::json::write_json;
use crate::output::plot::{self, Figure, Series};
use crate::setting::Setting;

/// A `semseq eval` request.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// The OUT_DIR of a finished `semseq run`.
    pub out_dir: PathBuf,
    /// The ground truth the run's matches are evaluated against.
    pub ground_truth: GroundTruthSource,
    /// The query recording (its files, as the run was given them), for
    /// [`GroundTruthSource::QueryChannel`] and [`GroundTruthSource::Positions`] (empty: the query
    /// sidecar, which holds the query's channels when the run used `--embed`). The run's time
    /// window (`query_range` in its metadata) applies to it.
    pub query: Vec<PathBuf>,
    /// The reference recording (its files), for [`GroundTruthSource::Positions`] (empty: the
    /// reference sidecar, which holds the reference's channels when the run used `--embed`); the
    /// run's `reference_range` applies.
    pub reference: Vec<PathBuf>,
    /// The position channel of [`GroundTruthSource::Positions`] in both recordings (default:
    /// the run's `position_topic`, else the only one of its kind).
    pub position_topic: Option<String>,
    /// How many frames a match may be off its true reference and count as correct (default:
    /// the run's tolerance).
    pub tolerance: Option<usize>,
    /// Where to write the report (default: `out_dir`).
    pub report: Option<PathBuf>,
}

/// The evaluation of one method, as `eval.json` holds it.
#[derive(Debug, Clone, Serialize)]
pub struct MethodEvaluation {
    /// The method's name (`vanilla`, `semantic`).
    pub method: String,
    /// Precision, recall and F1 at the threshold, and the PR curve.
    #[serde(flatten)]
    pub evaluation: Evaluation,
}

/// `eval.json`.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// The semseq version that evaluated.
    pub semseq_version: String,
    /// `identity`, `query` or the ground-truth file's name.
    pub ground_truth: String,
    /// The tolerance used, in frames.
    pub tolerance: usize,
    /// The run's acceptance threshold (the `precision` / `recall` / `f1` fields are at it).
    pub threshold: f64,
    /// Query frames of the run.
    pub query_frames: usize,
    /// Reference frames of the run.
    pub reference_frames: usize,
    /// One evaluation per method, in the run's order.
    pub methods: Vec<MethodEvaluation>,
    /// What the report leaves out and why (e.g. Recall@K of a run without candidates).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

/// What `semseq eval` did.
#[derive(Debug, Clone)]
pub struct EvalOutcome {
    /// What `eval.json` holds.
    pub report: EvalReport,
    /// The directory the report was written to.
    pub dir: PathBuf,
    /// The files written, relative to `dir`.
    pub files: Vec<String>,
    /// Whether the plots carry text (a font was found).
    pub text: bool,
}

/// The two PR figures (recall over queries with ground truth; the lab's recall) of `methods`.
pub fn pr_figures(methods: &[MethodEvaluation]) -> [Figure; 2] {
    let named = || methods.iter().map(|m| (m.method.as_str(), &m.evaluation));
    [pr_figure(named(), false), pr_figure(named(), true)]
}

/// The PR figure of `methods` (name, evaluation): recall over the queries with ground truth, or
/// with `lab` the lab's recall (`pr.png`, `pr_lab.png`; the `.rrd` shows the first).
pub fn pr_figure<'a>(methods: impl Iterator<Item = (&'a str, &'a Evaluation)>, lab: bool) -> Figure {
    Figure {
        title: if lab {
            "Precision-recall (recall = TP / (TP + FN), FN = rejected but correct)".into()
        } else {
            "Precision-recall (recall over all queries with ground truth)".into()
        },
        x_label: if lab {
            "recall (lab: TP / (TP + FN))".into()
        } else {
            "recall (over queries with ground truth)".into()
        },
        y_label: "precision".into(),
        x_range: 0.0..1.0,
        y_range: 0.0..1.02,
        x_format: |x| format!("{x:.1}"),
        series: methods
            .enumerate()
            .map(|(k, (name, e))| {
                let pts = e.curve.iter().map(|p| (if lab { p.recall_lab } else { p.recall }, p.precision)).collect();
                let (f, auc) = if lab { (e.max_f1_lab, e.auc_lab) } else { (e.max_f1, e.auc) };
                Series { label: format!("{name} (max F1 {f:.3}, AUC {auc:.3})"), points: pts, colour: k, dashed: false }
            })
            .collect(),
    }
}

/// Why a method's `recall_at_k` is missing: its run wrote no candidates channel.
fn no_candidates_note(method: &str) -> String {
    crate::msg![
        format!(
            "{method}: no recall_at_k: the run has no {} channel (made with ",
            crate::format::candidates_topic(method)
        ),
        crate::setting::Setting::Candidates,
        " 0, or by an older semseq); rerun it to get Recall@K"
    ]
    .worded()
}

/// The largest K `recall_at_k.png` draws.
const PLOT_MAX_K: usize = 20;

/// Recall@K against K = 1..=20 (or as many as the run kept) of the methods with candidates
/// (`recall_at_k.png`, the figure beside the PR curve).
pub fn recall_at_k_figure(curves: &[(String, RecallAtK)]) -> Figure {
    Figure {
        title: "Recall@K (a correct place among the K best sequence candidates)".into(),
        x_label: "K (sequence candidates)".into(),
        y_label: "Recall@K (over queries with ground truth)".into(),
        x_range: 0.5..PLOT_MAX_K as f64 + 0.5,
        y_range: 0.0..1.02,
        x_format: |x| format!("{x:.0}"),
        series: curves
            .iter()
            .enumerate()
            .map(|(k, (method, rk))| Series {
                label: format!("{method} (R@1 {})", rk.get(1).map_or("-".to_string(), |v| format!("{v:.3}"))),
                points: rk.0.iter().map(|&(k, r)| (k as f64, r)).collect(),
                colour: k,
                dashed: false,
            })
            .collect(),
    }
}

/// Every method of `run`: its evaluation (with Recall@K where the run has candidates), its
/// Recall@K curve for the plot, and the notes of what is left out.
fn evaluate_methods(
    run: &crate::input::outdir::FinishedRun,
    truth: &crate::evaluate::GroundTruth,
    tolerance: usize,
) -> (Vec<MethodEvaluation>, Vec<(String, RecallAtK)>, Vec<String>) {
    let (mut methods, mut curves, mut notes) = (Vec::new(), Vec::new(), Vec::new());
    let every_k: Vec<usize> = (1..=PLOT_MAX_K).collect();
    for ((name, matches), candidates) in run.methods.iter().zip(&run.candidates) {
        let mut evaluation = evaluate(matches, truth, tolerance, run.threshold);
        match candidates {
            Some(c) => {
                evaluation.recall_at_k = Some(recall_at_k(c, truth, tolerance, &RECALL_KS, run.kept_candidates));
                curves.push((name.clone(), recall_at_k(c, truth, tolerance, &every_k, run.kept_candidates)));
                if run.kept_candidates < RECALL_KS[RECALL_KS.len() - 1] {
                    notes.push(format!(
                        "{name}: the run kept {} candidates per query: Recall@K only for K up to that",
                        run.kept_candidates
                    ));
                }
            }
            None => notes.push(no_candidates_note(name)),
        }
        methods.push(MethodEvaluation { method: name.clone(), evaluation });
    }
    (methods, curves, notes)
}

/// The position ground truth of a finished run: the kept frames' stamps read again from the
/// recordings' image channels as the run read them (its topics, `every` and skipped frames).
fn positions_truth(
    cfg: &EvalConfig,
    run: &crate::input::outdir::FinishedRun,
    kind: crate::input::positions::PositionKind,
    radius: ground_truth::Radius,
    query: &InputSpec,
    (q_skip, r_skip): (&[usize], &[usize]),
) -> Result<crate::evaluate::GroundTruth> {
    // The kept frames' stamps, read again from the recordings' image channels as the run read them.
    let reference = side_input(cfg, run, "reference", &cfg.reference, REFERENCE_SIDECAR)?;
    let every = run
        .metadata
        .get(run_keys::PARAMETERS)
        .and_then(|p| serde_json::from_str::<serde_json::Value>(p).ok())
        .and_then(|p| p.get("every").and_then(|e| e.as_u64()))
        .map_or(1, |e| e as usize);
    let topic = |side: &str| {
        run.metadata.get(&format!("{side}_image_topic")).cloned().ok_or_else(|| Error::NotARun {
            path: cfg.out_dir.clone(),
            reason: format!("the run metadata has no {side}_image_topic"),
        })
    };
    let (q_topic, r_topic) = (topic("query")?, topic("reference")?);
    // A sidecar holds the image channel only when the run used --embed.
    for (given, input, topic, setting) in
        [(&cfg.query, query, &q_topic, Setting::Query), (&cfg.reference, &reference, &r_topic, Setting::Reference)]
    {
        let path = input.first();
        if given.is_empty() && !crate::input::Recording::open(path)?.channels()?.values().any(|c| &c.topic == topic) {
            let why = format!(
                "{} needs the recordings' image channel {topic:?}, which this sidecar does not hold \
                 (the run did not embed its inputs): give the recording with ",
                cfg.ground_truth
            );
            let reason = crate::msg![why, setting].worded();
            return Err(Error::GroundTruth { path: path.to_path_buf(), reason });
        }
    }
    let frames = |topic, skipped, kept| FrameStamps::Channel { topic, every, skipped, kept };
    let position_topic = cfg.position_topic.as_deref().or(run.metadata.get("position_topic").map(String::as_str));
    ground_truth::positions_truth(
        kind,
        radius,
        position_topic,
        (query, frames(&q_topic, q_skip, run.query_frames)),
        (&reference, frames(&r_topic, r_skip, run.reference_frames)),
    )
}

/// One side's recording as the run read it: the files given (`given`) with the run's time
/// window (`<side>_range` in its metadata), or, none given, the run's own sidecar `sidecar`
/// (which holds the side's channels when the run used `--embed`, allowed only without a window).
fn side_input(
    cfg: &EvalConfig,
    run: &crate::input::outdir::FinishedRun,
    side: &str,
    given: &[PathBuf],
    sidecar: &str,
) -> Result<InputSpec> {
    if given.is_empty() {
        return Ok(InputSpec::file(cfg.out_dir.join(sidecar)));
    }
    let setting = if side == "query" { Setting::QueryRange } else { Setting::ReferenceRange };
    let window = run.metadata.get(&format!("{side}_range")).map(|t| TimeWindow::parse(t, setting)).transpose()?;
    Ok(InputSpec { paths: given.to_vec(), window })
}

/// Run `semseq eval`.
pub fn execute(cfg: &EvalConfig) -> Result<EvalOutcome> {
    if cfg.position_topic.is_some() && !matches!(cfg.ground_truth, GroundTruthSource::Positions { .. }) {
        return Err(crate::command::request::position_topic_without_positions());
    }
    let run = read_run(&cfg.out_dir)?;
    let query = side_input(cfg, &run, "query", &cfg.query, QUERY_SIDECAR)?;
    // Frames the run dropped (--skip-bad-frames): ground truth indexes the recorded frames.
    let skipped = |side: &str| -> Vec<usize> {
        run.metadata
            .get(&run_keys::skipped_frames(side))
            .and_then(|v| serde_json::from_str::<Vec<(usize, u64)>>(v).ok())
            .map(|l| l.into_iter().map(|(i, _)| i).collect())
            .unwrap_or_default()
    };
    let (mut q_skip, mut r_skip) = (skipped("query"), skipped("reference"));
    q_skip.sort_unstable();
    q_skip.dedup();
    r_skip.sort_unstable();
    r_skip.dedup();
    let recorded = |kept: usize, skipped: &[usize]| {
        kept.checked_add(skipped.len()).ok_or_else(|| Error::NotARun {
            path: cfg.out_dir.clone(),
            reason: "the run metadata's frame counts overflow".into(),
        })
    };
    let (n_query, n_reference) = (recorded(run.query_frames, &q_skip)?, recorded(run.reference_frames, &r_skip)?);
    // The kept query frames (read_run checked their count against the matches); the reference
    // side by arithmetic on the skipped list, so that nothing is sized by the metadata's counts.
    let query_kept: Vec<usize> = (0..n_query).filter(|i| q_skip.binary_search(i).is_err()).collect();
    let reference_kept = |r: usize| r_skip.binary_search(&r).is_err().then(|| r - r_skip.partition_point(|&s| s < r));
    let truth = match cfg.ground_truth {
        GroundTruthSource::Positions { kind, radius } => {
            positions_truth(cfg, &run, kind, radius, &query, (&q_skip, &r_skip))?
        }
        _ => {
            ground_truth::load(&cfg.ground_truth, &query, n_query, n_reference)?.remap_with(&query_kept, reference_kept)
        }
    };
    let tolerance = cfg.tolerance.unwrap_or(run.tolerance);
    let (methods, curves, notes) = evaluate_methods(&run, &truth, tolerance);
    let report = EvalReport {
        semseq_version: env!("CARGO_PKG_VERSION").into(),
        ground_truth: cfg.ground_truth.to_string(),
        tolerance,
        threshold: run.threshold,
        query_frames: run.query_frames,
        reference_frames: run.reference_frames,
        methods,
        notes,
    };
    let dir = cfg.report.clone().unwrap_or_else(|| cfg.out_dir.clone());
    let created = std::fs::symlink_metadata(&dir).is_err();
    std::fs::create_dir_all(&dir).map_err(|source| Error::Write { path: dir.clone(), source })?;
    write_json(&dir.join(EVAL_JSON), &report)?;
    let [all, lab] = pr_figures(&report.methods);
    let text = plot::write_png(&dir.join(PR_PNG), &all)?;
    plot::write_png(&dir.join(PR_LAB_PNG), &lab)?;
    let mut files = vec![EVAL_JSON.to_string(), PR_PNG.to_string(), PR_LAB_PNG.to_string()];
    if !curves.is_empty() {
        plot::write_png(&dir.join(RECALL_AT_K_PNG), &recall_at_k_figure(&curves))?;
        files.push(RECALL_AT_K_PNG.to_string());
    }
    // The report files are semseq's: a later `run --force` may replace a directory holding them.
    crate::output::commit::mark_written(&dir, "eval", &files, created)?;
    Ok(EvalOutcome { report, dir, files, text })
}

impl fmt::Display for EvalOutcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.report;
        writeln!(
            f,
            "ground truth {} (tolerance +-{}), threshold {}",
            crate::display::display_name(&r.ground_truth),
            r.tolerance,
            r.threshold
        )?;
        writeln!(
            f,
            "{:<9} {:>7} {:>7} {:>9} {:>9}   {:>10} {:>7} {:>13}",
            "method", "max F1", "AUC", "R@100%P", "F1@thr", "lab max F1", "lab AUC", "lab R@100%P"
        )?;
        for m in &r.methods {
            let e = &m.evaluation;
            writeln!(
                f,
                "{:<9} {:>7.3} {:>7.3} {:>9.3} {:>9.3}   {:>10.3} {:>7.3} {:>13.3}",
                m.method,
                e.max_f1,
                e.auc,
                e.recall_at_full_precision,
                e.f1,
                e.max_f1_lab,
                e.auc_lab,
                e.recall_lab_at_full_precision
            )?;
        }
        writeln!(
            f,
            "recall: over the {} queries with ground truth; lab: TP / (TP + FN), FN = rejected but correct",
            r.methods.first().map_or(0, |m| m.evaluation.queries_with_truth)
        )?;
        let with_k: Vec<_> =
            r.methods.iter().filter_map(|m| m.evaluation.recall_at_k.as_ref().map(|k| (&m.method, k))).collect();
        if !with_k.is_empty() {
            write!(f, "{:<9}", "method")?;
            for k in RECALL_KS {
                write!(f, " {:>7}", format!("R@{k}"))?;
            }
            writeln!(f)?;
            for (method, rk) in &with_k {
                write!(f, "{method:<9}")?;
                for k in RECALL_KS {
                    write!(f, " {:>7}", rk.get(k).map_or("-".into(), |v| format!("{v:.3}")))?;
                }
                writeln!(f)?;
            }
            writeln!(
                f,
                "R@K: a correct place among the K best sequence candidates, whatever the threshold, over the queries with ground truth"
            )?;
        }
        for note in &r.notes {
            writeln!(f, "note: {note}")?;
        }
        if !self.text {
            writeln!(f, "(no TrueType font found: the plots have no text; set SEMSEQ_FONT)")?;
        }
        write!(f, "wrote {}: {}", crate::display::display_path(&self.dir), self.files.join(", "))
    }
}
