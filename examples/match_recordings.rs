//! Match two recordings with the library and print the matches.
//!
//! `cargo run --example match_recordings -- REFERENCE.mcap QUERY.mcap` (default: the committed
//! fixtures). Both methods run; the semantic one segments the reference by its scene attributes
//! (a `semseq.SceneAttributes` channel), which the reference must therefore have.

use std::path::PathBuf;
use std::process::ExitCode;

use semseq::{read_traversal, run_pipeline, AttributeMatrix, Method, Params, Preset, ReadOptions};

fn main() -> ExitCode {
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let reference = args.next().unwrap_or_else(|| fixtures.join("reference.mcap"));
    let query = args.next().unwrap_or_else(|| fixtures.join("query.mcap"));
    match run(&reference, &query) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("match_recordings: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(reference: &std::path::Path, query: &std::path::Path) -> semseq::Result<()> {
    let params = Params::preset(Preset::Paper);
    let opts = ReadOptions { every: 1, ..ReadOptions::default() };
    let with_attributes = ReadOptions { need_attributes: true, method_name: "semantic".into(), ..opts.clone() };
    let reference = read_traversal(reference, &with_attributes, &params.preprocess)?;
    let query = read_traversal(query, &opts, &params.preprocess)?;
    let attributes = reference.attributes.as_ref().map(|a| AttributeMatrix { values: &a.values, dims: a.dims });
    let methods = [Method::Vanilla, Method::Semantic];
    let result = run_pipeline(&reference.normalised, &query.normalised, attributes, &methods, &params)?;
    println!("method,query_index,reference_index,score,accepted");
    for m in &result.methods {
        for x in &m.matches {
            let r = x.reference_index.map_or(String::new(), |r| r.to_string());
            let score = x.score.map_or(String::new(), |s| format!("{s:.6}"));
            println!("{},{},{r},{score},{}", m.method.name(), x.query_index, x.accepted);
        }
    }
    Ok(())
}
