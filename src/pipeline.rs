//! The whole offline run on plain data: preprocess -> difference matrix -> segmentation ->
//! contrast enhancement -> sequence search. No MCAP or Rerun in here.

use crate::descriptor::{distance_block, Descriptors, Distance, Prepared};
use crate::difference::{difference_block, difference_matrix, Kernel, Packed};
use crate::enhance::{enhance, enhance_shifted, z_minimum, Window};
use crate::error::{Error, Result};
use crate::params::{DifferenceScale, EnhanceParams, Params, SearchParams};
use crate::search::{effective_ds, search_columns, search_full, Searched};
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
    /// The contrast-enhanced difference matrix (after OpenSeqSLAM's global-minimum shift).
    pub enhanced: Matrix,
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
        let clock = std::time::Instant::now();
        let enhanced = enhance(&difference, window, params.enhance.zero_variance, params.enhance.arithmetic);
        times.enhance += clock.elapsed();
        log::info!("{}: contrast enhancement {:.2?}", method.name(), clock.elapsed());
        let clock = std::time::Instant::now();
        let Searched { matches, candidates } = search_full(&enhanced, &params.search);
        times.search += clock.elapsed();
        log::info!("{}: sequence search {:.2?}", method.name(), clock.elapsed());
        results.push(MethodResult { method, enhanced, matches, candidates });
    }
    PipelineResult { difference, segmentation, methods: results }
}

/// The rows the streaming mode hands to its sink: for the queries `queries` (global indices),
/// their difference rows, enhanced rows (one per method) and matches. `difference` and
/// `enhanced` hold the columns `col0 ..` of the whole matrices.
pub struct StreamRows<'a> {
    /// The queries of this block (global indices).
    pub queries: std::ops::Range<usize>,
    /// The global index of the first column held by `difference` and `enhanced`.
    pub col0: usize,
    /// Difference columns `col0 ..`.
    pub difference: &'a Matrix,
    /// Per method, enhanced columns `col0 ..`.
    pub enhanced: Vec<&'a Matrix>,
    /// Per method, the matches of `queries`, in order.
    pub matches: Vec<&'a [Match]>,
    /// Per method, the candidates of `queries`, in order.
    pub candidates: Vec<&'a [Vec<Candidate>]>,
}

impl StreamRows<'_> {
    /// The difference row of global query `q` (one of `queries`).
    pub fn difference_row(&self, q: usize) -> &[f32] {
        self.difference.column(q - self.col0)
    }
    /// The enhanced row of global query `q` for the `method`-th method.
    pub fn enhanced_row(&self, method: usize, q: usize) -> &[f32] {
        self.enhanced[method].column(q - self.col0)
    }
}

/// Columns `col0 .. col0 + n_query` of a query-major matrix, growing at the right and trimmed
/// at the left: the streaming mode's window over D or an enhanced matrix.
struct Columns {
    col0: usize,
    m: Matrix,
}

impl Columns {
    fn new(n: usize) -> Self {
        Columns { col0: 0, m: Matrix::zeros(n, 0) }
    }
    fn push(&mut self, block: &Matrix) {
        self.m.data.extend_from_slice(&block.data);
        self.m.n_query += block.n_query;
    }
    /// Drop the columns before `keep_from`.
    fn trim(&mut self, keep_from: usize) {
        let k = keep_from.saturating_sub(self.col0).min(self.m.n_query);
        self.m.data.drain(..k * self.m.n_ref);
        self.m.n_query -= k;
        self.col0 += k;
    }
}

/// Stages 2-5 in streaming mode: D is computed in blocks of `block` queries and never held
/// whole, so memory grows with n x (ds + block) rather than n x m.
///
/// Two passes over D: the first computes each block's enhanced z-scores only for OpenSeqSLAM's
/// global minimum (`DD - min(DD(:))`, which every match depends on); the second recomputes the
/// block, enhances it with that shift, keeps the last ds columns for the sequence search and
/// hands every query whose sequence is complete to `sink`, in query order. Rows and matches are
/// bit-identical to [`run_pipeline`]'s. The returned [`PipelineResult`] has the matches and the
/// segmentation but empty matrices. `segmentation` ([`segment_reference`]) is needed only by
/// [`Method::Semantic`].
#[allow(clippy::too_many_arguments)]
pub fn run_streaming(
    inputs: DifferenceInputs,
    segmentation: Option<SegmentationResult>,
    methods: &[Method],
    params: &Params,
    block: usize,
    times: &mut StageTimes,
    mut sink: impl FnMut(StreamRows) -> Result<()>,
) -> Result<PipelineResult> {
    check_streaming(methods, segmentation.as_ref(), block, params)?;
    let windows: Vec<Window> =
        methods.iter().map(|&method| method_window(method, segmentation.as_ref(), params.enhance.window)).collect();
    let source = BlockSource::new(inputs, params.difference.scale)?;
    let blocks = source.blocks(block);
    let shifts = z_shifts(&source, &blocks, &windows, &params.enhance, times);
    let all = enhance_and_search_blocks(&source, &blocks, &windows, &shifts, params, times, &mut sink)?;
    let methods = methods
        .iter()
        .zip(all)
        .map(|(&method, Searched { matches, candidates })| MethodResult {
            method,
            enhanced: Matrix::zeros(0, 0),
            matches,
            candidates,
        })
        .collect();
    Ok(PipelineResult { difference: Matrix::zeros(0, 0), segmentation, methods })
}

