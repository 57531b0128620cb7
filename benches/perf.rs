//! `cargo bench --bench perf`: semseq against the hardware (issue #6).
//!
//! Sections (all by default; choose with
//! `SEMSEQ_BENCH=kernel,nordland,scaling,jpeg,models,frames,descriptors,video,search,pool,dblock`):
//!
//! - `kernel`: the difference matrix on random 8-bit 2048-byte images (64x32), ours against a
//!   *limit kernel* written here: a tiled `vpsadbw` loop (AVX-512BW where the CPU has it, else
//!   AVX2) on both cores that only sums and stores, no scaling, no layout. Absolute times drift
//!   on shared machines; the ratio ours / limit, measured in the same run, holds.
//! - `nordland`: the whole `semseq run` (openseqslam preset, vanilla, `--no-rrd`, sidecars
//!   written) on Nordland summer -> winter, 3576 x 3576, packed with `semseq import`; the stage
//!   breakdown, the wall time against 3x the limit kernel on the same matrix, and the peak RSS.
//!   Data: `SEMSEQ_NORDLAND` or `../shared/data/nordland-64x32` next to the repository.
//! - `scaling`: whole runs on synthetic drives of n = m frames (`SEMSEQ_BENCH_SIZES`, default
//!   1000,3576,10000,20000,30000,50000) at the default settings (`--method vanilla --no-rrd`;
//!   streaming where the whole matrices exceed `--memory-budget`), each against the limit
//!   kernel on the same n x n in the same bench run; with the peak RSS and the sidecar size.
//!   `SEMSEQ_BENCH_PAIRS=K` times the limit kernel and the run in turn K times and tables the
//!   best of each (this machine's speed drifts), printing each pair.
//! - `jpeg`: decoding 640x480 JPEGs to 64x32, full decode + resize against DCT-scaled decode.
//! - `models`: `semseq attributes` (tract; decode, resize, inference and write) against
//!   onnxruntime (Python, `tools/bench_onnxruntime.py`, inference alone and with Pillow's
//!   preprocessing) on the same frames at 1 and 2 threads: a ResNet-18-shaped network at
//!   224x224 with random weights and 102 sigmoid outputs (`tools/make_test_models.py --resnet18`),
//!   `SEMSEQ_BENCH_MODEL_FRAMES` (default 96) 320x240 PNG frames. Needs python3 with onnx,
//!   onnxruntime, numpy and pillow.
//! - `frames`: the peak RSS of a whole run on full-resolution frames (issue 13): reference and
//!   query of 20 grey PNG frames of 4000x4000 each (`SEMSEQ_BENCH_FRAME_SIDE`), packed with
//!   `semseq import`, at 1 and 2 threads, against the 20 decoded frames (16 MB each) that were
//!   held until preprocessing before frames were decoded one at a time.
//! - `descriptors`: the learned-descriptor difference matrix (issue 16) on random f32
//!   descriptors, 3576 references x 3576 queries, D = 512 and D = 4096:
//!   `semseq::descriptor::gemm::dot_block` (the product alone) and `distance_matrix` (cosine:
//!   normalisation, product, 1 - dot) and numpy in turn, `SEMSEQ_BENCH_REPEATS` (5) rounds (the
//!   ratio is the median of the rounds': both see the same load), at rayon's default thread count
//!   and in a pool of 1 thread, with GFLOP/s (2 n m D / s), against numpy's `a @ b.T` on float32
//!   in the same run (`tools/bench_numpy_matmul.py`; its BLAS at its default threads, and with
//!   `OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1` for the 1-thread rows); the target is
//!   numpy / ours >= 0.5 (printed, not asserted). Then the frames/s `semseq descriptors` prints
//!   (decoding, preprocessing and inference) for `fixtures/models/tiny_descriptor.onnx` on
//!   `fixtures/reference.mcap` and for the `models` section's ResNet-18-shaped network (its 102
//!   outputs as a D = 102 descriptor) on its frames. numpy is needed for the numpy column, onnx
//!   and numpy for the ResNet-18 model.
//! - `video`: H.264 decoding (issue 20): the Corridor reference frames scaled to 640x480 and
//!   encoded by FFmpeg (libx264, keyframe every 30, no B-frames, crf 23; `tools/write_video.py`),
//!   decoded by semseq's `H264Decoder` (OpenH264; frames to their luma plane) and by FFmpeg through
//!   PyAV (`tools/bench_pyav_decode.py`), one thread each, `SEMSEQ_BENCH_REPEATS` (5) rounds in
//!   turn; frames/s of the best round, and the ratio semseq / FFmpeg (the target >= 0.5;
//!   printed, not asserted); and an SVT-AV1 stream of the same frames, decoded by semseq's
//!   `Av1Decoder` (rav1d) and FFmpeg's libdav1d (no target). Then the decoding and
//!   preprocessing of each stream as `semseq run` does it (`read_traversal`: one decoder
//!   thread, preprocessing on the others). Needs the
//!   shared data and python3 with av, mcap, mcap-protobuf-support, foxglove-schemas-protobuf
//!   and pillow.
//! - `search`: the sequence search alone (`search_raw`, `paper` preset) on random z-scores,
//!   3576 x 3576 and one streaming block of 30 000 references (400 columns), best of
//!   `SEMSEQ_BENCH_REPEATS`, in ns per start and query.
//! - `pool`: the min-pooling of the rows a streamed 30 000 x 30 000 run writes (2 x 30 000 rows
//!   of 30 000 values, pooled by 15; `semseq::output::rows::min_pool`) against its naive twin, on
//!   2000 random rows, best of `SEMSEQ_BENCH_REPEATS`, in ns per value.
//!
//! Each whole run is a subprocess (`semseq -v run`), so its peak RSS is its own.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use rayon::prelude::*;

const PIXELS: usize = 2048;

fn lcg(s: &mut u64) -> u64 {
    *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    *s >> 33
}

fn random_images(count: usize, seed: u64) -> Vec<u8> {
    let mut s = seed;
    (0..count * PIXELS).map(|_| lcg(&mut s) as u8).collect()
}

/// The limit kernel: which ISA it runs.
fn limit_isa() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512bw") {
            return "AVX-512BW (_mm512_sad_epu8)";
        }
        if std::is_x86_feature_detected!("avx2") {
            return "AVX2 (_mm256_sad_epu8)";
        }
    }
    "none (no x86-64 SIMD: the limit kernel is the portable SAD)"
}

#[cfg(target_arch = "x86_64")]
mod limit {
    use std::arch::x86_64::*;

