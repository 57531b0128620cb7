//! Write the MCAP conformance inputs (see `tools/conformance_gen.rs`) into a directory, as
//! `DIR/<Input>/<Input>-<features>.mcap`, and print `sha256  name` for each (the format of
//! `tests/data/mcap_conformance.sha256`).
//!
//! cargo run --no-default-features --example mcap-conformance -- DIR

#[path = "conformance_gen.rs"]
mod conformance_gen;

use sha2::{Digest, Sha256};

fn main() {
    let Some(dir) = std::env::args_os().nth(1).map(std::path::PathBuf::from) else {
        eprintln!("usage: mcap-conformance DIR");
        std::process::exit(2);
    };
    for v in conformance_gen::variants() {
        let bytes = conformance_gen::generate(&v);
        let sub = dir.join(v.input.name);
        let file = sub.join(format!("{}.mcap", v.name));
        if let Err(e) = std::fs::create_dir_all(&sub).and_then(|_| std::fs::write(&file, &bytes)) {
            eprintln!("error: cannot write {}: {e}", file.display());
            std::process::exit(1);
        }
        let hex: String = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
        println!("{hex}  {}.mcap", v.name);
    }
}
