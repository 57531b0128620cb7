//! The whole offline run on plain data: preprocess -> difference matrix -> segmentation ->
//! contrast enhancement -> sequence search. No MCAP or Rerun in here.

use crate::descriptor::{distance_block, Descriptors, Distance, Prepared};
use crate::difference::{difference_block_into, difference_matrix, Kernel, Packed};
use crate::enhance::{apply_shift, shift_of, z_scores, z_scores_into, Window};
use crate::error::{Error, Result};
use crate::params::{DifferenceScale, Params, SearchParams};
use crate::search::{effective_ds, search_columns, search_raw, RawMatch, Searched, Unshifted};
use crate::segment::{hmm, merge_short_runs, segments_from_labels, select};
use crate::timing::StageTimes;
use crate::types::{Candidate, GreyImage, Match, Matrix, Method, Segment};

/// Where a segmentation came from.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum SegmentationSource {
    /// The HMM fitted to the reference attributes (paper Section III-B).
    #[default]
    Hmm,
    /// `--segments FILE` (the file name).
    File(String),
}

impl SegmentationSource {
    /// As in the run metadata (`segmentation`): `hmm` or `file NAME`.
    pub fn describe(&self) -> String {
        match self {
            SegmentationSource::Hmm => "hmm".into(),
            SegmentationSource::File(name) => format!("file {name}"),
        }
    }
}

/// The segmentation of the reference traversal, as the outputs need it: the HMM's, or a given
/// one ([`given_segmentation`]).
#[derive(Debug, Clone)]
pub struct SegmentationResult {
    /// Number of HMM states N (for a given segmentation: the largest label + 1).
    pub n_states: usize,
    /// Label of every reference frame: the decoded state (posterior argmax, paper Eq. 7, or
    /// Viterbi with `segment.decoding`) after the merge of short runs.
    pub labels: Vec<usize>,
    /// The posterior probability of that label, per reference frame.
    pub posterior: Vec<f64>,
    /// Maximal runs of one label.
    pub segments: Vec<Segment>,
    /// Final log-likelihood of the fitted model.
    pub log_likelihood: f64,
    /// Per state, the attribute means (N x D, row-major), to name the segments.
    pub means: Vec<f64>,
    /// Number of attributes D per frame (0 for a given segmentation).
    pub n_attributes: usize,
    /// `--states auto`: every N tried, in order (empty for a fixed N).
    pub model_selection: Vec<StateCandidate>,
    /// How many frames `--min-segment` relabelled.
    pub merged_frames: usize,
    /// Where the segmentation came from.
    pub source: SegmentationSource,
}

/// A segmentation given as segments (`--segments FILE`, parsed by
/// [`crate::input::segments::parse_segments`]): labels from the segments, posterior 1, no model.
pub fn given_segmentation(segments: Vec<Segment>, source: SegmentationSource) -> SegmentationResult {
    let labels: Vec<usize> = segments.iter().flat_map(|s| std::iter::repeat_n(s.label, s.len())).collect();
    SegmentationResult {
        n_states: segments.iter().map(|s| s.label + 1).max().unwrap_or(0),
        posterior: vec![1.0; labels.len()],
        labels,
        segments,
        log_likelihood: f64::NAN,
        means: Vec::new(),
        n_attributes: 0,
        model_selection: Vec::new(),
        merged_frames: 0,
        source,
    }
}

/// One N tried by `--states auto` (its scores; see [`crate::segment::select`]).
pub use crate::segment::select::Candidate as StateCandidate;

/// Chooses N for `--states auto`: fits N = 1..=`max_states` (each with the usual restarts) and
/// takes the highest held-out log-likelihood on 5 folds of interleaved 20-frame blocks
/// ([`select::DEFAULT_CRITERION`], chosen by measurement: docs/pipeline.md, "Choosing N"); the smallest N
/// on ties. Stops early when a fit fails for lack of frames.
pub fn choose_states(
    x: &[f64],
    t: usize,
    d: usize,
    params: &hmm::HmmParams,
    max_states: usize,
) -> Result<(hmm::HmmFit, Vec<StateCandidate>)> {
    let criterion = select::DEFAULT_CRITERION;
    let (fit, table, best) = select::choose(x, t, d, params, max_states, criterion)?;
    for (k, c) in table.iter().enumerate() {
        log::info!(
            "choosing N: N = {}  held-out log-likelihood {:.1}  BIC {:.1}  runs {} (shortest {}){}",
            c.n_states,
            c.heldout.unwrap_or(f64::NAN),
            c.bic,
            c.runs,
            c.shortest_run,
            if k == best { "  <- chosen" } else { "" }
        );
    }
    Ok((fit, table))
}

