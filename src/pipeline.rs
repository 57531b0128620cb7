//! The whole offline run on plain data: preprocess -> difference matrix -> segmentation ->
//! contrast enhancement -> sequence search. No MCAP or Rerun in here.

use crate::difference::difference_matrix;
use crate::enhance::{enhance, Window};
use crate::error::{Error, Result};
use crate::params::Params;
use crate::search::search;
use crate::segment::{hmm, merge_short_runs, segments_from_labels};
use crate::types::{GreyImage, Match, Matrix, Method, Segment};

/// The HMM segmentation of the reference traversal, as the outputs need it.
#[derive(Debug, Clone)]
pub struct SegmentationResult {
    /// Number of HMM states N.
    pub n_states: usize,
    /// Posterior-argmax label of every reference frame (paper Eq. 7).
    pub labels: Vec<usize>,
    /// The posterior probability of that label, per reference frame.
    pub posterior: Vec<f64>,
    /// Maximal runs of one label.
    pub segments: Vec<Segment>,
    /// Final log-likelihood of the fitted model.
    pub log_likelihood: f64,
    /// Per state, the attribute means (N x D, row-major), to name the segments.
    pub means: Vec<f64>,
    pub n_attributes: usize,
    /// `--states auto`: every N tried, in order (empty for a fixed N).
    pub model_selection: Vec<StateCandidate>,
    /// How many frames `--min-segment` relabelled.
    pub merged_frames: usize,
}

/// One N tried by `--states auto`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateCandidate {
    pub n_states: usize,
    pub bic: f64,
    pub log_likelihood: f64,
    /// The shortest run of the posterior-argmax labels (before merging).
    pub shortest_run: usize,
}

/// Chooses N for `--states auto`: fits N = 1..=`max_states` (each with the usual restarts) and
/// takes the lowest BIC among N = 1..=cap, where cap is the largest N whose labels have no run
/// shorter than `min_len` (N = 1 always qualifies). Stops early when a fit fails for lack of frames.
pub fn choose_states(
    x: &[f64],
    t: usize,
    d: usize,
    params: &hmm::HmmParams,
    max_states: usize,
    min_len: usize,
) -> Result<(hmm::HmmFit, Vec<StateCandidate>)> {
    let mut fits = Vec::new();
    let mut table = Vec::new();
    for n in 1..=max_states.max(1) {
        let fit = match hmm::fit(x, t, d, &hmm::HmmParams { n_states: n, ..params.clone() }) {
            Ok(f) => f,
            Err(e) if n == 1 => return Err(e.into()),
            Err(e) => {
                log::info!("--states auto: stopping at N = {n}: {e}");
                break;
            }
        };
        let shortest_run = segments_from_labels(&fit.labels).iter().map(|s| s.len()).min().unwrap_or(0);
        table.push(StateCandidate {
            n_states: n,
            bic: hmm::bic(&fit, t),
            log_likelihood: fit.log_likelihood,
            shortest_run,
        });
        fits.push(fit);
    }
    let cap =
        table.iter().filter(|c| c.n_states == 1 || c.shortest_run >= min_len).map(|c| c.n_states).max().unwrap_or(1);
    let best = table[..cap].iter().enumerate().min_by(|a, b| a.1.bic.total_cmp(&b.1.bic)).map_or(0, |(k, _)| k);
    for c in &table {
        log::info!(
            "--states auto: N = {}  BIC {:.1}  shortest run {}{}",
            c.n_states,
            c.bic,
            c.shortest_run,
            if c.n_states == best + 1 {
                "  <- chosen"
            } else if c.n_states > cap {
                "  (above the cap)"
            } else {
                ""
            }
        );
    }
    Ok((fits.swap_remove(best), table))
}

/// Enhanced matrix and matches of one method.
#[derive(Debug, Clone)]
pub struct MethodResult {
    pub method: Method,
    /// The contrast-enhanced difference matrix (after OpenSeqSLAM's global-minimum shift).
    pub enhanced: Matrix,
    /// One entry per query frame, in query order.
    pub matches: Vec<Match>,
}

/// Everything a run computes.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Raw difference matrix D (n reference x m query).
    pub difference: Matrix,
    /// Present when a method needed it (semantic).
    pub segmentation: Option<SegmentationResult>,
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
    pub values: &'a [f64],
    pub dims: usize,
}

/// Segment the reference traversal (paper Section III-B): Baum-Welch, posterior argmax, runs.
pub fn segment_reference(attributes: AttributeMatrix, params: &Params) -> Result<SegmentationResult> {
    let t = attributes.values.len() / attributes.dims.max(1);
    let min_len = params.min_segment();
    let (fit, model_selection) = if params.segment.auto_states {
        let hp = params.segment.hmm();
        choose_states(attributes.values, t, attributes.dims, &hp, params.segment.max_states, min_len)?
    } else {
        (hmm::fit(attributes.values, t, attributes.dims, &params.segment.hmm())?, Vec::new())
    };
    let n = fit.model.n_states;
    let labels = merge_short_runs(&fit.labels, &fit.posteriors, n, min_len);
    let merged_frames = labels.iter().zip(&fit.labels).filter(|(a, b)| a != b).count();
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

/// Stages 2-5 on preprocessed frames. `attributes` is needed only by [`Method::Semantic`].
pub fn run_pipeline(
    reference: &[Vec<u8>],
    query: &[Vec<u8>],
    attributes: Option<AttributeMatrix>,
    methods: &[Method],
    params: &Params,
) -> Result<RunResult> {
    let clock = std::time::Instant::now();
    let difference = difference_matrix(reference, query, params.difference.scale);
    log::info!("difference matrix {}x{}: {:.2?}", reference.len(), query.len(), clock.elapsed());
    let segmentation = if methods.contains(&Method::Semantic) {
        let attrs = attributes
            .ok_or_else(|| Error::InvalidParameter("the semantic method needs reference attributes".into()))?;
        let clock = std::time::Instant::now();
        let s = segment_reference(attrs, params)?;
        log::info!("HMM segmentation ({} states, {} segments): {:.2?}", s.n_states, s.segments.len(), clock.elapsed());
        Some(s)
    } else {
        None
    };
    let methods = methods
        .iter()
        .map(|&method| {
            let window = method_window(method, segmentation.as_ref(), params.enhance.window);
            let clock = std::time::Instant::now();
            let enhanced = enhance(&difference, window, params.enhance.zero_variance, params.enhance.arithmetic);
            log::info!("{}: contrast enhancement {:.2?}", method.name(), clock.elapsed());
            let clock = std::time::Instant::now();
            let matches = search(&enhanced, &params.search);
            log::info!("{}: sequence search {:.2?}", method.name(), clock.elapsed());
            MethodResult { method, enhanced, matches }
        })
        .collect();
    Ok(RunResult { difference, segmentation, methods })
}
