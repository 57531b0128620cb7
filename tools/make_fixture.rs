//! Generates a synthetic reference/query traversal pair with local condition changes, the way
//! the paper's argument needs them (Garg et al. 2017, Section I and Fig. 1): a route through
//! bright open road, an indoor corridor, a dark room and an underground car park. Indoor
//! segments share a strong common structure (corridors look alike), so a frame there is close to
//! every frame of its segment; the query is driven at night (darker, lower contrast, noisier
//! outdoors, lights on indoors) at a varying speed.
//!
//! ```text
//! cargo run --release --example make-fixture -- fixtures/          # the committed pair
//! cargo run --release --example make-fixture -- OUT --frames 600 --seed 7
//! ```
//!
//! Writes `reference.mcap` (foxglove.CompressedImage protobuf, 128x64 JPEG, plus
//! `semseq.SceneAttributes` with 12 named attributes), `query.mcap` (foxglove.RawImage protobuf,
//! mono8 64x32), `ground_truth.csv` (`query_index,reference_index`) and `segments.csv` (the true
//! environment of each reference frame).

use std::io::Write;
use std::path::PathBuf;

use semseq::output::recording::{ImageEncoding, TraversalWriter};
use semseq::rng::SplitMix64 as Rng;

const W: usize = 128;
const H: usize = 64;

/// A smooth random field in [-1, 1]-ish: a sum of Gaussian blobs and oriented bars.
fn random_field(rng: &mut Rng, blobs: usize) -> Vec<f64> {
    let mut f = vec![0.0; W * H];
    for _ in 0..blobs {
        let (cx, cy) = (rng.next_f64() * W as f64, rng.next_f64() * H as f64);
        let s = 2.0 + rng.next_f64() * 7.0;
        let a = rng.normal();
        let bar = rng.next_f64() < 0.3;
        let theta = rng.next_f64() * std::f64::consts::PI;
        let (c, sn) = (theta.cos(), theta.sin());
        for y in 0..H {
            for x in 0..W {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let r2 = if bar {
                    let along = dx * c + dy * sn;
                    let across = -dx * sn + dy * c;
                    across * across + (along * along) / 16.0
                } else {
                    dx * dx + dy * dy
                };
                f[y * W + x] += a * (-r2 / (2.0 * s * s)).exp();
            }
        }
    }
    let sd = (f.iter().map(|v| v * v).sum::<f64>() / f.len() as f64).sqrt().max(1e-9);
    f.iter_mut().for_each(|v| *v /= sd);
    f
}

/// The environments along the route.
#[derive(Clone, Copy)]
struct Env {
    name: &'static str,
    /// Weight of the structure shared by every frame of this environment.
    shared: f64,
    brightness: f64,
    contrast: f64,
    noise: f64,
    /// Night: brightness and contrast factors, extra noise (lights on indoors).
    night: (f64, f64, f64),
    /// Mean scene attributes (12 named below).
    attributes: [f64; 12],
}

const LABELS: [&str; 12] = [
    "open area",
    "natural light",
    "sky",
    "vegetation",
    "enclosed area",
    "man-made",
    "artificial light",
    "cluttered",
    "dark",
    "concrete",
    "driving",
    "indoor lighting",
];

const ENVS: [Env; 4] = [
    Env {
        name: "open road",
        shared: 0.0,
        brightness: 140.0,
        contrast: 38.0,
        noise: 3.0,
        night: (0.15, 0.25, 0.8),
        attributes: [0.9, 0.85, 0.8, 0.6, 0.1, 0.4, 0.1, 0.2, 0.1, 0.3, 0.8, 0.05],
    },
    Env {
        name: "indoor corridor",
        shared: 0.5,
        brightness: 115.0,
        contrast: 40.0,
        noise: 3.0,
        night: (0.9, 0.9, 3.0),
        attributes: [0.1, 0.1, 0.0, 0.05, 0.9, 0.9, 0.8, 0.5, 0.2, 0.3, 0.05, 0.85],
    },
    Env {
        name: "dark room",
        shared: 0.3,
        brightness: 14.0,
        contrast: 8.0,
        noise: 0.6,
        night: (0.9, 0.9, 0.3),
        attributes: [0.2, 0.05, 0.0, 0.05, 0.8, 0.6, 0.2, 0.3, 0.9, 0.2, 0.05, 0.3],
    },
    Env {
        name: "car park",
        shared: 0.45,
        brightness: 85.0,
        contrast: 35.0,
        noise: 3.0,
        night: (0.85, 0.85, 3.0),
        attributes: [0.4, 0.1, 0.05, 0.0, 0.6, 0.95, 0.6, 0.2, 0.5, 0.9, 0.7, 0.4],
    },
];

/// (environment, length) runs of the reference route, scaled to `frames`.
const ROUTE: [(usize, usize); 7] = [(0, 50), (1, 45), (0, 35), (2, 30), (3, 45), (1, 35), (0, 40)];

