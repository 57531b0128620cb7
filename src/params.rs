//! Parameters of every stage, and the two presets.
//!
//! `paper` follows Garg et al. 2017, Table I; `openseqslam` reproduces OpenSeqSLAM 2013
//! (`matlab/defaultParameters.m`) exactly, quirks included. Each field says where its default
//! comes from. [`Params::validate`] is the one place parameters are checked; the stages trust
//! what they are given.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::msg;
use crate::segment::hmm::HmmParams;
pub use crate::segment::hmm::VarianceRule;
use crate::setting::{Message, Setting};

/// Default `--min-segment`: runs of 1-3 frames are flicker.
pub const DEFAULT_MIN_SEGMENT: usize = 4;

/// Default `--candidates`: the sequence candidates kept per query, enough for `semseq eval`'s
/// Recall@K up to K = 20 ([`crate::evaluate::RECALL_KS`]).
pub const DEFAULT_CANDIDATES: usize = 20;

/// The most `--candidates` accepted (a bound on the output size, 20 KiB of JSON per query).
pub const MAX_CANDIDATES: usize = 1000;

/// Named parameter sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Garg et al., IROS 2017, Table I (the default).
    Paper,
    /// OpenSeqSLAM 2013 (Sünderhauf), `defaultParameters.m`, reproduced exactly.
    Openseqslam,
}

/// `ALL`, `name()` and a [`FromStr`](std::str::FromStr) that parses the names, for an enum of
/// named choices: one definition per enum, which a front end (the CLI) parses with.
macro_rules! named_choices {
    ($ty:ident { $($var:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// Every value, in the order a front end lists them.
            pub const ALL: &'static [$ty] = &[$($ty::$var),+];

            /// The value's name, what [`FromStr`](std::str::FromStr) parses.
            pub fn name(self) -> &'static str {
                match self {
                    $($ty::$var => $name),+
                }
            }
        }

        impl std::str::FromStr for $ty {
            type Err = String;

            fn from_str(s: &str) -> std::result::Result<Self, String> {
                $ty::ALL.iter().copied().find(|v| v.name() == s).ok_or_else(|| {
                    let names: Vec<_> = $ty::ALL.iter().map(|v| v.name()).collect();
                    format!("{s:?}: expected one of {}", names.join(", "))
                })
            }
        }
    };
}

named_choices!(Preset { Paper => "paper", Openseqslam => "openseqslam" });
named_choices!(NormMode { ZScore => "zscore", MinMax => "minmax" });
named_choices!(DifferenceScale { ReferenceCount => "reference-count", PixelCount => "pixel-count" });
named_choices!(ZeroVariance { Nan => "nan", Zero => "zero" });
named_choices!(Arithmetic { Single => "single", Double => "double" });
named_choices!(ReportedIndex { OpenSeqSlam => "openseqslam", TrajectoryCentre => "trajectory-centre" });
named_choices!(Decoding { Posterior => "posterior", Viterbi => "viterbi" });
named_choices!(VarianceRule { Hmmlearn => "hmmlearn", Murphy => "murphy" });

/// How the fitted HMM labels the reference frames (before short runs are merged).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decoding {
    /// The state of highest posterior probability per frame (forward-backward; the default,
    /// whose posteriors the merge of short runs and the sidecar use too).
    #[default]
    Posterior,
    /// The most likely state sequence as a whole (Viterbi; the paper's "most likely hidden
    /// state sequence").
    Viterbi,
}

/// How a patch is normalised (OpenSeqSLAM `patchNormalize.m`, `normalization.mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormMode {
    /// mode 1: `127 + round((p - mean(p)) / std(p))`, std with N-1.
    ZScore,
    /// mode 0: `round(255 * (p - min) / (max - min))`.
    MinMax,
}

/// Stage 1: grey conversion, resize, crop, patch normalisation (`doPreprocessing.m`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PreprocessParams {
    /// Target width after resizing. 64: paper Table I and OpenSeqSLAM `downsample.size = [32 64]`.
    pub width: usize,
    /// Target height after resizing. 32: as above.
    pub height: usize,
    /// Optional crop `[x0, y0, x1, y1]`, inclusive pixel indices after resizing (0-based here;
    /// OpenSeqSLAM's `params.preprocessing.crop` is the same rectangle 1-based). Default none.
    pub crop: Option<[usize; 4]>,
    /// Patch side P. Paper Table I: 4. OpenSeqSLAM `normalization.sideLength`: 8.
    pub patch_size: usize,
    /// OpenSeqSLAM `normalization.mode` 1 (z-score) in both presets.
    pub norm_mode: NormMode,
}