/// The requests [`run_streaming`] refuses: a block of no query, the semantic method without the
/// reference segmentation.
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

    /// The blocks of at most `block` queries, `(first query, count)`, in query order.
    fn blocks(&self, block: usize) -> Vec<(usize, usize)> {
        let m = self.counts().1;
        (0..m).step_by(block).map(|q0| (q0, block.min(m - q0))).collect()
    }

    /// The columns `q0 .. q0 + count` of D, their time added to `times.difference`.
    fn block(&self, q0: usize, count: usize, times: &mut StageTimes) -> Matrix {
        let clock = std::time::Instant::now();
        let d = match self {
            BlockSource::Images { kernel, reference, query, scale } => {
                difference_block(*kernel, reference, query, q0, count, *scale)
            }
            BlockSource::Descriptors { reference, query, distance } => {
                distance_block(reference, query, *distance, q0, count)
            }
        };
        times.difference += clock.elapsed();
        d
    }
}

/// Pass 1 of [`run_streaming`]: per method, OpenSeqSLAM's global minimum of the enhanced
/// z-scores over all blocks (the shift of `DD - min(DD(:))`, 0 when no z-score is finite).
fn z_shifts(
    source: &BlockSource,
    blocks: &[(usize, usize)],
    windows: &[Window],
    e: &EnhanceParams,
    times: &mut StageTimes,
) -> Vec<f64> {
    let mut minima = vec![f64::INFINITY; windows.len()];
    for &(q0, count) in blocks {
        let d = source.block(q0, count, times);
        let clock = std::time::Instant::now();
        for (min, &w) in minima.iter_mut().zip(windows) {
            *min = min.min(z_minimum(&d, w, e.zero_variance, e.arithmetic));
        }
        times.enhance += clock.elapsed();
    }
    minima.iter().map(|&v| if v.is_finite() { v } else { 0.0 }).collect()
}

/// Pass 2 of [`run_streaming`]: recomputes each block of D, enhances it with the method's
/// `shifts`, keeps the last ds columns, searches the queries whose sequence is complete and
/// hands them to `sink`, in query order. Returns every method's matches and candidates.
fn enhance_and_search_blocks(
    source: &BlockSource,
    blocks: &[(usize, usize)],
    windows: &[Window],
    shifts: &[f64],
    params: &Params,
    times: &mut StageTimes,
    sink: &mut impl FnMut(StreamRows) -> Result<()>,
) -> Result<Vec<Searched>> {
    let ((n, m), e) = (source.counts(), &params.enhance);
    let h = effective_ds(params.search.ds) / 2;
    let mut dcols = Columns::new(n);
    let mut ecols: Vec<Columns> = windows.iter().map(|_| Columns::new(n)).collect();
    let mut all: Vec<Searched> = windows.iter().map(|_| Searched::default()).collect();
    let mut done = 0;
    for &(q0, count) in blocks {
        let d = source.block(q0, count, times);
        let clock = std::time::Instant::now();
        for ((cols, &w), &shift) in ecols.iter_mut().zip(windows).zip(shifts) {
            cols.push(&enhance_shifted(&d, w, e.zero_variance, e.arithmetic, shift));
        }
        times.enhance += clock.elapsed();
        dcols.push(&d);
        let end = q0 + count;
        // Queries whose columns q - h ..= q + h are all in (or past the end of the traversal).
        let ready = if end == m { m } else { end.saturating_sub(h) };
        if ready <= done {
            continue;
        }
        let start = all[0].matches.len();
        search_ready(&ecols, m, done..ready, &params.search, &mut all, times);
        let clock = std::time::Instant::now();
        sink(StreamRows {
            queries: done..ready,
            col0: dcols.col0,
            difference: &dcols.m,
            enhanced: ecols.iter().map(|c| &c.m).collect(),
            matches: all.iter().map(|v| &v.matches[start..]).collect(),
            candidates: all.iter().map(|v| &v.candidates[start..]).collect(),
        })?;
        times.write += clock.elapsed();
        done = ready;
        // Keep the columns the next searches read: from done - h on.
        dcols.trim(done.saturating_sub(h));
        for c in &mut ecols {
            c.trim(done.saturating_sub(h));
        }
    }
    Ok(all)
}

/// The sequence search of the queries `ready` on each method's enhanced columns, appended to
/// that method's matches and candidates; its time added to `times.search`.
fn search_ready(
    ecols: &[Columns],
    m: usize,
    ready: std::ops::Range<usize>,
    params: &SearchParams,
    all: &mut [Searched],
    times: &mut StageTimes,
) {
    let clock = std::time::Instant::now();
    for (cols, found) in ecols.iter().zip(all.iter_mut()) {
        let Searched { matches, candidates } = search_columns(&cols.m, cols.col0, m, ready.clone(), params);
        found.matches.extend(matches);
        found.candidates.extend(candidates);
    }
    times.search += clock.elapsed();
}