fn main() {
    let mut args = std::env::args().skip(1);
    let mut out = PathBuf::from("fixtures");
    let mut frames = 280usize;
    let mut seed = 2017u64;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--frames" => frames = args.next().and_then(|v| v.parse().ok()).expect("--frames N"),
            "--seed" => seed = args.next().and_then(|v| v.parse().ok()).expect("--seed N"),
            "-h" | "--help" => {
                eprintln!("usage: make-fixture [OUT_DIR] [--frames N] [--seed S]");
                return;
            }
            other => out = PathBuf::from(other),
        }
    }
    std::fs::create_dir_all(&out).expect("create output directory");
    let mut rng = Rng::new(seed);

    // Environment of every reference position.
    let total: usize = ROUTE.iter().map(|r| r.1).sum();
    let mut env_of = Vec::with_capacity(frames);
    for &(e, len) in &ROUTE {
        let n = (len * frames + total / 2) / total;
        env_of.extend(std::iter::repeat_n(e, n));
    }
    env_of.resize(frames, ROUTE[ROUTE.len() - 1].0);
    let shared: Vec<Vec<f64>> = ENVS.iter().map(|_| random_field(&mut rng, 40)).collect();
    // One place field per reference position, correlated along the route like video frames
    // (AR(1), correlation RHO between neighbours); between positions it is interpolated.
    const RHO: f64 = 0.85;
    let mut places: Vec<Vec<f64>> = vec![random_field(&mut rng, 30)];
    for _ in 0..frames {
        let fresh = random_field(&mut rng, 30);
        let prev = places.last().expect("non-empty");
        let next = prev.iter().zip(&fresh).map(|(p, f)| RHO * p + (1.0 - RHO * RHO).sqrt() * f).collect();
        places.push(next);
    }

    let render = |rng: &mut Rng, pos: f64, night: bool| -> Vec<u8> {
        let k = (pos.floor() as usize).min(frames - 1);
        let f = pos - k as f64;
        let env = ENVS[env_of[k]];
        let (bf, cf, extra) = if night { env.night } else { (1.0, 1.0, 0.0) };
        let (b, c, noise) = (env.brightness * bf, env.contrast * cf, (env.noise * env.noise + extra * extra).sqrt());
        let s = &shared[env_of[k]];
        (0..W * H)
            .map(|i| {
                let place = (1.0 - f) * places[k][i] + f * places[k + 1][i];
                let v = b + c * ((1.0 - env.shared) * place + env.shared * s[i]) + noise * rng.normal();
                v.round().clamp(0.0, 255.0) as u8
            })
            .collect()
    };

    // Reference: one frame per position, 1 Hz, 128x64 JPEG, attributes per frame.
    let labels: Vec<String> = LABELS.iter().map(|s| s.to_string()).collect();
    let t_ref = 1_700_000_000_000_000_000u64;
    let mut w = TraversalWriter::create(
        &out.join("reference.mcap"),
        "/camera/image/compressed",
        ImageEncoding::CompressedProtobuf,
        Some(&labels),
    )
    .expect("create reference.mcap");
    for i in 0..frames {
        let px = render(&mut rng, i as f64, false);
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 80)
            .encode(&px, W as u32, H as u32, image::ExtendedColorType::L8)
            .expect("encode JPEG");
        let t = t_ref + i as u64 * 1_000_000_000;
        w.compressed_image(t, &jpeg, "jpeg").expect("write image");
        let attrs: Vec<f64> =
            ENVS[env_of[i]].attributes.iter().map(|&a| (a + 0.06 * rng.normal()).clamp(0.0, 1.0)).collect();
        w.attributes(t, &attrs).expect("write attributes");
    }
    w.finish().expect("finish reference.mcap");

    // Query: at night, speed varying smoothly between about 0.8 and 1.2, 64x32 raw mono8.
    let t_query = t_ref + 86_400 * 180 * 1_000_000_000;
    let mut w = TraversalWriter::create(&out.join("query.mcap"), "/camera/image_raw", ImageEncoding::RawProtobuf, None)
        .expect("create query.mcap");
    let mut gt = std::fs::File::create(out.join("ground_truth.csv")).expect("create ground_truth.csv");
    writeln!(gt, "query_index,reference_index").unwrap();
    let (mut pos, mut j) = (2.0f64, 0usize);
    while pos < (frames - 2) as f64 {
        let px = render(&mut rng, pos, true);
        // 2x2 box down-sampling to 64x32.
        let small: Vec<u8> = (0..H / 2)
            .flat_map(|y| (0..W / 2).map(move |x| (y, x)))
            .map(|(y, x)| {
                let s: u32 = [(0, 0), (0, 1), (1, 0), (1, 1)]
                    .iter()
                    .map(|(dy, dx)| px[(2 * y + dy) * W + 2 * x + dx] as u32)
                    .sum();
                ((s + 2) / 4) as u8
            })
            .collect();
        w.raw_mono8(t_query + j as u64 * 1_000_000_000, W / 2, H / 2, &small).expect("write image");
        writeln!(gt, "{j},{}", pos.round() as usize).unwrap();
        let speed = 1.0 + 0.17 * (j as f64 / 23.0).sin();
        pos += speed;
        j += 1;
    }
    w.finish().expect("finish query.mcap");

    let mut seg = std::fs::File::create(out.join("segments.csv")).expect("create segments.csv");
    writeln!(seg, "reference_index,environment").unwrap();
    for (i, &e) in env_of.iter().enumerate() {
        writeln!(seg, "{i},{}", ENVS[e].name).unwrap();
    }
    eprintln!("wrote {} reference and {j} query frames to {}", frames, out.display());
}
