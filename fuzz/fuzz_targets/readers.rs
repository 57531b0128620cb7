//! MCAP bytes through the readers of `semseq info` (describe), `semseq diff` (a sidecar's
//! outputs) and `semseq eval` (a run's metadata and matches). Any outcome but a panic or an
//! abort (e.g. an allocation of whatever a damaged length says) is fine. Seeds: fixtures/*.mcap
//! and the sidecars of a `semseq run` (`--compression zstd` for compressed chunks).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use semseq::input::Recording;

fuzz_target!(|data: &[u8]| {
    let Ok(rec) = Recording::from_bytes(Path::new("fuzz.mcap"), data.to_vec()) else { return };
    let _ = semseq::command::info::describe_recording(&rec);
    let _ = semseq::input::outdir::read_recording_output(&rec);
    let _ = semseq::input::outdir::read_run_recording(&rec, Path::new("fuzz-run"));
});
