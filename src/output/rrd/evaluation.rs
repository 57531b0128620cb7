//! The evaluation entities (static; only with ground truth): each method's precision-recall
//! curve in a 100 x 100 box (x = recall, y = 1 - precision), the box and its corner labels, a
//! legend, and the summary table (max F1, AUC, ... per method).

use rerun::components::Radius;
use rerun::{LineStrips2D, Points2D, Rgba32, TextDocument};

use super::style::method_color;
use super::writer::Writer;
use super::{RrdError, RrdInput};
use crate::evaluate::Evaluation;
use crate::types::Method;

impl Writer<'_> {
    /// PR curves and the summary (static; only with ground truth).
    pub(super) fn evaluation(&self, input: &RrdInput) -> Result<(), RrdError> {
        if input.evaluations.is_empty() {
            return Ok(());
        }
        self.pr_axes()?;
        for (i, (method, e)) in input.evaluations.iter().enumerate() {
            let index = input.run.methods.iter().position(|m| m.method == *method).unwrap_or(i);
            self.pr_curve(*method, e, i, method_color(index))?;
        }
        self.log_static("eval/summary", &TextDocument::from_markdown(summary(input.evaluations)))
    }

    /// `eval/pr/axes`: the box, and its corners labelled.
    fn pr_axes(&self) -> Result<(), RrdError> {
        let grey = Rgba32::from_rgb(150, 150, 150);
        self.log_static(
            "eval/pr/axes",
            &LineStrips2D::new([[[0.0f32, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0], [0.0, 0.0]]])
                .with_colors([grey])
                .with_radii([Radius::new_ui_points(0.5)]),
        )?;
        self.log_static(
            "eval/pr/axes/labels",
            &Points2D::new([[0.0f32, 0.0], [100.0, 0.0], [0.0, 100.0], [100.0, 100.0]])
                .with_labels([
                    "recall 0, precision 1",
                    "recall 1, precision 1",
                    "recall 0, precision 0",
                    "recall 1, precision 0",
                ])
                .with_colors([grey])
                .with_radii([Radius::new_ui_points(2.0)]),
        )
    }

    /// `eval/pr/<method>` and its legend entry, the `i`-th line of the legend.
    fn pr_curve(&self, method: Method, e: &Evaluation, i: usize, colour: Rgba32) -> Result<(), RrdError> {
        let points: Vec<[f32; 2]> =
            e.curve.iter().map(|p| [(p.recall * 100.0) as f32, ((1.0 - p.precision) * 100.0) as f32]).collect();
        if !points.is_empty() {
            self.log_static(
                &format!("eval/pr/{}", method.name()),
                &LineStrips2D::new([points]).with_colors([colour]).with_radii([Radius::new_ui_points(1.5)]),
            )?;
        }
        // A legend inside the box (labels on the curves overlap where they share a start).
        self.log_static(
            &format!("eval/pr/{}/legend", method.name()),
            &Points2D::new([[6.0f32, 80.0 + 7.0 * i as f32]])
                .with_colors([colour])
                .with_labels([format!("{} (max F1 {:.3}, AUC {:.3})", method.name(), e.max_f1, e.auc)])
                .with_radii([Radius::new_ui_points(4.0)]),
        )
    }
}

/// The markdown of `eval/summary`: a row per method, then the tolerance and the queries counted.
fn summary(evaluations: &[(Method, Evaluation)]) -> String {
    let mut md = String::from(
        "| method | max F1 | at threshold | AUC | recall at precision 1 | P / R / F1 at the run's threshold |\n\
         |---|---|---|---|---|---|\n",
    );
    for (method, e) in evaluations {
        md.push_str(&format!(
            "| {} | {:.3} | {} | {:.3} | {:.3} | {:.3} / {:.3} / {:.3} at {} |\n",
            method.name(),
            e.max_f1,
            e.max_f1_threshold.map_or("-".into(), |t| format!("{t:.4}")),
            e.auc,
            e.recall_at_full_precision,
            e.precision,
            e.recall,
            e.f1,
            e.threshold
        ));
    }
    if let Some((_, e)) = evaluations.first() {
        md.push_str(&format!(
            "\nA match is correct within {} reference frames; recall is over the {} queries with ground truth.\n",
            e.tolerance, e.queries_with_truth
        ));
    }
    md
}
