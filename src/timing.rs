//! Stage times of a run and the process's peak memory, for `semseq run -v` and the benchmark.

use std::fmt;
use std::time::Duration;

/// Wall time of each stage of `semseq run`, both traversals together.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Reading the recordings and decoding the frames.
    pub decode: Duration,
    /// Resize, crop and patch normalisation.
    pub preprocess: Duration,
    /// The difference matrix D.
    pub difference: Duration,
    /// HMM segmentation (zero without the semantic method).
    pub hmm: Duration,
    /// Contrast enhancement, every method.
    pub enhance: Duration,
    /// Sequence search, every method.
    pub search: Duration,
    /// Writing the MCAP sidecars. When streaming, each block's rows are written while the next
    /// block's D is computed, so this time overlaps [`Self::difference`].
    pub write: Duration,
}

impl StageTimes {
    /// The sum of all stage times (more than the wall time where the writing overlaps D).
    pub fn total(&self) -> Duration {
        self.decode + self.preprocess + self.difference + self.hmm + self.enhance + self.search + self.write
    }
}

impl fmt::Display for StageTimes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = |d: Duration| d.as_secs_f64();
        write!(
            f,
            "decode {:.3} s, preprocess {:.3} s, D {:.3} s, HMM {:.3} s, enhancement {:.3} s, search {:.3} s, write {:.3} s",
            s(self.decode),
            s(self.preprocess),
            s(self.difference),
            s(self.hmm),
            s(self.enhance),
            s(self.search),
            s(self.write)
        )
    }
}

/// Peak resident set size of this process in bytes (`VmHWM` of `/proc/self/status`); `None`
/// where the file does not exist (not Linux).
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}