    /// 4 references x 3 queries of 2048 bytes: 12 accumulators in registers.
    #[target_feature(enable = "avx2")]
    pub unsafe fn tile_avx2(r: *const u8, q: *const u8, out: &mut [[u32; 4]; 3]) {
        let mut acc = [[_mm256_setzero_si256(); 4]; 3];
        let mut k = 0;
        while k < super::PIXELS {
            unsafe {
                let rv = [0, 1, 2, 3].map(|i| _mm256_loadu_si256(r.add(i * super::PIXELS + k) as *const __m256i));
                for (j, a) in acc.iter_mut().enumerate() {
                    let qv = _mm256_loadu_si256(q.add(j * super::PIXELS + k) as *const __m256i);
                    for i in 0..4 {
                        a[i] = _mm256_add_epi64(a[i], _mm256_sad_epu8(qv, rv[i]));
                    }
                }
            }
            k += 32;
        }
        for (o, a) in out.iter_mut().zip(&acc) {
            for i in 0..4 {
                let mut l = [0u64; 4];
                unsafe { _mm256_storeu_si256(l.as_mut_ptr() as *mut __m256i, a[i]) };
                o[i] = l.iter().sum::<u64>() as u32;
            }
        }
    }

    /// The same with 64-byte `vpsadbw` (AVX-512BW).
    #[target_feature(enable = "avx512bw")]
    pub unsafe fn tile_avx512(r: *const u8, q: *const u8, out: &mut [[u32; 4]; 3]) {
        let mut acc = [[_mm512_setzero_si512(); 4]; 3];
        let mut k = 0;
        while k < super::PIXELS {
            unsafe {
                let rv = [0, 1, 2, 3].map(|i| _mm512_loadu_si512(r.add(i * super::PIXELS + k) as *const __m512i));
                for (j, a) in acc.iter_mut().enumerate() {
                    let qv = _mm512_loadu_si512(q.add(j * super::PIXELS + k) as *const __m512i);
                    for i in 0..4 {
                        a[i] = _mm512_add_epi64(a[i], _mm512_sad_epu8(qv, rv[i]));
                    }
                }
            }
            k += 64;
        }
        for (o, a) in out.iter_mut().zip(&acc) {
            for i in 0..4 {
                o[i] = _mm512_reduce_add_epi64(a[i]) as u32;
            }
        }
    }
}

/// All pairs of `n` references x `m` queries (n multiple of 4, m of 3), query tiles of 48 on
/// the rayon pool; returns the sums, query-major.
fn limit_kernel(refs: &[u8], queries: &[u8], n: usize, m: usize) -> Vec<u32> {
    assert!(n.is_multiple_of(4) && m.is_multiple_of(3));
    let mut out = vec![0u32; n * m];
    const TILE: usize = 48;
    #[cfg(target_arch = "x86_64")]
    let avx512 = std::is_x86_feature_detected!("avx512bw");
    #[cfg(target_arch = "x86_64")]
    let avx2 = std::is_x86_feature_detected!("avx2");
    out.par_chunks_mut(TILE * n).enumerate().for_each(|(t, dst)| {
        let q0 = t * TILE;
        let nq = dst.len() / n;
        for i in (0..n).step_by(4) {
            for j in (0..nq).step_by(3) {
                let mut b = [[0u32; 4]; 3];
                let r = refs[i * PIXELS..].as_ptr();
                let q = queries[(q0 + j) * PIXELS..].as_ptr();
                #[cfg(target_arch = "x86_64")]
                {
                    // SAFETY: 4 references and 3 queries of PIXELS bytes lie at r and q; the
                    // features were detected.
                    if avx512 {
                        unsafe { limit::tile_avx512(r, q, &mut b) }
                    } else if avx2 {
                        unsafe { limit::tile_avx2(r, q, &mut b) }
                    } else {
                        portable_tile(refs, queries, i, q0 + j, &mut b)
                    }
                }
                #[cfg(not(target_arch = "x86_64"))]
                portable_tile(refs, queries, i, q0 + j, &mut b);
                for (jj, row) in b.iter().enumerate() {
                    dst[(j + jj) * n + i..(j + jj) * n + i + 4].copy_from_slice(row);
                }
            }
        }
    });
    out
}

fn portable_tile(refs: &[u8], queries: &[u8], i: usize, j: usize, out: &mut [[u32; 4]; 3]) {
    for (jj, o) in out.iter_mut().enumerate() {
        for (ii, v) in o.iter_mut().enumerate() {
            let r = &refs[(i + ii) * PIXELS..(i + ii + 1) * PIXELS];
            let q = &queries[(j + jj) * PIXELS..(j + jj + 1) * PIXELS];
            *v = semseq::difference::sad(q, r);
        }
    }
}

/// Best of `reps` wall times.
fn best_of<T>(reps: usize, mut f: impl FnMut() -> T) -> (Duration, T) {
    let mut best = Duration::MAX;
    let mut last = None;
    for _ in 0..reps {
        let clock = Instant::now();
        let v = f();
        best = best.min(clock.elapsed());
        last = Some(v);
    }
    (best, last.expect("reps >= 1"))
}

/// Limit-kernel pairs per second on an n x n problem (n rounded down to a multiple of 12).
fn limit_rate(n: usize) -> f64 {
    let n = n / 12 * 12;
    let refs = random_images(n, 1);
    let queries = random_images(n, 2);
    let (t, _) = best_of(3, || limit_kernel(&refs, &queries, n, n));
    (n * n) as f64 / t.as_secs_f64()
}

fn kernel_section(n: usize) -> f64 {
    println!("== difference matrix, {n} x {n} random 64x32 images, {} threads", rayon::current_num_threads());
    let m = n / 12 * 12;
    let refs = random_images(m, 1);
    let queries = random_images(m, 2);
    let (t_limit, sums) = best_of(3, || limit_kernel(&refs, &queries, m, m));
    let limit = (m * m) as f64 / t_limit.as_secs_f64();
    let split = |b: &[u8]| b.chunks_exact(PIXELS).map(|c| c.to_vec()).collect::<Vec<_>>();
    let (r, q) = (split(&refs), split(&queries));
    let kernel = semseq::difference::Kernel::detect();
    let scale = semseq::params::DifferenceScale::PixelCount;
    let (t_ours, d) = best_of(3, || semseq::difference::difference_matrix(&r, &q, scale));
    // The two agree (a spot check; the tests compare every kernel with the naive one).
    for k in [0, m * m / 2 + 7, m * m - 1] {
        assert_eq!(d.data[k], sums[k] as f32 / PIXELS as f32);
    }
    let ours = (m * m) as f64 / t_ours.as_secs_f64();
    println!("limit kernel: {} -> {:.3} s, {:.3e} pairs/s", limit_isa(), t_limit.as_secs_f64(), limit);
    println!("semseq:       {} -> {:.3} s, {:.3e} pairs/s", kernel.name(), t_ours.as_secs_f64(), ours);
    println!("ratio ours / limit: {:.2}  (issue target: 2.0e7 pairs/s)", ours / limit);
    limit
}

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn semseq_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_semseq"))
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("semseq-bench-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// What one `semseq -v run` reported.
struct RunFigures {
    wall: Duration,
    stages: String,
    peak_rss_mb: f64,
    /// `whole matrix`, or `streaming, N-query blocks` as the run's log says.
    mode: String,
}

fn whole_run(reference: &Path, query: &Path, out: &Path, extra: &[&str]) -> RunFigures {
    run_with(&["--preset", "openseqslam"], reference, query, out, extra)
}

/// `semseq -v run --method vanilla --no-rrd --force` with `preset` (e.g. `--preset openseqslam`,
/// or nothing for the default) and `extra`.
fn run_with(preset: &[&str], reference: &Path, query: &Path, out: &Path, extra: &[&str]) -> RunFigures {
    let clock = Instant::now();
    let output = Command::new(semseq_bin())
        .args(["-v", "run"])
        .args(preset)
        .args(["--method", "vanilla", "--no-rrd", "--force"])
        .arg("--reference")
        .arg(reference)
        .arg("--query")
        .arg(query)
        .arg("--out")
        .arg(out)
        .args(extra)
        .env("RUST_LOG", "info")
        .output()
        .expect("run semseq");
    let wall = clock.elapsed();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "semseq run failed:\n{stderr}");
    let after = |key: &str| stderr.lines().find_map(|l| l.split_once(key).map(|(_, v)| v.trim().to_string()));
    let stages = after("stages:").unwrap_or_default();
    let peak_rss_mb = after("peak RSS:").and_then(|v| v.trim_end_matches(" MB").parse().ok()).unwrap_or(f64::NAN);
    let mode = match after("streaming in blocks of ") {
        Some(v) => format!("streaming, {}-query blocks", v.split_whitespace().next().unwrap_or("?")),
        None if extra.contains(&"--block-queries") => "streaming (--block-queries)".to_string(),
        None => "whole matrix".to_string(),
    };
    RunFigures { wall, stages, peak_rss_mb, mode }
}

