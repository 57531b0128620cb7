//! Stage 2: the difference matrix D (OpenSeqSLAM `doDifferenceMatrix.m`).
//!
//! `D(i, j) = sum_p |Q_j(p) - R_i(p)| / s` over the patch-normalised 8-bit images, with s the
//! number of reference images (OpenSeqSLAM 2013) or of pixels (OpenSeqSLAM2), see
//! [`DifferenceScale`]. The sum of absolute differences is exact in integers; the division is
//! done in single precision as MATLAB does on its `single` data.
//!
//! Both presets store patch-normalised pixels as `u8` (OpenSeqSLAM's `uint8`), so the SAD is an
//! 8-bit integer sum and the SIMD kernels (`vpsadbw`) are exact: [`difference_matrix`] is
//! bit-identical to [`difference_matrix_naive`] whatever the kernel or the thread count.
//!
//! The fast path packs the images contiguously and works in tiles: a task takes [`QUERY_TILE`]
//! queries, and walks the references four at a time against three queries at a time, so that
//! twelve SAD accumulators stay in registers and the four reference images in L1. The kernel is
//! chosen at run time ([`Kernel::detect`]): AVX-512BW (`_mm512_sad_epu8`), AVX2
//! (`_mm256_sad_epu8`), or portable code the compiler vectorises. For 64x32 images (2048 bytes)
//! the AVX-512 kernel takes four references against six queries: 24 accumulators in the 32 zmm
//! registers. A block of queries takes the references [`REFERENCE_CHUNK`] at a time, so that
//! they are read from memory once per block rather than once per tile.

use std::ops::Range;

use rayon::prelude::*;

use crate::params::DifferenceScale;
use crate::types::Matrix;

/// Sum of absolute differences, the plain way: the twin the fast kernels are tested against.
pub fn sad_naive(a: &[u8], b: &[u8]) -> u32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as i32 - y as i32).unsigned_abs()).sum()
}

/// Sum of absolute differences in blocks of 32 bytes with 16-bit lanes, a shape the compiler
/// vectorises (`psadbw`-like) without target-specific code: the portable kernel. Exact: a block
/// adds at most 32 * 255 < 2^16 per lane sum.
pub fn sad(a: &[u8], b: &[u8]) -> u32 {
    assert_eq!(a.len(), b.len());
    const BLOCK: usize = 32;
    let mut total = 0u32;
    let mut ca = a.chunks_exact(BLOCK);
    let mut cb = b.chunks_exact(BLOCK);
    for (x, y) in (&mut ca).zip(&mut cb) {
        let mut lanes = [0u16; BLOCK];
        for k in 0..BLOCK {
            lanes[k] = x[k].abs_diff(y[k]) as u16;
        }
        total += lanes.iter().map(|&v| v as u32).sum::<u32>();
    }
    total + sad_naive(ca.remainder(), cb.remainder())
}

/// A SAD kernel. Every kernel gives the same integers; they differ only in speed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// [`sad`], vectorised by the compiler for the baseline target.
    Portable,
    /// `_mm256_sad_epu8` (`vpsadbw` on 32 bytes), x86-64 with AVX2.
    Avx2,
    /// `_mm512_sad_epu8` (`vpsadbw` on 64 bytes), x86-64 with AVX-512BW.
    Avx512,
}

