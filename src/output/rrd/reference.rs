//! The reference timeline ([`super::REFERENCE_FRAME`] plus [`super::MESSAGE_LOG_TIME`]): per
//! reference frame its image, a document naming its segment and its top attributes (Fig. 2), and
//! the cursor on the attribute map; at each segment start the segment state, at each transition a
//! text log line, and from halfway to each transition the images either side of it (Fig. 1); then
//! the most varying attributes as scalar columns. [`Segments`] also serves `follow`, which logs
//! the same entities on the query timeline for the frame each query matched.

use rerun::{Clear, StateChange, TextDocument, TextLog};

use super::attributes::{origin_paragraph, plotted_attributes, segment_attributes, AttributeMap, MAP_CURSOR};
use super::style::{attribute_name, label_color, top_k, StateName};
use super::writer::{nanos, seq, Writer};
use super::{RrdError, RrdInput, MESSAGE_LOG_TIME, REFERENCE_FRAME, TOP_SEGMENT_ATTRIBUTES};
use crate::types::Segment;

/// The reference's segments, their names and top attributes, computed once.
pub(super) struct Segments<'a> {
    pub(super) input: RrdInput<'a>,
    pub(super) segments: &'a [Segment],
    /// The top attributes of every segment.
    tops: Vec<Vec<(usize, f64)>>,
    names: Option<&'a [StateName]>,
    /// The attribute-source paragraph that starts every document.
    origin: String,
}

impl<'a> Segments<'a> {
    pub(super) fn new(input: &RrdInput<'a>, names: Option<&'a [StateName]>) -> Self {
        let seg = input.run.segmentation.as_ref();
        Segments {
            input: *input,
            segments: seg.map_or(&[][..], |s| &s.segments[..]),
            tops: seg.map(|s| segment_attributes(s, input.attributes)).unwrap_or_default(),
            names,
            origin: origin_paragraph(input),
        }
    }

    /// The attribute-source paragraph that starts every document (empty without a source).
    pub(super) fn origin(&self) -> &str {
        &self.origin
    }

    /// The short name of state `label` (`S<label>` without names).
    pub(super) fn state_name(&self, label: usize) -> String {
        self.names.and_then(|n| n.get(label)).map_or(format!("S{label}"), |n| n.short.clone())
    }

    /// The index of the segment holding reference frame `r` (None without segments).
    pub(super) fn segment_of(&self, r: usize) -> Option<usize> {
        segment_of(self.segments, r)
    }

    /// The transition nearest to reference frame `r` ([`nearest_transition`]).
    pub(super) fn nearest_transition(&self, r: usize) -> Option<usize> {
        nearest_transition(self.segments, r)
    }

    /// `segment i NAME -> segment j NAME` of the transition into segment `k` (k >= 1).
    pub(super) fn transition_name(&self, k: usize) -> String {
        let (before, after) = (&self.segments[k - 1], &self.segments[k]);
        format!(
            "segment {} {} -> segment {} {}",
            before.id,
            self.state_name(before.label),
            after.id,
            self.state_name(after.label)
        )
    }

    /// The markdown about reference frame `r` under `heading`: the attribute source, its segment
    /// (frames, position, nearest transition) and the top attributes of the frame and of the
    /// segment, by name.
    pub(super) fn frame_document(&self, r: usize, heading: &str) -> String {
        let mut md = format!("{}### {heading}\n\n", self.origin);
        if let Some(k) = self.segment_of(r) {
            let s = &self.segments[k];
            md.push_str(&format!(
                "In segment {} — {}: frames {}..={} ({} frames); {} after its start, {} before its end.\n\n",
                s.id,
                self.state_name(s.label),
                s.start,
                s.end,
                s.len(),
                frames(r - s.start),
                frames(s.end - r)
            ));
            if let Some(t) = self.nearest_transition(r) {
                let at = self.segments[t].start;
                md.push_str(&format!(
                    "Nearest transition: frame {at} ({}), {} away.\n\n",
                    self.transition_name(t),
                    frames(at.abs_diff(r))
                ));
            }
        }
        let labels = self.input.attribute_labels;
        if let Some(a) = self.input.attributes.filter(|a| (r + 1) * a.dims <= a.values.len()) {
            md.push_str(&format!("Top attributes of frame {r}:\n\n"));
            for (i, v) in top_k(&a.values[r * a.dims..(r + 1) * a.dims], TOP_SEGMENT_ATTRIBUTES) {
                md.push_str(&format!("* {} — {v:.3}\n", attribute_name(labels, i)));
            }
            md.push('\n');
        }
        if let Some(k) = self.segment_of(r).filter(|&k| !self.tops[k].is_empty()) {
            md.push_str(if self.input.attributes.is_some() {
                "Top attributes of the segment (mean over its frames):\n\n"
            } else {
                "Top attributes of the segment (its HMM state's means):\n\n"
            });
            for &(i, v) in &self.tops[k] {
                md.push_str(&format!("* {} — {v:.3}\n", attribute_name(labels, i)));
            }
        }
        md
    }
}

/// The index of the segment of `segments` (in traversal order) holding frame `r` (the last one
/// for a frame past the end; None without segments).
fn segment_of(segments: &[Segment], r: usize) -> Option<usize> {
    segments.partition_point(|s| s.start <= r).checked_sub(1)
}

