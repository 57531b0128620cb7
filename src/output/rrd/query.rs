//! The query timeline ([`super::QUERY_FRAME`] plus [`super::MESSAGE_LOG_TIME`]): per query frame
//! its image, the true reference image (Fig. 7), each method's matched reference image, decision
//! and matched segment, and the current row and normalisation window on the matrices (Eq. 11,
//! Fig. 5); then each method's score, acceptance, matched index and error as scalar columns.

use rerun::components::Radius;
use rerun::{LineStrips2D, Rgba32, StateChange};

use super::render::{matrix_image, MatrixImage, Stretch};
use super::style::{decision, label_color};
use super::writer::{image_size, nanos, seq, Writer};
use super::{enhanced_path, method_path, RrdError, RrdInput, MESSAGE_LOG_TIME, QUERY_FRAME};
use crate::enhance::window_bounds;
use crate::pipeline::{method_window, MethodResult};
use crate::types::{Match, Method};

/// What every query frame needs, computed once.
struct Frames<'a> {
    input: RrdInput<'a>,
    /// Per method, the match of each query frame (validated: query_index < n_query).
    by_query: Vec<Vec<Option<&'a Match>>>,
    /// Per method, the normalisation window of every reference row (as `enhance` computed it).
    bounds: Vec<Vec<(usize, usize)>>,
    /// The difference matrix image, whose coordinates the row and window lines use.
    d_img: MatrixImage,
    /// The segment label of every reference frame, with a segmentation.
    labels: Option<&'a [usize]>,
    n_ref: usize,
    /// The size of the reference images in the recording.
    image_size: (usize, usize),
}

/// Colour of the current query row on the matrices.
fn row_colour() -> Rgba32 {
    Rgba32::from_unmultiplied_rgba(255, 255, 255, 110)
}

/// Colour of a fixed (vanilla) normalisation window.
fn window_colour() -> Rgba32 {
    Rgba32::from_rgb(255, 215, 0)
}

/// The correct reference frames of query `q` (none without ground truth).
pub(super) fn truth<'a>(input: &RrdInput<'a>, q: usize) -> &'a [usize] {
    input.ground_truth.and_then(|g| g.correct.get(q)).map_or(&[][..], |c| &c[..])
}