impl Kernel {
    /// The fastest kernel this CPU runs (runtime CPU detection).
    pub fn detect() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512bw") {
                return Kernel::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") {
                return Kernel::Avx2;
            }
        }
        Kernel::Portable
    }

    /// Every kernel this CPU runs, portable first (for tests and benchmarks).
    pub fn available() -> Vec<Kernel> {
        let mut k = vec![Kernel::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                k.push(Kernel::Avx2);
            }
            if std::is_x86_feature_detected!("avx512bw") {
                k.push(Kernel::Avx512);
            }
        }
        k
    }

    /// The kernel's name in logs and benchmark reports.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2 (vpsadbw ymm)",
            Kernel::Avx512 => "avx512bw (vpsadbw zmm)",
        }
    }

    fn supported(self) -> bool {
        Kernel::available().contains(&self)
    }

    /// SAD of one pair through the tile (tests; exact while SAD < 2^24).
    #[cfg(test)]
    fn sad(self, a: &[u8], b: &[u8]) -> u32 {
        assert!(self.supported(), "{} is not available on this CPU", self.name());
        let (r, q) = (Packed::new(&[a.to_vec()]), Packed::new(&[b.to_vec()]));
        let mut out = [0f32];
        self.tile(&r, &q, 0, 0..1, &mut out, 1.0);
        out[0] as u32
    }

    /// One task of the tiled kernel: `out[j * n + i] = SAD(query[q0 + j], reference[i]) / div`
    /// for the `out.len() / n` queries from `q0` and the references `refs` (the other values of
    /// `out` are left as they are).
    fn tile(self, reference: &Packed, query: &Packed, q0: usize, refs: Range<usize>, out: &mut [f32], div: f32) {
        match self {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: a `Kernel` other than `Portable` is only used where its CPU feature was
            // detected (`difference_matrix_with` asserts `supported`).
            Kernel::Avx2 => unsafe { x86::tile_avx2(reference, query, q0, refs, out, div) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Kernel::Avx512 => unsafe { x86::tile_avx512(reference, query, q0, refs, out, div) },
            _ => tile_loop!(block_portable, reference, query, q0, refs, out, div),
        }
    }
}

/// References and queries of one register block of the tiled kernel.
const RB: usize = 4;
const QB: usize = 3;

/// The tile loop around a `RB x QB` block function: references four at a time (they stay in
/// L1) against the tile's queries three at a time. A partial block at the end repeats its last
/// image and stores only the real pairs. A macro, so that each SIMD block function inlines into
/// a loop compiled with its target feature.
macro_rules! tile_loop {
    ($block:path, $reference:expr, $query:expr, $q0:expr, $refs:expr, $out:expr, $div:expr) => {{
        let (reference, query, q0, refs, out, div): (&Packed, &Packed, usize, Range<usize>, &mut [f32], f32) =
            ($reference, $query, $q0, $refs, $out, $div);
        let n = reference.count;
        let nq = if n == 0 { 0 } else { out.len() / n };
        let hi = refs.end;
        for i in refs.step_by(RB) {
            let r: [&[u8]; RB] = std::array::from_fn(|k| reference.get((i + k).min(hi - 1)));
            for j in (0..nq).step_by(QB) {
                let q: [&[u8]; QB] = std::array::from_fn(|k| query.get(q0 + (j + k).min(nq - 1)));
                let b = $block(r, q);
                for (jj, row) in b.iter().enumerate().take(nq - j) {
                    for (ii, &v) in row.iter().enumerate().take(hi - i) {
                        out[(j + jj) * n + i + ii] = v as f32 / div;
                    }
                }
            }
        }
    }};
}
use tile_loop;

