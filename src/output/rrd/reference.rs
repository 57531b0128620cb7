//! The reference timeline ([`super::REFERENCE_FRAME`] plus [`super::MESSAGE_LOG_TIME`]): per
//! reference frame its image; at each segment start the segment state and its top-attributes
//! document (Fig. 2), and at each transition a text log line and the images either side of it
//! (Fig. 1); then the most varying attributes as scalar columns.

use rerun::{StateChange, TextDocument, TextLog};

use super::attributes::{origin_paragraph, plotted_attributes, segment_attributes};
use super::style::{attribute_name, label_color, StateName};
use super::writer::{nanos, seq, Writer};
use super::{RrdError, RrdInput, MESSAGE_LOG_TIME, REFERENCE_FRAME};
use crate::types::Segment;

/// What every segment start needs, computed once.
struct Segments<'a> {
    input: RrdInput<'a>,
    segments: &'a [Segment],
    /// The top attributes of every segment.
    tops: Vec<Vec<(usize, f64)>>,
    names: Option<&'a [StateName]>,
    /// The attribute-source paragraph that starts every segment document.
    origin: String,
}

impl Segments<'_> {
    /// The short name of state `label` (`S<label>` without names).
    fn state_name(&self, label: usize) -> String {
        self.names.and_then(|n| n.get(label)).map_or(format!("S{label}"), |n| n.short.clone())
    }
}

impl Writer<'_> {
    /// The reference timeline: every frame, then the plotted attributes as columns.
    pub(super) fn reference(&self, input: &RrdInput, names: Option<&[StateName]>) -> Result<(), RrdError> {
        let t = &input.reference;
        let seg = input.run.segmentation.as_ref();
        let cx = Segments {
            input: *input,
            segments: seg.map_or(&[][..], |s| &s.segments[..]),
            tops: seg.map(|s| segment_attributes(s, input.attributes)).unwrap_or_default(),
            names,
            origin: origin_paragraph(input),
        };
        let mut next_segment = cx.segments.iter().enumerate().peekable();
        for (r, &time) in t.log_times.iter().enumerate() {
            self.rec.set_time_sequence(REFERENCE_FRAME, seq(r));
            self.rec.set_timestamp_nanos_since_epoch(MESSAGE_LOG_TIME, nanos(time));
            if let Some(img) = t.images.get(r) {
                self.image("reference/image", img)?;
            }
            // Segments are in traversal order; log every one that starts here.
            while let Some((k, _)) = next_segment.next_if(|(_, s)| s.start <= r) {
                self.segment_start(&cx, k)?;
            }
        }
        self.attribute_columns(input)
    }

    /// Segment `k` starts at the current time: its state, its document and (after the first)
    /// the transition into it.
    fn segment_start(&self, cx: &Segments, k: usize) -> Result<(), RrdError> {
        let s = &cx.segments[k];
        self.log("reference/segment", &StateChange::single(s.label.to_string()))?;
        let mut md = format!(
            "{}### Segment {} — {}\n\nReference frames {}..={} ({} frames).\n\nTop attributes (mean over the segment):\n\n",
            cx.origin,
            s.id,
            cx.state_name(s.label),
            s.start,
            s.end,
            s.len()
        );
        for &(i, v) in &cx.tops[k] {
            md.push_str(&format!("* {} — {:.3}\n", attribute_name(cx.input.attribute_labels, i), v));
        }
        self.log("reference/segment/top_attributes", &TextDocument::from_markdown(md))?;
        if k == 0 {
            return Ok(());
        }
        let before = &cx.segments[k - 1];
        self.log(
            "reference/transitions",
            &TextLog::new(format!(
                "frame {}: segment {} {} -> segment {} {}",
                s.start,
                before.id,
                cx.state_name(before.label),
                s.id,
                cx.state_name(s.label)
            ))
            .with_color(label_color(s.label)),
        )?;
        let images = cx.input.reference.images;
        if let (Some(a), Some(b)) = (images.get(s.start - 1), images.get(s.start)) {
            self.image("reference/transition/before", a)?;
            self.image("reference/transition/after", b)?;
        }
        Ok(())
    }

    /// The attributes that vary most, as columns (one chunk per attribute).
    fn attribute_columns(&self, input: &RrdInput) -> Result<(), RrdError> {
        let Some(a) = input.attributes else { return Ok(()) };
        let times = input.reference.log_times;
        for (i, _, path) in plotted_attributes(input) {
            let rows: Vec<(usize, f64)> =
                (0..times.len()).map(|r| (r, a.values[r * a.dims + i])).filter(|(_, v)| v.is_finite()).collect();
            self.scalar_columns(path, REFERENCE_FRAME, times, &rows)?;
        }
        Ok(())
    }
}
