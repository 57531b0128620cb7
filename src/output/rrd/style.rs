//! How the recording names and colours things: the HMM states (by their top attributes), the
//! segment labels, the methods, the plotted attribute series and the match decisions.

use rerun::Rgba32;

use super::TOP_ATTRIBUTES;
use crate::pipeline::SegmentationResult;
use crate::types::Match;

/// Display names of one HMM state.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct StateName {
    /// e.g. `S2: road, sky, building` (or `S2` without attribute labels).
    pub(super) short: String,
    /// e.g. `state 2: road 0.41, sky 0.22, building 0.1`.
    pub(super) long: String,
}

/// The `k` largest finite values of `row` as (index, value), ties broken by index.
pub(super) fn top_k(row: &[f64], k: usize) -> Vec<(usize, f64)> {
    let mut order: Vec<(usize, f64)> = row.iter().copied().enumerate().filter(|(_, v)| v.is_finite()).collect();
    order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    order.truncate(k);
    order
}

/// The name of attribute `i`: its label, or `attribute i` without one.
pub(super) fn attribute_name(labels: Option<&[String]>, i: usize) -> String {
    labels.and_then(|l| l.get(i)).cloned().unwrap_or_else(|| format!("attribute {i}"))
}

/// Line colour of the `k`-th plotted attribute (not the segment colours: a line is no segment).
pub(super) fn series_color(k: usize) -> Rgba32 {
    const COLORS: [(u8, u8, u8); 8] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (188, 189, 34),
    ];
    let (r, g, b) = COLORS[k % COLORS.len()];
    Rgba32::from_rgb(r, g, b)
}

/// Names every state by its [`TOP_ATTRIBUTES`] largest finite mean attributes (ties broken by
/// attribute index). Without labels, the states are just numbered.
pub(super) fn state_names(seg: &SegmentationResult, labels: Option<&[String]>) -> Vec<StateName> {
    let d = seg.n_attributes;
    (0..seg.n_states)
        .map(|s| {
            if labels.is_none() {
                return StateName { short: format!("S{s}"), long: format!("state {s}") };
            }
            let row = seg.means.get(s * d..(s + 1) * d).unwrap_or(&[]);
            let order = top_k(row, TOP_ATTRIBUTES);
            let short: Vec<String> = order.iter().map(|&(i, _)| attribute_name(labels, i)).collect();
            let long: Vec<String> =
                order.iter().map(|&(i, v)| format!("{} {}", attribute_name(labels, i), round3(v))).collect();
            StateName {
                short: if short.is_empty() { format!("S{s}") } else { format!("S{s}: {}", short.join(", ")) },
                long: if long.is_empty() { format!("state {s}") } else { format!("state {s}: {}", long.join(", ")) },
            }
        })
        .collect()
}

/// `v` rounded to 3 decimals (state names).
fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// A distinct, deterministic colour per HMM label (hues spaced by the golden angle).
pub(super) fn label_color(label: usize) -> Rgba32 {
    let h = (label as f64 * 0.618_033_988_749_895).fract() * 6.0;
    let (s, v) = (0.7, 0.95);
    let c = v * s;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    let to8 = |f: f64| ((f + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    Rgba32::from_rgb(to8(r), to8(g), to8(b))
}

/// The colours of [`method_color`] in `crate::output::plot`'s palette, for the PR figure.
pub(super) const METHOD_PLOT_COLOURS: [usize; 4] = [0, 4, 2, 3];

/// The colour of the `index`-th method in plots and PR curves.
pub(super) fn method_color(index: usize) -> Rgba32 {
    const COLORS: [(u8, u8, u8); 4] = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189)];
    let (r, g, b) = COLORS[index % COLORS.len()];
    Rgba32::from_rgb(r, g, b)
}

/// Decision state of an accepted match.
pub(super) const ACCEPTED: &str = "accepted";
/// Decision state of a rejected match.
pub(super) const REJECTED: &str = "rejected";
/// Decision state of a query frame without a match.
pub(super) const NO_MATCH: &str = "no match";

/// State of `query/true_segment` where a query has no true reference.
pub(super) const NO_TRUTH: &str = "none";

/// The decision state of a match: [`ACCEPTED`], [`REJECTED`] or [`NO_MATCH`].
pub(super) fn decision(x: &Match) -> &'static str {
    match (x.reference_index, x.accepted) {
        (None, _) => NO_MATCH,
        (Some(_), true) => ACCEPTED,
        (Some(_), false) => REJECTED,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Segment;

    #[test]
    fn states_are_named_by_top_finite_attributes() {
        let seg = SegmentationResult {
            n_states: 2,
            labels: vec![0, 1],
            posterior: vec![1.0, 1.0],
            segments: vec![Segment { id: 0, label: 0, start: 0, end: 1 }],
            log_likelihood: 0.0,
            means: vec![0.1, 0.5, f64::NAN, 0.5, 0.9, 0.0, 0.2, 0.3],
            n_attributes: 4,
            model_selection: Vec::new(),
            merged_frames: 0,
            source: Default::default(),
        };
        let labels: Vec<String> = ["road", "sky", "tree"].map(String::from).to_vec();
        let names = state_names(&seg, Some(&labels));
        assert_eq!(names[0].short, "S0: sky, attribute 3, road");
        assert_eq!(names[0].long, "state 0: sky 0.5, attribute 3 0.5, road 0.1");
        assert_eq!(names[1].short, "S1: road, attribute 3, tree");
        assert_eq!(state_names(&seg, None)[1].short, "S1");
    }

    #[test]
    fn label_colours_differ() {
        let c: Vec<Rgba32> = (0..8).map(label_color).collect();
        for i in 0..c.len() {
            for j in i + 1..c.len() {
                assert_ne!(c[i], c[j]);
            }
        }
    }
}