/// The portable block: [`sad`] per pair.
#[inline]
fn block_portable(r: [&[u8]; RB], q: [&[u8]; QB]) -> [[u32; RB]; QB] {
    q.map(|q| r.map(|r| sad(q, r)))
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{sad_naive, Packed, Range, QB, RB};

    /// `out[j][i] = SAD(q[j], r[i])` with `vpsadbw` on 32 bytes (AVX2); the tail (len % 32) in
    /// scalar. 12 accumulators and 4 reference vectors: 16 ymm registers.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn block_avx2<const LEN: usize>(r: [&[u8]; RB], q: [&[u8]; QB]) -> [[u32; RB]; QB] {
        // LEN > 0: the image length known at compile time (64x32), so the loop has a fixed
        // trip count; 0: any length.
        let len = if LEN > 0 { LEN } else { q[0].len() };
        assert!(r.iter().chain(&q).all(|x| x.len() == len));
        let body = len / 32 * 32;
        let mut acc = [[_mm256_setzero_si256(); RB]; QB];
        let mut k = 0;
        while k < body {
            // Plain loops, no closures: a closure would not inherit the target feature and the
            // loads would become calls (seen in a profile of the 4 x 6 block).
            let mut rv = [_mm256_setzero_si256(); RB];
            for i in 0..RB {
                // SAFETY: k + 32 <= body <= len for every slice (asserted above).
                rv[i] = unsafe { _mm256_loadu_si256(r[i].as_ptr().add(k) as *const __m256i) };
            }
            for j in 0..QB {
                // SAFETY: as above.
                let qv = unsafe { _mm256_loadu_si256(q[j].as_ptr().add(k) as *const __m256i) };
                for i in 0..RB {
                    acc[j][i] = _mm256_add_epi64(acc[j][i], _mm256_sad_epu8(qv, rv[i]));
                }
            }
            k += 32;
        }
        let mut out = [[0u32; RB]; QB];
        for j in 0..QB {
            for i in 0..RB {
                let a = acc[j][i];
                let s = _mm_add_epi64(_mm256_castsi256_si128(a), _mm256_extracti128_si256::<1>(a));
                let s = _mm_add_epi64(s, _mm_unpackhi_epi64(s, s));
                out[j][i] = _mm_cvtsi128_si64(s) as u32 + sad_naive(&q[j][body..], &r[i][body..]);
            }
        }
        out
    }

    /// As [`block_avx2`] with `vpsadbw` on 64 bytes (AVX-512BW).
    #[inline]
    #[target_feature(enable = "avx512bw")]
    fn block_avx512(r: [&[u8]; RB], q: [&[u8]; QB]) -> [[u32; RB]; QB] {
        let len = q[0].len();
        assert!(r.iter().chain(&q).all(|x| x.len() == len));
        let body = len / 64 * 64;
        let mut acc = [[_mm512_setzero_si512(); RB]; QB];
        let mut k = 0;
        while k < body {
            let mut rv = [_mm512_setzero_si512(); RB];
            for i in 0..RB {
                // SAFETY: k + 64 <= body <= len for every slice (asserted above).
                rv[i] = unsafe { _mm512_loadu_si512(r[i].as_ptr().add(k) as *const __m512i) };
            }
            for j in 0..QB {
                // SAFETY: as above.
                let qv = unsafe { _mm512_loadu_si512(q[j].as_ptr().add(k) as *const __m512i) };
                for i in 0..RB {
                    acc[j][i] = _mm512_add_epi64(acc[j][i], _mm512_sad_epu8(qv, rv[i]));
                }
            }
            k += 64;
        }
        let mut out = [[0u32; RB]; QB];
        for j in 0..QB {
            for i in 0..RB {
                out[j][i] = _mm512_reduce_add_epi64(acc[j][i]) as u32 + sad_naive(&q[j][body..], &r[i][body..]);
            }
        }
        out
    }

    /// [`block_avx2`] for 64x32 images (2048 bytes) of a full block: the four references and
    /// the three queries are consecutive images in their [`Packed`] buffers, so each is a
    /// constant offset from one base pointer (two address registers instead of seven).
    ///
    /// # Safety
    /// `r` must point at 4 x 2048 readable bytes and `q` at 3 x 2048; the CPU must have AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn block_avx2_packed_2048(r: *const u8, q: *const u8) -> [[u32; RB]; QB] {
        const LEN: usize = 2048;
        let mut acc = [[_mm256_setzero_si256(); RB]; QB];
        let mut k = 0;
        while k < LEN {
            let mut rv = [_mm256_setzero_si256(); RB];
            for (i, v) in rv.iter_mut().enumerate() {
                // SAFETY: k + 32 <= LEN, inside the images the caller guarantees.
                *v = unsafe { _mm256_loadu_si256(r.add(i * LEN + k) as *const __m256i) };
            }
            for (j, a) in acc.iter_mut().enumerate() {
                let qv = unsafe { _mm256_loadu_si256(q.add(j * LEN + k) as *const __m256i) };
                for i in 0..RB {
                    a[i] = _mm256_add_epi64(a[i], _mm256_sad_epu8(qv, rv[i]));
                }
            }
            k += 32;
        }
        let mut out = [[0u32; RB]; QB];
        for (o, a) in out.iter_mut().flatten().zip(acc.iter().flatten()) {
            let s = _mm_add_epi64(_mm256_castsi256_si128(*a), _mm256_extracti128_si256::<1>(*a));
            let s = _mm_add_epi64(s, _mm_unpackhi_epi64(s, s));
            *o = _mm_cvtsi128_si64(s) as u32;
        }
        out
    }

    /// The tile loop for 2048-byte images: full blocks of `RB` references x `$wide` queries
    /// through `$full` (images at constant offsets from two base pointers), the partial ones at
    /// the edges through `$partial`, `QB` queries at a time with the last image repeated (as
    /// [`tile_loop`]). A macro, so that the blocks inline into a function compiled with their
    /// target feature.
    macro_rules! tile_2048 {
        ($full:path, $wide:expr, $partial:path, $reference:expr, $query:expr, $q0:expr, $refs:expr, $out:expr, $div:expr) => {{
            let (reference, query, q0, refs, out, div): (&Packed, &Packed, usize, Range<usize>, &mut [f32], f32) =
                ($reference, $query, $q0, $refs, $out, $div);
            const LEN: usize = 2048;
            let n = reference.count;
            let nq = out.len().checked_div(n).unwrap_or(0);
            assert!(reference.data.len() == n * LEN && query.data.len() >= (q0 + nq) * LEN);
            let hi = refs.end;
            for i in refs.step_by(RB) {
                for j in (0..nq).step_by($wide) {
                    if i + RB <= hi && j + $wide <= nq {
                        // SAFETY: images i..i+RB and q0+j..q0+j+$wide exist (asserted sizes),
                        // the block's feature is enabled for the function this expands in.
                        let b = unsafe {
                            $full(reference.data.as_ptr().add(i * LEN), query.data.as_ptr().add((q0 + j) * LEN))
                        };
                        for (jj, row) in b.iter().enumerate() {
                            for (ii, &v) in row.iter().enumerate() {
                                out[(j + jj) * n + i + ii] = v as f32 / div;
                            }
                        }
                    } else {
                        let r: [&[u8]; RB] = std::array::from_fn(|k| reference.get((i + k).min(hi - 1)));
                        for j3 in (j..(j + $wide).min(nq)).step_by(QB) {
                            let q: [&[u8]; QB] = std::array::from_fn(|k| query.get(q0 + (j3 + k).min(nq - 1)));
                            let b = $partial(r, q);
                            for (jj, row) in b.iter().enumerate().take(nq - j3) {
                                for (ii, &v) in row.iter().enumerate().take(hi - i) {
                                    out[(j3 + jj) * n + i + ii] = v as f32 / div;
                                }
                            }
                        }
                    }
                }
            }
        }};
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn tile_avx2(
        reference: &Packed,
        query: &Packed,
        q0: usize,
        refs: Range<usize>,
        out: &mut [f32],
        div: f32,
    ) {
        if reference.len == 2048 {
            tile_2048!(block_avx2_packed_2048, QB, block_avx2::<2048>, reference, query, q0, refs, out, div)
        } else {
            tile_loop!(block_avx2::<0>, reference, query, q0, refs, out, div)
        }
    }

    /// Queries of the wide AVX-512 block for 64x32 images: 4 references x 6 queries, 24
    /// accumulators, 4 reference vectors and the query vector in 29 of the 32 zmm registers
    /// (10 loads per 24 pairs where the 4 x 3 block makes 7 per 12).
    const QB_WIDE: usize = 6;

    /// The 4 x 6 block of [`block_avx512`] for 2048-byte images: the four references and the
    /// six queries are consecutive images in their [`Packed`] buffers, at constant offsets
    /// from two base pointers.
    ///
    /// # Safety
    /// `r` must point at 4 x 2048 readable bytes and `q` at 6 x 2048; the CPU must have
    /// AVX-512BW.
    #[inline]
    #[target_feature(enable = "avx512bw")]
    unsafe fn block_avx512_packed_2048(r: *const u8, q: *const u8) -> [[u32; RB]; QB_WIDE] {
        const LEN: usize = 2048;
        let mut acc = [[_mm512_setzero_si512(); RB]; QB_WIDE];
        let mut k = 0;
        while k < LEN {
            let mut rv = [_mm512_setzero_si512(); RB];
            for (i, v) in rv.iter_mut().enumerate() {
                // SAFETY: k + 64 <= LEN, inside the images the caller guarantees.
                *v = unsafe { _mm512_loadu_si512(r.add(i * LEN + k) as *const __m512i) };
            }
            for (j, a) in acc.iter_mut().enumerate() {
                let qv = unsafe { _mm512_loadu_si512(q.add(j * LEN + k) as *const __m512i) };
                for i in 0..RB {
                    a[i] = _mm512_add_epi64(a[i], _mm512_sad_epu8(qv, rv[i]));
                }
            }
            k += 64;
        }
        let mut out = [[0u32; RB]; QB_WIDE];
        for (o, a) in out.iter_mut().flatten().zip(acc.iter().flatten()) {
            *o = _mm512_reduce_add_epi64(*a) as u32;
        }
        out
    }

    #[target_feature(enable = "avx512bw")]
    pub(super) fn tile_avx512(
        reference: &Packed,
        query: &Packed,
        q0: usize,
        refs: Range<usize>,
        out: &mut [f32],
        div: f32,
    ) {
        if reference.len == 2048 {
            tile_2048!(block_avx512_packed_2048, QB_WIDE, block_avx512, reference, query, q0, refs, out, div)
        } else {
            tile_loop!(block_avx512, reference, query, q0, refs, out, div)
        }
    }
}

