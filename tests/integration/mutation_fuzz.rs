//! A bounded, deterministic mutation fuzzer on the stable toolchain, in the normal test suite:
//! seed recordings (every image schema semseq writes, with attributes; compressed and
//! uncompressed chunks) are mutated with bit flips, interesting values, truncations, deletions,
//! duplications and splices of the file bytes, and with the same mutations of the message
//! payloads re-packed into valid MCAP (so that the decoders, not only the container checks,
//! see the damage). Every input goes through MCAP bytes -> frames -> preprocessed images ->
//! attributes (recorded and image-statistics), and through the readers of `semseq info`
//! (describe), `semseq diff` (a sidecar's outputs) and `semseq eval` (a run's metadata and
//! matches); a seed is a run's query sidecar with zstd chunks, so that the last two read more
//! than their first check. Any outcome but a panic is fine.
//!
//! `SEMSEQ_FUZZ_ITERATIONS=N` changes the number of inputs per seed (default 300);
//! `SEMSEQ_FUZZ_TRACE=FILE` writes each input to FILE before trying it, so that an abort (an
//! allocation failure is not a panic) leaves its input behind. A coverage-guided target for
//! `cargo fuzz` (nightly) is in `fuzz/`.

use crate::common;
use crate::common::repack::{self, Msg};

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use semseq::attributes::SourceKind;
use semseq::input::{read_recording, ReadOptions, Recording};
use semseq::output::recording::{ImageEncoding, TraversalWriter};
use semseq::params::{Params, Preset};
use semseq::rng::SplitMix64;

const W: usize = 24;
const H: usize = 12;
const FRAMES: usize = 5;

fn pixels(i: usize) -> Vec<u8> {
    (0..W * H).map(|p| ((p * 37 + i * 101 + (p / W) * 13) % 251) as u8).collect()
}

fn encode(px: &[u8], format: image::ImageFormat) -> Vec<u8> {
    let img = image::GrayImage::from_raw(W as u32, H as u32, px.to_vec()).unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageLuma8(img).write_to(&mut out, format).unwrap();
    out.into_inner()
}

/// A seed written by semseq's own writer (zstd chunks, summary).
fn seed(dir: &Path, name: &str, encoding: ImageEncoding, format: Option<image::ImageFormat>) -> Vec<u8> {
    let path = dir.join(name);
    let labels = vec!["a".to_string(), "b".to_string(), "c".to_string()];
    let mut w = TraversalWriter::create(&path, "/cam", encoding, Some(&labels)).unwrap();
    for i in 0..FRAMES {
        let t = 1_000 + i as u64 * 1_000_000;
        match format {
            Some(f) => {
                w.compressed_image(t, &encode(&pixels(i), f), if f == image::ImageFormat::Png { "png" } else { "jpeg" })
            }
            None => w.raw_mono8(t, W, H, &pixels(i)),
        }
        .unwrap();
        w.attributes(t, &[0.2, 0.5, 0.1 * i as f64]).unwrap();
    }
    w.finish().unwrap();
    std::fs::read(&path).unwrap()
}

/// The messages of a seed, without their channels' metadata.
fn messages(bytes: &[u8]) -> Vec<Msg> {
    repack::messages(bytes).into_iter().map(|m| Msg { metadata: BTreeMap::new(), ..m }).collect()
}

/// Valid MCAP around `msgs`: uncompressed chunks of about `chunk` bytes, CRCs right.
fn pack(msgs: &[Msg], chunk: u64) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    let opts = mcap::WriteOptions::new().compression(None).chunk_size(Some(chunk));
    repack::write(msgs, &mut out, opts, |m| m.log_time);
    out.into_inner()
}

/// The query sidecar of a small `semseq run` (zstd chunks; run metadata, matches, matrix rows).
fn run_sidecar(dir: &Path, traversal: &[u8]) -> Vec<u8> {
    let input = dir.join("run-input.mcap");
    std::fs::write(&input, traversal).unwrap();
    let mut params = Params::preset(Preset::Paper);
    params.search.ds = 2;
    params.preprocess.width = W;
    params.preprocess.height = H;
    params.preprocess.patch_size = 4;
    let out = dir.join("run-out");
    let cfg = semseq::command::run::RunConfig {
        compression: Some(semseq::output::sidecar::ChunkCompression::Zstd),
        force: true,
        ..semseq::command::run::RunConfig::new(
            input.clone(),
            input,
            out.clone(),
            vec![semseq::types::Method::Vanilla],
            params,
        )
    };
    semseq::command::run::execute(&cfg).unwrap();
    std::fs::read(out.join(semseq::format::QUERY_SIDECAR)).unwrap()
}

