//! Property tests: every fast kernel against its naive twin on random inputs (seeded, so a
//! failure reproduces), and independence of the thread count.
//!
//! - Difference matrix: every SAD kernel this CPU runs (portable, AVX2, AVX-512BW) equals the
//!   naive SAD bit for bit, for image lengths around the vector widths and any n, m (partial
//!   register blocks).
//! - Contrast enhancement: single precision (the `openseqslam` preset) bit for bit; double
//!   precision (prefix sums) within 1e-5 relative of the two-pass statistics; zero-variance
//!   windows and one-frame segments give the same NaN/zero pattern.
//! - Grey conversion: [`rgb_to_grey`] equals the formula on all 2^24 colours; decoded PNGs of
//!   every colour type and bit depth (palettes, 1/2/4/8/16-bit, tRNS transparency) give the grey
//!   of the plain `to_rgb8` path.
//! - Patch normalisation: equal to the naive twin for any image size, patch side and mode,
//!   constant patches and the 0/255 extremes included.
//! - Sequence search: every search kernel this CPU runs (portable, AVX2) gives the naive
//!   search's matches exactly (indices, acceptance, the bits of the f64 ratios), on matrices
//!   with NaN, +-inf, -0.0 and ties, for n around the block size of 16 starts, odd and even ds,
//!   one or many velocities, both presets and both reported indices; the streaming window
//!   (`search_columns`) and the thread count change nothing. The same for the best sequence
//!   candidates of every query (`search_full` against `search_naive_full`, the literal
//!   suppress-and-take-the-next loop), for K from 0 to more than the places there are.