fn divisor(scale: DifferenceScale, n_ref: usize, pixels: usize) -> f32 {
    match scale {
        DifferenceScale::ReferenceCount => n_ref as f32,
        DifferenceScale::PixelCount => pixels as f32,
    }
}

/// Queries per parallel task of the tiled kernel (with 2048-byte images: 96 KiB, L2-resident).
pub const QUERY_TILE: usize = 48;

/// Images of one length, contiguous: the layout the tiled kernel reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packed {
    /// Bytes per image (the patch-normalised pixels of one frame).
    pub len: usize,
    /// Number of images (n for the reference traversal, m for the query).
    pub count: usize,
    /// The images one after the other, `count * len` bytes.
    pub data: Vec<u8>,
}

impl Packed {
    /// Packs `images`; panics if they differ in length.
    pub fn new(images: &[Vec<u8>]) -> Self {
        let len = images.first().map_or(0, |i| i.len());
        assert!(images.iter().all(|i| i.len() == len), "difference matrix: images of different sizes");
        Packed { len, count: images.len(), data: images.concat() }
    }
    /// Image `i` (0-based).
    pub fn get(&self, i: usize) -> &[u8] {
        &self.data[i * self.len..(i + 1) * self.len]
    }
}

/// D over all pairs with the given kernel, in parallel over tiles of [`QUERY_TILE`] queries.
/// Panics if the kernel is not available on this CPU.
pub fn difference_matrix_with(
    kernel: Kernel,
    reference: &[Vec<u8>],
    query: &[Vec<u8>],
    scale: DifferenceScale,
) -> Matrix {
    assert!(kernel.supported(), "{} is not available on this CPU", kernel.name());
    let (r, q) = (Packed::new(reference), Packed::new(query));
    assert!(r.count == 0 || q.count == 0 || r.len == q.len, "difference matrix: images of different sizes");
    difference_block(kernel, &r, &q, 0, q.count, scale)
}

