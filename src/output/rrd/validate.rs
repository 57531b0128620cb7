//! The input checks of [`super::write_rrd`]: every slice agrees with the difference matrix, so
//! that the writers can index without checking (a failure is a bug upstream).

use super::{RrdError, RrdInput};
use crate::pipeline::{SegmentationResult, TraversalView};
use crate::types::Matrix;

/// Check that the matrices, traversals, matches, segments and attributes of `input` agree.
pub(super) fn validate(input: &RrdInput) -> Result<(), RrdError> {
    let run = input.run;
    let (n_ref, n_query) = (run.difference.n_ref, run.difference.n_query);
    check_matrix("difference matrix", &run.difference)?;
    check_traversal("reference", &input.reference, n_ref)?;
    check_traversal("query", &input.query, n_query)?;
    for m in &run.methods {
        let name = m.method.name();
        check_matrix(&format!("{name} enhanced matrix"), &m.enhanced)?;
        if let Some(bad) = m.matches.iter().find(|x| x.query_index >= n_query) {
            return Err(RrdError::Input(format!("{name}: match for query {} of {n_query}", bad.query_index)));
        }
    }
    if let Some(seg) = &run.segmentation {
        check_segments(seg, n_ref)?;
    }
    if let Some(a) = input.attributes {
        if a.dims == 0 || a.values.len() != a.dims * n_ref {
            return Err(RrdError::Input(format!(
                "{} attribute values of {} dimensions for {n_ref} reference frames",
                a.values.len(),
                a.dims
            )));
        }
    }
    Ok(())
}

fn check_matrix(what: &str, m: &Matrix) -> Result<(), RrdError> {
    if m.data.len() != m.n_ref * m.n_query {
        return Err(RrdError::Input(format!("{what}: {} values for {} x {}", m.data.len(), m.n_ref, m.n_query)));
    }
    Ok(())
}

/// `n` log times and no images or `n` whole images.
fn check_traversal(what: &str, t: &TraversalView, n: usize) -> Result<(), RrdError> {
    if t.log_times.len() != n {
        return Err(RrdError::Input(format!(
            "{what}: {} log times for {n} frames of the difference matrix",
            t.log_times.len()
        )));
    }
    if !t.images.is_empty() && t.images.len() != n {
        return Err(RrdError::Input(format!("{what}: {} images for {n} frames", t.images.len())));
    }
    for (i, img) in t.images.iter().enumerate() {
        if img.pixels.len() != img.width * img.height {
            return Err(RrdError::Input(format!(
                "{what} image {i}: {} pixels for {} x {}",
                img.pixels.len(),
                img.width,
                img.height
            )));
        }
    }
    Ok(())
}

/// The segments lie within the `n_ref` reference frames and tile them in order.
fn check_segments(seg: &SegmentationResult, n_ref: usize) -> Result<(), RrdError> {
    if let Some(bad) = seg.segments.iter().find(|s| s.start > s.end || s.end >= n_ref) {
        return Err(RrdError::Input(format!(
            "segment {} spans {}..={} of {n_ref} reference frames",
            bad.id, bad.start, bad.end
        )));
    }
    let covered: usize = seg.segments.iter().map(|s| s.len()).sum();
    if covered != n_ref || seg.segments.windows(2).any(|w| w[1].start != w[0].end + 1) {
        return Err(RrdError::Input(format!("the segments do not tile the {n_ref} reference frames")));
    }
    Ok(())
}