impl PreprocessParams {
    /// The size (width, height) of the images D compares: the crop's when there is one, else the
    /// resize target.
    pub fn output_size(&self) -> (usize, usize) {
        match self.crop {
            Some([x0, y0, x1, y1]) => ((x1 + 1).saturating_sub(x0), (y1 + 1).saturating_sub(y0)),
            None => (self.width, self.height),
        }
    }
}

/// What a difference is divided by (OpenSeqSLAM `doDifferenceMatrix.m`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DifferenceScale {
    /// OpenSeqSLAM 2013: `sum(abs(d)) / n` with n the number of REFERENCE images (a quirk).
    ReferenceCount,
    /// Mean absolute difference per pixel (OpenSeqSLAM2). The scale cancels in the z-score of
    /// the enhancement, so this changes only how D reads.
    PixelCount,
}

/// Stage 2: the difference matrix.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DifferenceParams {
    /// The divisor of every difference.
    pub scale: DifferenceScale,
    /// Image-offset matching (`--offset-search PX`): each pair compared over horizontal shifts
    /// of up to this many pixels, the smallest difference kept
    /// ([`crate::difference::difference_matrix_offset`]). Default 0 (off, both presets);
    /// recorded in the run's parameters only when on.
    #[serde(skip_serializing_if = "is_default")]
    pub offset: usize,
}

/// What a zero-variance normalisation window gives (with [`Arithmetic::Double`]; in `Single`
/// only an exact 0/0 is degenerate, see [`crate::enhance`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ZeroVariance {
    /// OpenSeqSLAM: 0/0 = NaN; the search then skips trajectories through it (MATLAB's `min`
    /// ignores NaN).
    Nan,
    /// The frame is exactly average in its window: z = 0 (paper preset; see docs/fidelity.md).
    Zero,
}

/// Precision of the window statistics of the contrast enhancement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Arithmetic {
    /// f64 throughout (paper preset).
    Double,
    /// As MATLAB/Octave on OpenSeqSLAM's `single` D: sequential single-precision sums.
    Single,
}

/// Stage 3: contrast enhancement (`doContrastEnhancement.m`; paper Eq. 10-11).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnhanceParams {
    /// Window R for `vanilla`: rows `i - R/2 ..= i + R/2`, truncated at the ends.
    /// Paper Table I and OpenSeqSLAM `contrastEnhancement.R`: 10.
    pub window: usize,
    /// Value of a zero-variance window, and of a one-frame semantic segment.
    pub zero_variance: ZeroVariance,
    /// `single` for the openseqslam preset (MATLAB on `single` data), `double` for paper.
    pub arithmetic: Arithmetic,
}

/// Which reference index a match reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReportedIndex {
    /// OpenSeqSLAM: trajectory start + ds/2, the centre assuming speed 1; may exceed n - 1.
    OpenSeqSlam,
    /// The reference frame the best trajectory passes through at the query frame itself:
    /// start + floor(ds/2 * v_best). `None` when it would lie past the last reference frame.
    TrajectoryCentre,
}