/// The columns `q0 .. q0 + count` of D: a matrix of `count` queries (the streaming mode's
/// block), computed exactly as [`difference_matrix`] computes them.
pub fn difference_block(
    kernel: Kernel,
    reference: &Packed,
    query: &Packed,
    q0: usize,
    count: usize,
    scale: DifferenceScale,
) -> Matrix {
    let mut m = Matrix::zeros(reference.count, count);
    difference_block_into(kernel, reference, query, q0, scale, &mut m.data);
    m
}

/// [`difference_block`] into `out`, `count x n` values (`count = out.len() / n`): the streaming
/// mode reuses one buffer for every block instead of fresh pages.
pub fn difference_block_into(
    kernel: Kernel,
    reference: &Packed,
    query: &Packed,
    q0: usize,
    scale: DifferenceScale,
    out: &mut [f32],
) {
    let n = reference.count;
    if n == 0 {
        return;
    }
    difference_block_into_chunked(kernel, reference, query, q0, scale, REFERENCE_CHUNK, out)
}

/// References per pass of [`difference_block_into`]: 4 MiB of 64x32 images, which stay in the
/// last-level cache while every query tile of the block reads them (read from memory once per
/// block, not once per tile).
pub const REFERENCE_CHUNK: usize = 2048;

/// [`difference_block_into`] with the references taken `chunk` at a time (at least 1): for each
/// chunk, every query tile in parallel. The same values whatever the chunk (each is one SAD).
pub fn difference_block_into_chunked(
    kernel: Kernel,
    reference: &Packed,
    query: &Packed,
    q0: usize,
    scale: DifferenceScale,
    chunk: usize,
    out: &mut [f32],
) {
    let n = reference.count;
    if n == 0 {
        return;
    }
    let div = divisor(scale, n, reference.len);
    for r0 in (0..n).step_by(chunk.max(1)) {
        let refs = r0..(r0 + chunk.max(1)).min(n);
        out.par_chunks_mut(QUERY_TILE * n).enumerate().for_each(|(t, out)| {
            kernel.tile(reference, query, q0 + t * QUERY_TILE, refs.clone(), out, div);
        });
    }
}