use semseq::difference::{
    difference_block_into_chunked, difference_matrix, difference_matrix_naive, difference_matrix_with, Kernel, Packed,
};
use semseq::enhance::{enhance, enhance_naive, Window};
use semseq::input::image::decode_compressed;
use semseq::params::{
    Arithmetic, DifferenceScale, NormMode, Params, Preset, ReportedIndex, SearchParams, ZeroVariance,
};
use semseq::preprocess::{patch_normalise, patch_normalise_naive, rgb_to_grey, rgb_to_grey_naive};
use semseq::search::{
    search, search_columns_full, search_full, search_naive, search_naive_full, search_with, SearchKernel, Searched,
};
use semseq::segment::segments_from_labels;
use semseq::types::{Candidate, GreyImage, Match, Matrix, Segment};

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
    for case in 0..125 {
        let len = [1, 2, 31, 32, 33, 63, 64, 65, 127, 200, 2048][rng.below(11)];
        let (n, m) = (rng.below(14), rng.below(11));
        // The last cases: 64x32 images (the AVX2 kernel's packed path) in full and partial
        // register blocks, and over several query tiles (q0 > 0).
        let (len, n, m) = if case >= 120 {
            (2048, [13, 4, 9, 16, 10][case - 120], [10, 3, 7, 12, 101][case - 120])
        } else {
            (len, n, m)
        };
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

/// The references in chunks (`difference_block_into_chunked`, the streaming mode's passes) give
/// the naive values with every kernel: chunks of 1, 3, 4 and 5 references put partial register
/// blocks at every chunk's end; 64x32 images, several query tiles, a query block from q0 > 0.
#[test]
fn every_sad_kernel_equals_naive_over_reference_chunks() {
    let mut rng = Rng(3);
    let (r, q) = (rng.images(23, 2048), rng.images(110, 2048));
    let scale = DifferenceScale::PixelCount;
    let want = difference_matrix_naive(&r, &q[7..], scale);
    let (pr, pq) = (Packed::new(&r), Packed::new(&q));
    for &k in &Kernel::available() {
        for chunk in [1, 3, 4, 5, 8, 12, 23, 1000] {
            let mut out = vec![f32::NAN; r.len() * (q.len() - 7)];
            difference_block_into_chunked(k, &pr, &pq, 7, scale, chunk, &mut out);
            let got: Vec<u32> = out.iter().map(|v| v.to_bits()).collect();
            assert_eq!(got, bits(&want), "{} with chunks of {chunk} references", k.name());
        }
    }
}

/// The extremes of `vpsadbw` and its sums: black against white (the largest SAD of 64x32 images, 522 240), equal images (0), and
/// pixels at 0, 1, 254 and 255 mixed, in full 4 x 6 blocks and partial ones.
#[test]
fn every_sad_kernel_equals_naive_on_extreme_images() {
    let mut rng = Rng(4);
    let levels = [0u8, 1, 254, 255];
    let mut images: Vec<Vec<u8>> = vec![vec![0; 2048], vec![255; 2048]];
    for _ in 0..12 {
        images.push((0..2048).map(|_| levels[rng.below(4)]).collect());
    }
    let (r, q) = (images[..9].to_vec(), [images[1..].to_vec(), images[..3].to_vec()].concat());
    let want = difference_matrix_naive(&r, &q, DifferenceScale::PixelCount);
    assert_eq!(want.get(0, 0), 255.0, "black against white: 522 240 / 2048");
    assert_eq!(want.get(1, 0), 0.0, "white against white");
    for &k in &Kernel::available() {
        let got = difference_matrix_with(k, &r, &q, DifferenceScale::PixelCount);
        assert_eq!(bits(&got), bits(&want), "{}", k.name());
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
        let fast = search_full(&dd, &p);
        assert_same_search(&fast, &search_naive_full(&dd, &p), &format!("case {case}: n {n} m {m} {p:?}"));
        assert_same_search(&fast, &with_threads(1, || search_full(&dd, &p)), &format!("case {case}: one thread"));
        assert_same_matches(&search(&dd, &p), &fast.matches, &format!("case {case}: search"));
    }
}

/// A match with its ratio as bits: `==` on f64 would let -0.0 pass for 0.0.
fn match_bits(m: &Match) -> (usize, Option<usize>, Option<u64>, bool) {
    (m.query_index, m.reference_index, m.score.map(f64::to_bits), m.accepted)
}

fn assert_same_matches(got: &[Match], want: &[Match], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: number of matches");
    for (g, w) in got.iter().zip(want) {
        assert_eq!(match_bits(g), match_bits(w), "{what}: query {}: {g:?} vs {w:?}", w.query_index);
    }
}

/// A candidate with its score as bits.
fn candidate_bits(c: &Candidate) -> (usize, u64) {
    (c.reference_index, c.score.to_bits())
}

/// Matches and candidates equal, bit for bit; candidate 0 is the match.
fn assert_same_search(got: &Searched, want: &Searched, what: &str) {
    assert_same_matches(&got.matches, &want.matches, what);
    assert_eq!(got.candidates.len(), want.candidates.len(), "{what}: number of candidate lists");
    for (q, (g, w)) in got.candidates.iter().zip(&want.candidates).enumerate() {
        let (g, w): (Vec<_>, Vec<_>) = (g.iter().map(candidate_bits).collect(), w.iter().map(candidate_bits).collect());
        assert_eq!(g, w, "{what}: query {q}: candidates");
    }
    for (m, c) in want.matches.iter().zip(&want.candidates) {
        assert_eq!(c.first().map(|c| c.reference_index), m.reference_index.filter(|_| !c.is_empty()), "{what}");
        assert!(c.windows(2).all(|p| p[0].score <= p[1].score), "{what}: query {}: scores ascend", m.query_index);
    }
}

/// An enhanced-like matrix with the awkward values: NaN (zero-variance windows), +inf, -inf,
/// -0.0 and, when `coarse`, values on a grid of 0.5 so that sums tie across velocities and
/// starts (first index on ties).
fn awkward_matrix(rng: &mut Rng, n: usize, m: usize, coarse: bool, special: usize) -> Matrix {
    let mut dd = Matrix::zeros(n, m);
    for v in &mut dd.data {
        *v = if coarse { (rng.below(9) as f32 - 4.0) * 0.5 } else { (rng.next() % 2_000_001) as f32 / 250_000.0 - 4.0 };
    }
    // sprinkle special values, about one in `special`
    for _ in 0..(n * m).checked_div(special).unwrap_or(0) {
        let k = rng.below(n * m);
        dd.data[k] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 0.0, f32::NAN][rng.below(6)];
    }
    // now and then a whole NaN reference row (OpenSeqSLAM's zero-variance frames)
    if n > 3 && rng.below(3) == 0 {
        let r = rng.below(n);
        for q in 0..m {
            dd.data[q * n + r] = f32::NAN;
        }
    }
    dd
}

