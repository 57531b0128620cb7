//! The segments tab on the query timeline. A view only shows data on the time panel's timeline,
//! which opens on [`QUERY_FRAME`]; so the reference entities of the segments tab are logged again
//! on [`QUERY_FRAME`] alone (no [`super::MESSAGE_LOG_TIME`], so that the reference's own rows on
//! that timeline stay in traversal order), for the reference frame the focus method (semantic,
//! else the first) matched at each query:
//!
//! * `reference/image`: the matched frame (cleared without a match);
//! * `reference/segment/top_attributes`: the query, its match, the match's segment and nearest
//!   transition, the frame's and the segment's top attributes, and the true reference's segment;
//! * `reference/segment`: the matched frame's segment label (`no match` without one);
//! * `reference/transition/{before,after}`: the frames either side of the transition nearest to
//!   the match;
//! * `reference/transitions`: a line where the match moves to another segment;
//! * `reference/attributes/<name>`: the matched frame's attributes;
//! * `reference/attribute_map/cursor`: the matched frame on the attribute map;
//! * `query/true_segment` (with ground truth): the true reference's segment label.
//!
//! On [`super::REFERENCE_FRAME`] the same entities walk the reference on its own.

use rerun::{Clear, StateChange, TextDocument, TextLog};

use super::attributes::{plotted_attributes, AttributeMap, MAP_CURSOR};
use super::query::{truth, valid};
use super::reference::Segments;
use super::style::{decision, label_color, NO_MATCH, NO_TRUTH};
use super::writer::{image_size, seq, Writer};
use super::{RrdError, RrdInput, QUERY_FRAME};
use crate::pipeline::MethodResult;
use crate::types::{Match, Method};

/// The method whose matches the segments tab follows: semantic (the paper's, whose windows are
/// the segments), else the first.
pub(super) fn focus<'a>(input: &RrdInput<'a>) -> Option<&'a MethodResult> {
    let methods = &input.run.methods;
    methods.iter().find(|m| m.method == Method::Semantic).or(methods.first())
}

/// The match of every query of `m` (None where it has none), and its valid reference frame.
fn by_query(m: &MethodResult, n_query: usize, n_ref: usize) -> Vec<Option<(&Match, Option<usize>)>> {
    let mut v = vec![None; n_query];
    for x in &m.matches {
        if let Some(slot) = v.get_mut(x.query_index) {
            *slot = Some((x, valid(x, n_ref)));
        }
    }
    v
}

/// What was last logged on the query timeline, to log the slowly changing entities only when
/// they change (`None`: not logged yet).
#[derive(Default)]
struct Last {
    /// Whether the "no match" label is shown ([`Writer::image_or_label`]).
    labelled: Option<bool>,
    segment: Option<Option<usize>>,
    transition: Option<Option<usize>>,
    truth: Option<Option<usize>>,
    /// The segment of the last valid match.
    valid_segment: Option<usize>,
}

