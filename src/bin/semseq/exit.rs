//! What the binary makes of a library error: its message, with each setting worded as the flag
//! that sets it, and the process exit status.
//!
//! Exit codes: 0 success; 1 the run failed on valid input (writing outputs, numerics:
//! [`ErrorKind::Failed`]) or `semseq diff` found a difference; 2 a usage or input error
//! ([`ErrorKind::Input`], and clap's usage errors).

use semseq::setting::Setting;
use semseq::ErrorKind;

/// The flag (or flags) that set `s` on the command line.
pub fn flag(s: Setting) -> &'static str {
    match s {
        Setting::Every => "--every",
        Setting::Crop => "--crop",
        Setting::PatchSize => "--patch-size",
        Setting::Window => "--window",
        Setting::Ds => "--ds",
        Setting::Vmin => "--vmin",
        Setting::Vmax => "--vmax",
        Setting::Threshold => "--threshold",
        Setting::Candidates => "--candidates",
        Setting::States => "--states",
        Setting::MaxStates => "--max-states",
        Setting::HmmMaxIter => "--hmm-max-iter",
        Setting::HmmRestarts => "--hmm-restarts",
        Setting::HmmCovarsPrior => "--hmm-covars-prior",
        Setting::HmmTolRel => "--hmm-tol-rel",
        Setting::OffsetSearch => "--offset-search",
        Setting::SourceCrop => "--source-crop",
        Setting::Method => "--method",
        Setting::ImageTopic => "--image-topic",
        Setting::ReferenceImageTopic => "--reference-image-topic (or --image-topic)",
        Setting::QueryImageTopic => "--query-image-topic (or --image-topic)",
        Setting::AttributeTopic => "--attribute-topic",
        Setting::Force => "--force",
        Setting::NoRrd => "--no-rrd",
        Setting::BlockQueries => "--block-queries",
        Setting::DifferenceRows => "--difference-rows",
        Setting::MemoryBudget => "--memory-budget",
        Setting::QueryShard => "--query-shard",
        Setting::Parts => "PART",
        Setting::SegmentOnly => "--segment-only",
        Setting::SegmentationFrom => "--segmentation-from",
        Setting::MatrixImages => "--matrix-images",
        Setting::MatchedImages => "--matched-images",
        Setting::MatchedImageMaxSide => "--matched-image-max-side",
        Setting::MatchedImageQuality => "--matched-image-quality",
        Setting::Segments => "--segments",
        Setting::Glob => "--glob",
        Setting::Times => "--times",
        Setting::ImportAttributes => "--attributes",
        Setting::ImportRate => "--rate",
        Setting::ImportStart => "--start",
        Setting::ImportTopic => "--topic",
        Setting::ImportCrop => "--crop",
        Setting::GroundTruth => "--ground-truth",
        Setting::PositionTopic => "--position-topic",
        Setting::ZeroVariance => "--zero-variance",
        Setting::SweepWindows => "--r-values",
        Setting::SweepPatchSizes => "--p-values",
        Setting::StrictVersion => "--strict-version",
        Setting::MaxFramePixels => "--max-frame-pixels",
        Setting::SkipBadFrames => "--skip-bad-frames",
        Setting::Reference => "--reference",
        Setting::Query => "--query",
        Setting::ReferenceRange => "--reference-range",
        Setting::QueryRange => "--query-range",
        Setting::Embed => "--embed",
        Setting::Attributes => "--attributes",
        Setting::AttributeModel => "--attributes model:",
        Setting::Recording => "REC.mcap",
        Setting::Model => "--model",
        Setting::Folder => "FOLDER",
        Setting::OutDir => "--out",
        Setting::OutFile => "-o",
        Setting::AttributeTransform => "--attribute-transform",
        Setting::ModelBackend => "--model-backend",
        Setting::Descriptor => "--descriptor",
        Setting::QueryDescriptor => "--query-descriptor",
        Setting::DescriptorDistance => "--distance",
        // With its value: the library's message reads "give Backend::Onnxruntime(Some(path))".
        Setting::OnnxruntimeLib => "--onnxruntime-lib PATH",
        // `Setting` is non-exhaustive: a setting added later reads as its field until it has a flag.
        other => other.field(),
    }
}

/// [`flag`] as a `String`: the wording the binary installs for the library's messages.
pub fn flag_words(s: Setting) -> String {
    flag(s).to_string()
}

/// The message printed for `e`: a library error with its settings worded as flags.
pub fn message(e: &anyhow::Error) -> String {
    match e.downcast_ref::<semseq::Error>() {
        Some(e) => e.render(&|s| flag(s).to_string()),
        None => e.to_string(),
    }
}