/// Stage 5: the sequence search (`doFindMatches.m`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SearchParams {
    /// Sequence length ds as given. Paper Table I: 15. OpenSeqSLAM `matching.ds`: 10.
    /// OpenSeqSLAM rounds it up to even (`ds + mod(ds, 2)`) and uses ds + 1 query frames; both
    /// presets do, since the paper ran OpenSeqSLAM's search (15 -> 16).
    pub ds: usize,
    /// Lowest velocity. Paper Table I: 1 - 0.2; OpenSeqSLAM `matching.vmin`: 0.8.
    pub vmin: f64,
    /// Highest velocity. Paper Table I: 1 + 0.2; OpenSeqSLAM `matching.vmax`: 1.2.
    pub vmax: f64,
    /// Half-width of the window around the best start excluded when looking for the second best
    /// (`matching.Rwindow / 2`). OpenSeqSLAM: Rwindow 10 -> 5. Paper: "image matching offset
    /// +-10" read as this radius -> 10.
    pub exclusion_radius: usize,
    /// A match is accepted when its uniqueness ratio is at most this. OpenSeqSLAM demo: 0.9
    /// (both presets).
    pub threshold: f64,
    /// Which reference index a match reports (OpenSeqSLAM's or the trajectory's).
    pub reported_index: ReportedIndex,
    /// How many sequence candidates are kept per query (`--candidates`, the
    /// `/semseq/<method>/candidates` channel; 0: none, no channel): distinct places, best first
    /// ([`crate::search`]). Not in OpenSeqSLAM; default [`DEFAULT_CANDIDATES`] in both presets,
    /// recorded in the run's parameters only when not the default.
    #[serde(skip_serializing_if = "is_default_candidates")]
    pub candidates: usize,
}

fn is_default_candidates(v: &usize) -> bool {
    *v == DEFAULT_CANDIDATES
}

/// Stage 4: HMM segmentation of the reference attribute vectors.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentParams {
    /// Number of hidden states N when not `auto_states` (the paper chose N by hand per data set).
    /// Default 4.
    pub n_states: usize,
    /// Baum-Welch iterations at most (stops earlier when the gain is below max(1e-3, 1e-8 |L|),
    /// `../shared/docs/hmm-segmentation.md`). Default 100.
    pub max_iter: usize,
    /// Restarts of the whole fit from different k-means++ seeds, best log-likelihood kept. Default 3.
    pub restarts: usize,
    /// Seed of the deterministic initialisation. Default 2017.
    pub seed: u64,
    /// `--states auto`: choose N in 1..=`max_states` by the held-out log-likelihood on 5 folds of
    /// interleaved 20-frame blocks ([`crate::segment::select::DEFAULT_CRITERION`]; the paper names
    /// cross-validation, its ref. 22). `n_states` is then unused. Default true: it recovered the
    /// true number of categories where BIC over-picks on correlated frames and a minimum-run cap
    /// collapses to N = 1 (docs/pipeline.md, "Choosing N", `tools/segment_selection.rs`).
    pub auto_states: bool,
    /// Largest N tried by `--states auto`. Default 8.
    pub max_states: usize,
    /// Minimum segment length L (`--min-segment`): runs of the decoded labels shorter
    /// than L frames are flicker and are merged into a neighbour. `None`: [`DEFAULT_MIN_SEGMENT`]
    /// (4: 1-3 frame flicker goes, a real 5-6 frame place stays; docs/pipeline.md, "Short runs"). 0 or
    /// 1 = off.
    pub min_segment: Option<usize>,
    /// How the frames are labelled from the fit (`--hmm-decoding`). Default posterior argmax;
    /// recorded in the run's parameters only when it is not the default.
    #[serde(skip_serializing_if = "is_default")]
    pub decoding: Decoding,
    /// The M-step's variance update (`--hmm-variance-rule`): hmmlearn's (default) or Murphy's
    /// `mixgauss_Mstep` (docs/hmm-segmentation.md); recorded only when not the default.
    #[serde(skip_serializing_if = "is_default")]
    pub variance_rule: VarianceRule,
    /// The variance prior added in the M-step (`--hmm-covars-prior`; hmmlearn's `covars_prior`,
    /// Murphy's `cov_prior`). Default 0.01; recorded only when not the default.
    #[serde(skip_serializing_if = "is_default_covars_prior")]
    pub covars_prior: f64,
    /// The stopping rule's relative part (`--hmm-tol-rel`): Baum-Welch stops when the gain in
    /// log p(X) is below `max(1e-3, tol_rel * |L|)`. Default 1e-8; Murphy's `mhmm_em` stops on a
    /// relative change of 1e-4, which `1e-4` approaches wherever 1e-4 |L| > 1e-3. Recorded only
    /// when not the default.
    #[serde(skip_serializing_if = "is_default_tol_rel")]
    pub tol_rel: f64,
}