/// Enhanced matrix and matches of one method.
#[derive(Debug, Clone)]
pub struct MethodResult {
    /// The method these results are for.
    pub method: Method,
    /// The contrast-enhanced difference matrix (after OpenSeqSLAM's global-minimum shift; empty
    /// in streaming mode).
    pub enhanced: Matrix,
    /// OpenSeqSLAM's global shift `min(DD(:))` subtracted from the z-scores (0 when none is
    /// finite).
    pub shift: f64,
    /// One entry per query frame, in query order.
    pub matches: Vec<Match>,
    /// Per query frame, in query order, its best sequence candidates (`search.candidates`;
    /// [`crate::search::Searched::candidates`]).
    pub candidates: Vec<Vec<Candidate>>,
}

/// Everything a run computes.
#[derive(Debug, Clone)]
pub struct PipelineResult {
    /// Raw difference matrix D (n reference x m query).
    pub difference: Matrix,
    /// Present when a method needed it (semantic).
    pub segmentation: Option<SegmentationResult>,
    /// One result per method asked for, in the order asked.
    pub methods: Vec<MethodResult>,
}

/// What the viewers need of one traversal.
#[derive(Debug, Clone, Copy)]
pub struct TraversalView<'a> {
    /// Log time of each kept frame, nanoseconds since the epoch (MCAP log_time).
    pub log_times: &'a [u64],
    /// The grey images after resizing and cropping, before patch normalisation.
    pub images: &'a [GreyImage],
}

/// Scene-attribute vectors of the reference traversal: frames x dims, row-major.
#[derive(Debug, Clone, Copy)]
pub struct AttributeMatrix<'a> {
    /// frames x dims values, row-major.
    pub values: &'a [f64],
    /// Number of attributes D per frame.
    pub dims: usize,
}

/// Segment the reference traversal (paper Section III-B): Baum-Welch, the decoded labels
/// (posterior argmax or Viterbi), short runs merged, runs.
pub fn segment_reference(attributes: AttributeMatrix, params: &Params) -> Result<SegmentationResult> {
    let t = attributes.values.len() / attributes.dims.max(1);
    let min_len = params.min_segment();
    let (fit, model_selection) = if params.segment.auto_states {
        let hp = params.segment.hmm();
        choose_states(attributes.values, t, attributes.dims, &hp, params.segment.max_states)?
    } else {
        (hmm::fit(attributes.values, t, attributes.dims, &params.segment.hmm())?, Vec::new())
    };
    let n = fit.model.n_states;
    // Posterior argmax (the fit's labels) or the most likely sequence, then the merge.
    let decoded = match params.segment.decoding {
        crate::params::Decoding::Posterior => fit.labels.clone(),
        crate::params::Decoding::Viterbi => hmm::viterbi(&fit.model, attributes.values, t).0,
    };
    let labels = merge_short_runs(&decoded, &fit.posteriors, n, min_len);
    let merged_frames = labels.iter().zip(&decoded).filter(|(a, b)| a != b).count();
    let posterior = labels.iter().enumerate().map(|(i, &l)| fit.posteriors[i * n + l]).collect();
    Ok(SegmentationResult {
        n_states: n,
        segments: segments_from_labels(&labels),
        model_selection,
        merged_frames,
        labels,
        posterior,
        log_likelihood: fit.log_likelihood,
        means: fit.model.means,
        n_attributes: attributes.dims,
        source: SegmentationSource::Hmm,
    })
}

/// The normalisation window a method enhances with: the HMM segment holding each reference frame
/// for `semantic` (paper Eq. 11, when segmented), else OpenSeqSLAM's fixed window `r`.
pub fn method_window(method: Method, segmentation: Option<&SegmentationResult>, r: usize) -> Window<'_> {
    match (method, segmentation) {
        (Method::Semantic, Some(s)) => Window::Segments(&s.segments),
        _ => Window::Fixed(r),
    }
}

