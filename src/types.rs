//! Plain data passed between the pipeline stages.
//!
//! Every numeric stage takes slices of these and returns plain structs; only `input` knows MCAP
//! and only `output` knows MCAP writing and Rerun.

use serde::Serialize;

/// An 8-bit grey image, row-major, `pixels.len() == width * height`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GreyImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` grey values, row by row.
    pub pixels: Vec<u8>,
}

impl GreyImage {
    /// An image of `pixels`; panics unless `pixels.len() == width * height` (a caller's bug).
    pub fn new(width: usize, height: usize, pixels: Vec<u8>) -> Self {
        assert_eq!(pixels.len(), width * height, "GreyImage: pixel count");
        Self { width, height, pixels }
    }
}

/// A dense matrix over (reference frame, query frame), stored query-major: the `n_ref` values of
/// query `q` are contiguous (`data[q * n_ref + r]`). That is one column of OpenSeqSLAM's `D`
/// (rows = reference = `dataset(1)`, columns = query = `dataset(2)`), the unit that contrast
/// enhancement and the sequence search work on.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    /// Number of reference frames (the length of a column).
    pub n_ref: usize,
    /// Number of query frames (the number of columns).
    pub n_query: usize,
    /// `n_query` columns of `n_ref` values each.
    pub data: Vec<f32>,
}

impl Matrix {
    /// An `n_ref` x `n_query` matrix of zeros.
    pub fn zeros(n_ref: usize, n_query: usize) -> Self {
        Self { n_ref, n_query, data: vec![0.0; n_ref * n_query] }
    }
    /// The values of query `q` over all reference frames (a column of OpenSeqSLAM's D).
    pub fn column(&self, q: usize) -> &[f32] {
        &self.data[q * self.n_ref..(q + 1) * self.n_ref]
    }
    /// The value of reference frame `r` against query frame `q`.
    pub fn get(&self, r: usize, q: usize) -> f32 {
        self.data[q * self.n_ref + r]
    }
}

/// Which contrast-enhancement window the place-recognition stage uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// OpenSeqSLAM: a fixed window of R reference frames around each reference frame.
    Vanilla,
    /// Garg et al. 2017, Eq. 11: the HMM segment that holds the reference frame.
    Semantic,
}

impl Method {
    /// The method's name (`vanilla`, `semantic`), as in the outputs.
    pub fn name(self) -> &'static str {
        match self {
            Method::Vanilla => "vanilla",
            Method::Semantic => "semantic",
        }
    }
}

/// One maximal run of equal HMM labels over the reference traversal (inclusive indices).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Segment {
    /// 0-based running number of the segment along the traversal.
    pub id: usize,
    /// The HMM state (place category) of every frame in the run.
    pub label: usize,
    /// First reference frame of the run (0-based, inclusive).
    pub start: usize,
    /// Last reference frame of the run (0-based, inclusive).
    pub end: usize,
}

impl Segment {
    /// Number of frames in the run.
    pub fn len(&self) -> usize {
        self.end + 1 - self.start
    }
    /// Always false: a run holds at least one frame.
    pub fn is_empty(&self) -> bool {
        false
    }
}

/// The place match of one query frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Match {
    /// 0-based index of the query frame.
    pub query_index: usize,
    /// 0-based reference index, `None` where the search is undefined (the first and last ds/2
    /// queries). With the `openseqslam` preset this is OpenSeqSLAM's reported index, which may
    /// exceed the last reference frame (see docs/fidelity.md).
    pub reference_index: Option<usize>,
    /// Uniqueness ratio best / second best outside the exclusion window (lower = more
    /// distinctive); `None` where undefined.
    pub score: Option<f64>,
    /// Whether the score passed the threshold (`search.threshold`).
    pub accepted: bool,
}

/// One of the best sequence candidates of a query frame (`search.candidates`): a start of the
/// sequence search that no better candidate's uniqueness window covers (see
/// [`crate::search::search_full`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Candidate {
    /// The reference index this start reports, read as the match's ([`Match::reference_index`],
    /// `search.reported_index`).
    pub reference_index: usize,
    /// The sequence score of the start: the smallest sum over the velocities of the enhanced
    /// differences along the trajectory (OpenSeqSLAM `doFindMatches.m`'s `score`; lower is
    /// better). Infinite only for a first candidate whose every trajectory runs off the end.
    pub score: f64,
}
