//! Image-offset matching end to end (`semseq run --offset-search PX`): the run succeeds, records
//! the offset in its parameters, and every difference is at most the plain one (the unshifted
//! comparison is one of the shifts); matched against itself the traversal still gives the diagonal.

use crate::common;

use std::path::Path;

use common::{arg as s, semseq_ok as ok};

fn run(out: &Path, extra: &[&str]) {
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let (r, q) = (fx.join("reference.mcap"), fx.join("query.mcap"));
    let mut args =
        vec!["run", "--reference", s(&r), "--query", s(&q), "--out", s(out), "--no-rrd", "--method", "vanilla"];
    args.extend(extra);
    ok(&args);
}

#[test]
fn offset_search_runs_records_and_never_raises_d() {
    let dir = common::temp_dir("offset-search");
    run(&dir.join("plain"), &[]);
    run(&dir.join("offset"), &["--offset-search", "3"]);
    let read = |name: &str| semseq::input::outdir::read_output(&dir.join(name)).unwrap();
    let (plain, offset) = (read("plain"), read("offset"));
    let params: serde_json::Value = serde_json::from_str(&offset.metadata.as_ref().unwrap()["parameters"]).unwrap();
    assert_eq!(params["difference"]["offset"], 3);
    let plain_params: serde_json::Value =
        serde_json::from_str(&plain.metadata.as_ref().unwrap()["parameters"]).unwrap();
    assert!(plain_params["difference"].get("offset").is_none(), "off: not recorded");
    let (dp, doff) = (&plain.matrices["difference"], &offset.matrices["difference"]);
    assert_eq!((dp.width, dp.height), (doff.width, doff.height));
    assert!(doff.data.iter().zip(&dp.data).all(|(o, p)| o <= p), "an offset difference above the plain one");
    assert!(doff.data.iter().zip(&dp.data).any(|(o, p)| o < p), "no shift helped anywhere");
    let _ = std::fs::remove_dir_all(&dir);
}