/// The reference segmentation when `methods` include [`Method::Semantic`] (which needs
/// `attributes`), else `None`; its time is added to `times.hmm`. Shared by the whole-matrix
/// pipeline and the streaming run.
pub fn segment_for(
    methods: &[Method],
    attributes: Option<AttributeMatrix>,
    params: &Params,
    times: &mut StageTimes,
) -> Result<Option<SegmentationResult>> {
    if !methods.contains(&Method::Semantic) {
        return Ok(None);
    }
    let attrs =
        attributes.ok_or_else(|| Error::InvalidParameter("the semantic method needs reference attributes".into()))?;
    let clock = std::time::Instant::now();
    let s = segment_reference(attrs, params)?;
    times.hmm += clock.elapsed();
    log::info!("HMM segmentation ({} states, {} segments): {:.2?}", s.n_states, s.segments.len(), clock.elapsed());
    Ok(Some(s))
}

/// Stages 2-5 on preprocessed frames. `attributes` is needed only by [`Method::Semantic`].
pub fn run_pipeline(
    reference: &[Vec<u8>],
    query: &[Vec<u8>],
    attributes: Option<AttributeMatrix>,
    methods: &[Method],
    params: &Params,
) -> Result<PipelineResult> {
    run_pipeline_timed(reference, query, attributes, methods, params, &mut StageTimes::default())
}

/// What the difference matrix D is computed from.
#[derive(Debug, Clone, Copy)]
pub enum DifferenceInputs<'a> {
    /// SeqSLAM: the patch-normalised images of both traversals ([`crate::difference`]).
    Images {
        /// The reference frames.
        reference: &'a [Vec<u8>],
        /// The query frames.
        query: &'a [Vec<u8>],
    },
    /// Learned descriptors of both traversals ([`crate::descriptor`]), of one length D.
    Descriptors {
        /// The reference descriptors.
        reference: &'a Descriptors,
        /// The query descriptors.
        query: &'a Descriptors,
        /// How they are compared.
        distance: Distance,
    },
}

/// Stage 2, the difference matrix, its time added to `times.difference`.
pub fn difference_timed(reference: &[Vec<u8>], query: &[Vec<u8>], params: &Params, times: &mut StageTimes) -> Matrix {
    let clock = std::time::Instant::now();
    let difference = if params.difference.offset == 0 {
        difference_matrix(reference, query, params.difference.scale)
    } else {
        let (width, offset) = (params.preprocess.output_size().0, params.difference.offset);
        crate::difference::difference_matrix_offset(reference, query, width, offset, params.difference.scale)
    };
    times.difference += clock.elapsed();
    log::info!("difference matrix {}x{}: {:.2?}", reference.len(), query.len(), clock.elapsed());
    difference
}

/// Stage 2 from either input ([`difference_timed`] for images), its time added to
/// `times.difference`.
pub fn difference_of(inputs: DifferenceInputs, params: &Params, times: &mut StageTimes) -> Matrix {
    match inputs {
        DifferenceInputs::Images { reference, query } => difference_timed(reference, query, params, times),
        DifferenceInputs::Descriptors { reference, query, distance } => {
            let clock = std::time::Instant::now();
            let d = crate::descriptor::distance_matrix(reference, query, distance);
            times.difference += clock.elapsed();
            log::info!(
                "difference matrix {}x{} ({} of {}-value descriptors): {:.2?}",
                reference.frames(),
                query.frames(),
                distance.name(),
                reference.dims,
                clock.elapsed()
            );
            d
        }
    }
}

/// [`run_pipeline`], adding the time of each stage (D, HMM, enhancement, search) to `times`.
pub fn run_pipeline_timed(
    reference: &[Vec<u8>],
    query: &[Vec<u8>],
    attributes: Option<AttributeMatrix>,
    methods: &[Method],
    params: &Params,
    times: &mut StageTimes,
) -> Result<PipelineResult> {
    let difference = difference_timed(reference, query, params, times);
    let segmentation = segment_for(methods, attributes, params, times)?;
    Ok(enhance_and_search(difference, segmentation, methods, params, times))
}

/// Stages 3 and 5 on a difference matrix with the reference `segmentation` already made (the HMM's
/// or `--segments`; needed only by [`Method::Semantic`], which falls back to the fixed window
/// without one).
pub fn enhance_and_search(
    difference: Matrix,
    segmentation: Option<SegmentationResult>,
    methods: &[Method],
    params: &Params,
    times: &mut StageTimes,
) -> PipelineResult {
    let mut results = Vec::with_capacity(methods.len());
    for &method in methods {
        let window = method_window(method, segmentation.as_ref(), params.enhance.window);
        let (enhanced, shift, Searched { matches, candidates }) =
            enhance_and_search_one(&difference, window, params, times);
        log::info!("{}: contrast enhancement and sequence search done", method.name());
        results.push(MethodResult { method, enhanced, shift, matches, candidates });
    }
    PipelineResult { difference, segmentation, methods: results }
}

