//! The static (timeless) entities: the segment states' annotation context and state
//! configurations, the segment table, the matrix images with their boundaries and matches
//! (Fig. 5), and the decision states.

use rerun::components::Radius;
use rerun::{AnnotationContext, ClassDescription, LineStrips2D, Points2D, Rgba32, StateConfiguration, TextDocument};

use super::attributes::{origin_paragraph, segments_table, AttributeMap, MAP};
use super::render::{matrix_image, MatrixImage, Stretch};
use super::style::{label_color, StateName, ACCEPTED, NO_MATCH, NO_TRUTH, REJECTED};
use super::writer::{grey, Writer};
use super::{enhanced_path, method_path, RrdError, RrdInput};
use crate::pipeline::{MethodResult, SegmentationResult};
use crate::types::Matrix;

impl Writer<'_> {
    /// Everything static but the evaluation: the states (with a segmentation), the matrices and
    /// the decision states.
    pub(super) fn statics(
        &self,
        input: &RrdInput,
        names: Option<&[StateName]>,
        map: Option<&AttributeMap>,
    ) -> Result<(), RrdError> {
        let run = input.run;
        let segmentation = run.segmentation.as_ref();
        if let (Some(seg), Some(names)) = (segmentation, names) {
            self.states(input, seg, names)?;
        }
        if let Some(map) = map {
            self.attribute_map(map, segmentation)?;
        }
        self.matrix("matrix/difference", &run.difference, segmentation, None)?;
        for m in &run.methods {
            self.matrix(&enhanced_path(m), &m.enhanced, segmentation, Some(m))?;
        }
        let decisions = StateConfiguration::new().with_values([ACCEPTED, REJECTED, NO_MATCH]).with_colors([
            Rgba32::from_rgb(0, 170, 0),
            Rgba32::from_rgb(210, 40, 40),
            Rgba32::from_rgb(110, 110, 110),
        ]);
        for m in &run.methods {
            self.log_static(&method_path(m, "decision"), &decisions)?;
        }
        Ok(())
    }

    /// The HMM states as classes on `/` and as state configurations, and the segment table.
    fn states(&self, input: &RrdInput, seg: &SegmentationResult, names: &[StateName]) -> Result<(), RrdError> {
        let classes: Vec<ClassDescription> = names
            .iter()
            .enumerate()
            .filter_map(|(s, n)| {
                let id = u16::try_from(s).ok()?;
                Some(ClassDescription::from((id, n.short.as_str(), label_color(s))))
            })
            .collect();
        // On the root, so that every view (matrices, PR plot, ...) shares the segment colours.
        self.log_static("/", &AnnotationContext::new(classes))?;
        // On the query timeline, `reference/segment` is the matched frame's segment, or none.
        // and on `query/true_segment`, `none` where the query has no true reference.
        let grey = Rgba32::from_rgb(110, 110, 110);
        let configuration = StateConfiguration::new()
            .with_values((0..seg.n_states).map(|s| s.to_string()).chain([NO_MATCH.into(), NO_TRUTH.into()]))
            .with_labels(names.iter().map(|n| n.short.clone()).chain([NO_MATCH.into(), "no true reference".into()]))
            .with_colors((0..seg.n_states).map(label_color).chain([grey, grey]));
        self.log_static("reference/segment", &configuration)?;
        if input.ground_truth.is_some() {
            self.log_static("query/true_segment", &configuration)?;
        }
        for m in &input.run.methods {
            self.log_static(&method_path(m, "segment"), &configuration)?;
        }
        let table = segments_table(seg, names, input.attributes, input.attribute_labels);
        self.log_static("reference/segments", &TextDocument::from_markdown(origin_paragraph(input) + &table))
    }

    /// [`MAP`]: the attribute bands, their names on the left, and the segment boundaries.
    fn attribute_map(&self, map: &AttributeMap, seg: Option<&SegmentationResult>) -> Result<(), RrdError> {
        let img = &map.image;
        self.log_static(MAP, &grey(&img.pixels, img.width, img.height))?;
        self.log_static(
            &format!("{MAP}/names"),
            // Left of the map: a label is centred on its point.
            &Points2D::new((0..map.names.len()).map(|k| [-0.12 * img.width as f32, map.band_middle(k)]))
                .with_labels(map.names.iter().map(String::as_str))
                .with_colors([Rgba32::from_rgb(50, 50, 50)])
                .with_radii([Radius::new_ui_points(1.0)]),
        )?;
        if let Some(seg) = seg.filter(|s| !s.segments.is_empty()) {
            self.boundaries(MAP, img, seg)?;
        }
        Ok(())
    }

    /// One matrix image plus its segment boundaries and (for a method) its matches.
    fn matrix(
        &self,
        entity: &str,
        m: &Matrix,
        seg: Option<&SegmentationResult>,
        method: Option<&MethodResult>,
    ) -> Result<(), RrdError> {
        if m.n_ref == 0 || m.n_query == 0 {
            return Ok(());
        }
        let stretch = if method.is_some() { Stretch::Global } else { Stretch::RowRank };
        let img = matrix_image(m, self.max_side, stretch);
        self.log_static(entity, &grey(&img.pixels, img.width, img.height))?;
        if let Some(seg) = seg.filter(|s| !s.segments.is_empty()) {
            self.boundaries(entity, &img, seg)?;
        }
        if let Some(method) = method {
            self.matches(entity, &img, m.n_ref, method)?;
        }
        Ok(())
    }

    /// `<entity>/boundaries`: a vertical line per segment start, in its label's colour (Fig. 5).
    fn boundaries(&self, entity: &str, img: &MatrixImage, seg: &SegmentationResult) -> Result<(), RrdError> {
        let height = img.height as f32;
        let strips = seg.segments.iter().map(|s| [[img.x(s.start), 0.0], [img.x(s.start), height]]);
        self.log_static(
            &format!("{entity}/boundaries"),
            &LineStrips2D::new(strips)
                .with_colors(seg.segments.iter().map(|s| label_color(s.label)))
                .with_class_ids(seg.segments.iter().map(|s| u16::try_from(s.label).unwrap_or(u16::MAX)))
                // The class labels of neighbouring boundaries overlap in the viewer (checked in
                // the web viewer): the colours, named in the segment view, are enough.
                .with_show_labels(false)
                .with_radii([Radius::new_ui_points(0.75)]),
        )
    }

    /// `<entity>/matches`: a point per match inside the matrix (green accepted, red rejected).
    fn matches(&self, entity: &str, img: &MatrixImage, n_ref: usize, method: &MethodResult) -> Result<(), RrdError> {
        let valid: Vec<_> =
            method.matches.iter().filter_map(|x| Some((x, x.reference_index.filter(|&r| r < n_ref)?))).collect();
        if valid.is_empty() {
            return Ok(());
        }
        let positions = valid.iter().map(|&(x, r)| [img.x(r) + 0.5 / img.step_ref as f32, img.y(x.query_index)]);
        let colors =
            valid.iter().map(
                |(x, _)| {
                    if x.accepted {
                        Rgba32::from_rgb(0, 200, 0)
                    } else {
                        Rgba32::from_rgb(220, 40, 40)
                    }
                },
            );
        self.log_static(
            &format!("{entity}/matches"),
            &Points2D::new(positions).with_colors(colors).with_radii([Radius::new_ui_points(1.5)]),
        )
    }
}
