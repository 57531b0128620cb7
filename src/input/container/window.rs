//! Time windows: `--reference-range` / `--query-range START..END`.
//!
//! Each end is seconds (a decimal with up to 9 fractional digits) from the side's first
//! message, the smallest log time of any message on any channel of the side's files; with the
//! suffix `u` it is absolute Unix seconds instead (`1700000000.5u..`). Either end may be
//! omitted. The window is half open, like a Rust range: a message is kept when
//! `START <= log time < END`. It filters every channel alike (images, attributes, positions).

use crate::error::{Error, Result};
use crate::setting::Setting;

/// One end of a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bound {
    /// Nanoseconds: from the first message, or since the Unix epoch when `absolute`.
    pub ns: u64,
    /// Absolute Unix time (the `u` suffix).
    pub absolute: bool,
}

/// A parsed window; `text` is what the user wrote (recorded in the run metadata).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TimeWindow {
    /// The window as written.
    pub text: String,
    /// The inclusive start, `None`: the first message.
    pub start: Option<Bound>,
    /// The exclusive end, `None`: after the last message.
    pub end: Option<Bound>,
    /// The setting that gave it, for messages.
    pub setting: Setting,
}

impl TimeWindow {
    /// Parse `START..END` for `setting`.
    pub fn parse(text: &str, setting: Setting) -> Result<Self> {
        let bad = |why: &str| {
            Error::InvalidSetting(crate::msg![
                setting,
                format!(
                    " {:?}: {why}; expected START..END in seconds from the first message (e.g. 10..25.5, 10.., ..60), or absolute Unix seconds with the suffix u (1700000000.5u..)",
                    crate::display::display_name(text)
                )
            ])
        };
        let Some((a, b)) = text.split_once("..") else { return Err(bad("no `..`")) };
        let start = parse_bound(a.trim()).map_err(|w| bad(&w))?;
        let end = parse_bound(b.trim()).map_err(|w| bad(&w))?;
        if let (Some(s), Some(e)) = (start, end) {
            if s.absolute == e.absolute && e.ns <= s.ns {
                return Err(bad("the end is not after the start"));
            }
        }
        Ok(TimeWindow { text: text.to_string(), start, end, setting })
    }

    /// The window widened by `ns` at each end (kept within the recording's start and the
    /// representable times): what positions are read through, so that a frame at the window's
    /// edge still finds a fix before and after it ([`crate::input::ground_truth::positions_truth`]).
    pub fn widened(&self, ns: u64) -> TimeWindow {
        let earlier = |b: Bound| Bound { ns: b.ns.saturating_sub(ns), ..b };
        let later = |b: Bound| Bound { ns: b.ns.saturating_add(ns), ..b };
        TimeWindow { start: self.start.map(earlier), end: self.end.map(later), ..self.clone() }
    }

    /// The window in log-time nanoseconds for a side whose first message is at `first`:
    /// `(start, end)`, `start <= t < end` (`None`: no end).
    pub fn resolve(&self, first: u64) -> (u64, Option<u64>) {
        let at = |b: Bound| if b.absolute { b.ns } else { first.saturating_add(b.ns) };
        (self.start.map_or(0, at), self.end.map(at))
    }
}

/// One end: empty, or `SECONDS[u]` with SECONDS = digits, optionally `.` and 1..=9 digits.
fn parse_bound(s: &str) -> std::result::Result<Option<Bound>, String> {
    if s.is_empty() {
        return Ok(None);
    }
    let (num, absolute) = match s.strip_suffix('u') {
        Some(n) => (n, true),
        None => (s, false),
    };
    let (int, frac) = num.split_once('.').unwrap_or((num, ""));
    let digits = |d: &str| !d.is_empty() && d.bytes().all(|c| c.is_ascii_digit());
    if !digits(int) || (num.contains('.') && !digits(frac)) {
        return Err(format!("{s:?} is not a number of seconds (digits, an optional fraction, no sign)"));
    }
    if frac.len() > 9 {
        return Err(format!("{s:?} has more than 9 fractional digits (nanoseconds)"));
    }
    let secs: u64 = int.parse().map_err(|_| format!("{s:?} is too large"))?;
    let nanos: u64 = if frac.is_empty() { 0 } else { format!("{frac:0<9}").parse().unwrap_or(0) };
    let ns = secs.checked_mul(1_000_000_000).and_then(|n| n.checked_add(nanos));
    let ns = ns.ok_or_else(|| format!("{s:?} is too large"))?;
    Ok(Some(Bound { ns, absolute }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_parse_and_resolve() {
        let w = TimeWindow::parse("1.5..3", Setting::ReferenceRange).unwrap();
        assert_eq!(w.resolve(10_000_000_000), (11_500_000_000, Some(13_000_000_000)));
        let w = TimeWindow::parse("..0.000000001", Setting::QueryRange).unwrap();
        assert_eq!(w.resolve(5), (0, Some(6)));
        let w = TimeWindow::parse("1700000000.25u..", Setting::QueryRange).unwrap();
        assert_eq!(w.resolve(5), (1_700_000_000_250_000_000, None));
        assert_eq!(TimeWindow::parse("..", Setting::QueryRange).unwrap().resolve(7), (0, None));
        let w = TimeWindow::parse("1.5..3", Setting::ReferenceRange).unwrap().widened(2_000_000_000);
        assert_eq!(w.resolve(10_000_000_000), (10_000_000_000, Some(15_000_000_000)));
        let w = TimeWindow::parse("1700000000.25u..", Setting::QueryRange).unwrap().widened(250_000_000);
        assert_eq!(w.resolve(5), (1_700_000_000_000_000_000, None));
        for bad in ["", "5", "a..b", "-1..2", "3..2", "2..2", "1.0000000001..", "1...2", "1e3..", ".5..", "1u..2u3"] {
            assert!(TimeWindow::parse(bad, Setting::QueryRange).is_err(), "{bad:?}");
        }
    }
}
