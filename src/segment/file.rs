//! A given segmentation instead of the HMM (`--segments FILE`): CSV rows `first,last[,label]`
//! ([`parse_segments_csv`]) or the `/semseq/segment_boundary` channel of an MCAP file (as
//! `semseq run` writes it in `reference.semseq.mcap`, read by [`crate::input::segments`]).
//!
//! Indices are 0-based, inclusive, and count the reference frames the pipeline sees (after
//! `--every` and `--skip-bad-frames`). The segments must cover `0..n` exactly, in order: a gap,
//! an overlap, a row out of order, `first > last` or a frame past the last one is an error
//! naming the row. The parsing takes bytes and returns plain [`Segment`]s; reading the file is
//! the caller's business.

use crate::types::Segment;

/// Why a segmentation file was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}{reason}", row.as_ref().map(|r| format!("{r}: ")).unwrap_or_default())]
pub struct SegmentsError {
    /// Where: "line 3" of a CSV, "boundary message 2" of an MCAP; `None` for the whole file.
    pub row: Option<String>,
    /// What is wrong with it.
    pub reason: String,
}

/// A [`SegmentsError`] at `row` (`None`: the whole file).
pub fn err(row: Option<String>, reason: impl Into<String>) -> SegmentsError {
    SegmentsError { row, reason: reason.into() }
}

/// CSV rows `first,last[,label]` (0-based inclusive frame indices; label default = row index);
/// a header line first is allowed, blank lines are skipped.
pub fn parse_segments_csv(text: &str, n: usize) -> Result<Vec<Segment>, SegmentsError> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let at = || Some(format!("line {}", i + 1));
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let nums: Option<Vec<usize>> = fields.iter().map(|f| f.parse::<usize>().ok()).collect();
        let nums = match nums {
            Some(v) => v,
            None if rows.is_empty() && fields.iter().any(|f| f.parse::<f64>().is_err()) && i == first_line(text) => {
                continue; // a header
            }
            None => return Err(err(at(), format!("{line:?}: expected first,last[,label] as non-negative integers"))),
        };
        let (first, last, label) = match nums[..] {
            [a, b] => (a, b, None),
            [a, b, l] => (a, b, Some(l)),
            _ => return Err(err(at(), format!("{line:?}: expected 2 or 3 fields (first,last[,label])"))),
        };
        rows.push((at(), first, last, label));
    }
    check(rows, n)
}

/// Index of the first non-blank line.
fn first_line(text: &str) -> usize {
    text.lines().position(|l| !l.trim().is_empty()).unwrap_or(0)
}

/// One row of a segmentation file: where it is (for messages), its first and last frame, and
/// its label if it has one.
pub type SegmentRow = (Option<String>, usize, usize, Option<usize>);

/// Checks that the rows cover `0..n` exactly, in order, and makes the segments (a row without a
/// label takes its index).
pub fn check(rows: Vec<SegmentRow>, n: usize) -> Result<Vec<Segment>, SegmentsError> {
    if rows.is_empty() {
        return Err(err(None, "no segments"));
    }
    let mut out: Vec<Segment> = Vec::with_capacity(rows.len());
    for (k, (at, first, last, label)) in rows.into_iter().enumerate() {
        if first > last {
            return Err(err(at, format!("first {first} > last {last}")));
        }
        if last >= n {
            return Err(err(
                at,
                format!("{first}..={last} goes past the last reference frame {} ({n} frames)", n.saturating_sub(1)),
            ));
        }
        let expected = out.last().map_or(0, |s| s.end + 1);
        if first > expected {
            return Err(err(at, format!("gap: frames {expected}..={} are in no segment", first - 1)));
        }
        if let Some(prev) = out.last() {
            if first < prev.start {
                return Err(err(
                    at,
                    format!(
                        "out of order: {first}..={last} starts before the previous row {}..={}",
                        prev.start, prev.end
                    ),
                ));
            }
            if first <= prev.end {
                return Err(err(
                    at,
                    format!("{first}..={last} overlaps the previous row {}..={}", prev.start, prev.end),
                ));
            }
        }
        out.push(Segment { id: k, label: label.unwrap_or(k), start: first, end: last });
    }
    let end = out.last().map_or(0, |s| s.end);
    if end + 1 < n {
        return Err(err(
            None,
            format!("frames {}..={} are in no segment (the last row ends at {end})", end + 1, n - 1),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spans(s: &[Segment]) -> Vec<(usize, usize, usize)> {
        s.iter().map(|s| (s.start, s.end, s.label)).collect()
    }

    #[test]
    fn csv_rows_with_and_without_labels() {
        let s = parse_segments_csv("first,last,label\n0,4,2\n5,5\n\n6,9,2\n", 10).unwrap();
        assert_eq!(spans(&s), vec![(0, 4, 2), (5, 5, 1), (6, 9, 2)]);
        assert_eq!(s.iter().map(|s| s.id).collect::<Vec<_>>(), vec![0, 1, 2]);
    }

    #[test]
    fn bad_rows_name_the_line() {
        let e = |t: &str| parse_segments_csv(t, 10).unwrap_err().to_string();
        assert_eq!(e("0,3\n5,9\n"), "line 2: gap: frames 4..=4 are in no segment");
        assert_eq!(e("0,4\n4,9\n"), "line 2: 4..=9 overlaps the previous row 0..=4");
        assert_eq!(e("0,4\n5,7\n2,9\n"), "line 3: out of order: 2..=9 starts before the previous row 5..=7");
        assert_eq!(e("0,4\n5,10\n"), "line 2: 5..=10 goes past the last reference frame 9 (10 frames)");
        assert_eq!(e("0,4\n5,8\n"), "frames 9..=9 are in no segment (the last row ends at 8)");
        assert_eq!(e("0,4\n6,5\n"), "line 2: first 6 > last 5");
        assert_eq!(e("1,9\n"), "line 1: gap: frames 0..=0 are in no segment");
        assert_eq!(e("0,4\nx,9\n"), "line 2: \"x,9\": expected first,last[,label] as non-negative integers");
        assert_eq!(e("0,4,1,1\n"), "line 1: \"0,4,1,1\": expected 2 or 3 fields (first,last[,label])");
        assert_eq!(e("first,last\n"), "no segments");
    }
}
