//! OpenSeqSLAM fidelity: the `openseqslam` preset against OpenSeqSLAM's own outputs (Octave run
//! of the 2013 MATLAB code) on Nordland frames 10010..20000, summer = reference, winter = query.

use crate::common;

use semseq::command::run::{execute, RunConfig};
use semseq::params::{Params, Preset};
use semseq::types::Method;

#[test]
fn openseqslam_preset_reproduces_openseqslam_on_nordland() {
    let (Some(data), Some(reference)) =
        (common::shared("data/nordland-64x32"), common::shared("reference/openseqslam-nordland"))
    else {
        return;
    };
    let dir = common::temp_dir("oss-fidelity");
    let files = |season: &str| -> Vec<_> {
        (10010..=20000).step_by(10).map(|k| data.join(season).join(format!("images-{k:05}.png"))).collect()
    };
    let (ref_mcap, query_mcap) = (dir.join("summer.mcap"), dir.join("winter.mcap"));
    common::pack_images(&files("summer"), &ref_mcap, 1_000_000_000);
    common::pack_images(&files("winter"), &query_mcap, 1_000_000_000);

    // What `semseq run --preset openseqslam --method vanilla --no-rrd` does.
    let cfg = RunConfig::new(
        ref_mcap,
        query_mcap,
        dir.join("out"),
        vec![Method::Vanilla],
        Params::preset(Preset::Openseqslam),
    );
    let report = execute(&cfg).unwrap();
    assert_eq!((report.reference_frames, report.query_frames), (1000, 1000));
    let run = &report.result;

    // The sidecar holds the same matrix, bit for bit (one semseq.DifferenceRow per query,
    // read back as `semseq diff` reads it).
    let written = semseq::input::outdir::read_output(&dir.join("out")).unwrap();
    let d_written = &written.matrices["difference"];
    assert_eq!((d_written.width, d_written.height), (1000, 1000));
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&d_written.data), bits(&run.difference.data));

    // D to float precision (OpenSeqSLAM prints 9 significant digits).
    let d = common::read_csv_gz(&reference.join("D.csv.gz"));
    let mut worst = 0f64;
    for (i, row) in d.iter().enumerate() {
        for (j, &want) in row.iter().enumerate() {
            let got = run.difference.get(i, j) as f64;
            worst = worst.max((got - want).abs() / want.abs().max(1e-6));
        }
    }
    println!("D: max relative error {worst:e}");
    // Measured 4.96e-9 (OpenSeqSLAM prints 9 significant digits); docs/fidelity.md says 5e-9.
    assert!(worst < 1e-8, "D differs from OpenSeqSLAM: max relative error {worst}");

    // The enhanced matrix, after the global-minimum shift.
    let dd = common::read_csv_gz(&reference.join("DD.csv.gz"));
    let enhanced = &run.methods[0].enhanced;
    let mut worst = 0f64;
    for (i, row) in dd.iter().enumerate() {
        for (j, &want) in row.iter().enumerate() {
            let got = enhanced.get(i, j) as f64;
            assert_eq!(got.is_nan(), want.is_nan(), "NaN pattern differs at ({i}, {j})");
            if !want.is_nan() {
                worst = worst.max((got - want).abs() / want.abs().max(1.0));
            }
        }
    }
    println!("DD: max error {worst:e}");
    // Measured 4.97e-9.
    assert!(worst < 1e-8, "enhanced matrix differs from OpenSeqSLAM: max error {worst}");

    // Matches: OpenSeqSLAM's 1-based reported index and ratio, NaN where undefined.
    let want = common::openseqslam_matches(&reference);
    assert_eq!(want.len(), 1000);
    let matches = &run.methods[0].matches;
    let (defined, worst_score) = common::assert_matches_openseqslam(matches, &want, 1e-6);
    // Every defined match identical; scores measured within 2.3e-7 (docs/fidelity.md: 3e-7).
    println!("matches: {defined} of {defined} identical, max score error {worst_score:e}");
    assert_eq!(defined, 990);
    // OpenSeqSLAM accepts 523 at ratio <= 0.9 (its matches.txt).
    let accepted = matches.iter().filter(|m| m.accepted).count();
    let oss_accepted = want.iter().filter(|(_, r)| *r <= 0.9).count();
    println!("accepted at 0.9: {accepted}");
    assert_eq!(oss_accepted, 523);
    assert_eq!(accepted, 523, "OpenSeqSLAM accepted 523");
    let _ = std::fs::remove_dir_all(&dir);
}