/// D over all pairs, in parallel over query tiles, with the fastest kernel of this CPU.
/// `reference[i]` and `query[j]` are the patch-normalised images, all of one length.
pub fn difference_matrix(reference: &[Vec<u8>], query: &[Vec<u8>], scale: DifferenceScale) -> Matrix {
    difference_matrix_with(Kernel::detect(), reference, query, scale)
}

/// Image-offset matching (`offset > 0`, `--offset-search PX`): each pair compared over the
/// horizontal shifts `dx = -offset ..= offset` of the reference image, keeping the smallest
/// difference, as OpenSeqSLAM2 offers for cameras that sit a little to one side (the other
/// reading of the paper's Table I "image matching offset +-10"). A shift compares the
/// `width - |dx|` columns both images cover; its SAD is scaled to the full width
/// (`SAD * width / (width - |dx|)`) so that shifts compare fairly, then divided like D. With
/// `offset = 0` this is [`difference_matrix`], bit for bit. Images are `width` pixels wide,
/// row-major, at most 65 793 pixels (the SADs stay exact in f32; 64x32 is 2048); each shift runs
/// the tiled SAD kernel on the covered columns, packed. Panics when `width` does not divide the
/// images or they are larger.
pub fn difference_matrix_offset(
    reference: &[Vec<u8>],
    query: &[Vec<u8>],
    width: usize,
    offset: usize,
    scale: DifferenceScale,
) -> Matrix {
    if offset == 0 {
        return difference_matrix(reference, query, scale);
    }
    let n = reference.len();
    let pixels = reference.first().map_or(0, |r| r.len());
    assert!(
        width > 0 && pixels.is_multiple_of(width),
        "difference matrix: images of {pixels} pixels are not rows of {width}"
    );
    // The kernel's SADs are exact integers as f32 below 2^24: 65 793 pixels of 255 at most.
    assert!(pixels * 255 < 1 << 24, "offset matching: images of {pixels} pixels are too large");
    let div = divisor(scale, n, pixels);
    let kernel = Kernel::detect();
    let offset = offset.min(width.saturating_sub(1)) as isize;
    // One shift at a time: the columns both images cover, packed, through the tiled kernel
    // (exact integer SADs, as f32 with divisor 1), scaled to the full width, the minimum kept.
    let mut best = vec![f64::INFINITY; n * query.len()];
    for dx in -offset..=offset {
        let (qx, rx, cover) = shift_columns(dx, width);
        let r = Packed::new(&reference.par_iter().map(|img| columns(img, width, rx, cover)).collect::<Vec<_>>());
        let q = Packed::new(&query.par_iter().map(|img| columns(img, width, qx, cover)).collect::<Vec<_>>());
        let mut sads = Matrix::zeros(n, query.len());
        if n > 0 {
            sads.data.par_chunks_mut(QUERY_TILE * n).enumerate().for_each(|(t, out)| {
                kernel.tile(&r, &q, t * QUERY_TILE, 0..r.count, out, 1.0);
            });
        }
        // The twin's expression exactly: SAD * width / cover, in f64.
        best.par_iter_mut().zip(&sads.data).for_each(|(b, &v)| *b = b.min(v as f64 * width as f64 / cover as f64));
    }
    Matrix { n_ref: n, n_query: query.len(), data: best.iter().map(|&b| b as f32 / div).collect() }
}

