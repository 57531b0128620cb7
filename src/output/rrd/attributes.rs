//! The attributes in the recording: where they came from (the first line of the segment
//! documents), which ones are plotted along the reference, and each segment's top attributes
//! (the table of paper Fig. 2).

use rerun::components::Radius;
use rerun::{EntityPath, EntityPathPart, LineStrips2D, Rgba32};

use super::render::{matrix_image, MatrixImage, Stretch};
use super::style::{attribute_name, top_k, StateName};
use super::{AttributeOrigin, RrdInput, MAP_ATTRIBUTES, PLOTTED_ATTRIBUTES, TOP_SEGMENT_ATTRIBUTES};
use crate::attributes::SourceKind;
use crate::pipeline::{AttributeMatrix, SegmentationResult, SegmentationSource};
use crate::types::Matrix;

/// The static image of the attributes along the reference.
pub(super) const MAP: &str = "reference/attribute_map";
/// The reference frame shown, as a line on [`MAP`] (on both frame timelines).
pub(super) const MAP_CURSOR: &str = "reference/attribute_map/cursor";

/// The attributes that vary most along the reference as an image: a band per attribute (most
/// varying on top), a column per reference frame (block-averaged down to the side limit), each
/// band scaled from its own minimum to its maximum, then the map stretched from its 1st to 99th
/// percentile as the matrices are (`Stretch::Global`; non-finite values black).
pub(super) struct AttributeMap {
    /// The pixels and their frame axis.
    pub(super) image: MatrixImage,
    /// The name of each band, top to bottom.
    pub(super) names: Vec<String>,
    /// Pixel rows per band.
    pub(super) band: usize,
}

impl AttributeMap {
    /// The map of `input`'s attributes (None without attributes or without one that varies).
    pub(super) fn new(input: &RrdInput, max_side: usize) -> Option<AttributeMap> {
        let a = input.attributes?;
        let frames = a.values.len() / a.dims.max(1);
        let rows = attribute_entities(&varying_attributes(a, MAP_ATTRIBUTES), input.attribute_labels);
        if rows.is_empty() || frames == 0 {
            return None;
        }
        // Bands tall enough that the map is about three times wider than tall.
        let width = frames.min(max_side.max(1));
        let band = (width / (3 * rows.len())).clamp(1, (max_side.max(1) / rows.len()).max(1));
        let mut data = Vec::with_capacity(rows.len() * band * frames);
        for &(i, _, _) in &rows {
            let column: Vec<f64> = (0..frames).map(|r| a.values[r * a.dims + i]).collect();
            let finite = column.iter().copied().filter(|v| v.is_finite());
            let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
            // A band whose values are all equal (in f64) is mid-grey.
            let scaled: Vec<f32> =
                column.iter().map(|&v| if hi > lo { ((v - lo) / (hi - lo)) as f32 } else { 0.5 }).collect();
            for _ in 0..band {
                data.extend_from_slice(&scaled);
            }
        }
        // A matrix with a "query" row per pixel row of a band and a column per frame.
        let m = Matrix { n_ref: frames, n_query: rows.len() * band, data };
        let image = matrix_image(&m, max_side, Stretch::Global);
        Some(AttributeMap { image, names: rows.into_iter().map(|(_, name, _)| name).collect(), band })
    }

    /// The vertical line at the centre of reference frame `r` (in the map's pixels).
    pub(super) fn cursor(&self, r: usize) -> LineStrips2D {
        let img = &self.image;
        let x = img.x(r) + 0.5 / img.step_ref as f32;
        LineStrips2D::new([[[x, 0.0], [x, img.height as f32]]])
            .with_colors([Rgba32::from_rgb(255, 60, 60)])
            .with_radii([Radius::new_ui_points(1.0)])
    }

    /// The pixel y of the middle of band `k`.
    pub(super) fn band_middle(&self, k: usize) -> f32 {
        ((k * self.band) as f32 + self.band as f32 / 2.0) / self.image.step_query as f32
    }
}

/// The first line of the segment documents: where the attributes came from and their D, e.g.
/// `attributes: model tiny.onnx (sha256 4ed2718b…, D = 6)`, `attributes: recorded
/// (/scene_attributes, D = 102)`, `attributes: image-statistics (stand-in, not a place
/// classifier, D = 14)`.
fn origin_line(origin: &AttributeOrigin, dims: usize) -> String {
    let sha = |s: &str| format!("sha256 {}…", s.get(..8).unwrap_or(s));
    let made_by = origin.model.map_or(String::new(), |(name, s)| format!(", made by model {name} ({})", sha(s)));
    match origin.source {
        SourceKind::Model(_) => match origin.model {
            Some((name, s)) => format!("attributes: model {name} ({}, D = {dims})", sha(s)),
            None => format!("attributes: {} (D = {dims})", origin.source.name()),
        },
        SourceKind::File(p) => {
            format!("attributes: file {} ({}, D = {dims}){made_by}", crate::display::file_name(p), origin.topic)
        }
        SourceKind::Recorded => format!("attributes: recorded ({}, D = {dims}){made_by}", origin.topic),
        SourceKind::ImageStatistics => {
            format!("attributes: image-statistics (stand-in, not a place classifier, D = {dims})")
        }
    }
}

