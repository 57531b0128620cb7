//! Property tests: every fast kernel against its naive twin on random inputs (seeded, so a
//! failure reproduces), and independence of the thread count.
//!
//! - Difference matrix: every SAD kernel this CPU runs (portable, AVX2, AVX-512BW) equals the
//!   naive SAD bit for bit, for image lengths around the vector widths and any n, m (partial
//!   register blocks).
//! - Contrast enhancement: single precision (the `openseqslam` preset) bit for bit; double
//!   precision (prefix sums) within 1e-5 relative of the two-pass statistics; zero-variance
//!   windows and one-frame segments give the same NaN/zero pattern.
//! - Sequence search: identical matches (indices, f64 ratios, acceptance).

use semseq::difference::{difference_matrix, difference_matrix_naive, difference_matrix_with, Kernel};
use semseq::enhance::{enhance, enhance_naive, Window};
use semseq::params::{Arithmetic, DifferenceScale, Params, Preset, ZeroVariance};
use semseq::search::{search, search_naive};
use semseq::segment::segments_from_labels;
use semseq::types::{Matrix, Segment};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn images(&mut self, count: usize, len: usize) -> Vec<Vec<u8>> {
        let mode = self.below(3);
        (0..count)
            .map(|_| {
                (0..len)
                    .map(|_| match mode {
                        0 => self.next() as u8,
                        // the extremes: every |a - b| is 0 or 255
                        1 => [0, 255][self.below(2)],
                        // patch-normalised-like: around 127
                        _ => (127 + self.below(7) as i32 - 3) as u8,
                    })
                    .collect()
            })
            .collect()
    }
}

fn with_threads<T: Send>(n: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(f)
}