/// For a shift `dx` of the reference: the first query column, the first reference column and
/// the number of columns both images cover (query column x against reference column x + dx).
fn shift_columns(dx: isize, width: usize) -> (usize, usize, usize) {
    let cover = width - dx.unsigned_abs();
    if dx >= 0 {
        (0, dx as usize, cover)
    } else {
        ((-dx) as usize, 0, cover)
    }
}

/// Columns `x0 .. x0 + cover` of every row of a `width`-wide image, packed.
fn columns(img: &[u8], width: usize, x0: usize, cover: usize) -> Vec<u8> {
    img.chunks_exact(width).flat_map(|row| &row[x0..x0 + cover]).copied().collect()
}

/// The smallest SAD of `q` against `r` over the shifts `-offset ..= offset`, each scaled to the
/// full width, in f32 (the naive twin's way, row by row with `row_sad`).
fn best_shift(q: &[u8], r: &[u8], width: usize, offset: usize, row_sad: impl Fn(&[u8], &[u8]) -> u32) -> f32 {
    let rows = q.len() / width.max(1);
    let offset = offset.min(width.saturating_sub(1)) as isize;
    let mut best = f64::INFINITY;
    for dx in -offset..=offset {
        // Query columns x and reference columns x + dx, for x where both exist.
        let (qx, rx, cover) = shift_columns(dx, width);
        let total: u32 = (0..rows)
            .map(|y| row_sad(&q[y * width + qx..y * width + qx + cover], &r[y * width + rx..y * width + rx + cover]))
            .sum();
        best = best.min(total as f64 * width as f64 / cover as f64);
    }
    best as f32
}

/// The naive twin of [`difference_matrix_offset`]: one thread, pixel by pixel.
pub fn difference_matrix_offset_naive(
    reference: &[Vec<u8>],
    query: &[Vec<u8>],
    width: usize,
    offset: usize,
    scale: DifferenceScale,
) -> Matrix {
    if offset == 0 {
        return difference_matrix_naive(reference, query, scale);
    }
    let n = reference.len();
    let pixels = reference.first().map_or(0, |r| r.len());
    let div = divisor(scale, n, pixels);
    let mut m = Matrix::zeros(n, query.len());
    for (j, q) in query.iter().enumerate() {
        for (i, r) in reference.iter().enumerate() {
            m.data[j * n + i] = best_shift(q, r, width, offset, sad_naive) / div;
        }
    }
    m
}

