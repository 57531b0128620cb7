//! Command-line arguments (clap derive) and their translation into a validated [`RunConfig`].

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::attributes::SourceKind;
use crate::error::{Error, Result};
use crate::params::{Arithmetic, DifferenceScale, NormMode, Params, Preset, ReportedIndex, ZeroVariance};
use crate::run::RunConfig;
use crate::types::Method;

#[derive(Debug, Parser)]
#[command(name = "semseq", version, about = "Semantic SeqSLAM over MCAP traversals (Garg et al., IROS 2017)")]
pub struct Cli {
    /// More log output on stderr (-v info, -vv debug).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Match a query traversal against a reference traversal and write the results.
    Run(RunArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    Semantic,
    Vanilla,
    Both,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PresetArg {
    /// Garg et al. 2017, Table I.
    Paper,
    /// OpenSeqSLAM 2013, exactly.
    Openseqslam,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum NormModeArg {
    /// OpenSeqSLAM mode 1: 127 + round(z).
    Zscore,
    /// OpenSeqSLAM mode 0: min..max -> 0..255.
    Minmax,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ArithmeticArg {
    Single,
    Double,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ZeroVarianceArg {
    Nan,
    Zero,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScaleArg {
    ReferenceCount,
    PixelCount,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReportedIndexArg {
    Openseqslam,
    TrajectoryCentre,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AttributesArg {
    /// The semseq.SceneAttributes channel of the reference recording.
    Recorded,
    /// Intensity histogram, contrast, gradient energy, edge density and brightness of the top and
    /// bottom halves, computed from the grey frames (a stand-in for CNN scene attributes).
    ImageStatistics,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The reference (database) traversal: an MCAP recording with images and scene attributes.
    #[arg(long, value_name = "REF.mcap")]
    pub reference: PathBuf,
    /// The query traversal: an MCAP recording with images.
    #[arg(long, value_name = "QUERY.mcap")]
    pub query: PathBuf,
    /// Output directory (created; refused if it exists, unless --force).
    #[arg(long, value_name = "OUT_DIR")]
    pub out: PathBuf,
    /// Which contrast enhancement: the HMM segment (semantic), the fixed window R (vanilla), or both.
    #[arg(long, value_enum, default_value = "both")]
    pub method: MethodArg,
    /// Parameter set; every parameter below overrides it.
    #[arg(long, value_enum, default_value = "paper")]
    pub preset: PresetArg,
    /// Image topic of both recordings (when a recording has more than one image channel).
    #[arg(long)]
    pub image_topic: Option<String>,
    /// Image topic of the reference recording.
    #[arg(long)]
    pub reference_image_topic: Option<String>,
    /// Image topic of the query recording.
    #[arg(long)]
    pub query_image_topic: Option<String>,
    /// Attribute topic of the reference (default: the channel with schema semseq.SceneAttributes).
    #[arg(long)]
    pub attribute_topic: Option<String>,
    /// Where the reference's scene attributes come from: the semseq.SceneAttributes channel
    /// (recorded), or a built-in stand-in computed from the images (image-statistics).
    #[arg(long, value_enum, default_value = "recorded")]
    pub attributes: AttributesArg,
    /// Keep every N-th image of each traversal.
    #[arg(long, value_name = "N")]
    pub every: Option<usize>,
    /// Number of HMM states N, or `auto`: BIC over 1..=--max-states capped by --min-segment.
    #[arg(long, value_name = "N|auto", value_parser = parse_states)]
    pub states: Option<StatesArg>,
    /// Largest N tried by --states auto.
    #[arg(long, value_name = "N")]
    pub max_states: Option<usize>,
    /// Minimum segment length L: shorter runs are merged into the neighbour with more posterior
    /// mass, and --states auto only takes N whose runs are all at least L (default: effective ds; 0 = off).
    #[arg(long, value_name = "L")]
    pub min_segment: Option<usize>,
    /// Seed of the HMM's deterministic initialisation.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Baum-Welch iterations at most.
    #[arg(long, value_name = "N")]
    pub hmm_max_iter: Option<usize>,
    /// Restarts of the whole HMM fit (the best log-likelihood is kept).
    #[arg(long, value_name = "N")]
    pub hmm_restarts: Option<usize>,
    /// Target image width after resizing.
    #[arg(long)]
    pub width: Option<usize>,
    /// Target image height after resizing.
    #[arg(long)]
    pub height: Option<usize>,
    /// Crop after resizing: x0,y0,x1,y1 (inclusive, 0-based).
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = parse_crop)]
    pub crop: Option<[usize; 4]>,
    /// Patch normalisation side P.
    #[arg(long, value_name = "P")]
    pub patch_size: Option<usize>,
    /// Patch normalisation mode.
    #[arg(long, value_enum)]
    pub norm_mode: Option<NormModeArg>,
    /// Precision of the contrast-enhancement window statistics.
    #[arg(long, value_enum)]
    pub arithmetic: Option<ArithmeticArg>,
    /// Contrast-enhancement window R (vanilla).
    #[arg(long, value_name = "R")]
    pub window: Option<usize>,
    /// What a zero-variance window gives.
    #[arg(long, value_enum)]
    pub zero_variance: Option<ZeroVarianceArg>,
    /// What the difference matrix is divided by.
    #[arg(long, value_enum)]
    pub difference_scale: Option<ScaleArg>,
    /// Sequence length ds (rounded up to even, as OpenSeqSLAM does).
    #[arg(long)]
    pub ds: Option<usize>,
    /// Lowest trajectory velocity.
    #[arg(long)]
    pub vmin: Option<f64>,
    /// Highest trajectory velocity.
    #[arg(long)]
    pub vmax: Option<f64>,
    /// Half-width of the window excluded around the best match for the uniqueness ratio (Rwindow/2).
    #[arg(long)]
    pub exclusion_radius: Option<usize>,
    /// Accept a match when its uniqueness ratio is at most this.
    #[arg(long)]
    pub threshold: Option<f64>,
    /// Which reference index a match reports.
    #[arg(long, value_enum)]
    pub reported_index: Option<ReportedIndexArg>,
    /// Ground truth CSV (query_index,reference_index, or query_index then a space-separated list).
    #[arg(long, value_name = "CSV")]
    pub ground_truth: Option<PathBuf>,
    /// A match is correct within this many reference frames.
    #[arg(long)]
    pub tolerance: Option<usize>,
    /// Write full copies of the inputs with the derived channels added, instead of sidecars.
    #[arg(long)]
    pub embed: bool,
    /// Do not write the Rerun recording.
    #[arg(long)]
    pub no_rrd: bool,
    /// Replace OUT_DIR if it exists (only once the new one is complete).
    #[arg(long)]
    pub force: bool,
}

/// `--states`: a number of states, or `auto`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatesArg {
    Fixed(usize),
    Auto,
}

fn parse_states(s: &str) -> std::result::Result<StatesArg, String> {
    if s.eq_ignore_ascii_case("auto") {
        return Ok(StatesArg::Auto);
    }
    s.trim().parse::<usize>().map(StatesArg::Fixed).map_err(|_| format!("{s:?}: expected a number of states or `auto`"))
}

fn parse_crop(s: &str) -> std::result::Result<[usize; 4], String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|x| x.trim().parse::<usize>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("{s:?}: expected four non-negative integers x0,y0,x1,y1"))?;
    <[usize; 4]>::try_from(v).map_err(|_| format!("{s:?}: expected exactly four numbers x0,y0,x1,y1"))
}

impl RunArgs {
    /// The checked configuration these arguments stand for.
    pub fn into_config(self) -> Result<RunConfig> {
        let mut p = Params::preset(match self.preset {
            PresetArg::Paper => Preset::Paper,
            PresetArg::Openseqslam => Preset::Openseqslam,
        });
        macro_rules! set {
            ($opt:expr, $field:expr) => {
                if let Some(v) = $opt {
                    $field = v;
                }
            };
        }
        set!(self.every, p.every);
        match self.states {
            Some(StatesArg::Fixed(n)) => {
                p.segment.n_states = n;
                p.segment.auto_states = false;
            }
            Some(StatesArg::Auto) => p.segment.auto_states = true,
            None => {}
        }
        set!(self.max_states, p.segment.max_states);
        if self.min_segment.is_some() {
            p.segment.min_segment = self.min_segment;
        }
        set!(self.seed, p.segment.seed);
        set!(self.hmm_max_iter, p.segment.max_iter);
        set!(self.hmm_restarts, p.segment.restarts);
        if let Some(m) = self.norm_mode {
            p.preprocess.norm_mode = match m {
                NormModeArg::Zscore => NormMode::ZScore,
                NormModeArg::Minmax => NormMode::MinMax,
            };
        }
        if let Some(a) = self.arithmetic {
            p.enhance.arithmetic = match a {
                ArithmeticArg::Single => Arithmetic::Single,
                ArithmeticArg::Double => Arithmetic::Double,
            };
        }
        set!(self.width, p.preprocess.width);
        set!(self.height, p.preprocess.height);
        set!(self.patch_size, p.preprocess.patch_size);
        set!(self.window, p.enhance.window);
        set!(self.ds, p.search.ds);
        set!(self.vmin, p.search.vmin);
        set!(self.vmax, p.search.vmax);
        set!(self.exclusion_radius, p.search.exclusion_radius);
        set!(self.threshold, p.search.threshold);
        set!(self.tolerance, p.tolerance);
        if self.crop.is_some() {
            p.preprocess.crop = self.crop;
        }
        if let Some(z) = self.zero_variance {
            p.enhance.zero_variance = match z {
                ZeroVarianceArg::Nan => ZeroVariance::Nan,
                ZeroVarianceArg::Zero => ZeroVariance::Zero,
            };
        }
        if let Some(s) = self.difference_scale {
            p.difference.scale = match s {
                ScaleArg::ReferenceCount => DifferenceScale::ReferenceCount,
                ScaleArg::PixelCount => DifferenceScale::PixelCount,
            };
        }
        if let Some(r) = self.reported_index {
            p.search.reported_index = match r {
                ReportedIndexArg::Openseqslam => ReportedIndex::OpenSeqSlam,
                ReportedIndexArg::TrajectoryCentre => ReportedIndex::TrajectoryCentre,
            };
        }
        p.validate()?;
        let methods = match self.method {
            MethodArg::Semantic => vec![Method::Semantic],
            MethodArg::Vanilla => vec![Method::Vanilla],
            MethodArg::Both => vec![Method::Vanilla, Method::Semantic],
        };
        if self.image_topic.is_some() && (self.reference_image_topic.is_some() || self.query_image_topic.is_some()) {
            return Err(Error::InvalidParameter(
                "give either --image-topic or the per-side --reference-image-topic / --query-image-topic".into(),
            ));
        }
        Ok(RunConfig {
            reference: self.reference,
            query: self.query,
            out: self.out,
            methods,
            params: p,
            reference_image_topic: self.reference_image_topic.or(self.image_topic.clone()),
            query_image_topic: self.query_image_topic.or(self.image_topic),
            attribute_topic: self.attribute_topic,
            attributes: match self.attributes {
                AttributesArg::Recorded => SourceKind::Recorded,
                AttributesArg::ImageStatistics => SourceKind::ImageStatistics,
            },
            ground_truth: self.ground_truth,
            embed: self.embed,
            rrd: !self.no_rrd,
            force: self.force,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<RunConfig> {
        let cli = Cli::try_parse_from(args).expect("parses");
        let Command::Run(r) = cli.command;
        r.into_config()
    }

    #[test]
    fn defaults_and_overrides() {
        let c = parse(&["semseq", "run", "--reference", "a.mcap", "--query", "b.mcap", "--out", "o"]).unwrap();
        assert_eq!(c.params, Params::preset(Preset::Paper));
        assert_eq!(c.methods, vec![Method::Vanilla, Method::Semantic]);
        assert!(c.rrd);
        let c = parse(&[
            "semseq",
            "run",
            "--reference",
            "a",
            "--query",
            "b",
            "--out",
            "o",
            "--preset",
            "openseqslam",
            "--method",
            "vanilla",
            "--ds",
            "12",
            "--crop",
            "1,2,30,20",
            "--image-topic",
            "/cam",
        ])
        .unwrap();
        assert_eq!(c.params.search.ds, 12);
        assert_eq!(c.params.preprocess.patch_size, 8);
        assert_eq!(c.params.preprocess.crop, Some([1, 2, 30, 20]));
        assert_eq!(c.reference_image_topic.as_deref(), Some("/cam"));
        assert_eq!(c.query_image_topic.as_deref(), Some("/cam"));
    }

    #[test]
    fn invalid_values_are_errors() {
        assert!(parse(&["semseq", "run", "--reference", "a", "--query", "b", "--out", "o", "--vmin", "2"]).is_err());
        assert!(
            parse(&["semseq", "run", "--reference", "a", "--query", "b", "--out", "o", "--patch-size", "1"]).is_err()
        );
        assert!(Cli::try_parse_from(["semseq", "run", "--reference", "a"]).is_err());
    }
}