fn random_search_params(rng: &mut Rng, case: usize) -> SearchParams {
    let preset = if case.is_multiple_of(2) { Preset::Openseqslam } else { Preset::Paper };
    let mut p = Params::preset(preset).search;
    p.ds = [1, 2, 3, 4, 5, 7, 10, 11, 15, 16, 20][rng.below(11)];
    p.vmin = [0.5, 0.8, 1.0, 1.3, 0.25][rng.below(5)];
    // vmin == vmax: one velocity; + 0.05: one or two; up to many
    p.vmax = p.vmin + [0.0, 0.05, 0.4, 1.0, 2.0][rng.below(5)];
    p.exclusion_radius = rng.below(12);
    p.threshold = [0.9, 1.0, 0.5][rng.below(3)];
    if rng.below(2) == 0 {
        p.reported_index = [ReportedIndex::OpenSeqSlam, ReportedIndex::TrajectoryCentre][rng.below(2)];
    }
    p.candidates = [0, 1, 2, 5, 20, 20, 1000][rng.below(7)];
    p
}

#[test]
fn every_search_kernel_equals_naive_on_awkward_matrices() {
    let kernels = SearchKernel::available();
    println!("search kernels on this CPU: {:?} (detected: {:?})", kernels, SearchKernel::detect());
    let mut rng = Rng(6);
    for case in 0..400 {
        let p = random_search_params(&mut rng, case);
        // n from 1 to 100: partial blocks of 16 starts, trajectories longer than the matrix
        let n = 1 + if case < 100 { case } else { rng.below(100) };
        let m = 1 + rng.below(30);
        let coarse = rng.below(2) == 0;
        let special = [0, 3, 10, 50][rng.below(4)];
        let dd = awkward_matrix(&mut rng, n, m, coarse, special);
        let want = search_naive_full(&dd, &p);
        for &k in &kernels {
            let what = format!("case {case}: {} n {n} m {m} coarse {coarse} special {special} {p:?}", k.name());
            assert_same_search(&search_columns_full(k, &dd, 0, m, 0..m, &p), &want, &what);
        }
    }
}

#[test]
fn search_kernels_on_all_nan_all_inf_and_negative_zero() {
    let p = Params::preset(Preset::Openseqslam).search;
    for value in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 0.0, 1.0] {
        for n in [1, 15, 16, 17, 40] {
            let mut dd = Matrix::zeros(n, 14);
            dd.data.fill(value);
            let want = search_naive_full(&dd, &p);
            for k in SearchKernel::available() {
                let got = search_columns_full(k, &dd, 0, 14, 0..14, &p);
                assert_same_search(&got, &want, &format!("{value} n {n} {}", k.name()));
            }
        }
    }
    // Sums of -0.0 terms only: 0.0 from OpenSeqSLAM's 0.0 start (-0.0 from Rust's `Sum`), and
    // the ratio's sign shows it: 0.0 / positive.
    let (n, m) = (40, 14);
    let mut dd = Matrix::zeros(n, m);
    for (i, v) in dd.data.iter_mut().enumerate() {
        *v = if i % n < 9 { -0.0 } else { 1.0 };
    }
    let want = search_naive(&dd, &p);
    assert!(want.iter().any(|w| w.score.is_some_and(|r| r == 0.0 && r.is_sign_positive())), "{want:?}");
    for k in SearchKernel::available() {
        assert_same_matches(&search_with(k, &dd, &p), &want, &format!("-0.0 band, {}", k.name()));
    }
}