/// The exit status for `e` (1 for an error that is not the library's, e.g. writing stdout).
pub fn code(e: &anyhow::Error) -> u8 {
    match e.downcast_ref::<semseq::Error>().map(semseq::Error::kind) {
        Some(ErrorKind::Input) => 2,
        Some(ErrorKind::Failed) | None => 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn library_errors_are_worded_with_flags_and_mapped_to_exit_codes() {
        let e = anyhow::Error::from(semseq::Error::TooFewFrames { path: "r.mcap".into(), frames: 3, ds: 16 });
        assert_eq!(
            message(&e),
            "r.mcap: 3 frames kept, fewer than the sequence length ds = 16 (--ds): no sequence fits; lower --ds or use a longer traversal"
        );
        assert_eq!(code(&e), 2);
        let e = anyhow::Error::from(semseq::Error::Plot { path: "p.png".into(), reason: "x".into() });
        assert_eq!(code(&e), 1);
        assert_eq!(code(&anyhow::anyhow!("cannot write to stdout")), 1);
    }

    /// A refused output names the input and the output by their flags.
    #[test]
    fn output_refusals_name_the_flags() {
        use semseq::output::commit::{Input, Target};
        let dir = std::env::temp_dir().join(format!("semseq-exit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let manifest = dir.join("tiny.json");
        std::fs::write(&manifest, "{}").unwrap();
        let inputs = vec![Input::manifest(Setting::Model, &manifest)];
        let e = Target::prepare_file(&manifest, Setting::OutFile, "attributes", true, inputs).unwrap_err();
        let m = message(&anyhow::Error::from(e));
        assert!(m.contains("it is the --model (manifest) input") && m.contains("tiny.json"), "{m}");
        let e = Target::prepare_dir(std::path::Path::new("."), Setting::OutDir, "run", false, vec![]).unwrap_err();
        let m = message(&anyhow::Error::from(e));
        assert!(m.contains("--out \".\" names no new entry") && m.ends_with("such as --out results"), "{m}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The messages users see name the flags, as before the library stopped naming them.
    #[test]
    fn validation_messages_name_the_flags() {
        use semseq::command::run::{execute, RunConfig};
        use semseq::params::{Params, Preset};
        let run = |edit: &dyn Fn(&mut RunConfig)| {
            let params = Params::preset(Preset::Paper);
            let mut cfg = RunConfig::new(
                std::path::PathBuf::from("r"),
                std::path::PathBuf::from("q"),
                "o".into(),
                vec![semseq::types::Method::Vanilla],
                params,
            );
            edit(&mut cfg);
            let e = anyhow::Error::from(execute(&cfg).unwrap_err());
            (message(&e), code(&e))
        };
        let (m, c) = run(&|c| {
            c.block_queries = Some(4);
            c.rrd = true;
        });
        assert_eq!(
            m,
            "invalid parameter: --block-queries (streaming) holds no whole matrix and writes no .rrd: add --no-rrd"
        );
        assert_eq!(c, 2);
        let (m, _) = run(&|c| {
            c.block_queries = Some(4);
            c.matrix_images = true;
        });
        assert!(m.starts_with("invalid parameter: --block-queries (streaming) holds no whole matrix, so it cannot write --matrix-images;"), "{m}");
        assert_eq!(run(&|c| c.params.search.ds = 0).0, "invalid parameter: --ds must be at least 1");
        let (m, _) = run(&|c| {
            c.params.search.vmin = 2.0;
            c.params.search.vmax = 1.0;
        });
        assert_eq!(m, "invalid parameter: velocities --vmin 2 --vmax 1 need 0 < vmin <= vmax");
        assert_eq!(
            run(&|c| c.params.segment.restarts = 0).0,
            "invalid parameter: --hmm-max-iter and --hmm-restarts must be at least 1"
        );
        let (m, _) = run(&|c| c.params.preprocess.crop = Some([0, 0, 64, 1]));
        assert!(m.starts_with("invalid parameter: --crop 0,0,64,1 must satisfy"), "{m}");
    }

    /// Import's validations name its flags.
    #[test]
    fn import_messages_name_the_flags() {
        use semseq::command::import::{import_folder, ImportOptions, Timing};
        let run = |edit: &dyn Fn(&mut ImportOptions)| {
            let mut opts = ImportOptions::new("no-such-folder", "out.mcap");
            edit(&mut opts);
            message(&anyhow::Error::from(import_folder(&opts).unwrap_err()))
        };
        assert_eq!(run(&|o| o.every = 0), "invalid parameter: --every must be at least 1");
        assert_eq!(
            run(&|o| o.timing = Timing::Rate { hz: 0.0, start_ns: 0 }),
            "invalid parameter: --rate must be a positive number of images per second, not 0"
        );
        assert_eq!(run(&|o| o.topic.clear()), "invalid parameter: --topic must not be empty");
        assert_eq!(
            run(&|o| o.crop = Some([5, 0, 4, 0])),
            "invalid parameter: --crop 5,0,4,0: expected x0 <= x1 and y0 <= y1 (inclusive corners)"
        );
    }

    /// Text the library makes before the binary sees it (reasons inside errors, warnings) is
    /// worded with the flags once the binary installed them.
    #[test]
    fn installed_wording_names_the_flags() {
        semseq::setting::set_wording(flag_words);
        let m = semseq::msg![Setting::Every, " and ", Setting::Glob];
        assert_eq!(m.worded(), "--every and --glob");
        assert_eq!(m.to_string(), "every and glob", "Display keeps the fields");
        let m = semseq::msg![Setting::ModelBackend, " onnxruntime: give ", Setting::OnnxruntimeLib];
        assert_eq!(m.worded(), "--model-backend onnxruntime: give --onnxruntime-lib PATH");
        let e = semseq::model::check_probabilities(&[1.5], semseq::model::Transform::None).unwrap_err();
        assert!(e.contains("map them with --attribute-transform sigmoid|softmax|minmax"), "{e}");
    }

    /// Sweep's validations name its flags.
    #[test]
    fn sweep_messages_name_the_flags() {
        use semseq::command::run::RunConfig;
        use semseq::command::sweep::{execute, resolve_r, RValue, SweepConfig};
        use semseq::input::ground_truth::GroundTruthSource;
        let params = semseq::params::Params::preset(semseq::params::Preset::Paper);
        let run = RunConfig::new(
            std::path::PathBuf::from("r"),
            std::path::PathBuf::from("q"),
            "o".into(),
            vec![semseq::types::Method::Vanilla],
            params,
        );
        let word = |e: semseq::Error| message(&anyhow::Error::from(e));
        let cfg = SweepConfig { run: run.clone(), r_values: None, p_values: vec![4] };
        assert_eq!(
            word(execute(&cfg).unwrap_err()),
            "invalid parameter: semseq sweep needs --ground-truth (CSV, MCAP, query, identity, gps:RADIUS or pose:RADIUS)"
        );
        let run = RunConfig { ground_truth: Some(GroundTruthSource::Identity), ..run };
        let cfg = SweepConfig { run, r_values: None, p_values: vec![] };
        assert_eq!(word(execute(&cfg).unwrap_err()), "invalid parameter: --p-values is empty");
        assert_eq!(
            word(resolve_r(Some(&[RValue::Frames(1)]), 10).unwrap_err()),
            "invalid parameter: --r-values: window 1 must be at least 2"
        );
    }

    /// The HMM flags: parsed into the segmentation settings, a bad prior refused naming its flag.
    #[test]
    fn hmm_flags() {
        use semseq::command::run::{execute, RunConfig};
        use semseq::params::{Decoding, Params, Preset, VarianceRule};
        let mut params = Params::preset(Preset::Paper);
        params.segment.covars_prior = -1.0;
        let cfg = RunConfig::new(
            std::path::PathBuf::from("r"),
            std::path::PathBuf::from("q"),
            "o".into(),
            vec![semseq::types::Method::Semantic],
            params,
        );
        let m = message(&anyhow::Error::from(execute(&cfg).unwrap_err()));
        assert_eq!(m, "invalid parameter: --hmm-covars-prior must be finite and >= 0, not -1");
        assert_eq!("viterbi".parse::<Decoding>(), Ok(Decoding::Viterbi));
        assert_eq!("murphy".parse::<VarianceRule>(), Ok(VarianceRule::Murphy));
    }

    /// Offset matching: refused at the image width and with streaming, naming the flags.
    #[test]
    fn offset_search_messages_name_the_flags() {
        use semseq::command::run::{execute, RunConfig};
        use semseq::params::{Params, Preset};
        let run = |edit: &dyn Fn(&mut RunConfig)| {
            let mut cfg = RunConfig::new(
                std::path::PathBuf::from("r"),
                std::path::PathBuf::from("q"),
                "o".into(),
                vec![semseq::types::Method::Vanilla],
                Params::preset(Preset::Paper),
            );
            edit(&mut cfg);
            message(&anyhow::Error::from(execute(&cfg).unwrap_err()))
        };
        assert_eq!(
            run(&|c| c.params.difference.offset = 64),
            "invalid parameter: --offset-search 64 must be smaller than the image width 64"
        );
        assert_eq!(
            run(&|c| {
                c.params.difference.offset = 4;
                c.block_queries = Some(8);
            }),
            "invalid parameter: --block-queries (streaming) computes D with the plain kernel: it cannot be combined with --offset-search"
        );
    }
}