impl Writer<'_> {
    /// The query timeline: every frame, then the scalar columns.
    pub(super) fn query(&self, input: &RrdInput) -> Result<(), RrdError> {
        let cx = self.frames(input);
        // Per method, whether its "no match" label is shown (None: nothing logged yet).
        let mut labelled = vec![None; input.run.methods.len()];
        for (q, &time) in input.query.log_times.iter().enumerate() {
            self.rec.set_time_sequence(QUERY_FRAME, seq(q));
            self.rec.set_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, nanos(time));
            self.query_frame(&cx, q, &mut labelled)?;
        }
        self.query_columns(input)
    }

    fn frames<'a>(&self, input: &RrdInput<'a>) -> Frames<'a> {
        let run = input.run;
        let (n_query, n_ref) = (input.query.log_times.len(), run.difference.n_ref);
        let seg = run.segmentation.as_ref();
        let by_query = run
            .methods
            .iter()
            .map(|m| {
                let mut v = vec![None; n_query];
                for x in &m.matches {
                    v[x.query_index] = Some(x);
                }
                v
            })
            .collect();
        let bounds =
            run.methods.iter().map(|m| window_bounds(method_window(m.method, seg, input.window), n_ref)).collect();
        Frames {
            input: *input,
            by_query,
            bounds,
            d_img: matrix_image(&run.difference, self.max_side, Stretch::RowRank),
            labels: seg.map(|s| &s.labels[..]),
            n_ref,
            image_size: image_size(input.reference.images, self.max_side),
        }
    }

    /// Query frame `q` (the time is set): its images, the row on D, each method's match.
    fn query_frame(&self, cx: &Frames, q: usize, labelled: &mut [Option<bool>]) -> Result<(), RrdError> {
        let input = &cx.input;
        if let Some(img) = input.query.images.get(q) {
            self.image("query/image", img)?;
        }
        if let Some(img) = truth(input, q).first().and_then(|&r| input.reference.images.get(r)) {
            self.image("query/true_reference_image", img)?;
        }
        if cx.n_ref > 0 {
            let (y, width) = (cx.d_img.y(q), cx.d_img.width as f32);
            self.log(
                "matrix/difference/query",
                &LineStrips2D::new([[[0.0, y], [width, y]]])
                    .with_colors([row_colour()])
                    .with_radii([Radius::new_ui_points(0.5)]),
            )?;
        }
        for (k, m) in input.run.methods.iter().enumerate() {
            if let Some(x) = cx.by_query[k][q] {
                self.method_frame(cx, m, x, &mut labelled[k], &cx.bounds[k])?;
            }
        }
        Ok(())
    }

    /// One method's match `x` at its query frame: the matched image (without a valid match:
    /// cleared, and a "no match" label), the decision, the matched segment, and the row and window
    /// on its enhanced matrix. `labelled`: whether the label is shown (updated).
    fn method_frame(
        &self,
        cx: &Frames,
        m: &MethodResult,
        x: &Match,
        labelled: &mut Option<bool>,
        bounds: &[(usize, usize)],
    ) -> Result<(), RrdError> {
        let valid = valid(x, cx.n_ref);
        let entity = method_path(m, "reference_image");
        let images = cx.input.reference.images;
        if !images.is_empty() {
            let label = format!("no {} match", m.method.name());
            self.image_or_label(&entity, valid.and_then(|r| images.get(r)), &label, cx.image_size, labelled)?;
        }
        self.log(&method_path(m, "decision"), &StateChange::single(decision(x)))?;
        if let (Some(r), Some(labels)) = (valid, cx.labels) {
            self.log(&method_path(m, "segment"), &StateChange::single(labels[r].to_string()))?;
        }
        if cx.n_ref == 0 {
            return Ok(());
        }
        self.log(&format!("{}/window", enhanced_path(m)), &window_strips(cx, m, x.query_index, valid, bounds))
    }

    /// Each method's per-query scalars as columns, one chunk per entity.
    fn query_columns(&self, input: &RrdInput) -> Result<(), RrdError> {
        let q_times = input.query.log_times;
        for m in &input.run.methods {
            let score: Vec<(usize, f64)> = m.matches.iter().filter_map(|x| Some((x.query_index, x.score?))).collect();
            self.scalar_columns(method_path(m, "score"), QUERY_FRAME, Some(q_times), &score)?;
            let accepted: Vec<(usize, f64)> =
                m.matches.iter().map(|x| (x.query_index, if x.accepted { 1.0 } else { 0.0 })).collect();
            self.scalar_columns(method_path(m, "accepted"), QUERY_FRAME, Some(q_times), &accepted)?;
            let index: Vec<(usize, f64)> =
                m.matches.iter().filter_map(|x| Some((x.query_index, x.reference_index? as f64))).collect();
            self.scalar_columns(method_path(m, "reference_index"), QUERY_FRAME, Some(q_times), &index)?;
            if input.ground_truth.is_some() {
                let error: Vec<(usize, f64)> = m
                    .matches
                    .iter()
                    .filter_map(|x| {
                        Some((x.query_index, match_error(x.reference_index?, truth(input, x.query_index))? as f64))
                    })
                    .collect();
                self.scalar_columns(method_path(m, "error"), QUERY_FRAME, Some(q_times), &error)?;
            }
        }
        Ok(())
    }
}

/// The query row `q`, and the window the matched row `valid` was normalised over (Eq. 11): R
/// frames for vanilla (gold), its segment for semantic (in the segment's colour).
fn window_strips(
    cx: &Frames,
    m: &MethodResult,
    q: usize,
    valid: Option<usize>,
    bounds: &[(usize, usize)],
) -> LineStrips2D {
    let d_img = &cx.d_img;
    let y = d_img.y(q);
    let mut strips = vec![vec![[0.0, y], [d_img.width as f32, y]]];
    let mut colours = vec![row_colour()];
    let mut radii = vec![Radius::new_ui_points(0.5)];
    if let Some(r) = valid {
        let (a, b) = bounds[r];
        let (xa, xb) = (d_img.x(a), d_img.x(b + 1));
        let tick = 3.0 / d_img.step_query as f32 + 2.0;
        strips.push(vec![[xa, y - tick], [xa, y], [xb, y], [xb, y - tick]]);
        colours.push(match (m.method, cx.labels) {
            (Method::Semantic, Some(l)) => label_color(l[r]),
            _ => window_colour(),
        });
        radii.push(Radius::new_ui_points(2.0));
    }
    LineStrips2D::new(strips).with_colors(colours).with_radii(radii)
}

/// The reference frame of match `x` where it is one of the `n_ref` frames.
pub(super) fn valid(x: &Match, n_ref: usize) -> Option<usize> {
    x.reference_index.filter(|&r| r < n_ref)
}

/// Signed distance in frames from `r` to the nearest of `truth` (None without truth).
fn match_error(r: usize, truth: &[usize]) -> Option<i64> {
    truth.iter().map(|&t| seq(r) - seq(t)).min_by_key(|e| (e.unsigned_abs(), *e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn match_error_is_signed_distance_to_nearest_truth() {
        assert_eq!(match_error(10, &[]), None);
        assert_eq!(match_error(10, &[4, 13]), Some(-3));
        assert_eq!(match_error(10, &[7, 13]), Some(-3));
        assert_eq!(match_error(10, &[12, 30]), Some(-2));
        assert_eq!(match_error(10, &[8]), Some(2));
    }
}
