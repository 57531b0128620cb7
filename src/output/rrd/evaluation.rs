//! The evaluation entities (static; only with ground truth): `eval/pr`, the precision-recall
//! figure `semseq eval` draws (`pr.png`: precision on y, recall on x, ticks, grid, a legend with
//! max F1 and AUC) as a PNG image, and `eval/summary`, the table (max F1, AUC, ... per method).

use image::ImageEncoder;
use rerun::components::MediaType;
use rerun::{EncodedImage, TextDocument};

use super::style::METHOD_PLOT_COLOURS;
use super::writer::Writer;
use super::{RrdError, RrdInput};
use crate::evaluate::Evaluation;
use crate::output::plot;
use crate::types::Method;

impl Writer<'_> {
    /// The PR figure and the summary (static; only with ground truth).
    pub(super) fn evaluation(&self, input: &RrdInput) -> Result<(), RrdError> {
        if input.evaluations.is_empty() {
            return Ok(());
        }
        if let Some(fig) = input.pr_figure {
            let png = png_of(fig).map_err(|reason| RrdError::Input(format!("the PR figure: {reason}")))?;
            self.log_static("eval/pr", &EncodedImage::new(png).with_media_type(MediaType::png()))?;
        }
        self.log_static("eval/summary", &TextDocument::from_markdown(summary(input.evaluations)))
    }
}

/// `fig` drawn as `semseq eval` draws it (with text where a font is found), in the recording's
/// method colours, and encoded as PNG.
fn png_of(fig: &plot::Figure) -> Result<Vec<u8>, String> {
    let mut fig = fig.clone();
    for (k, s) in fig.series.iter_mut().enumerate() {
        s.colour = METHOD_PLOT_COLOURS[k % METHOD_PLOT_COLOURS.len()];
    }
    let rgb = plot::render(&fig, true)?;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&rgb, plot::WIDTH, plot::HEIGHT, image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(png)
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