/// The transition nearest to frame `r`: the index (>= 1) of the segment it starts, the start of
/// `r`'s own segment on a tie; None with fewer than two segments.
fn nearest_transition(segments: &[Segment], r: usize) -> Option<usize> {
    let k = segment_of(segments, r)?;
    let own = (k >= 1).then_some(k);
    let next = (k + 1 < segments.len()).then_some(k + 1);
    match (own, next) {
        (Some(a), Some(b)) => Some(if r - segments[a].start <= segments[b].start - r { a } else { b }),
        (a, b) => a.or(b),
    }
}

/// `1 frame`, `n frames`.
fn frames(n: usize) -> String {
    if n == 1 {
        "1 frame".into()
    } else {
        format!("{n} frames")
    }
}

impl Writer<'_> {
    /// The reference timeline: every frame, then the plotted attributes as columns.
    pub(super) fn reference(&self, cx: &Segments, map: Option<&AttributeMap>) -> Result<(), RrdError> {
        let input = &cx.input;
        let t = &input.reference;
        let documents = !cx.segments.is_empty() || input.attributes.is_some();
        let mut next_segment = cx.segments.iter().enumerate().peekable();
        let mut shown_transition = None;
        for (r, &time) in t.log_times.iter().enumerate() {
            self.rec.set_time_sequence(REFERENCE_FRAME, seq(r));
            self.rec.set_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, nanos(time));
            if let Some(img) = t.images.get(r) {
                self.image("reference/image", img)?;
            }
            // Segments are in traversal order; log every one that starts here.
            while let Some((k, _)) = next_segment.next_if(|(_, s)| s.start <= r) {
                self.segment_start(cx, k)?;
            }
            // The frames around the nearest transition, from the frame where it becomes the
            // nearest (halfway from the previous one).
            let nearest = cx.nearest_transition(r);
            if nearest.is_some() && nearest != shown_transition {
                self.transition_images(cx, nearest)?;
                shown_transition = nearest;
            }
            if documents {
                let md = cx.frame_document(r, &format!("Reference frame {r}"));
                self.log("reference/segment/top_attributes", &TextDocument::from_markdown(md))?;
            }
            if let Some(map) = map {
                self.log(MAP_CURSOR, &map.cursor(r))?;
            }
        }
        self.attribute_columns(input)
    }

    /// Segment `k` starts at the current time: its state and (after the first) a log line for the
    /// transition into it.
    fn segment_start(&self, cx: &Segments, k: usize) -> Result<(), RrdError> {
        let s = &cx.segments[k];
        self.log("reference/segment", &StateChange::single(s.label.to_string()))?;
        if k == 0 {
            return Ok(());
        }
        self.log(
            "reference/transitions",
            &TextLog::new(format!("frame {}: {}", s.start, cx.transition_name(k))).with_color(label_color(s.label)),
        )
    }

    /// `reference/transition/{before,after}`: the frames either side of transition `t` (the
    /// start of segment `t`), cleared for None; nothing without reference images.
    pub(super) fn transition_images(&self, cx: &Segments, t: Option<usize>) -> Result<(), RrdError> {
        let images = cx.input.reference.images;
        if images.is_empty() {
            return Ok(());
        }
        let start = t.map(|t| cx.segments[t].start);
        match start.and_then(|s| Some((images.get(s.checked_sub(1)?)?, images.get(s)?))) {
            Some((a, b)) => {
                self.image("reference/transition/before", a)?;
                self.image("reference/transition/after", b)
            }
            None => {
                self.log("reference/transition/before", &Clear::flat())?;
                self.log("reference/transition/after", &Clear::flat())
            }
        }
    }

    /// The attributes that vary most, as columns (one chunk per attribute).
    fn attribute_columns(&self, input: &RrdInput) -> Result<(), RrdError> {
        let Some(a) = input.attributes else { return Ok(()) };
        let times = input.reference.log_times;
        for (i, _, path) in plotted_attributes(input) {
            let rows: Vec<(usize, f64)> =
                (0..times.len()).map(|r| (r, a.values[r * a.dims + i])).filter(|(_, v)| v.is_finite()).collect();
            self.scalar_columns(path, REFERENCE_FRAME, Some(times), &rows)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_found_in_their_segment_and_near_their_transition() {
        let segments = [
            Segment { id: 0, label: 0, start: 0, end: 9 },
            Segment { id: 1, label: 1, start: 10, end: 13 },
            Segment { id: 2, label: 0, start: 14, end: 30 },
        ];
        assert_eq!([0, 9, 10, 30, 31].map(|r| segment_of(&segments, r)), [Some(0), Some(0), Some(1), Some(2), Some(2)]);
        // Frame 3 is nearest the start of segment 1; 11 is one after 10 and three before 14;
        // 12 ties (2 and 2): its own segment's start; 13 is nearer 14; 20 is in the last one.
        assert_eq!(
            [0, 3, 9, 11, 12, 13, 20].map(|r| nearest_transition(&segments, r)),
            [Some(1), Some(1), Some(1), Some(1), Some(1), Some(2), Some(2)]
        );
        assert_eq!(nearest_transition(&segments[..1], 3), None);
        assert_eq!(segment_of(&[], 3), None);
    }
}