/// The naive twin of [`difference_matrix`]: one thread, [`sad_naive`].
pub fn difference_matrix_naive(reference: &[Vec<u8>], query: &[Vec<u8>], scale: DifferenceScale) -> Matrix {
    let n = reference.len();
    let pixels = reference.first().map_or(0, |r| r.len());
    let div = divisor(scale, n, pixels);
    let mut m = Matrix::zeros(n, query.len());
    for (j, q) in query.iter().enumerate() {
        for (i, r) in reference.iter().enumerate() {
            m.data[j * n + i] = sad_naive(q, r) as f32 / div;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> u8 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 56) as u8
    }

    #[test]
    fn fast_sad_equals_naive() {
        let mut s = 7;
        for len in [0, 1, 31, 32, 33, 63, 64, 65, 100, 2048] {
            let a: Vec<u8> = (0..len).map(|_| lcg(&mut s)).collect();
            let b: Vec<u8> = (0..len).map(|_| lcg(&mut s)).collect();
            for k in Kernel::available() {
                assert_eq!(k.sad(&a, &b), sad_naive(&a, &b), "len {len} {}", k.name());
            }
            assert_eq!(sad(&a, &b), sad_naive(&a, &b), "len {len}");
        }
        let a = vec![255u8; 2048];
        let b = vec![0u8; 2048];
        for k in Kernel::available() {
            assert_eq!(k.sad(&a, &b), 255 * 2048);
        }
    }

    #[test]
    fn matrix_equals_naive_and_self_match_is_diagonal() {
        let mut s = 11;
        let frames: Vec<Vec<u8>> = (0..9).map(|_| (0..64).map(|_| lcg(&mut s)).collect()).collect();
        for scale in [DifferenceScale::ReferenceCount, DifferenceScale::PixelCount] {
            let fast = difference_matrix(&frames, &frames, scale);
            assert_eq!(fast, difference_matrix_naive(&frames, &frames, scale));
            for q in 0..9 {
                let col = fast.column(q);
                assert_eq!(col[q], 0.0);
                assert!(col.iter().enumerate().all(|(r, &v)| r == q || v > 0.0));
            }
        }
    }

    /// Offset matching: the fast path equals its twin; a shifted copy of an image matches it
    /// exactly at its shift (D = 0 there, while plain D is not); offset 0 is plain D.
    #[test]
    fn offset_matching() {
        let mut s = 11;
        let (w, h) = (16, 4);
        let refs: Vec<Vec<u8>> = (0..5).map(|_| (0..w * h).map(|_| lcg(&mut s)).collect()).collect();
        // Query 0: reference 2 shifted right by 3 columns (the first 3 columns new).
        let shifted: Vec<u8> = (0..w * h).map(|p| if p % w >= 3 { refs[2][p - 3] } else { lcg(&mut s) }).collect();
        let queries = vec![shifted, refs[4].clone()];
        // Random images of odd sizes through every shift (the kernel's remainders).
        for (w2, h2, k) in [(64, 32, 10), (37, 5, 3), (9, 2, 8)] {
            let r2: Vec<Vec<u8>> = (0..53).map(|_| (0..w2 * h2).map(|_| lcg(&mut s)).collect()).collect();
            let q2: Vec<Vec<u8>> = (0..50).map(|_| (0..w2 * h2).map(|_| lcg(&mut s)).collect()).collect();
            let scale = DifferenceScale::PixelCount;
            assert_eq!(
                difference_matrix_offset(&r2, &q2, w2, k, scale),
                difference_matrix_offset_naive(&r2, &q2, w2, k, scale),
                "{w2}x{h2} offset {k}"
            );
        }
        for scale in [DifferenceScale::ReferenceCount, DifferenceScale::PixelCount] {
            let fast = difference_matrix_offset(&refs, &queries, w, 4, scale);
            assert_eq!(fast, difference_matrix_offset_naive(&refs, &queries, w, 4, scale));
            assert_eq!(fast.get(2, 0), 0.0, "the shifted copy matches at dx = -3");
            assert!(difference_matrix(&refs, &queries, scale).get(2, 0) > 0.0);
            assert_eq!(fast.get(4, 1), 0.0);
            assert_eq!(
                difference_matrix_offset(&refs, &queries, w, 0, scale),
                difference_matrix(&refs, &queries, scale)
            );
            // Every offset value is at most the unshifted one.
            let plain = difference_matrix(&refs, &queries, scale);
            assert!(fast.data.iter().zip(&plain.data).all(|(a, b)| a <= b));
        }
    }
}