/// Stages 3 and 5 of one method on the whole matrix: the z-scores and their minimum
/// ([`z_scores`]), the search on the z-scores ([`search_raw`]), then OpenSeqSLAM's global shift
/// applied to the sums ([`Unshifted::shifted`]) and to the matrix ([`apply_shift`]): the same
/// arithmetic as the streaming mode and the shards, which know the minimum only at the end.
/// Returns the enhanced matrix, the shift and the matches; the times are added to `times`.
pub fn enhance_and_search_one(
    difference: &Matrix,
    window: Window,
    params: &Params,
    times: &mut StageTimes,
) -> (Matrix, f64, Searched) {
    let e = &params.enhance;
    let clock = std::time::Instant::now();
    let (mut z, min) = z_scores(difference, window, e.zero_variance, e.arithmetic);
    times.enhance += clock.elapsed();
    let clock = std::time::Instant::now();
    let raw = search_raw(&z, &params.search);
    let shift = shift_of(min);
    let searched = raw.shifted(shift, &params.search);
    times.search += clock.elapsed();
    let clock = std::time::Instant::now();
    apply_shift(&mut z.data, shift);
    times.enhance += clock.elapsed();
    (z, shift, searched)
}

/// What the streaming mode hands to its sink for a block: for the queries `queries` (global
/// indices), their difference rows, their z-scores before the global shift (one matrix per
/// method; [`crate::enhance::z_scores`]) and their matches before the shift
/// ([`Unshifted`]). `difference` and `z` hold the columns `col0 ..` of the whole matrices.
pub struct StreamRows<'a> {
    /// The queries of this block (global indices).
    pub queries: std::ops::Range<usize>,
    /// The global index of the first column held by `difference` and `z`.
    pub col0: usize,
    /// Difference columns `col0 ..`.
    pub difference: &'a Matrix,
    /// Per method, the z-score columns `col0 ..` (before OpenSeqSLAM's shift).
    pub z: Vec<&'a Matrix>,
    /// Per method, the matches of `queries` before the shift, in order.
    pub matches: Vec<&'a [RawMatch]>,
}

impl StreamRows<'_> {
    /// The difference row of global query `q` (one of `queries`).
    pub fn difference_row(&self, q: usize) -> &[f32] {
        self.difference.column(q - self.col0)
    }
    /// The z-score row (before the shift) of global query `q` for the `method`-th method.
    pub fn z_row(&self, method: usize, q: usize) -> &[f32] {
        self.z[method].column(q - self.col0)
    }
}

/// Columns `col0 .. col0 + n_query` of a query-major matrix, growing at the right and trimmed
/// at the left: the streaming mode's window over D or a z-score matrix. Its buffer is reused
/// from block to block: values are zero-filled only where a window is longer than any before.
struct Columns {
    col0: usize,
    m: Matrix,
}

impl Columns {
    fn new(n: usize, col0: usize) -> Self {
        Columns { col0, m: Matrix::zeros(n, 0) }
    }

    /// Drop the columns before `keep_from` and make room for `count` more at the right: that
    /// room, whose values are stale, for the caller to overwrite.
    fn advance(&mut self, keep_from: usize, count: usize) -> &mut [f32] {
        let n = self.m.n_ref;
        let k = keep_from.saturating_sub(self.col0).min(self.m.n_query);
        let kept = self.m.n_query - k;
        self.m.data.copy_within(k * n.., 0);
        set_len(&mut self.m.data, (kept + count) * n);
        self.m.n_query = kept + count;
        self.col0 += k;
        &mut self.m.data[kept * n..]
    }