fn bits(m: &Matrix) -> Vec<u32> {
    m.data.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn every_sad_kernel_equals_naive() {
    let kernels = Kernel::available();
    println!("kernels on this CPU: {:?} (detected: {:?})", kernels, Kernel::detect());
    let mut rng = Rng(1);
    for case in 0..120 {
        let len = [1, 2, 31, 32, 33, 63, 64, 65, 127, 200, 2048][rng.below(11)];
        let (n, m) = (rng.below(14), rng.below(11));
        let r = rng.images(n, len);
        let q = rng.images(m, len);
        let scale = if case % 2 == 0 { DifferenceScale::ReferenceCount } else { DifferenceScale::PixelCount };
        let want = difference_matrix_naive(&r, &q, scale);
        for &k in &kernels {
            let got = difference_matrix_with(k, &r, &q, scale);
            assert_eq!(bits(&got), bits(&want), "case {case}: {} on {n} x {m} of {len} bytes", k.name());
        }
    }
}

#[test]
fn difference_matrix_is_thread_independent_on_many_tiles() {
    let mut rng = Rng(2);
    let r = rng.images(203, 2048);
    let q = rng.images(157, 2048);
    let one = with_threads(1, || difference_matrix(&r, &q, DifferenceScale::ReferenceCount));
    let two = with_threads(2, || difference_matrix(&r, &q, DifferenceScale::ReferenceCount));
    let three = with_threads(3, || difference_matrix(&r, &q, DifferenceScale::ReferenceCount));
    assert_eq!(bits(&one), bits(&two));
    assert_eq!(bits(&one), bits(&three));
    assert_eq!(bits(&one), bits(&difference_matrix_naive(&r, &q, DifferenceScale::ReferenceCount)));
}

/// A D as the presets produce it: SAD of random images over n (openseqslam) or the pixel count,
/// with runs of identical frames (zero-variance windows) and the occasional identical pair.
fn random_d(rng: &mut Rng, n: usize, m: usize) -> Matrix {
    let len = 64;
    let mut r = rng.images(n, len);
    let q = rng.images(m, len);
    // runs of identical reference frames: constant windows in every column
    if n > 6 {
        let start = rng.below(n - 5);
        for k in start + 1..start + 1 + rng.below(5) {
            r[k] = r[start].clone();
        }
    }
    let scale = if rng.below(2) == 0 { DifferenceScale::ReferenceCount } else { DifferenceScale::PixelCount };
    difference_matrix(&r, &q, scale)
}

fn random_segments(rng: &mut Rng, n: usize) -> Vec<Segment> {
    let mut labels = Vec::with_capacity(n);
    let mut label = 0;
    while labels.len() < n {
        // runs of 1 (one-frame segments) to 12 frames
        let run = 1 + rng.below(12);
        labels.extend(std::iter::repeat_n(label, run.min(n - labels.len())));
        label = (label + 1 + rng.below(2)) % 3;
    }
    segments_from_labels(&labels)
}

fn assert_close(a: &Matrix, b: &Matrix, what: &str) {
    for (k, (x, y)) in a.data.iter().zip(&b.data).enumerate() {
        assert!(
            (x.is_nan() && y.is_nan()) || (x - y).abs() <= 1e-5 * (1.0 + y.abs()),
            "{what}: element {k}: {x} vs {y}"
        );
    }
}

#[test]
fn enhancement_equals_naive_for_any_window() {
    let mut rng = Rng(3);
    for case in 0..60 {
        let (n, m) = (1 + rng.below(70), 1 + rng.below(6));
        let d = random_d(&mut rng, n, m);
        let segs = random_segments(&mut rng, n);
        let r = 2 + rng.below(n + 10);
        for window in [Window::Fixed(r), Window::Fixed(10), Window::Fixed(2), Window::Segments(&segs)] {
            for zero in [ZeroVariance::Nan, ZeroVariance::Zero] {
                let what = format!("case {case}: n {n} m {m} {window:?} {zero:?}");
                let single = enhance(&d, window, zero, Arithmetic::Single);
                assert_eq!(bits(&single), bits(&enhance_naive(&d, window, zero, Arithmetic::Single)), "{what}, single");
                let double = enhance(&d, window, zero, Arithmetic::Double);
                assert_close(&double, &enhance_naive(&d, window, zero, Arithmetic::Double), &format!("{what}, double"));
            }
        }
    }
}

#[test]
fn enhancement_is_thread_independent() {
    let mut rng = Rng(4);
    let d = random_d(&mut rng, 300, 97);
    let segs = random_segments(&mut rng, 300);
    for arithmetic in [Arithmetic::Single, Arithmetic::Double] {
        for window in [Window::Fixed(10), Window::Fixed(77), Window::Segments(&segs)] {
            let one = with_threads(1, || enhance(&d, window, ZeroVariance::Nan, arithmetic));
            let two = with_threads(2, || enhance(&d, window, ZeroVariance::Nan, arithmetic));
            assert_eq!(bits(&one), bits(&two), "{arithmetic:?} {window:?}");
        }
    }
}

#[test]
fn search_equals_naive_on_random_matrices() {
    let mut rng = Rng(5);
    for case in 0..40 {
        let preset = if case % 2 == 0 { Preset::Openseqslam } else { Preset::Paper };
        let mut p = Params::preset(preset).search;
        p.ds = 1 + rng.below(14);
        p.vmin = [0.5, 0.8, 1.0][rng.below(3)];
        p.vmax = p.vmin + [0.0, 0.4, 1.0][rng.below(3)];
        p.exclusion_radius = rng.below(8);
        let (n, m) = (1 + rng.below(60), 1 + rng.below(40));
        let d = random_d(&mut rng, n, m);
        let mut dd = enhance(&d, Window::Fixed(10), ZeroVariance::Nan, Arithmetic::Single);
        if case % 3 == 0 {
            // sprinkle NaN (zero-variance windows) over the matrix
            for _ in 0..n * m / 7 {
                let k = rng.below(n * m);
                dd.data[k] = f32::NAN;
            }
        }
        let fast = search(&dd, &p);
        assert_eq!(fast, search_naive(&dd, &p), "case {case}: n {n} m {m} {p:?}");
        assert_eq!(fast, with_threads(1, || search(&dd, &p)), "case {case}: one thread");
    }
}