impl Writer<'_> {
    /// The segments tab's entities on the query timeline (see the module documentation).
    pub(super) fn follow(&self, cx: &Segments, map: Option<&AttributeMap>) -> Result<(), RrdError> {
        let input = &cx.input;
        let Some(m) = focus(input) else { return Ok(()) };
        let (n_query, n_ref) = (input.query.log_times.len(), input.run.difference.n_ref);
        let matches = by_query(m, n_query, n_ref);
        let size = image_size(input.reference.images, self.max_side);
        let mut last = Last::default();
        for (q, x) in matches.iter().enumerate() {
            self.rec.set_time_sequence(QUERY_FRAME, seq(q));
            self.follow_frame(cx, m, q, *x, (map, size), &mut last)?;
        }
        let Some(a) = input.attributes else { return Ok(()) };
        for (i, _, path) in plotted_attributes(input) {
            let rows: Vec<(usize, f64)> = (0..n_query)
                .filter_map(|q| {
                    let v = a.values[matches[q]?.1? * a.dims + i];
                    v.is_finite().then_some((q, v))
                })
                .collect();
            self.scalar_columns(path, QUERY_FRAME, None, &rows)?;
        }
        Ok(())
    }

    /// Query `q` (the time is set) with its match `x` and the match's valid reference frame;
    /// `(map, size)`: the attribute map and the size of the reference images.
    fn follow_frame(
        &self,
        cx: &Segments,
        m: &MethodResult,
        q: usize,
        x: Option<(&Match, Option<usize>)>,
        (map, size): (Option<&AttributeMap>, (usize, usize)),
        last: &mut Last,
    ) -> Result<(), RrdError> {
        let input = &cx.input;
        let r = x.and_then(|(_, r)| r);
        let images = input.reference.images;
        if !images.is_empty() {
            self.image_or_label(
                "reference/image",
                r.and_then(|r| images.get(r)),
                "no match",
                size,
                &mut last.labelled,
            )?;
        }
        if !cx.segments.is_empty() || input.attributes.is_some() {
            self.log("reference/segment/top_attributes", &TextDocument::from_markdown(query_document(cx, m, q, x)))?;
        }
        if let Some(map) = map {
            match r {
                Some(r) => self.log(MAP_CURSOR, &map.cursor(r))?,
                None => self.log(MAP_CURSOR, &Clear::flat())?,
            }
        }
        if cx.segments.is_empty() {
            return Ok(());
        }
        let k = r.and_then(|r| cx.segment_of(r));
        if last.segment != Some(k) {
            let state = k.map_or(NO_MATCH.to_string(), |k| cx.segments[k].label.to_string());
            self.log("reference/segment", &StateChange::single(state))?;
            last.segment = Some(k);
        }
        if let (Some(k), Some(from)) = (k, last.valid_segment) {
            if k != from {
                let (a, b) = (&cx.segments[from], &cx.segments[k]);
                let line = format!(
                    "query {q}: the match moves from segment {} {} to segment {} {} (reference frame {})",
                    a.id,
                    cx.state_name(a.label),
                    b.id,
                    cx.state_name(b.label),
                    r.unwrap_or_default()
                );
                self.log("reference/transitions", &TextLog::new(line).with_color(label_color(b.label)))?;
            }
        }
        last.valid_segment = k.or(last.valid_segment);
        self.follow_transition(cx, r.and_then(|r| cx.nearest_transition(r)), last)?;
        if input.ground_truth.is_some() {
            let t = truth(input, q).first().and_then(|&t| cx.segment_of(t));
            if last.truth != Some(t) {
                let state = t.map_or(NO_TRUTH.to_string(), |t| cx.segments[t].label.to_string());
                self.log("query/true_segment", &StateChange::single(state))?;
                last.truth = Some(t);
            }
        }
        Ok(())
    }

    /// The frames either side of transition `t` (the start of segment `t`), when it changed.
    fn follow_transition(&self, cx: &Segments, t: Option<usize>, last: &mut Last) -> Result<(), RrdError> {
        if last.transition == Some(t) {
            return Ok(());
        }
        last.transition = Some(t);
        self.transition_images(cx, t)
    }
}

/// The document of query `q` on the query timeline: its match by `m` and the matched frame
/// ([`Segments::frame_document`]), then the true reference's segment.
fn query_document(cx: &Segments, m: &MethodResult, q: usize, x: Option<(&Match, Option<usize>)>) -> String {
    let name = m.method.name();
    let ratio = |x: &Match| x.score.map_or("undefined".into(), |s| format!("{s:.3}"));
    let mut md = match x {
        Some((x, Some(r))) => cx.frame_document(
            r,
            &format!("Query {q} → reference frame {r} ({name}: {}, ratio {})", decision(x), ratio(x)),
        ),
        // The `openseqslam` preset reports start + ds/2, which can pass the last frame.
        Some((x, None)) if x.reference_index.is_some() => format!(
            "{}### Query {q} → reference index {} ({name}: {}, ratio {})\n\nPast the last reference frame: no \
             frame to show.\n\n",
            cx.origin(),
            x.reference_index.unwrap_or_default(),
            decision(x),
            ratio(x)
        ),
        _ => format!(
            "{}### Query {q}: no match ({name})\n\nThe sequence search has no match here (the first and last ds/2 \
             queries have none, nor does a trajectory off the reference's end).\n\n",
            cx.origin()
        ),
    };
    let input = &cx.input;
    if let Some(&t) = truth(input, q).first() {
        let same = match (x.and_then(|(_, r)| r).and_then(|r| cx.segment_of(r)), cx.segment_of(t)) {
            (Some(a), Some(b)) if a == b => ", the match's segment",
            (Some(_), Some(_)) => ", not the match's segment",
            _ => "",
        };
        let segment = cx.segment_of(t).map_or(String::new(), |k| {
            let s = &cx.segments[k];
            format!(" is in segment {} — {}{same}", s.id, cx.state_name(s.label))
        });
        let near = cx.nearest_transition(t).map_or(String::new(), |k| {
            let at = cx.segments[k].start;
            format!(" Its nearest transition: frame {at}, {} frames away.", at.abs_diff(t))
        });
        md.push_str(&format!("\nTrue reference: frame {t}{segment}.{near}\n"));
    } else if input.ground_truth.is_some() {
        md.push_str("\nNo true reference for this query.\n");
    }
    md
}