    /// The columns of `self` from `keep_from` on, then room for `count` more (stale values, to
    /// be overwritten: [`Columns::last_mut`]), in `buffer`: the next window over D, filled
    /// while `self` is still read.
    fn successor(&self, keep_from: usize, count: usize, mut buffer: Vec<f32>) -> Columns {
        let n = self.m.n_ref;
        let k = keep_from.saturating_sub(self.col0).min(self.m.n_query);
        let kept = &self.m.data[k * n..];
        set_len(&mut buffer, kept.len() + count * n);
        buffer[..kept.len()].copy_from_slice(kept);
        let m = Matrix { n_ref: n, n_query: self.m.n_query - k + count, data: buffer };
        Columns { col0: self.col0 + k, m }
    }

    /// The last `count` columns.
    fn last(&self, count: usize) -> &[f32] {
        &self.m.data[(self.m.n_query - count) * self.m.n_ref..]
    }

    /// The last `count` columns, to write.
    fn last_mut(&mut self, count: usize) -> &mut [f32] {
        let start = (self.m.n_query - count) * self.m.n_ref;
        &mut self.m.data[start..]
    }
}

/// `v` at length `len`: truncated, or grown with zeros (only the values past its old length
/// are written).
fn set_len(v: &mut Vec<f32>, len: usize) {
    if v.len() > len {
        v.truncate(len);
    } else {
        v.resize(len, 0.0);
    }
}

/// One method of a streamed run, before the global shift: its matches and candidates on the
/// z-scores, and the smallest z-score of the columns it saw (NaN ignored; infinity if none).
#[derive(Debug, Clone)]
pub struct StreamedMethod {
    /// The method.
    pub method: Method,
    /// Its matches and candidates before the shift.
    pub raw: Unshifted,
    /// The smallest z-score over the columns computed.
    pub min: f64,
}

/// What [`run_streaming`] computed: the segmentation and, per method, the search before the
/// global shift. [`Streamed::finish`] applies the shift.
#[derive(Debug, Clone)]
pub struct Streamed {
    /// Present when a method needed it (semantic).
    pub segmentation: Option<SegmentationResult>,
    /// One per method, in the order asked.
    pub methods: Vec<StreamedMethod>,
}

impl Streamed {
    /// The matches after OpenSeqSLAM's global shift, the minimum of `min` over every part of the
    /// run (the reduce step of a sharded run: each part's minimum, then the smallest): a
    /// [`PipelineResult`] with empty matrices.
    pub fn finish(self, min: &[f64], params: &Params) -> PipelineResult {
        let methods = self
            .methods
            .into_iter()
            .zip(min)
            .map(|(m, &min)| {
                let shift = shift_of(min);
                let Searched { matches, candidates } = m.raw.shifted(shift, &params.search);
                MethodResult { method: m.method, enhanced: Matrix::zeros(0, 0), shift, matches, candidates }
            })
            .collect();
        PipelineResult { difference: Matrix::zeros(0, 0), segmentation: self.segmentation, methods }
    }

    /// Per method, the smallest z-score it saw.
    pub fn minima(&self) -> Vec<f64> {
        self.methods.iter().map(|m| m.min).collect()
    }
}

/// Stages 2-5 in streaming mode, one pass over D: D is computed in blocks of `block` queries and
/// never held whole, so memory grows with n x (ds + block) rather than n x m.
///
/// Each block's z-scores are computed ([`z_scores`]) and the last ds columns kept for the
/// sequence search, which runs on the z-scores before OpenSeqSLAM's global shift
/// ([`Unshifted`]); every query whose sequence is complete is handed to `sink`, in query
/// order, with its rows before the shift. Only the queries `queries` are searched and handed
/// over (a shard of a run, with the ds/2 columns of context it needs on each side; `0..m` for
/// the whole run). The shift, the minimum of the blocks' minima, is applied by
/// [`Streamed::finish`]: matches, candidates and (shifted) rows are bit-identical to
/// [`run_pipeline`]'s, which does the same arithmetic. `segmentation`
/// ([`segment_reference`]) is needed only by [`Method::Semantic`].
#[allow(clippy::too_many_arguments)]
pub fn run_streaming(
    inputs: DifferenceInputs,
    segmentation: Option<SegmentationResult>,
    methods: &[Method],
    params: &Params,
    block: usize,
    queries: std::ops::Range<usize>,
    times: &mut StageTimes,
    mut sink: impl FnMut(StreamRows) -> Result<()> + Send,
) -> Result<Streamed> {
    check_streaming(methods, segmentation.as_ref(), block, params)?;
    let windows: Vec<Window> =
        methods.iter().map(|&method| method_window(method, segmentation.as_ref(), params.enhance.window)).collect();
    let source = BlockSource::new(inputs, params.difference.scale)?;
    let (raw, minima) = stream_blocks(&source, &windows, block, queries, params, times, &mut sink)?;
    let methods =
        methods.iter().zip(raw).zip(minima).map(|((&method, raw), min)| StreamedMethod { method, raw, min }).collect();
    Ok(Streamed { segmentation, methods })
}