fn is_default_tol_rel(v: &f64) -> bool {
    *v == HmmParams::default().tol_rel
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

fn is_default_covars_prior(v: &f64) -> bool {
    *v == HmmParams::default().covars_prior
}

/// Everything a run needs, validated by [`Params::validate`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Params {
    /// The preset these values started from (recorded in the run metadata).
    pub preset: Preset,
    /// Stage 1: grey, resize, crop, patch normalisation.
    pub preprocess: PreprocessParams,
    /// Stage 2: the difference matrix.
    pub difference: DifferenceParams,
    /// Stage 3: contrast enhancement.
    pub enhance: EnhanceParams,
    /// Stage 5: the sequence search.
    pub search: SearchParams,
    /// Stage 4: the HMM segmentation of the reference attributes.
    pub segment: SegmentParams,
    /// Keep every N-th image of each traversal (the paper used every 10th to 200th video frame).
    pub every: usize,
    /// Ground-truth tolerance in reference frames (paper: +-5).
    pub tolerance: usize,
}

impl Params {
    /// The values of `preset` (each field's doc says where its default comes from).
    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Paper => Params {
                preset,
                preprocess: PreprocessParams {
                    width: 64,
                    height: 32,
                    crop: None,
                    patch_size: 4,
                    norm_mode: NormMode::ZScore,
                },
                difference: DifferenceParams { scale: DifferenceScale::PixelCount, offset: 0 },
                enhance: EnhanceParams {
                    window: 10,
                    zero_variance: ZeroVariance::Zero,
                    arithmetic: Arithmetic::Double,
                },
                search: SearchParams {
                    ds: 15,
                    vmin: 0.8,
                    vmax: 1.2,
                    exclusion_radius: 10,
                    threshold: 0.9,
                    reported_index: ReportedIndex::TrajectoryCentre,
                    candidates: DEFAULT_CANDIDATES,
                },
                segment: SegmentParams::default(),
                every: 1,
                tolerance: 5,
            },
            Preset::Openseqslam => Params {
                preset,
                preprocess: PreprocessParams {
                    width: 64,
                    height: 32,
                    crop: None,
                    patch_size: 8,
                    norm_mode: NormMode::ZScore,
                },
                difference: DifferenceParams { scale: DifferenceScale::ReferenceCount, offset: 0 },
                enhance: EnhanceParams { window: 10, zero_variance: ZeroVariance::Nan, arithmetic: Arithmetic::Single },
                search: SearchParams {
                    ds: 10,
                    vmin: 0.8,
                    vmax: 1.2,
                    exclusion_radius: 5,
                    threshold: 0.9,
                    reported_index: ReportedIndex::OpenSeqSlam,
                    candidates: DEFAULT_CANDIDATES,
                },
                segment: SegmentParams::default(),
                every: 1,
                tolerance: 5,
            },
        }
    }

    /// Check every parameter once; the stages rely on this.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: Message| Err(Error::InvalidSetting(m));
        let p = &self.preprocess;
        if p.width == 0 || p.height == 0 {
            return bad(format!("image size {}x{} must be positive", p.width, p.height).into());
        }
        if let Some([x0, y0, x1, y1]) = p.crop {
            if x0 > x1 || y0 > y1 || x1 >= p.width || y1 >= p.height {
                return bad(msg![
                    Setting::Crop,
                    format!(" {x0},{y0},{x1},{y1} must satisfy x0<=x1<{}, y0<=y1<{}", p.width, p.height)
                ]);
            }
        }
        let (w, h) = self.processed_size();
        if p.patch_size < 2 || p.patch_size > w.min(h) {
            return bad(msg![
                Setting::PatchSize,
                format!(" {} must be at least 2 and at most the smaller image side ({})", p.patch_size, w.min(h))
            ]);
        }
        if self.enhance.window < 2 {
            return bad(msg![Setting::Window, format!(" {} must be at least 2", self.enhance.window)]);
        }
        let s = &self.search;
        if s.ds < 1 {
            return bad(msg![Setting::Ds, " must be at least 1"]);
        }
        if !(s.vmin.is_finite() && s.vmax.is_finite() && s.vmin > 0.0 && s.vmin <= s.vmax) {
            return bad(msg![
                "velocities ",
                Setting::Vmin,
                format!(" {} ", s.vmin),
                Setting::Vmax,
                format!(" {} need 0 < vmin <= vmax", s.vmax)
            ]);
        }
        if !s.threshold.is_finite() || s.threshold < 0.0 {
            return bad(msg![Setting::Threshold, format!(" {} must be >= 0", s.threshold)]);
        }
        if s.candidates > MAX_CANDIDATES {
            return bad(msg![Setting::Candidates, format!(" {} must be at most {MAX_CANDIDATES}", s.candidates)]);
        }
        if self.segment.n_states == 0 {
            return bad(msg![Setting::States, " must be at least 1"]);
        }
        if self.segment.auto_states && self.segment.max_states == 0 {
            return bad(msg![Setting::MaxStates, " must be at least 1"]);
        }
        if self.segment.max_iter == 0 || self.segment.restarts == 0 {
            return bad(msg![Setting::HmmMaxIter, " and ", Setting::HmmRestarts, " must be at least 1"]);
        }
        if self.difference.offset > 0 && w * h * 255 >= 1 << 24 {
            return bad(msg![Setting::OffsetSearch, format!(" needs images of at most 65793 pixels, not {w}x{h}")]);
        }
        if self.difference.offset >= w {
            return bad(msg![
                Setting::OffsetSearch,
                format!(" {} must be smaller than the image width {w}", self.difference.offset)
            ]);
        }
        if !(self.segment.tol_rel.is_finite() && self.segment.tol_rel >= 0.0) {
            return bad(msg![Setting::HmmTolRel, format!(" must be finite and >= 0, not {}", self.segment.tol_rel)]);
        }
        if !(self.segment.covars_prior.is_finite() && self.segment.covars_prior >= 0.0) {
            return bad(msg![
                Setting::HmmCovarsPrior,
                format!(" must be finite and >= 0, not {}", self.segment.covars_prior)
            ]);
        }
        if self.every == 0 {
            return bad(msg![Setting::Every, " must be at least 1"]);
        }
        Ok(())
    }

    /// The minimum segment length L actually used (`min_segment`, else [`DEFAULT_MIN_SEGMENT`]).
    pub fn min_segment(&self) -> usize {
        self.segment.min_segment.unwrap_or(DEFAULT_MIN_SEGMENT)
    }

    /// Image size after resize and crop.
    pub fn processed_size(&self) -> (usize, usize) {
        self.preprocess.output_size()
    }
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams {
            n_states: 4,
            max_iter: 100,
            restarts: 3,
            seed: 2017,
            auto_states: true,
            max_states: 8,
            min_segment: None,
            decoding: Decoding::Posterior,
            variance_rule: VarianceRule::Hmmlearn,
            covars_prior: HmmParams::default().covars_prior,
            tol_rel: HmmParams::default().tol_rel,
        }
    }
}