/// The (at most) `k` attributes whose values vary most over the frames (population standard
/// deviation of the finite values, largest first, ties by index); constant ones are left out.
fn varying_attributes(a: AttributeMatrix, k: usize) -> Vec<usize> {
    let frames = a.values.len() / a.dims.max(1);
    let mut spread: Vec<(usize, f64)> = (0..a.dims)
        .map(|i| {
            let column = || (0..frames).map(|r| a.values[r * a.dims + i]).filter(|v| v.is_finite());
            let (n, sum) = column().fold((0usize, 0.0), |(n, s), v| (n + 1, s + v));
            let mean = sum / n.max(1) as f64;
            // Two passes: a constant column has exactly zero spread.
            let sq: f64 = column().map(|v| (v - mean) * (v - mean)).sum();
            (i, (sq / n.max(1) as f64).sqrt())
        })
        .filter(|&(_, sd)| sd > 1e-12)
        .collect();
    spread.sort_by(|x, y| y.1.total_cmp(&x.1).then(x.0.cmp(&y.0)));
    spread.into_iter().take(k).map(|(i, _)| i).collect()
}

/// The entity `reference/attributes/<name>` of each attribute in `indices` (a name met twice gets
/// its index appended, so that every attribute has its own entity).
fn attribute_entities(indices: &[usize], labels: Option<&[String]>) -> Vec<(usize, String, EntityPath)> {
    let mut seen = std::collections::BTreeSet::new();
    indices
        .iter()
        .map(|&i| {
            let mut name = attribute_name(labels, i);
            if !seen.insert(name.clone()) {
                name = format!("{name} ({i})");
                seen.insert(name.clone());
            }
            let path =
                EntityPath::new(vec!["reference".into(), "attributes".into(), EntityPathPart::new(name.as_str())]);
            (i, name, path)
        })
        .collect()
}

/// Top [`TOP_SEGMENT_ATTRIBUTES`] attributes of every segment (paper Fig. 2): the mean of each
/// attribute over the segment's frames, or the state's HMM mean without per-frame attributes.
pub(super) fn segment_attributes(
    seg: &SegmentationResult,
    attributes: Option<AttributeMatrix>,
) -> Vec<Vec<(usize, f64)>> {
    seg.segments
        .iter()
        .map(|s| match attributes {
            Some(a) => {
                let mut mean = vec![0.0; a.dims];
                for r in s.start..=s.end {
                    for (m, &v) in mean.iter_mut().zip(&a.values[r * a.dims..(r + 1) * a.dims]) {
                        *m += v;
                    }
                }
                mean.iter_mut().for_each(|m| *m /= s.len() as f64);
                top_k(&mean, TOP_SEGMENT_ATTRIBUTES)
            }
            None => {
                let d = seg.n_attributes;
                top_k(seg.means.get(s.label * d..(s.label + 1) * d).unwrap_or(&[]), TOP_SEGMENT_ATTRIBUTES)
            }
        })
        .collect()
}

/// The attributes drawn along the reference timeline ([`PLOTTED_ATTRIBUTES`] that vary most).
pub(super) fn plotted_attributes(input: &RrdInput) -> Vec<(usize, String, EntityPath)> {
    input.attributes.map_or_else(Vec::new, |a| {
        attribute_entities(&varying_attributes(a, PLOTTED_ATTRIBUTES), input.attribute_labels)
    })
}

/// [`origin_line`] as a markdown paragraph (empty without an origin).
pub(super) fn origin_paragraph(input: &RrdInput) -> String {
    let dims = input.attributes.map(|a| a.dims).or(input.run.segmentation.as_ref().map(|s| s.n_attributes));
    match (input.attribute_origin, dims) {
        (Some(o), Some(d)) => format!("{}\n\n", origin_line(&o, d)),
        _ => String::new(),
    }
}