/// The refusal of streaming with image-offset matching (streaming computes D with the plain
/// kernel, block by block).
pub fn streaming_with_offset() -> Error {
    use crate::setting::Setting;
    Error::InvalidSetting(crate::msg![
        Setting::BlockQueries,
        " (streaming) computes D with the plain kernel: it cannot be combined with ",
        Setting::OffsetSearch
    ])
}

/// The requests [`run_streaming`] refuses: a block of no query, image-offset matching, the
/// semantic method without the reference segmentation.
fn check_streaming(
    methods: &[Method],
    segmentation: Option<&SegmentationResult>,
    block: usize,
    params: &Params,
) -> Result<()> {
    use crate::setting::Setting;
    if block == 0 {
        return Err(Error::InvalidSetting(crate::msg![Setting::BlockQueries, " must be at least 1"]));
    }
    if params.difference.offset > 0 {
        return Err(streaming_with_offset());
    }
    if methods.contains(&Method::Semantic) && segmentation.is_none() {
        return Err(Error::InvalidParameter("the semantic method needs the reference segmentation".into()));
    }
    Ok(())
}

/// The difference matrix D block by block: both traversals packed for the tiled kernel of
/// [`crate::difference`] with the scale of D, or both sides' descriptors prepared for
/// [`crate::descriptor`].
enum BlockSource {
    Images { kernel: Kernel, reference: Packed, query: Packed, scale: DifferenceScale },
    Descriptors { reference: Prepared, query: Prepared, distance: Distance },
}

impl BlockSource {
    /// Packs (or prepares) both traversals; their images must be of one size, their
    /// descriptors of one length.
    fn new(inputs: DifferenceInputs, scale: DifferenceScale) -> Result<Self> {
        match inputs {
            DifferenceInputs::Images { reference, query } => {
                let kernel = Kernel::detect();
                let (reference, query) = (Packed::new(reference), Packed::new(query));
                if reference.count > 0 && query.count > 0 && reference.len != query.len {
                    return Err(Error::InvalidParameter("reference and query images differ in size".into()));
                }
                Ok(BlockSource::Images { kernel, reference, query, scale })
            }
            DifferenceInputs::Descriptors { reference, query, distance } => {
                if reference.dims != query.dims {
                    return Err(Error::InvalidParameter("reference and query descriptors differ in length".into()));
                }
                let (reference, query) = (Prepared::new(reference, distance), Prepared::new(query, distance));
                Ok(BlockSource::Descriptors { reference, query, distance })
            }
        }
    }

    /// (reference frames, query frames).
    fn counts(&self) -> (usize, usize) {
        match self {
            BlockSource::Images { reference, query, .. } => (reference.count, query.count),
            BlockSource::Descriptors { reference, query, .. } => (reference.frames(), query.frames()),
        }
    }

    /// The columns `q0 .. q0 + count` of D into `out` (`count` columns, every value written),
    /// their time added to `times.difference`.
    fn block_into(&self, q0: usize, count: usize, out: &mut [f32], times: &mut StageTimes) {
        let clock = std::time::Instant::now();
        match self {
            BlockSource::Images { kernel, reference, query, scale } => {
                assert_eq!(out.len(), reference.count * count);
                difference_block_into(*kernel, reference, query, q0, *scale, out);
            }
            BlockSource::Descriptors { reference, query, distance } => {
                out.copy_from_slice(&distance_block(reference, query, *distance, q0, count).data);
            }
        }
        times.difference += clock.elapsed();
    }
}