const INTERESTING: [u64; 8] = [0, 1, 0x7f, 0x80, 0xff, 0xffff, 0xffff_ffff, u64::MAX];

/// One random byte-level mutation of `b` (in place); `other` is for splices. Returns its name.
fn mutate(b: &mut Vec<u8>, other: &[u8], rng: &mut SplitMix64) -> &'static str {
    if b.is_empty() {
        b.push(rng.below(256) as u8);
        return "grow";
    }
    let n = b.len();
    match rng.below(7) {
        0 => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(n);
                b[i] ^= 1 << rng.below(8);
            }
            "bit flips"
        }
        1 => {
            let i = rng.below(n);
            b[i] = INTERESTING[rng.below(5)] as u8;
            "interesting byte"
        }
        2 => {
            let v = INTERESTING[rng.below(INTERESTING.len())].to_le_bytes();
            let width = [2usize, 4, 8][rng.below(3)];
            let i = rng.below(n);
            for (k, &x) in v.iter().take(width).enumerate() {
                if i + k < n {
                    b[i + k] = x;
                }
            }
            "interesting integer"
        }
        3 => {
            b.truncate(rng.below(n));
            "truncation"
        }
        4 => {
            let i = rng.below(n);
            let len = 1 + rng.below((n - i).min(64));
            b.drain(i..i + len);
            "deletion"
        }
        5 => {
            let i = rng.below(n);
            let len = 1 + rng.below((n - i).min(64));
            let copy: Vec<u8> = b[i..i + len].to_vec();
            let at = rng.below(n);
            b.splice(at..at, copy);
            "duplication"
        }
        _ => {
            let cut = rng.below(n);
            let from = rng.below(other.len().max(1));
            b.truncate(cut);
            b.extend_from_slice(&other[from.min(other.len())..]);
            "splice"
        }
    }
}

/// The whole input path on `bytes`, and the readers of info, diff and eval; true when it
/// produced a traversal or a run's outputs.
fn exercise(bytes: Vec<u8>) -> bool {
    let pre = Params::preset(Preset::Paper).preprocess;
    let Ok(rec) = Recording::from_bytes(Path::new("fuzz.mcap"), bytes) else { return false };
    let _ = semseq::command::info::describe_recording(&rec);
    let mut ok = matches!(semseq::input::outdir::read_recording_output(&rec), Ok(Some(_)));
    ok |= semseq::input::outdir::read_run_recording(&rec, Path::new("fuzz-run")).is_ok();
    for need_attributes in [true, false] {
        // The second pass also takes the other decoding paths: skipping bad frames, DCT-scaled JPEG.
        let opts = ReadOptions {
            need_attributes,
            every: 1,
            skip_bad_frames: !need_attributes,
            jpeg_scaled_decode: !need_attributes,
            ..Default::default()
        };
        if let Ok(t) = read_recording(&rec, &opts, &pre) {
            ok = true;
            assert_eq!(t.images.len(), t.log_times.len());
            assert_eq!(t.normalised.len(), t.log_times.len());
            let _ = SourceKind::ImageStatistics.source(None, None, &Default::default()).unwrap().compute(&t);
        }
    }
    ok
}

thread_local! {
    /// Set on the fuzzing thread while it tries an input: those panics are expected, caught and
    /// counted, so they are not printed.
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Install, once per process, a panic hook that stays silent for a thread while its `QUIET` is
/// set and otherwise prints as before. The other tests of this binary run in the same process at
/// the same time: a process-wide silent hook would hide their failure messages.
fn quiet_panics_where_flagged() {
    static INSTALL: std::sync::Once = std::sync::Once::new();
    INSTALL.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(|q| q.get()) {
                previous(info)
            }
        }));
    });
}

#[test]
fn the_quiet_hook_only_silences_the_flagged_thread() {
    quiet_panics_where_flagged();
    // A flagged thread's panic is still a panic (caught and counted by the fuzzer) ...
    QUIET.with(|q| q.set(true));
    let caught = catch_unwind(|| panic!("expected"));
    QUIET.with(|q| q.set(false));
    assert!(caught.is_err());
    // ... and the flag belongs to the thread that set it: other threads (other tests) keep theirs.
    QUIET.with(|q| q.set(true));
    let elsewhere = std::thread::spawn(|| QUIET.with(|q| q.get())).join().unwrap();
    QUIET.with(|q| q.set(false));
    assert!(!elsewhere, "the quiet flag leaked to another thread");
}