fn nordland_section(limit: f64) {
    let data = std::env::var_os("SEMSEQ_NORDLAND")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join("../shared/data/nordland-64x32"));
    if !data.join("summer").is_dir() || !data.join("winter").is_dir() {
        println!("== nordland: skipped, no {}/{{summer,winter}} (set SEMSEQ_NORDLAND)", data.display());
        return;
    }
    let dir = temp_dir("nordland");
    for season in ["summer", "winter"] {
        let status = Command::new(semseq_bin())
            .arg("import")
            .arg(data.join(season))
            .arg("-o")
            .arg(dir.join(format!("{season}.mcap")))
            .args(["--rate", "1"])
            .stdout(std::process::Stdio::null())
            .status()
            .expect("semseq import");
        assert!(status.success());
    }
    let n = 3576usize;
    let t_limit = (n * n) as f64 / limit;
    println!("== whole run, Nordland summer -> winter {n} x {n}, openseqslam, vanilla, sidecars, no .rrd");
    println!(
        "limit kernel on {n} x {n}: {t_limit:.3} s (this run); target: whole run <= 3 x limit = {:.3} s",
        3.0 * t_limit
    );
    // Three runs per setting, the fastest reported (the machine is shared; the minimum is the
    // least disturbed), each a separate process with its own peak RSS. The default writes the
    // sidecars uncompressed; zstd is the archiving choice (docs/outputs.md, Compression).
    let settings =
        [("default (--compression auto: none)", &[][..]), ("--compression zstd", &["--compression", "zstd"][..])];
    for (label, extra) in settings {
        let runs: Vec<RunFigures> = (0..3)
            .map(|_| whole_run(&dir.join("summer.mcap"), &dir.join("winter.mcap"), &dir.join("out"), extra))
            .collect();
        let walls: Vec<String> = runs.iter().map(|f| format!("{:.2}", f.wall.as_secs_f64())).collect();
        let f = runs.iter().min_by(|a, b| a.wall.cmp(&b.wall)).unwrap();
        let size = std::fs::metadata(dir.join("out/query.semseq.mcap")).map(|m| m.len()).unwrap_or(0);
        println!("{label}: stages (fastest run): {}", f.stages);
        println!(
            "{label}: wall {:.2} s (process, including start-up; runs {} s); run / limit = {:.2} (target <= 3); \
             peak RSS {:.1} MB (target < 300 MB); query sidecar {:.1} MB",
            f.wall.as_secs_f64(),
            walls.join(", "),
            f.wall.as_secs_f64() / t_limit,
            f.peak_rss_mb,
            size as f64 / 1e6
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A synthetic drive of `n` frames in `dir/{reference,query}` (64x32 grey PNG): random
/// reference frames, and query frames that are the reference frames with noise on a tenth of
/// the pixels, so that the diagonal matches.
fn synthetic_drive(dir: &Path, n: usize) {
    for side in ["reference", "query"] {
        std::fs::create_dir_all(dir.join(side)).unwrap();
    }
    (0..n).into_par_iter().for_each(|k| {
        let mut s = 0x9e37_79b9_7f4a_7c15 ^ k as u64;
        let frame: Vec<u8> = (0..PIXELS).map(|_| lcg(&mut s) as u8).collect();
        let mut noisy = frame.clone();
        for p in noisy.iter_mut() {
            if lcg(&mut s).is_multiple_of(10) {
                *p = p.wrapping_add((lcg(&mut s) % 41) as u8).wrapping_sub(20);
            }
        }
        for (side, px) in [("reference", &frame), ("query", &noisy)] {
            let path = dir.join(side).join(format!("{k:06}.png"));
            image::save_buffer(&path, px, 64, 32, image::ExtendedColorType::L8).unwrap();
        }
    });
}

fn import(folder: &Path, out: &Path) {
    let status = Command::new(semseq_bin())
        .arg("import")
        .arg(folder)
        .arg("-o")
        .arg(out)
        .args(["--rate", "1", "--force"])
        .stdout(std::process::Stdio::null())
        .status()
        .expect("semseq import");
    assert!(status.success());
}

/// The limit kernel's time for all pairs of `n` x `m` random images, in tiles of 48 queries
/// whose sums are only checksummed (no n x m output held): the time of the very D a run of
/// that size computes, on this machine, in this bench run.
fn limit_time(n: usize, m: usize) -> Duration {
    let (n, m) = (n / 4 * 4, m / 48 * 48);
    let refs = random_images(n, 1);
    let queries = random_images(m, 2);
    let clock = Instant::now();
    let check: u64 = (0..m / 48)
        .into_par_iter()
        .map(|t| {
            let sums = limit_kernel(&refs, &queries[t * 48 * PIXELS..(t + 1) * 48 * PIXELS], n, 48);
            sums.iter().map(|&v| v as u64).sum::<u64>()
        })
        .sum();
    let t = clock.elapsed();
    assert!(check > 0);
    t
}

/// Whole runs at the default settings (paper preset, no --block-queries: the whole matrix up to
/// `--memory-budget`, 2 GiB, then streaming; pooled rows), `--method vanilla` (the synthetic
/// drives have no scene attributes) and `--no-rrd`, against the limit kernel on the same n x m
/// in the same bench run.
fn scaling_section() {
    let sizes: Vec<usize> = std::env::var("SEMSEQ_BENCH_SIZES")
        .unwrap_or_else(|_| "1000,3576,10000,20000,30000,50000".into())
        .split(',')
        .map(|v| v.trim().parse().expect("SEMSEQ_BENCH_SIZES: numbers"))
        .collect();
    println!("== scaling: synthetic drives, n = m, default settings (paper, vanilla), sidecars, no .rrd");
    println!(
        "| n = m | mode | wall s | D s | enhancement s | search s | write s | peak RSS MB | query sidecar MB | \
         limit kernel s | wall / limit |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for n in sizes {
        let dir = temp_dir(&format!("scaling-{n}"));
        synthetic_drive(&dir, n);
        import(&dir.join("reference"), &dir.join("reference.mcap"));
        import(&dir.join("query"), &dir.join("query.mcap"));
        let _ = std::fs::remove_dir_all(dir.join("reference"));
        let _ = std::fs::remove_dir_all(dir.join("query"));
        // The limit kernel and the run in turn, `SEMSEQ_BENCH_PAIRS` times (default 1): this
        // machine's speed drifts over tens of seconds, so the table takes the best of each.
        let pairs: usize =
            std::env::var("SEMSEQ_BENCH_PAIRS").ok().and_then(|v| v.parse().ok()).filter(|&p| p > 0).unwrap_or(1);
        let (mut t_limit, mut f) = (f64::INFINITY, None::<RunFigures>);
        for pair in 0..pairs {
            let limit = limit_time(n, n).as_secs_f64();
            let run = run_with(&[], &dir.join("reference.mcap"), &dir.join("query.mcap"), &dir.join("out"), &[]);
            if pairs > 1 {
                let wall = run.wall.as_secs_f64();
                println!("   pair {}: limit kernel {limit:.2} s, run {wall:.2} s, ratio {:.2}", pair + 1, wall / limit);
            }
            t_limit = t_limit.min(limit);
            if f.as_ref().is_none_or(|b| run.wall < b.wall) {
                f = Some(run);
            }
        }
        let f = f.expect("pairs >= 1");
        let stage = |name: &str| {
            f.stages
                .split(", ")
                .find_map(|p| p.strip_prefix(name).map(|v| v.trim().trim_end_matches(" s").to_string()))
                .unwrap_or_default()
        };
        let sidecar = std::fs::metadata(dir.join("out/query.semseq.mcap")).map(|m| m.len()).unwrap_or(0);
        println!(
            "| {n} | {} | {:.2} | {} | {} | {} | {} | {:.0} | {:.0} | {:.2} | {:.2} |",
            f.mode,
            f.wall.as_secs_f64(),
            stage("D "),
            stage("enhancement "),
            stage("search "),
            stage("write "),
            f.peak_rss_mb,
            sidecar as f64 / 1e6,
            t_limit,
            f.wall.as_secs_f64() / t_limit
        );
        if std::env::var_os("SEMSEQ_BENCH_KEEP").is_some() {
            println!("   kept {} (SEMSEQ_BENCH_KEEP)", dir.display());
        } else {
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}

/// 480 synthetic 640x480 colour JPEGs (smooth scenes with edges and texture, quality 75, as a
/// camera writes them).
fn jpeg_frames(count: usize) -> Vec<Vec<u8>> {
    (0..count)
        .into_par_iter()
        .map(|k| {
            let mut s = 0x9e37_79b9 ^ k as u64;
            let noise: Vec<u8> = (0..640 * 480).map(|_| (lcg(&mut s) % 24) as u8).collect();
            let img = image::RgbImage::from_fn(640, 480, |x, y| {
                let (x, y) = (x as usize, y as usize);
                let sky = if y < 200 + (x + 7 * k) % 90 { 150 } else { 60 };
                let bar = if (x + 13 * k) % 160 < 20 { 80 } else { 0 };
                let v = (sky + bar + noise[y * 640 + x] as usize + (x * 40) / 640) as u8;
                image::Rgb([v, v.saturating_add(10), v.saturating_sub(20)])
            });
            let mut out = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 75).encode_image(&img).unwrap();
            out
        })
        .collect()
}

/// Decoding 480p JPEGs to the 64x32 patch-normalised frames: full decode + resize against the
/// DCT-scaled decode (1/8: 80x60) + resize, both on every core, as `semseq run` decodes.
fn jpeg_section() {
    use semseq::input::image::{decode_with, ImageSchema};
    let frames = jpeg_frames(480);
    let pre = semseq::params::Params::preset(semseq::params::Preset::Paper).preprocess;
    let schema = ImageSchema::FoxgloveCompressedProtobuf;
    let messages: Vec<Vec<u8>> = frames
        .iter()
        .map(|jpeg| {
            use foxglove::Encode;
            let m = foxglove::messages::CompressedImage {
                data: jpeg.clone().into(),
                format: "jpeg".into(),
                ..Default::default()
            };
            let mut buf = Vec::new();
            m.encode(&mut buf).unwrap();
            buf
        })
        .collect();
    let run = |scaled: bool| {
        let min = scaled.then_some((pre.width, pre.height));
        messages
            .par_iter()
            .map(|m| {
                semseq::preprocess::preprocess(
                    &decode_with(schema, m, min, semseq::input::image::DEFAULT_MAX_FRAME_PIXELS).unwrap().image,
                    &pre,
                )
            })
            .collect::<Vec<_>>()
    };
    let (full_t, full) = best_of(3, || run(false));
    let (scaled_t, scaled) = best_of(3, || run(true));
    let diff: f64 = full
        .iter()
        .zip(&scaled)
        .map(|(a, b)| a.0.pixels.iter().zip(&b.0.pixels).map(|(&x, &y)| (x as f64 - y as f64).abs()).sum::<f64>())
        .sum::<f64>()
        / (full.len() * pre.width * pre.height) as f64;
    let mean_bytes = frames.iter().map(Vec::len).sum::<usize>() / frames.len();
    println!(
        "== JPEG decoding, {} frames of 640x480 (mean {} KB) to 64x32, 2 threads",
        frames.len(),
        mean_bytes / 1024
    );
    let rate = |t: Duration| frames.len() as f64 / t.as_secs_f64();
    println!("full decode + resize:        {:.3} s, {:.0} frames/s", full_t.as_secs_f64(), rate(full_t));
    println!("DCT-scaled (1/8) + resize:   {:.3} s, {:.0} frames/s", scaled_t.as_secs_f64(), rate(scaled_t));
    println!(
        "gain {:.1}x (--jpeg-scaled-decode); mean |grey difference| of the 64x32 frames {:.2} of 255",
        full_t.as_secs_f64() / scaled_t.as_secs_f64(),
        diff
    );
}

/// The value of `key=` in a line of `key=value` words.
fn field(line: &str, key: &str) -> Option<f64> {
    line.split_whitespace().find_map(|w| w.strip_prefix(key)?.strip_prefix('=')?.parse().ok())
}

/// `SEMSEQ_BENCH_MODEL_FRAMES` (default 96): the frames the ResNet-18-shaped network sees.
fn model_frame_count() -> usize {
    std::env::var("SEMSEQ_BENCH_MODEL_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(96)
}

/// `dir/resnet18.onnx`: the ResNet-18-shaped network at 224x224 with random weights and 102
/// sigmoid outputs (`tools/make_test_models.py --resnet18`, python3 with onnx and numpy).
fn resnet18_model(dir: &Path) -> PathBuf {
    let root = repo_root();
    let model = dir.join("resnet18.onnx");
    let labels = root.join("../shared/data/places365/labels_sunattribute.txt");
    let mut gen = Command::new("python3");
    gen.arg(root.join("tools/make_test_models.py")).arg("--resnet18").arg(&model);
    if labels.exists() {
        gen.arg("--labels").arg(&labels);
    }
    let o = gen.output().expect("python3");
    assert!(o.status.success(), "make_test_models.py: {}", String::from_utf8_lossy(&o.stderr));
    model
}

/// `dir/frames.mcap`: `frames` synthetic 320x240 PNG scenes (compressed images), and the same
/// PNG bytes as files in `pngs` when given (what onnxruntime reads).
fn model_frames(dir: &Path, frames: usize, pngs: Option<&Path>) -> PathBuf {
    if let Some(folder) = pngs {
        std::fs::create_dir_all(folder).unwrap();
    }
    let rec = dir.join("frames.mcap");
    let mut w = semseq::output::recording::TraversalWriter::create(
        &rec,
        "/camera/image/compressed",
        semseq::output::recording::ImageEncoding::CompressedProtobuf,
        None,
    )
    .unwrap();
    for k in 0..frames {
        let img = image::RgbImage::from_fn(320, 240, |x, y| {
            let (x, y) = (x as usize, y as usize);
            let sky = if y < 100 + (x + 7 * k) % 60 { 170 } else { 70 };
            let v = (sky + (x * 50) / 320 + ((x / 8 + y / 8 + k) % 4) * 10) as u8;
            image::Rgb([v, v.saturating_add(15), v.saturating_sub(30)])
        });
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        if let Some(folder) = pngs {
            std::fs::write(folder.join(format!("frame{k:04}.png")), &png).unwrap();
        }
        w.compressed_image(k as u64 * 100_000_000, &png, "png").unwrap();
    }
    w.finish().unwrap();
    rec
}

/// `semseq attributes` with tract against onnxruntime on the same frames and thread counts.
fn models_section() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python_ok = Command::new("python3")
        .args(["-c", "import onnx, onnxruntime, numpy, PIL"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !python_ok {
        println!("== models: skipped (python3 needs onnx, onnxruntime, numpy and pillow)");
        return;
    }
    let frames = model_frame_count();
    let dir = temp_dir("models");
    let model = resnet18_model(&dir);
    // The frames: PNG files for onnxruntime, the same bytes in a recording for semseq.
    let images = dir.join("frames");
    let rec = model_frames(&dir, frames, Some(&images));
    println!("== scene-attribute model: ResNet-18 shape, 224x224, 102 outputs, {frames} frames of 320x240 PNG");
    // The library pip's onnxruntime ships, for semseq's second backend.
    let lib = Command::new("python3")
        .args([
            "-c",
            "import onnxruntime, os, glob; print(sorted(glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi', 'libonnxruntime.so*')))[0])",
        ])
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|l| !l.is_empty());
    println!("{:<46} {:>8} {:>10}", "engine", "threads", "frames/s");
    for threads in [1usize, 2] {
        let attributes = |backend: &[&str]| {
            let out = dir.join(format!("attrs{threads}.mcap"));
            let (t, _) = best_of(3, || {
                let o = Command::new(semseq_bin())
                    .env("RAYON_NUM_THREADS", threads.to_string())
                    .arg("attributes")
                    .arg(&rec)
                    .arg("--model")
                    .arg(&model)
                    .arg("-o")
                    .arg(&out)
                    .arg("--force")
                    .args(backend)
                    .output()
                    .expect("semseq");
                assert!(o.status.success(), "semseq attributes: {}", String::from_utf8_lossy(&o.stderr));
            });
            frames as f64 / t.as_secs_f64()
        };
        let ours = attributes(&[]);
        let ours_ort = lib.as_ref().map(|l| attributes(&["--model-backend", "onnxruntime", "--onnxruntime-lib", l]));
        let o = Command::new("python3")
            .arg(root.join("tools/bench_onnxruntime.py"))
            .arg(&model)
            .arg(&images)
            .args(["--threads", &threads.to_string(), "--batch", "8", "--repeat", "3"])
            .output()
            .expect("python3");
        assert!(o.status.success(), "bench_onnxruntime.py: {}", String::from_utf8_lossy(&o.stderr));
        let line = String::from_utf8_lossy(&o.stdout).to_string();
        let infer = field(&line, "infer_fps").unwrap_or(f64::NAN);
        let total = field(&line, "total_fps").unwrap_or(f64::NAN);
        println!("{:<46} {:>8} {:>10.1}", "semseq attributes (tract, whole process)", threads, ours);
        if let Some(o) = ours_ort {
            println!("{:<46} {:>8} {:>10.1}", "semseq attributes (--model-backend onnxruntime)", threads, o);
        }
        println!("{:<46} {:>8} {:>10.1}", "onnxruntime inference only", threads, infer);
        println!("{:<46} {:>8} {:>10.1}", "onnxruntime + Pillow decode and resize", threads, total);
        println!(
            "ratio semseq / onnxruntime at {threads} thread{}: {:.2} (inference only), {:.2} (with preprocessing)",
            if threads == 1 { "" } else { "s" },
            ours / infer,
            ours / total
        );
        if let Some(o) = ours_ort {
            println!(
                "ratio semseq --model-backend onnxruntime / onnxruntime: {:.2} (inference only), {:.2} (with preprocessing)",
                o / infer,
                o / total
            );
        }
    }
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument is ignored.
    let sections =
        std::env::var("SEMSEQ_BENCH").unwrap_or_else(|_| "kernel,nordland,scaling,jpeg,models,descriptors".into());
    let on = |s: &str| sections.split(',').any(|x| x.trim() == s);
    let mut limit = None;
    if on("kernel") {
        limit = Some(kernel_section(3576));
    }
    if on("nordland") {
        let l = *limit.get_or_insert_with(|| limit_rate(3576));
        nordland_section(l);
    }
    if on("scaling") {
        scaling_section();
    }
    if on("jpeg") {
        jpeg_section();
    }
    if on("models") {
        models_section();
    }
    if on("frames") {
        frames_section();
    }
    if on("descriptors") {
        descriptors_section();
    }
    if on("video") {
        video_section();
    }
    if on("search") {
        search_section();
    }
    if on("pool") {
        pool_section();
    }
    if on("dblock") {
        dblock_section();
    }
}

/// One streamed block of D at 30 000 references (`SEMSEQ_BENCH_REFS`): 384 random 64x32
/// queries against random references, every SAD kernel of this CPU, with the references in
/// chunks of `REFERENCE_CHUNK` (the default) and in one pass (`n`, as before the chunks), best
/// of `SEMSEQ_BENCH_REPEATS` (5) blocks, the kernels in turn; against the limit kernel on the
/// same 30 000 x 384 in the same run. The estimate for n x n is the block's time times n / 384.
fn dblock_section() {
    use semseq::difference::{difference_block_into_chunked, Kernel, Packed, REFERENCE_CHUNK};
    let n: usize = std::env::var("SEMSEQ_BENCH_REFS").ok().and_then(|v| v.parse().ok()).unwrap_or(30_000) / 4 * 4;
    let reps: usize = std::env::var("SEMSEQ_BENCH_REPEATS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    let m = 384;
    println!("== one streamed block of D: {n} references x {m} queries, {} threads", rayon::current_num_threads());
    let split = |b: &[u8]| b.chunks_exact(PIXELS).map(|c| c.to_vec()).collect::<Vec<_>>();
    let (refs, queries) = (random_images(n, 11), random_images(m, 12));
    let (r, q) = (Packed::new(&split(&refs)), Packed::new(&split(&queries)));
    let scale = semseq::params::DifferenceScale::PixelCount;
    let want = limit_kernel(&refs, &queries, n, m);
    let mut runs: Vec<(Kernel, usize, Duration)> = Vec::new();
    for &k in &Kernel::available() {
        for chunk in [REFERENCE_CHUNK, n] {
            runs.push((k, chunk, Duration::MAX));
        }
    }
    let mut out = vec![0f32; n * m];
    let mut t_limit = Duration::MAX;
    for _ in 0..reps {
        let clock = Instant::now();
        std::hint::black_box(limit_kernel(&refs, &queries, n, m));
        t_limit = t_limit.min(clock.elapsed());
        for (k, chunk, best) in runs.iter_mut() {
            let clock = Instant::now();
            difference_block_into_chunked(*k, &r, &q, 0, scale, *chunk, &mut out);
            *best = (*best).min(clock.elapsed());
            // Each kernel's block equals the limit kernel's sums (a spot check; the tests
            // compare every kernel with the naive one).
            for i in [0, n * m / 2 + 5, n * m - 1] {
                assert_eq!(out[i], want[i] as f32 / PIXELS as f32);
            }
        }
    }
    let per_nn = |t: Duration| t.as_secs_f64() * n as f64 / m as f64;
    println!("| kernel | references per pass | block s | estimate {n} x {n} s | / limit kernel |");
    println!("|---|---|---|---|---|");
    println!("| limit kernel ({}) | {n} | {:.4} | {:.2} | 1.00 |", limit_isa(), t_limit.as_secs_f64(), per_nn(t_limit));
    for (k, chunk, t) in runs {
        println!(
            "| {} | {chunk} | {:.4} | {:.2} | {:.2} |",
            k.name(),
            t.as_secs_f64(),
            per_nn(t),
            t.as_secs_f64() / t_limit.as_secs_f64()
        );
    }
}

/// `min_pool` against `min_pool_naive` on 2000 random rows of 30 000 values (a 30 000-frame
/// reference), pooled by 15 as a streamed run pools them to at most 2048 values.
fn pool_section() {
    use semseq::output::rows::{min_pool, min_pool_naive};
    let (n, rows, factor) = (30_000usize, 2000usize, 15usize);
    let data = random_f32(n * rows, 23);
    println!("== pool: {rows} rows of {n} values, pooled by {factor}");
    let mut times = Vec::new();
    for (name, pool) in [("min_pool", min_pool as fn(&[f32], usize) -> Vec<f32>), ("min_pool_naive", min_pool_naive)] {
        let (t, out) = best_of(product_repeats(), || data.chunks(n).map(|row| pool(row, factor)).collect::<Vec<_>>());
        println!("{name}: {:.3} s, {:.3} ns per value", t.as_secs_f64(), t.as_secs_f64() * 1e9 / (n * rows) as f64);
        times.push((t, out));
    }
    let bits = |rows: &[Vec<f32>]| rows.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&times[0].1), bits(&times[1].1), "min_pool and its naive twin disagree");
    println!("naive / fast: {:.2}", times[1].0.as_secs_f64() / times[0].0.as_secs_f64());
}

/// The sequence search alone (`semseq::search::search_raw`, the `paper` preset: ds 15, seven
/// velocities, 5 candidates) on random z-scores: the whole 3576 x 3576 matrix and one streaming
/// block of 30 000 references (384 queries and the ds columns around them); best of
/// `SEMSEQ_BENCH_REPEATS` (5), with the nanoseconds per start and query.
fn search_section() {
    let params = semseq::params::Params::preset(semseq::params::Preset::Paper).search;
    println!(
        "== search: `paper` preset (ds {}, v {}..{}), kernel {}",
        params.ds,
        params.vmin,
        params.vmax,
        semseq::search::SearchKernel::detect().name()
    );
    for (n, m) in [(3576usize, 3576usize), (30_000, 384 + 16)] {
        let dd = semseq::types::Matrix { n_ref: n, n_query: m, data: random_f32(n * m, 17) };
        let (t, u) = best_of(product_repeats(), || semseq::search::search_raw(&dd, &params));
        let found = u.matches.iter().filter(|m| m.sums.is_some()).count();
        println!(
            "{n} x {m}: {:.3} s, {:.2} ns per start and query ({found} queries searched)",
            t.as_secs_f64(),
            t.as_secs_f64() * 1e9 / (n as f64 * found as f64)
        );
    }
}

/// The access units of the video channel of `path`, in log-time order.
fn video_units(path: &Path) -> Vec<Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    let mut units: Vec<(u64, Vec<u8>)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.schema.as_ref().is_some_and(|s| s.name == "foxglove.CompressedVideo"))
        .map(|m| (m.log_time, semseq::input::video::compressed_video_protobuf(&m.data).unwrap().data.into_owned()))
        .collect();
    units.sort_by_key(|u| u.0);
    units.into_iter().map(|u| u.1).collect()
}

/// FFmpeg's best time over `repeats` decodings of the `codec` stream at `path` (PyAV, one
/// thread).
fn pyav_decode(path: &Path, repeats: usize, codec: semseq::input::video::Codec) -> Option<(f64, String)> {
    let o = Command::new("python3")
        .arg(repo_root().join("tools/bench_pyav_decode.py"))
        .arg(path)
        .arg(repeats.to_string())
        .arg(codec.name())
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    let line = String::from_utf8_lossy(&o.stdout).to_string();
    let best = line.split_once("\"best_s\":")?.1.split([',', '}']).next()?.trim().parse().ok()?;
    let version = line.split_once("\"ffmpeg\":")?.1.trim().trim_end_matches('}').trim().trim_matches('"').to_string();
    Some((best, version))
}

/// H.264 (and AV1) decoding against FFmpeg on the same 640x480 streams (see the module
/// documentation).
fn video_section() {
    use semseq::input::video::Codec;
    let Some(corridor) = Some(repo_root().join("../shared/data/corridor/ref")).filter(|p| p.is_dir()) else {
        println!("== video: skipped (no ../shared/data/corridor next to the repository)");
        return;
    };
    let dir = temp_dir("video");
    for (codec, profile, label) in [
        (Codec::H264, "high", "High profile (x264's default: CABAC, 8x8 transform)"),
        (Codec::H264, "baseline", "Constrained Baseline (CAVLC)"),
        (Codec::Av1, "", "SVT-AV1 (its default prediction structure, hidden frames)"),
    ] {
        let stream = dir.join(format!("corridor-640x480-{}{profile}.mcap", codec.name()));
        let mut args = vec!["--size", "640x480", "--codec", codec.name()];
        if !profile.is_empty() {
            args.extend(["--profile", profile]);
        }
        let made = Command::new("python3")
            .arg(repo_root().join("tools/write_video.py"))
            .args([corridor.as_os_str(), stream.as_os_str()])
            .args(args)
            .output();
        if !made.as_ref().is_ok_and(|o| o.status.success()) {
            println!(
                "== video: skipped (tools/write_video.py failed: python3 with av, mcap-protobuf-support, pillow?)"
            );
            return;
        }
        video_stream(&stream, codec, label);
    }
}

/// [`video_section`] on one stream.
fn video_stream(stream: &Path, codec: semseq::input::video::Codec, label: &str) {
    use semseq::input::video::{Codec, Decoded, VideoDecoder};
    let units = video_units(stream);
    let bytes: usize = units.iter().map(Vec::len).sum();
    let decode = || {
        let mut d = VideoDecoder::new(codec).unwrap();
        units.iter().filter(|u| matches!(d.decode(u).unwrap(), Decoded::Frame(_))).count()
    };
    let frames = decode();
    assert_eq!(frames, units.len(), "every access unit is a frame");
    let repeats = product_repeats();
    let (mut ours, mut theirs, mut version) = (f64::INFINITY, f64::INFINITY, String::new());
    for _ in 0..repeats {
        let t = Instant::now();
        decode();
        ours = ours.min(t.elapsed().as_secs_f64());
        if let Some((best, v)) = pyav_decode(stream, 1, codec) {
            theirs = theirs.min(best);
            version = v;
        }
    }
    let (name, ours_name, theirs_name, target) = match codec {
        Codec::Av1 => ("AV1", "rav1d", "libdav1d", "no target: the issue's is for H.264"),
        _ => ("H.264", "OpenH264", "h264", "target >= 0.5"),
    };
    println!(
        "== video: {name} {label}, {frames} frames of 640x480 (mean {} KB per access unit), one thread, best of {repeats}",
        bytes / units.len() / 1024
    );
    let rate = |t: f64| frames as f64 / t;
    println!("semseq ({ours_name}, to luma):  {ours:.3} s, {:.0} frames/s", rate(ours));
    if theirs.is_finite() {
        println!("FFmpeg {version} ({theirs_name}, PyAV):      {theirs:.3} s, {:.0} frames/s", rate(theirs));
        println!("semseq / FFmpeg: {:.2} ({target})", theirs / ours);
    } else {
        println!("FFmpeg (PyAV): not measured (tools/bench_pyav_decode.py failed)");
    }
    let pre = semseq::params::Params::preset(semseq::params::Preset::Paper).preprocess;
    let (t, traversal) =
        best_of(3, || semseq::input::read_traversal(stream, &semseq::input::ReadOptions::default(), &pre).unwrap());
    println!(
        "semseq run's reading (decode on one thread, preprocess to {}x{} on the others): {:.3} s, {:.0} frames/s",
        pre.width,
        pre.height,
        t.as_secs_f64(),
        traversal.images.len() as f64 / t.as_secs_f64()
    );
}

/// Peak memory of a run on large frames: decoded and preprocessed one at a time, so the peak is
/// about threads x one full-resolution frame, not every frame of the traversal.
fn frames_section() {
    let side: u32 = std::env::var("SEMSEQ_BENCH_FRAME_SIDE").ok().and_then(|v| v.parse().ok()).unwrap_or(4000);
    let frames = 20u32;
    let dir = temp_dir("frames");
    let mut recordings = Vec::new();
    for (name, shift) in [("reference", 0u32), ("query", 7)] {
        let folder = dir.join(name);
        std::fs::create_dir_all(&folder).expect("frame folder");
        for i in 0..frames {
            let img = image::GrayImage::from_fn(side, side, |x, y| {
                image::Luma([((x / 50 + y / 50) * 40 + i * 13 + shift) as u8])
            });
            img.save(folder.join(format!("{i:03}.png"))).expect("write a PNG frame");
        }
        let rec = dir.join(format!("{name}.mcap"));
        let o = Command::new(semseq_bin())
            .args(["import", "--force"])
            .arg(&folder)
            .arg("-o")
            .arg(&rec)
            .output()
            .expect("run semseq import");
        assert!(o.status.success(), "semseq import failed: {}", String::from_utf8_lossy(&o.stderr));
        recordings.push(rec);
    }
    let held_mb = (frames as f64) * (side as f64) * (side as f64) / 1e6;
    println!("== frames: {frames} + {frames} grey PNG frames of {side}x{side}, openseqslam, vanilla, no .rrd");
    println!("| threads | wall s | peak RSS MB | all decoded frames of one traversal, MB |");
    println!("|---|---|---|---|");
    for threads in ["1", "2"] {
        let clock = Instant::now();
        let o = Command::new(semseq_bin())
            .args(["-v", "run", "--preset", "openseqslam", "--method", "vanilla", "--no-rrd", "--force"])
            .arg("--reference")
            .arg(&recordings[0])
            .arg("--query")
            .arg(&recordings[1])
            .arg("--out")
            .arg(dir.join("out"))
            .env("RUST_LOG", "info")
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .expect("run semseq");
        let wall = clock.elapsed();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "semseq run failed:\n{stderr}");
        let peak = stderr
            .lines()
            .find_map(|l| l.split_once("peak RSS:").map(|(_, v)| v.trim().trim_end_matches(" MB").to_string()))
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        println!("| {threads} | {:.2} | {peak:.1} | {held_mb:.0} |", wall.as_secs_f64());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `len` deterministic random values in [-1, 1).
fn random_f32(len: usize, seed: u64) -> Vec<f32> {
    let mut s = seed;
    (0..len).map(|_| (lcg(&mut s) as f64 / (1u64 << 31) as f64) as f32 * 2.0 - 1.0).collect()
}

/// numpy's best time of `a @ b.T` (float32, m x d times (n x d)^T; `tools/bench_numpy_matmul.py`)
/// with its BLAS threads at their default, or at one thread.
fn numpy_matmul(n: usize, m: usize, d: usize, one_thread: bool) -> Option<f64> {
    let mut c = Command::new("python3");
    c.arg(repo_root().join("tools/bench_numpy_matmul.py")).args([n, m, d, 2].map(|v| v.to_string()));
    if one_thread {
        c.envs([("OPENBLAS_NUM_THREADS", "1"), ("OMP_NUM_THREADS", "1"), ("MKL_NUM_THREADS", "1")]);
    }
    let o = c.output().ok().filter(|o| o.status.success())?;
    let line = String::from_utf8_lossy(&o.stdout).to_string();
    // The value of "best_s" in the JSON line.
    line.split_once("\"best_s\":")?.1.split([',', '}']).next()?.trim().parse().ok()
}

/// The frames/s of `semseq descriptors REC --model MODEL` (best of 3, the figure it prints:
/// decoding, preprocessing and inference), at `threads` threads or rayon's default.
fn descriptor_inference(rec: &Path, model: &Path, out: &Path, threads: Option<usize>) -> f64 {
    let mut best = f64::NAN;
    for _ in 0..3 {
        let _ = std::fs::remove_file(out);
        let mut c = Command::new(semseq_bin());
        c.arg("descriptors").arg(rec).arg("--model").arg(model).arg("-o").arg(out);
        if let Some(t) = threads {
            c.env("RAYON_NUM_THREADS", t.to_string());
        }
        let o = c.output().expect("semseq");
        assert!(o.status.success(), "semseq descriptors: {}", String::from_utf8_lossy(&o.stderr));
        let stdout = String::from_utf8_lossy(&o.stdout).to_string();
        let fps = stdout
            .lines()
            .find_map(|l| l.strip_prefix("inference:")?.split_once('(')?.1.split_whitespace().next()?.parse().ok())
            .unwrap_or(f64::NAN);
        best = best.max(fps);
    }
    best
}

/// Rounds of the products, ours and numpy's in turn (`SEMSEQ_BENCH_REPEATS`, default 5): on a
/// shared machine a single run can take twice as long, for either.
fn product_repeats() -> usize {
    std::env::var("SEMSEQ_BENCH_REPEATS").ok().and_then(|v| v.parse().ok()).filter(|&r| r > 0).unwrap_or(5)
}

/// Learned descriptors (issue 16): the product `Q R^T` of `dot_block` and the cosine
/// `distance_matrix` against numpy's `@`, and the frames/s of `semseq descriptors`.
fn descriptors_section() {
    let (n, m) = (3576usize, 3576usize);
    let numpy_ok = Command::new("python3").args(["-c", "import numpy"]).output().is_ok_and(|o| o.status.success());
    let default_threads = rayon::current_num_threads();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a pool of 1 thread");
    println!("== descriptor distance matrix, {n} references x {m} queries, random f32 descriptors");
    println!(
        "ours: semseq::descriptor::gemm::dot_block (matrixmultiply sgemm, tiles {} x {}) and distance_matrix \
         (cosine: normalisation, dot_block, 1 - dot); {} rounds of ours (best of 2) and numpy's in turn",
        semseq::descriptor::gemm::TILE_QUERIES,
        semseq::descriptor::gemm::TILE_REFERENCES,
        product_repeats()
    );
    if numpy_ok {
        println!("numpy: a @ b.T on float32 (tools/bench_numpy_matmul.py), per round the best of 2 after a warm-up");
    } else {
        println!("numpy: skipped (python3 needs numpy)");
    }
    println!(
        "| D | threads | kernel | ours s (best) | GFLOP/s | numpy s (best) | numpy / ours: median of the rounds (range) | target >= 0.5 |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for dims in [512usize, 4096] {
        let reference = random_f32(n * dims, 16);
        let query = random_f32(m * dims, 17);
        let descriptors = |values: &[f32]| semseq::descriptor::Descriptors {
            dims,
            values: values.to_vec(),
            source: "bench".into(),
            model: None,
        };
        let (dr, dq) = (descriptors(&reference), descriptors(&query));
        let flop = 2.0 * n as f64 * m as f64 * dims as f64;
        for threads in [default_threads, 1] {
            let run = |f: &(dyn Fn() + Sync)| {
                let go = || {
                    let clock = Instant::now();
                    f();
                    clock.elapsed().as_secs_f64()
                };
                if threads == 1 {
                    one.install(go)
                } else {
                    go()
                }
            };
            let dot = || {
                std::hint::black_box(semseq::descriptor::gemm::dot_block(&reference, &query, dims, 0, m));
            };
            let dist = || {
                std::hint::black_box(semseq::descriptor::distance_matrix(
                    &dr,
                    &dq,
                    semseq::descriptor::Distance::Cosine,
                ));
            };
            // Rounds of ours and numpy's in turn, so that both see the same load; per round the
            // best of 2 (after a warm-up, once), and the ratio of the round.
            run(&dot);
            let mut rounds: Vec<[f64; 3]> = Vec::new();
            for _ in 0..product_repeats() {
                let ours = |f: &(dyn Fn() + Sync)| run(f).min(run(f));
                let (d, c) = (ours(&dot), ours(&dist));
                let np = if numpy_ok { numpy_matmul(n, m, dims, threads == 1).unwrap_or(f64::NAN) } else { f64::NAN };
                rounds.push([d, c, np]);
            }
            let numpy_threads = if threads == 1 { "1" } else { "default" };
            for (k, kernel) in ["dot_block", "distance_matrix cosine"].into_iter().enumerate() {
                let best = rounds.iter().map(|r| r[k]).fold(f64::INFINITY, f64::min);
                let np_best = rounds.iter().map(|r| r[2]).fold(f64::INFINITY, f64::min);
                let mut ratios: Vec<f64> = rounds.iter().map(|r| r[2] / r[k]).collect();
                ratios.sort_by(f64::total_cmp);
                let (np, ratio, target) = if numpy_ok && np_best.is_finite() {
                    let median = ratios[ratios.len() / 2];
                    (
                        format!("{np_best:.3} ({numpy_threads})"),
                        format!("{median:.2} ({:.2}..{:.2})", ratios[0], ratios[ratios.len() - 1]),
                        if median >= 0.5 { "met" } else { "NOT met" }.to_string(),
                    )
                } else {
                    ("skipped".into(), "-".into(), "-".into())
                };
                println!(
                    "| {dims} | {threads} | {kernel} | {best:.3} | {:.1} | {np} | {ratio} | {target} |",
                    flop / best / 1e9
                );
            }
        }
    }
    // Inference: what `semseq descriptors` prints (decoding and preprocessing included).
    let dir = temp_dir("descriptors");
    let root = repo_root();
    let mut cases = vec![(
        "tiny_descriptor.onnx (24x32, D = 16), fixtures/reference.mcap".to_string(),
        root.join("fixtures/reference.mcap"),
        root.join("fixtures/models/tiny_descriptor.onnx"),
        280usize,
    )];
    let python_ok =
        Command::new("python3").args(["-c", "import onnx, numpy"]).output().is_ok_and(|o| o.status.success());
    if python_ok {
        let frames = model_frame_count();
        let model = resnet18_model(&dir);
        let rec = model_frames(&dir, frames, None);
        cases.push((format!("ResNet-18 shape (224x224, D = 102), {frames} 320x240 PNG"), rec, model, frames));
    } else {
        println!("descriptor inference, ResNet-18 shape: skipped (python3 needs onnx and numpy)");
    }
    println!("== semseq descriptors: inference frames/s (decoding and preprocessing included, best of 3)");
    println!("| model, frames | frames | threads | frames/s |");
    println!("|---|---|---|---|");
    for (label, rec, model, frames) in &cases {
        for threads in [None, Some(1)] {
            let fps = descriptor_inference(rec, model, &dir.join("desc.npy"), threads);
            let t = threads.map_or(format!("{default_threads} (default)"), |t| t.to_string());
            println!("| {label} | {frames} | {t} | {fps:.1} |");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