#[test]
fn search_is_thread_and_window_independent() {
    let mut rng = Rng(7);
    for case in 0..4 {
        let p = random_search_params(&mut rng, case);
        let (n, m) = (300 + rng.below(400), 120 + rng.below(80));
        let dd = awkward_matrix(&mut rng, n, m, case.is_multiple_of(2), 200);
        let want = search_naive_full(&dd, &p);
        for k in SearchKernel::available() {
            let what = format!("case {case}: {} n {n} m {m} {p:?}", k.name());
            for threads in [1, 2, 3] {
                let got = with_threads(threads, || search_columns_full(k, &dd, 0, m, 0..m, &p));
                assert_same_search(&got, &want, &format!("{what}, {threads} threads"));
            }
            // The streaming mode's window: columns col0 .. col0 + w of the whole matrix.
            let h = semseq::search::effective_ds(p.ds) / 2;
            let (col0, w) = (rng.below(m / 2), m / 2);
            let window = Matrix { n_ref: n, n_query: w, data: dd.data[col0 * n..(col0 + w) * n].to_vec() };
            let queries = col0 + h..(col0 + w).saturating_sub(h).max(col0 + h);
            let got = search_columns_full(k, &window, col0, m, queries.clone(), &p);
            let want = Searched {
                matches: want.matches[queries.clone()].to_vec(),
                candidates: want.candidates[queries].to_vec(),
            };
            assert_same_search(&got, &want, &format!("{what}, window from {col0}"));
        }
    }
}

#[test]
fn grey_conversion_equals_the_formula_on_every_colour() {
    for r in 0..=255u8 {
        for g in 0..=255u8 {
            for b in 0..=255u8 {
                // one comparison per colour; a message only on failure (it is 2^24 times)
                if rgb_to_grey(r, g, b) != rgb_to_grey_naive(r, g, b) {
                    panic!("({r}, {g}, {b}): {} vs {}", rgb_to_grey(r, g, b), rgb_to_grey_naive(r, g, b));
                }
            }
        }
    }
}

/// `decode_compressed` as it was: `to_rgb8` for every colour image, then the formula; and the
/// decoded layout, to see which cases a test covers.
fn decode_compressed_plain(bytes: &[u8]) -> (GreyImage, image::ColorType) {
    let img = image::load_from_memory(bytes).unwrap();
    let (w, h, colour) = (img.width() as usize, img.height() as usize, img.color());
    let pixels = match img {
        image::DynamicImage::ImageLuma8(g) => g.into_raw(),
        other => other.to_rgb8().pixels().map(|p| rgb_to_grey_naive(p[0], p[1], p[2])).collect(),
    };
    (GreyImage::new(w, h, pixels), colour)
}

#[test]
fn decoded_pngs_of_every_colour_type_equal_the_plain_path() {
    use image::{ExtendedColorType, ImageEncoder};
    let mut rng = Rng(8);
    let (w, h) = (37, 11);
    for colour in [
        ExtendedColorType::L8,
        ExtendedColorType::La8,
        ExtendedColorType::Rgb8,
        ExtendedColorType::Rgba8,
        ExtendedColorType::L16,
        ExtendedColorType::La16,
        ExtendedColorType::Rgb16,
        ExtendedColorType::Rgba16,
    ] {
        let bytes = w * h * colour.bits_per_pixel() as usize / 8;
        let data: Vec<u8> = (0..bytes).map(|_| rng.next() as u8).collect();
        let mut png = Vec::new();
        image::codecs::png::PngEncoder::new(&mut png).write_image(&data, w as u32, h as u32, colour).unwrap();
        assert_eq!(decode_compressed(&png).unwrap(), decode_compressed_plain(&png).0, "{colour:?}");
    }
}