/// The one pass of [`run_streaming`] over the queries `queries` and their context: each block of
/// D, its z-scores per method (their minimum kept), the last ds columns kept, the search of the
/// queries whose sequence is complete, handed to `sink` in query order (on a thread of its own,
/// while the next block's D is computed: the same calls with the same rows, in the same order).
/// Returns every method's search before the shift and its minimum z-score.
fn stream_blocks(
    source: &BlockSource,
    windows: &[Window],
    block: usize,
    queries: std::ops::Range<usize>,
    params: &Params,
    times: &mut StageTimes,
    sink: &mut (impl FnMut(StreamRows) -> Result<()> + Send),
) -> Result<(Vec<Unshifted>, Vec<f64>)> {
    let ((n, m), e) = (source.counts(), &params.enhance);
    let h = effective_ds(params.search.ds) / 2;
    let (first, last) = (queries.start.min(m), queries.end.min(m));
    // The columns the searches of `queries` read: h on each side.
    let (lo, hi) = (first.saturating_sub(h), (last + h).min(m));
    let mut dcols = Columns::new(n, lo);
    let mut zcols: Vec<Columns> = windows.iter().map(|_| Columns::new(n, lo)).collect();
    let mut all: Vec<Unshifted> = windows.iter().map(|_| Unshifted::default()).collect();
    let mut minima = vec![f64::INFINITY; windows.len()];
    let mut done = first;
    if first == last {
        return Ok((all, minima));
    }
    // The columns D is written into while the sink reads `dcols`: the buffer of the window
    // before, reused.
    let mut spare = Vec::new();
    // The queries searched last (and where their matches start in `all`), handed to `sink` while
    // the next block's D is computed: the sink reads the kept columns, D goes to the next window.
    let mut pending: Option<(std::ops::Range<usize>, usize)> = None;
    for q0 in (lo..hi).step_by(block) {
        let count = block.min(hi - q0);
        // Once the searched queries are written, the next searches read the columns from done - h.
        let keep = if pending.is_some() { done.saturating_sub(h) } else { dcols.col0 };
        let mut next = dcols.successor(keep, count, std::mem::take(&mut spare));
        let rows = pending.take().map(|(queries, start)| stream_rows(queries, start, &dcols, &zcols, &all));
        let written = std::thread::scope(|scope| {
            let handle = rows.map(|rows| {
                let sink = &mut *sink;
                scope.spawn(move || {
                    let clock = std::time::Instant::now();
                    (sink(rows), clock.elapsed())
                })
            });
            source.block_into(q0, count, next.last_mut(count), times);
            handle.map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
        });
        if let Some((result, elapsed)) = written {
            result?;
            times.write += elapsed;
        }
        spare = std::mem::replace(&mut dcols, next).m.data;
        let clock = std::time::Instant::now();
        for ((cols, &w), min) in zcols.iter_mut().zip(windows).zip(minima.iter_mut()) {
            let z = cols.advance(keep, count);
            *min = min.min(z_scores_into(dcols.last(count), n, w, e.zero_variance, e.arithmetic, z));
        }
        times.enhance += clock.elapsed();
        let end = q0 + count;
        // Queries whose columns q - h ..= q + h are all in (or past the end of the traversal).
        let ready = if end == hi { last } else { end.saturating_sub(h).min(last) };
        if ready <= done {
            continue;
        }
        let start = all[0].matches.len();
        search_ready(&zcols, m, done..ready, &params.search, &mut all, times);
        pending = Some((done..ready, start));
        done = ready;
    }
    if let Some((queries, start)) = pending {
        let clock = std::time::Instant::now();
        sink(stream_rows(queries, start, &dcols, &zcols, &all))?;
        times.write += clock.elapsed();
    }
    Ok((all, minima))
}

/// What `sink` gets for the searched queries `queries`, whose matches start at `start` in `all`.
fn stream_rows<'a>(
    queries: std::ops::Range<usize>,
    start: usize,
    dcols: &'a Columns,
    zcols: &'a [Columns],
    all: &'a [Unshifted],
) -> StreamRows<'a> {
    StreamRows {
        queries,
        col0: dcols.col0,
        difference: &dcols.m,
        z: zcols.iter().map(|c| &c.m).collect(),
        matches: all.iter().map(|v| &v.matches[start..]).collect(),
    }
}

/// The sequence search of the queries `ready` on each method's z-score columns (before the
/// shift), appended to that method's search; its time added to `times.search`.
fn search_ready(
    zcols: &[Columns],
    m: usize,
    ready: std::ops::Range<usize>,
    params: &SearchParams,
    all: &mut [Unshifted],
    times: &mut StageTimes,
) {
    let clock = std::time::Instant::now();
    for (cols, found) in zcols.iter().zip(all.iter_mut()) {
        found.extend(search_columns(&cols.m, cols.col0, m, ready.clone(), params));
    }
    times.search += clock.elapsed();
}