impl SegmentParams {
    /// The HMM parameters these settings stand for.
    pub fn hmm(&self) -> HmmParams {
        HmmParams {
            n_states: self.n_states,
            max_iter: self.max_iter,
            restarts: self.restarts,
            seed: self.seed,
            variance_rule: self.variance_rule,
            covars_prior: self.covars_prior,
            tol_rel: self.tol_rel,
            ..HmmParams::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_choices_parse_their_names_and_nothing_else() {
        for &p in Preset::ALL {
            assert_eq!(p.name().parse::<Preset>(), Ok(p));
        }
        assert_eq!("trajectory-centre".parse::<ReportedIndex>(), Ok(ReportedIndex::TrajectoryCentre));
        assert_eq!("reference-count".parse::<DifferenceScale>(), Ok(DifferenceScale::ReferenceCount));
        assert_eq!("zscore".parse::<NormMode>(), Ok(NormMode::ZScore));
        let e = "Paper".parse::<Preset>().unwrap_err();
        assert_eq!(e, "\"Paper\": expected one of paper, openseqslam");
    }

    #[test]
    fn validation_names_the_field() {
        let mut p = Params::preset(Preset::Paper);
        p.search.ds = 0;
        assert_eq!(p.validate().unwrap_err().to_string(), "invalid parameter: search.ds must be at least 1");
    }
}