#[test]
fn mutated_recordings_never_panic() {
    let dir = common::temp_dir("mutation-fuzz");
    let per_seed: usize = std::env::var("SEMSEQ_FUZZ_ITERATIONS").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    let trace = std::env::var_os("SEMSEQ_FUZZ_TRACE").map(std::path::PathBuf::from);
    let mut seeds = vec![
        ("raw protobuf", seed(&dir, "raw.mcap", ImageEncoding::RawProtobuf, None)),
        ("raw json", seed(&dir, "raw-json.mcap", ImageEncoding::RawJson, None)),
        ("png", seed(&dir, "png.mcap", ImageEncoding::CompressedProtobuf, Some(image::ImageFormat::Png))),
        ("jpeg", seed(&dir, "jpeg.mcap", ImageEncoding::CompressedProtobuf, Some(image::ImageFormat::Jpeg))),
        ("jpeg json", seed(&dir, "jpeg-json.mcap", ImageEncoding::CompressedJson, Some(image::ImageFormat::Jpeg))),
    ];
    let raw_msgs = messages(&seeds[0].1);
    seeds.push(("uncompressed chunks", pack(&raw_msgs, 700)));
    seeds.push(("run sidecar", run_sidecar(&dir, &seeds[0].1)));
    // Every seed is a good recording to begin with.
    for (name, bytes) in &seeds {
        assert!(exercise(bytes.clone()), "seed {name} does not read");
    }
    let seed_msgs: Vec<Vec<Msg>> = seeds.iter().map(|(_, b)| messages(b)).collect();

    // A fixed seed: the same inputs on every run.
    let mut rng = SplitMix64::new(0x005e_35e9_2017);
    let (mut tried, mut read_ok) = (0usize, 0usize);
    let mut kinds: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut panics: Vec<String> = Vec::new();
    quiet_panics_where_flagged();
    for (s, (name, bytes)) in seeds.iter().enumerate() {
        for it in 0..per_seed {
            let (input, kind) = if it % 3 == 2 {
                // Payload mutation, re-packed into valid MCAP.
                let mut msgs = seed_msgs[s].clone();
                let k = rng.below(msgs.len());
                let other = seed_msgs[rng.below(seed_msgs.len())][0].data.clone();
                let kind = mutate(&mut msgs[k].data, &other, &mut rng);
                (pack(&msgs, 1 << 20), if kind == "splice" { "payload splice" } else { "payload" })
            } else {
                let mut b = bytes.clone();
                let other = &seeds[rng.below(seeds.len())].1;
                let mut kind = mutate(&mut b, other, &mut rng);
                if rng.below(4) == 0 {
                    kind = mutate(&mut b, other, &mut rng);
                }
                (b, kind)
            };
            *kinds.entry(kind).or_default() += 1;
            tried += 1;
            let keep = input.clone();
            if let Some(trace) = &trace {
                std::fs::write(trace, &keep).unwrap(); // an abort (not a panic) leaves its input here
            }
            QUIET.with(|q| q.set(true));
            let outcome = catch_unwind(AssertUnwindSafe(|| exercise(input)));
            QUIET.with(|q| q.set(false));
            match outcome {
                Ok(ok) => read_ok += ok as usize,
                Err(p) => {
                    let msg = p
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_default();
                    let file = dir.join(format!("panic-{name}-{it}.mcap").replace(' ', "-"));
                    std::fs::write(&file, &keep).unwrap();
                    panics.push(format!("{name} #{it} ({kind}): {msg} (input kept in {})", file.display()));
                }
            }
        }
    }
    println!(
        "mutation fuzz: {tried} inputs from {} seeds, {read_ok} still read as a traversal, {} panics; mutations: {kinds:?}",
        seeds.len(),
        panics.len()
    );
    assert!(panics.is_empty(), "{} of {tried} inputs panicked:\n{}", panics.len(), panics.join("\n"));
    assert!(read_ok > 0 && read_ok < tried, "the mutations should both keep and break recordings");
    let _ = std::fs::remove_dir_all(&dir);
}