/// A PNG written by hand, for what image's encoder does not write (palettes, 1/2/4-bit samples,
/// tRNS transparency): IHDR, then PLTE and tRNS when given, one IDAT of unfiltered rows, IEND.
fn png_by_hand(
    w: u32,
    h: u32,
    depth: u8,
    colour: u8,
    plte: Option<&[u8]>,
    trns: Option<&[u8]>,
    rng: &mut Rng,
) -> Vec<u8> {
    use std::io::Write;
    fn crc32(data: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in data {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend((data.len() as u32).to_be_bytes());
        let start = out.len();
        out.extend(kind);
        out.extend(data);
        let crc = crc32(&out[start..]);
        out.extend(crc.to_be_bytes());
    }
    let channels = match colour {
        0 | 3 => 1,
        2 => 3,
        4 => 2,
        _ => 4,
    };
    let row_bytes = (w as usize * channels * depth as usize).div_ceil(8);
    let mut raw = Vec::new();
    for _ in 0..h {
        raw.push(0); // filter type None
        raw.extend((0..row_bytes).map(|_| rng.next() as u8));
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([depth, colour, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    if let Some(p) = plte {
        chunk(&mut out, b"PLTE", p);
    }
    if let Some(t) = trns {
        chunk(&mut out, b"tRNS", t);
    }
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(&raw).unwrap();
    chunk(&mut out, b"IDAT", &z.finish().unwrap());
    chunk(&mut out, b"IEND", &[]);
    out
}

#[test]
fn decoded_palette_low_depth_and_transparent_pngs_equal_the_plain_path() {
    let mut rng = Rng(10);
    let (w, h) = (13, 7);
    let mut cases: Vec<(String, Vec<u8>)> = Vec::new();
    for depth in [1u8, 2, 4, 8] {
        // every index of the depth is in the palette, so random samples are valid
        let palette: Vec<u8> = (0..3 << depth).map(|_| rng.next() as u8).collect();
        let alpha: Vec<u8> = (0..1 << depth.min(4)).map(|_| rng.next() as u8).collect();
        for trns in [None, Some(alpha.as_slice())] {
            let png = png_by_hand(w, h, depth, 3, Some(&palette), trns, &mut rng);
            cases.push((format!("palette {depth}-bit, tRNS {}", trns.is_some()), png));
        }
        if depth < 8 {
            for trns in [None, Some([0u8, 1].as_slice())] {
                let png = png_by_hand(w, h, depth, 0, None, trns, &mut rng);
                cases.push((format!("grey {depth}-bit, tRNS {}", trns.is_some()), png));
            }
        }
    }
    for depth in [8u8, 16] {
        let key: Vec<u8> = (0..6).map(|_| rng.next() as u8).collect();
        cases.push((format!("rgb {depth}-bit with tRNS"), png_by_hand(w, h, depth, 2, None, Some(&key), &mut rng)));
        cases.push((
            format!("grey {depth}-bit with tRNS"),
            png_by_hand(w, h, depth, 0, None, Some(&key[..2]), &mut rng),
        ));
    }
    let mut layouts = std::collections::BTreeSet::new();
    for (what, png) in &cases {
        let (want, layout) = decode_compressed_plain(png);
        assert_eq!(decode_compressed(png).unwrap(), want, "{what}");
        layouts.insert(format!("{layout:?}"));
    }
    // palettes expand to RGB8 / RGBA8 (the direct paths), grey + tRNS to grey + alpha
    for layout in ["L8", "La8", "Rgb8", "Rgba8", "La16", "Rgba16"] {
        assert!(layouts.contains(layout), "{layout} not covered: {layouts:?}");
    }
}

#[test]
fn patch_normalisation_equals_naive() {
    let mut rng = Rng(9);
    for case in 0..600 {
        let (w, h) = (1 + rng.below(40), 1 + rng.below(40));
        let side = 1 + rng.below(if case % 5 == 0 { 12 } else { 9 });
        let kind = rng.below(5);
        let pixels: Vec<u8> = (0..w * h)
            .map(|i| match kind {
                0 => rng.next() as u8,
                // the extremes only
                1 => [0, 255][rng.below(2)],
                // constant: every patch has zero variance
                2 => 77,
                // few values: ties, halves, z-scores on the rounding boundary
                3 => (rng.below(4) * 2) as u8,
                // smooth with constant runs: some constant patches among textured ones
                _ => ((i % w) / 5 * 40 + (i / w) / 7 * 3) as u8,
            })
            .collect();
        let img = GreyImage::new(w, h, pixels);
        for mode in [NormMode::ZScore, NormMode::MinMax] {
            assert_eq!(
                patch_normalise(&img, side, mode),
                patch_normalise_naive(&img, side, mode),
                "case {case}: {w}x{h} side {side} kind {kind} {mode:?}"
            );
        }
    }
}