/// Markdown table of every segment and its top attributes (paper Fig. 2).
pub(super) fn segments_table(
    seg: &SegmentationResult,
    names: &[StateName],
    attributes: Option<AttributeMatrix>,
    labels: Option<&[String]>,
) -> String {
    let source = match (&seg.source, attributes.is_some()) {
        (_, true) => format!("Top {TOP_SEGMENT_ATTRIBUTES} attributes: mean over the segment's frames."),
        (SegmentationSource::Hmm, false) => format!("Top {TOP_SEGMENT_ATTRIBUTES} attributes: HMM state means."),
        // A segmentation read from a file has neither: say so instead of an empty column.
        (SegmentationSource::File(name), false) => {
            format!("Segments from {name}: no attribute values in this run, so no top attributes.")
        }
    };
    let mut md = format!(
        "{} segments, {} HMM states. {source}\n\n\
         | segment | state | frames | top attributes |\n|---|---|---|---|\n",
        seg.segments.len(),
        seg.n_states,
    );
    for (s, top) in seg.segments.iter().zip(segment_attributes(seg, attributes)) {
        let top: Vec<String> = top.iter().map(|&(i, v)| format!("{} {:.2}", attribute_name(labels, i), v)).collect();
        let state = names.get(s.label).map_or(format!("S{}", s.label), |n| n.short.clone());
        md.push_str(&format!("| {} | {state} | {}..={} | {} |\n", s.id, s.start, s.end, top.join(", ")));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Segment;

    #[test]
    fn segment_attributes_average_the_segment_frames() {
        let seg = SegmentationResult {
            n_states: 2,
            labels: vec![0, 0, 1],
            posterior: vec![1.0; 3],
            segments: vec![
                Segment { id: 0, label: 0, start: 0, end: 1 },
                Segment { id: 1, label: 1, start: 2, end: 2 },
            ],
            log_likelihood: 0.0,
            means: vec![0.0, 1.0, 1.0, 0.0],
            n_attributes: 2,
            model_selection: Vec::new(),
            merged_frames: 0,
            source: Default::default(),
        };
        let values = [0.2, 0.6, 0.4, 0.2, 0.9, 0.1];
        let tops = segment_attributes(&seg, Some(AttributeMatrix { values: &values, dims: 2 }));
        assert_eq!(tops[0].len(), 2);
        assert_eq!(tops[0][0].0, 1);
        assert!((tops[0][0].1 - 0.4).abs() < 1e-12 && (tops[0][1].1 - 0.3).abs() < 1e-12);
        assert_eq!(tops[1][0], (0, 0.9));
        // Without per-frame attributes: the state means.
        assert_eq!(segment_attributes(&seg, None)[1][0], (0, 1.0));
        let table = |seg: &SegmentationResult, a| segments_table(seg, &[], a, None);
        assert!(table(&seg, None).contains("Top 5 attributes: HMM state means."));
        assert!(
            table(&seg, Some(AttributeMatrix { values: &values, dims: 2 })).contains("mean over the segment's frames")
        );
        // Segments from a file without attribute values: no state means to show, and the table says so.
        let given = SegmentationResult {
            means: Vec::new(),
            n_attributes: 0,
            source: SegmentationSource::File("segments.csv".into()),
            ..seg
        };
        let md = table(&given, None);
        assert!(md.contains("Segments from segments.csv: no attribute values in this run"), "{md}");
        assert!(!md.contains("HMM state means"), "{md}");
    }

    #[test]
    fn origin_line_names_the_source() {
        let sha = "4ed2718b2156f98865723f0cedae410007d908161fc631e7b8cd0747a44f6d71";
        let model = SourceKind::Model("models/tiny.onnx".into());
        let o = AttributeOrigin { source: &model, topic: "(model:tiny.onnx)", model: Some(("tiny.onnx", sha)) };
        assert_eq!(origin_line(&o, 6), "attributes: model tiny.onnx (sha256 4ed2718b…, D = 6)");
        let recorded = AttributeOrigin { source: &SourceKind::Recorded, topic: "/scene_attributes", model: None };
        assert_eq!(origin_line(&recorded, 102), "attributes: recorded (/scene_attributes, D = 102)");
        let stats = AttributeOrigin { source: &SourceKind::ImageStatistics, topic: "(image-statistics)", model: None };
        assert_eq!(origin_line(&stats, 14), "attributes: image-statistics (stand-in, not a place classifier, D = 14)");
        let file = SourceKind::File("/tmp/a.mcap".into());
        let o = AttributeOrigin { source: &file, topic: "/scene_attributes", model: Some(("tiny.onnx", sha)) };
        assert_eq!(
            origin_line(&o, 6),
            "attributes: file a.mcap (/scene_attributes, D = 6), made by model tiny.onnx (sha256 4ed2718b…)"
        );
    }

    #[test]
    fn plotted_attributes_vary_most_and_have_distinct_entities() {
        // 3 frames x 4 attributes: 2 varies most, then 0 and 3 (tie: by index), 1 is constant.
        let values = [0.0, 0.5, 0.0, 0.1, 0.1, 0.5, 0.9, 0.2, 0.2, 0.5, 0.3, 0.3];
        let a = AttributeMatrix { values: &values, dims: 4 };
        assert_eq!(varying_attributes(a, 8), vec![2, 0, 3]);
        assert_eq!(varying_attributes(a, 1), vec![2]);
        let labels: Vec<String> = ["sky", "road", "sky"].map(String::from).to_vec();
        let e = attribute_entities(&[2, 0, 3], Some(&labels));
        let names: Vec<&str> = e.iter().map(|(_, n, _)| n.as_str()).collect();
        assert_eq!(names, ["sky", "sky (0)", "attribute 3"]);
        assert_eq!(e[0].2, EntityPath::from("reference/attributes/sky"));
        assert_ne!(e[0].2, e[1].2);
    }
}
