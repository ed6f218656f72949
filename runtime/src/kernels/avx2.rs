//! AVX2 dense kernels (with FMA and F16C), chosen at run time on x86_64 CPUs without AVX-512:
//! AMD Zen 1 to 4, Intel client cores, most industrial PCs.
//!
//! Compiled with `#[target_feature]` and reached only through an [`Avx2`] token, so a build for
//! baseline x86_64 runs them too. Every float row is summed in two 8-lane registers (its 16-value
//! blocks, then a zero-padded tail block), four rows at a time so that each block of `x` is loaded
//! once for all four and eight independent FMA chains are in flight. int8 rows widen their
//! weights to 16 bits (`vpmovsxbw`; on the grouped layout two rows' bytes are read as one
//! 16-bit word and 16 rows share a register, [`dense_i8_grouped`]) and multiply-add them against the 16-bit activation codes
//! (`vpmaddwd`): an exact i32 sum, so the same bits as every other kernel set.

use core::arch::x86_64::{
    __cpuid_count, __m128, __m128i, __m256, __m256i, _mm_add_epi32, _mm_add_ps, _mm_cvtepi32_ps,
    _mm_mul_ps, _mm_set1_ps, _mm256_add_epi32, _mm256_add_ps, _mm256_castps256_ps128,
    _mm256_castsi256_ps, _mm256_castsi256_si128, _mm256_cvtepi8_epi16, _mm256_cvtph_ps,
    _mm256_extractf128_ps, _mm256_extracti128_si256, _mm256_fmadd_ps, _mm256_hadd_epi32,
    _mm256_hadd_ps, _mm256_madd_epi16, _mm256_permute2f128_ps, _mm256_setzero_ps,
    _mm256_setzero_si256, _mm256_unpackhi_epi16, _mm256_unpacklo_epi16,
};

use core::mem::MaybeUninit;

use super::{ActivationsI16, BLOCK};
use crate::blob::MAX_WIDTH;

/// Proof that this CPU runs AVX2, FMA and F16C code and the OS saves `ymm` registers; only
/// [`Avx2::detect`] makes one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx2 {
    /// Whether the grouped kernels' stream loops prefetch their weights ([`PREFETCH_AHEAD`]):
    /// on AMD Zen 1 to Zen 3 ([`prefetches`]), where it made the steps faster; on Zen 4 it
    /// made every float step slower (f32 by a third), and no other CPU has been measured.
    prefetch: bool,
}

/// Rows per group: 4 rows x 2 registers = 8 FMA chains (latency 4, two per cycle on Zen 3 and
/// Intel cores) and 8 of the 16 `ymm` registers.
const ROWS: usize = 4;

/// Blocks of [`BLOCK`] values in the widest layer input.
const MAX_BLOCKS: usize = MAX_WIDTH / BLOCK;

impl Avx2 {
    /// The token when the CPU has AVX2, FMA and F16C and the OS saves their registers.
    pub(crate) fn detect() -> Option<Avx2> {
        // SSE and AVX state saved by the OS; FMA is cpuid 1 ecx bit 12, F16C bit 29.
        if !super::cpu::os_saves(0b110, (1 << 12) | (1 << 29)) {
            return None;
        }
        let avx2 = __cpuid_count(7, 0).ebx & (1 << 5) != 0;
        avx2.then_some(Avx2 {
            prefetch: super::cpu::amd_family_model()
                .is_some_and(|(family, model)| prefetches(family, model)),
        })
    }

    /// The same token with prefetching forced, so that tests run both loops on any CPU.
    #[cfg(test)]
    pub(crate) fn with_prefetch(self, prefetch: bool) -> Avx2 {
        Avx2 { prefetch }
    }

    /// Whether the grouped kernels' stream loops prefetch (the AVX-VNNI int8 loop too).
    pub(super) fn prefetch(self) -> bool {
        self.prefetch
    }
}

/// Whether an AMD CPU of this family and model gets the prefetching stream loops: Zen 1 and 2
/// (family 17h) and Zen 3 (family 19h, models 00h-0Fh and 20h-5Fh, the ranges Linux's
/// `bsp_init_amd` in arch/x86/kernel/cpu/amd.c gives Zen 3; 10h-1Fh and 60h-AFh are Zen 4).
/// Measured faster on Zen 2 (family 17h model 31h) and Zen 3 (19h model 01h), slower on Zen 4
/// (19h model 11h); the runtime README has the figures.
fn prefetches(family: u32, model: u32) -> bool {
    match family {
        0x17 => true,
        0x19 => matches!(model, 0x00..=0x0f | 0x20..=0x5f),
        _ => false,
    }
}

// SAFETY: the token exists only on CPUs with AVX2, FMA and F16C (`detect`).
token_kernels!(Avx2 {
    /// [`super::dense`] on AVX2.
    fn dense(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f32;
    /// [`super::dense_f16`] on AVX2 + F16C.
    fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f16;
    /// [`super::dense_bf16`] on AVX2.
    fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_bf16;
    /// [`Avx2::dense`] on the layout `Grouping::AVX2_FLOAT`: the same bits (prefetching or
    /// not as the token says, which changes no result).
    fn dense_grouped(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f32_grouped with self.prefetch;
    /// [`Avx2::dense_f16`] on the layout `Grouping::AVX2_FLOAT`: the same bits.
    fn dense_f16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f16_grouped with self.prefetch;
    /// [`Avx2::dense_bf16`] on the layout `Grouping::AVX2_FLOAT`: the same bits.
    fn dense_bf16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_bf16_grouped with self.prefetch;
    /// [`super::dense_i8`] on AVX2.
    fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_i8;
    /// [`Avx2::dense_i8`] on the layout `Grouping::AVX2_I8`: the same bits.
    fn dense_i8_grouped(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_i8_grouped with self.prefetch;
});

/// A layer input in 16-value blocks as the float kernels read it, the last block zero-padded:
/// in order for f32 and f16, for bf16 in the order [`bf16_block`] widens its weights into
/// (values 0-3 and 8-11, then 4-7 and 12-15). Only the blocks in use are written:
/// zeroing all 64 (and moving a returned 4 KiB struct) took a sixth of a small network's step.
#[repr(C, align(64))]
struct Input {
    blocks: [MaybeUninit<[f32; BLOCK]>; MAX_BLOCKS],
    /// Blocks in use, all written: `ceil(len / 16)`.
    used: usize,
}

impl Input {
    /// An input with no blocks in use, to [`Input::fill`] in place. A function with a
    /// `const` block: rustc 1.95 zeroes `[MaybeUninit::uninit(); N]` and a constant holding it
    /// (a 4 KiB `memset` per call).
    #[inline(always)]
    fn empty() -> Input {
        Input {
            blocks: [const { MaybeUninit::uninit() }; MAX_BLOCKS],
            used: 0,
        }
    }

    /// Writes the blocks of `x` (up to `MAX_WIDTH` values): the whole blocks moved (or put in
    /// bf16's order, two permutes each) straight into place, the tail block padded. Element by
    /// element (as it once was) a reordering ran as a scalar loop; the A/B is in the runtime
    /// README, "On an AVX2-only CPU".
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c")]
    fn fill(&mut self, x: &[f32], bf16: bool) {
        let x = &x[..x.len().min(MAX_WIDTH)];
        let (whole, rest) = x.as_chunks::<BLOCK>();
        let mut blocks = self.blocks.iter_mut();
        // `whole` first: `zip` takes from its left side first, so `blocks` is left at the tail's.
        for (xb, blk) in whole.iter().zip(blocks.by_ref()) {
            blk.write(if bf16 { bf16_order(xb) } else { *xb });
        }
        if let (Some(blk), false) = (blocks.next(), rest.is_empty()) {
            let mut b = [0.0f32; BLOCK];
            b[..rest.len()].copy_from_slice(rest);
            blk.write(if bf16 { bf16_order(&b) } else { b });
        }
        self.used = x.len().div_ceil(BLOCK);
    }

    /// The blocks in use.
    #[inline(always)]
    fn blocks(&self) -> &[[f32; BLOCK]] {
        let used = &self.blocks[..self.used.min(MAX_BLOCKS)];
        #[allow(unsafe_code)]
        // SAFETY: `fill` wrote blocks `0..used` (and `empty` none).
        unsafe {
            used.assume_init_ref()
        }
    }
}

/// A block in [`bf16_block`]'s order: values 0-3 and 8-11, then 4-7 and 12-15 (the 128-bit
/// halves of its two registers regrouped by two `vperm2f128`).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn bf16_order(xb: &[f32; BLOCK]) -> [f32; BLOCK] {
    let [a, b]: [__m256; 2] = bytemuck::cast(*xb);
    bytemuck::cast([
        _mm256_permute2f128_ps::<0x20>(a, b),
        _mm256_permute2f128_ps::<0x31>(a, b),
    ])
}

/// The sums of `R` rows against `x`: [`block_sums`] on their row-major blocks. `rows[r]` starts
/// at row `r` and runs to the end of the matrix, so that a row's tail block can be read whole
/// from the next row's values and masked ([`tail_block`]) instead of copied.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn float_sums<const R: usize, T: bytemuck::Pod + Default>(
    rows: [&[T]; R],
    n: usize,
    x: &Input,
    widen: impl Fn(&[T; BLOCK]) -> [__m256; 2],
) -> [f32; R] {
    let mut full = (n / BLOCK).min(x.used);
    for row in rows {
        full = full.min(row.as_chunks::<BLOCK>().0.len());
    }
    // Exactly `full` whole blocks per row (rows hold `n` values), so the loop indexes them
    // without a check or a branch per block.
    let mut blocks: [&[[T; BLOCK]]; R] = [&[]; R];
    for r in 0..R {
        blocks[r] = &rows[r].as_chunks::<BLOCK>().0[..full];
    }
    block_sums::<R, T>(
        full,
        |r, k| &blocks[r][k],
        |r| tail_block(rows[r].get(full * BLOCK..).unwrap_or(&[]), n - full * BLOCK),
        x,
        widen,
    )
}

/// The zero-padded last block of a row, `v[..len]` (`len < 16`) then zeros: where `v` holds 16
/// values (the rest from the next row) one 16-value load and an AND with a mask, where it does
/// not (the last row of a matrix) a copy. Zeros either way, so the same sums; the copy's
/// element stores then a whole-block load stall on store forwarding, which made the short
/// first layers (58 and 39 inputs) a quarter of the antmaze step.
#[inline(always)]
fn tail_block<T: bytemuck::Pod + Default>(v: &[T], len: usize) -> [T; BLOCK] {
    let len = len.min(BLOCK);
    match v.first_chunk::<BLOCK>() {
        Some(whole) => {
            let mut out = *whole;
            let bytes: &mut [u8] = bytemuck::bytes_of_mut(&mut out);
            let keep = &KEEP[KEEP.len() / 2 - len * size_of::<T>()..];
            for (b, m) in bytes.iter_mut().zip(keep) {
                *b &= *m;
            }
            out
        }
        None => {
            let mut out = [T::default(); BLOCK];
            for (o, w) in out.iter_mut().zip(&v[..len.min(v.len())]) {
                *o = *w;
            }
            out
        }
    }
}

/// 64 bytes of ones then 64 of zeros: from `64 - k` on, a mask keeping the first `k` bytes of
/// a block of up to 64.
static KEEP: [u8; 128] = {
    let mut m = [0u8; 128];
    let mut i = 0;
    while i < 64 {
        m[i] = 0xff;
        i += 1;
    }
    m
};

/// The sums of `R` rows whose `k`-th 16-value block is `block(r, k)` (for `k < full`) and whose
/// zero-padded last block is `tail(r)`, wherever they are stored: per row two accumulators, its whole
/// blocks in order, then its zero-padded tail block; the same operations for any storage, hence
/// the same bits.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn block_sums<'w, const R: usize, T: Copy + Default + 'w>(
    full: usize,
    block: impl Fn(usize, usize) -> &'w [T; BLOCK],
    tail: impl Fn(usize) -> [T; BLOCK],
    x: &Input,
    widen: impl Fn(&[T; BLOCK]) -> [__m256; 2],
) -> [f32; R] {
    let full = full.min(x.used);
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    for (k, xb) in x.blocks()[..full].iter().enumerate() {
        let xv: [__m256; 2] = bytemuck::cast(*xb);
        for (r, acc) in acc.iter_mut().enumerate() {
            let [w0, w1] = widen(block(r, k));
            acc[0] = _mm256_fmadd_ps(w0, xv[0], acc[0]);
            acc[1] = _mm256_fmadd_ps(w1, xv[1], acc[1]);
        }
    }
    if full < x.used {
        let xv: [__m256; 2] = bytemuck::cast(x.blocks()[full]);
        for (r, acc) in acc.iter_mut().enumerate() {
            let [w0, w1] = widen(&tail(r));
            acc[0] = _mm256_fmadd_ps(w0, xv[0], acc[0]);
            acc[1] = _mm256_fmadd_ps(w1, xv[1], acc[1]);
        }
    }
    reduce(acc)
}

/// Each row's sum from its two 8-lane accumulators: their lane sums added, then [`sum4`] on
/// four rows at a time (the same operations for a row whichever rows share its registers).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn reduce<const R: usize>(acc: [[__m256; 2]; R]) -> [f32; R] {
    let mut out = [0.0f32; R];
    for (rows, out) in acc.chunks(4).zip(out.chunks_mut(4)) {
        let mut s = [_mm256_setzero_ps(); 4];
        for (s, a) in s.iter_mut().zip(rows) {
            *s = _mm256_add_ps(a[0], a[1]);
        }
        out.copy_from_slice(&sum4(s)[..out.len()]);
    }
    out
}

/// The lane sums of four registers, in one register: three horizontal adds and one add of its
/// halves, shared by the four rows.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn sum4(s: [__m256; 4]) -> [f32; 4] {
    let h = _mm256_hadd_ps(_mm256_hadd_ps(s[0], s[1]), _mm256_hadd_ps(s[2], s[3]));
    let v: __m128 = _mm_add_ps(_mm256_castps256_ps128(h), _mm256_extractf128_ps::<1>(h));
    bytemuck::cast(v)
}

/// `y[o] = sum_i widen(w[o][i]) * x[i] + b[o]`, `ROWS` rows at a time.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn dense_float<T: bytemuck::Pod + Default>(
    w: &[T],
    b: &[f32],
    x: &Input,
    n: usize,
    y: &mut [f32],
    widen: impl Fn(&[T; BLOCK]) -> [__m256; 2] + Copy,
) {
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[T]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = w.get((o + r) * n..).unwrap_or(&[]);
        }
        let sums = float_sums::<ROWS, T>(rows, n, x, widen);
        for r in 0..ROWS {
            ys[r] = sums[r] + b[o + r];
        }
        o += ROWS;
    }
    for yo in rest {
        let row = w.get(o * n..).unwrap_or(&[]);
        *yo = float_sums::<1, T>([row], n, x, widen)[0] + b[o];
        o += 1;
    }
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f32(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let mut input = Input::empty();
    input.fill(x, false);
    dense_float(w, b, &input, x.len(), y, |blk| bytemuck::cast(*blk));
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let mut input = Input::empty();
    input.fill(x, false);
    dense_float(w, b, &input, x.len(), y, |blk| f16_block(blk));
}

/// A 16-value f16 block widened by `vcvtph2ps`, 8 values per instruction (exact, like
/// `super::f16_to_f32`).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn f16_block(blk: &[u16; BLOCK]) -> [__m256; 2] {
    let (h, _) = blk.as_chunks::<8>();
    [
        _mm256_cvtph_ps(bytemuck::cast::<[u16; 8], __m128i>(h[0])),
        _mm256_cvtph_ps(bytemuck::cast::<[u16; 8], __m128i>(h[1])),
    ]
}

/// A 16-value bf16 block widened exactly: each value interleaved with a zero word below it
/// (`vpunpcklwd` / `vpunpckhwd` against zero) is its f32, values 0-3 and 8-11 in the first
/// register and 4-7 and 12-15 in the second (each 128-bit half unpacked on its own). One
/// instruction per 8 values, which can take the weights from memory: cheaper than a shift and a
/// mask on Zen 4, the same on Zen 2 (`arithmetic_floor`, runtime README).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn bf16_block(blk: &[u16; BLOCK]) -> [__m256; 2] {
    let v: __m256i = bytemuck::cast(*blk);
    let zero = _mm256_setzero_si256();
    [
        _mm256_castsi256_ps(_mm256_unpacklo_epi16(zero, v)),
        _mm256_castsi256_ps(_mm256_unpackhi_epi16(zero, v)),
    ]
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let mut input = Input::empty();
    input.fill(x, true);
    dense_float(w, b, &input, x.len(), y, |blk| bf16_block(blk));
}

/// Rows per group of `Grouping::AVX2_FLOAT`.
const FLOAT_GROUP: usize = 6;
/// Rows per group of `Grouping::AVX2_I8`: 4 slabs of 16, whose even and odd rows' lanes take 8
/// `ymm` registers.
const INT_GROUP: usize = 64;
/// How far ahead of its reads, in bytes, a prefetching stream loop prefetches its weights
/// (every line of them, once; the token says on which CPUs: `Avx2::prefetch`). The hardware
/// prefetchers stop at each 4 KiB page and the weights come from L3 every step; the figures
/// are in the runtime README ("On an AVX2-only CPU"). A prefetch past the end of the weights
/// is harmless: it never faults.
const PREFETCH_AHEAD: usize = 1536;
const _: () = {
    assert!(super::Grouping::AVX2_FLOAT.rows == FLOAT_GROUP);
    assert!(super::Grouping::AVX2_FLOAT.block == BLOCK);
    assert!(super::Grouping::AVX2_I8.rows == INT_GROUP);
    assert!(super::Grouping::AVX2_I8.block == 2 && super::Grouping::AVX2_I8.pairs);
    // `Input::fill` writes `ceil(len / BLOCK)` blocks: there must be room for the tail block.
    assert!(MAX_WIDTH.is_multiple_of(BLOCK));
};

/// `y = W x + b` on the layout `Grouping::AVX2_FLOAT`: each row summed with the operations of
/// [`block_sums`] (two accumulators, block by block, the zero-padded tail block last,
/// [`reduce`]), so the same bits as [`dense_float`] on the row-major matrix. The groups whose
/// tail reads stay inside `w` (all but the last, or the last few for very short rows, of a
/// matrix with no rows after its groups) go through one loop over the whole
/// matrix (`stream`: [`stream_f32`], [`stream_f16`], [`stream_bf16`]), one sequential read;
/// the rest through [`block_sums`]. The rows after the last group are row-major.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn dense_float_grouped<T: bytemuck::Pod + Default>(
    w: &[T],
    b: &[f32],
    x: &Input,
    n: usize,
    y: &mut [f32],
    widen: impl Fn(&[T; BLOCK]) -> [__m256; 2] + Copy,
    stream: impl Fn(&mut [[f32; FLOAT_GROUP]], &[T], usize, &[[f32; BLOCK]]) -> usize,
) {
    const R: usize = FLOAT_GROUP;
    let full = (n / BLOCK).min(x.used);
    let tail = n - full * BLOCK;
    let (groups, _) = y.as_chunks_mut::<R>();
    let grouped = groups.len() * R;
    let (biases, _) = b.as_chunks::<R>();
    let streamed = stream(groups, w, n, x.blocks());
    let mut all = groups.iter_mut().zip(biases).enumerate();
    for (_, (ys, bs)) in all.by_ref().take(streamed) {
        for (yo, bo) in ys.iter_mut().zip(bs) {
            *yo += bo;
        }
    }
    for (g, (ys, bs)) in all {
        let values = w.get(g * R * n..).unwrap_or(&[]);
        let (blocks, _) = values.as_chunks::<BLOCK>();
        let (blocks, _) = blocks.as_chunks::<R>();
        let blocks = &blocks[..full.min(blocks.len())];
        let tails = values.get(R * full * BLOCK..).unwrap_or(&[]);
        let sums = block_sums::<R, T>(
            blocks.len(),
            |r, k| &blocks[k][r],
            |r| tail_block(tails.get(r * tail..).unwrap_or(&[]), tail),
            x,
            widen,
        );
        for ((yo, s), bo) in ys.iter_mut().zip(sums).zip(bs) {
            *yo = s + bo;
        }
    }
    let rest = w.get(grouped * n..).unwrap_or(&[]);
    dense_float(rest, &b[grouped..], x, n, &mut y[grouped..], widen);
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f32_grouped(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32], prefetch: bool) {
    let mut input = Input::empty();
    input.fill(x, false);
    dense_float_grouped(
        w,
        b,
        &input,
        x.len(),
        y,
        |blk| bytemuck::cast(*blk),
        |o, w, n, x| stream_f32(o, w, n, x, prefetch),
    );
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32], prefetch: bool) {
    let mut input = Input::empty();
    input.fill(x, false);
    dense_float_grouped(
        w,
        b,
        &input,
        x.len(),
        y,
        |blk| f16_block(blk),
        |o, w, n, x| stream_f16(o, w, n, x, prefetch),
    );
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_bf16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32], prefetch: bool) {
    let mut input = Input::empty();
    input.fill(x, true);
    dense_float_grouped(
        w,
        b,
        &input,
        x.len(),
        y,
        |blk| bf16_block(blk),
        |o, w, n, x| stream_bf16(o, w, n, x, prefetch),
    );
}

/// `w . codes` of `R` int8 rows (`n` weights each, row-major), exact in i32: [`int_block_sums`]
/// on their blocks, then [`int_sum4`].
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn int_sums<const R: usize>(rows: [&[i8]; R], n: usize, codes: &[[i16; BLOCK]]) -> [i32; R] {
    let mut full = (n / BLOCK).min(codes.len());
    for row in rows {
        full = full.min(row.as_chunks::<BLOCK>().0.len());
    }
    // Exactly `full` whole blocks per row, as in `float_sums`.
    let mut blocks: [&[[i8; BLOCK]]; R] = [&[]; R];
    for r in 0..R {
        blocks[r] = &rows[r].as_chunks::<BLOCK>().0[..full];
    }
    let tail = n - full * BLOCK;
    let acc = int_block_sums::<R>(
        full,
        |r, k| &blocks[r][k],
        |r| tail_block(rows[r].get(full * BLOCK..).unwrap_or(&[]), tail),
        tail > 0,
        codes,
    );
    let mut four = [_mm256_setzero_si256(); 4];
    four[..R].copy_from_slice(&acc);
    let all = int_sum4(four);
    let mut out = [0i32; R];
    out.copy_from_slice(&all[..R]);
    out
}

/// The 8-lane partial sums of `R` int8 rows whose `k`-th 16-weight block is `block(r, k)` (for
/// `k < full`) and, with `has_tail`, whose zero-padded last block is `tail(r)`, wherever they
/// are stored (the int8 [`block_sums`]): per 16 weights one `vpmovsxbw` and one `vpmaddwd`
/// (16 products summed in pairs into 8 i32 lanes) against the codes, loaded once for the `R`
/// rows. The padded codes are zero, so a row's zero-padded tail block adds nothing else. No
/// partial sum overflows (`super::activation_code_max`).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn int_block_sums<'w, const R: usize>(
    full: usize,
    block: impl Fn(usize, usize) -> &'w [i8; BLOCK],
    tail: impl Fn(usize) -> [i8; BLOCK],
    has_tail: bool,
    codes: &[[i16; BLOCK]],
) -> [__m256i; R] {
    let mut acc = [_mm256_setzero_si256(); R];
    for (k, cb) in codes[..full.min(codes.len())].iter().enumerate() {
        let cv: __m256i = bytemuck::cast(*cb);
        for (r, acc) in acc.iter_mut().enumerate() {
            let wv = _mm256_cvtepi8_epi16(bytemuck::cast::<[i8; BLOCK], __m128i>(*block(r, k)));
            *acc = _mm256_add_epi32(*acc, _mm256_madd_epi16(wv, cv));
        }
    }
    if has_tail && let Some(cb) = codes.get(full) {
        let cv: __m256i = bytemuck::cast(*cb);
        for (r, acc) in acc.iter_mut().enumerate() {
            let wv = _mm256_cvtepi8_epi16(bytemuck::cast::<[i8; BLOCK], __m128i>(tail(r)));
            *acc = _mm256_add_epi32(*acc, _mm256_madd_epi16(wv, cv));
        }
    }
    acc
}

/// Four rows' lane sums in one register (wrapping i32: exact, since the true sums fit).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn int_sum4(acc: [__m256i; 4]) -> [i32; 4] {
    let h = _mm256_hadd_epi32(
        _mm256_hadd_epi32(acc[0], acc[1]),
        _mm256_hadd_epi32(acc[2], acc[3]),
    );
    let v = _mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h));
    bytemuck::cast(v)
}

/// [`super::int8_output`] of four rows at once: the same conversion, two multiplies and add
/// per lane (none fused), so the same bits, without four scalar chains after each group.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn finish4(sums: [i32; 4], x_scale: f32, scale: &[f32; 4], bias: &[f32; 4]) -> [f32; 4] {
    let s = _mm_mul_ps(_mm_set1_ps(x_scale), bytemuck::cast(*scale));
    let y = _mm_mul_ps(_mm_cvtepi32_ps(bytemuck::cast(sums)), s);
    bytemuck::cast(_mm_add_ps(y, bytemuck::cast(*bias)))
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    // Quantised here, in 8-lane registers: the same codes as every kernel set.
    let mut xq = ActivationsI16::empty();
    xq.fill(x);
    let codes = xq.padded_codes();
    int_rows(&xq, q, scale, b, y, codes);
}

/// The rows of a row-major int8 matrix `q`, `ROWS` at a time.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn int_rows(
    xq: &ActivationsI16,
    q: &[i8],
    scale: &[f32],
    b: &[f32],
    y: &mut [f32],
    codes: &[[i16; BLOCK]],
) {
    let n = xq.len();
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let (scales, _) = scale.as_chunks::<ROWS>();
    let (biases, _) = b.as_chunks::<ROWS>();
    let mut o = 0;
    for ((ys, sc), bs) in groups.iter_mut().zip(scales).zip(biases) {
        let mut rows: [&[i8]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = q.get((o + r) * n..(o + r + 1) * n).unwrap_or(&[]);
        }
        *ys = finish4(int_sums::<ROWS>(rows, n, codes), xq.scale(), sc, bs);
        o += ROWS;
    }
    for yo in rest {
        let row = q.get(o * n..(o + 1) * n).unwrap_or(&[]);
        *yo = xq.finish(int_sums::<1>([row], n, codes)[0], scale[o], b[o]);
        o += 1;
    }
}

/// How many of a grouped matrix's first `groups` groups (of `rows` rows of `n` values, `full`
/// whole blocks per row and the rest a tail) lie wholly inside its `len` values with room for
/// their tails' 16-value reads: the groups a whole-matrix loop may stream. Each row's tail is
/// read by one 16-value load that runs into the next rows' values (masked for floats; the
/// int8 codes past the input are zero), which the last group of a matrix may not have.
fn streamable_groups(len: usize, groups: usize, rows: usize, n: usize, full: usize) -> usize {
    let tail = n - (full * BLOCK).min(n);
    let group = rows * n;
    // The furthest value a group reads, from its start.
    let reach = if tail == 0 {
        group
    } else {
        group.max(rows * full * BLOCK + (rows - 1) * tail + BLOCK)
    };
    match len.checked_sub(reach) {
        Some(spare) if group > 0 => groups.min(spare / group + 1),
        _ => 0,
    }
}

/// The sums of the first groups of a float matrix on `Grouping::AVX2_FLOAT`, for as many
/// groups as [`streamable_groups`] allows, by one `asm!` loop over them all (so the weights are
/// one sequential stream and no group pays a call). Per group: 12 accumulators zeroed; per
/// block `x`'s two registers loaded once and each row's `$row` (its 16 weights widened and
/// multiply-added, FMA as [`block_sums`]); with a tail, each row's `$tail` (one 16-value load
/// at the row's tail, ANDed with `KEEP`'s mask, then as `$row`); then [`reduce`]'s adds:
/// each row's two registers, [`sum4`] on rows 0-3 and on 4-5. Writes `out[g]`, returns the
/// number of groups done. `$row!(a, b, r)` and `$tail!(a, b)` (the row's two accumulators:
/// its block's first and second 8 lanes, or for bf16 the two registers [`bf16_block`] widens
/// into) give one row's instructions as one template string (`{wp}` the weights, `{x0}`/`{x1}`
/// the input block, `{t0}`/`{t1}` scratch, `{t1}` zero on entry (bf16 keeps it so, as the zero
/// it unpacks against), `{mp}` the tail mask, `{ts}` the tail's bytes). With `prefetch` the
/// loop prefetches every weight line [`PREFETCH_AHEAD`] bytes ahead; the loop is built twice,
/// the prefetch lines of the other an assembler comment (`#`), so both have the same operands.
macro_rules! stream_float {
    ($(#[$doc:meta])* $name:ident($t:ty), $stride:literal, [$($line:literal)*], $row:ident,
     $tail:ident) => {
        $(#[$doc])*
        #[inline]
        #[target_feature(enable = "avx2,fma,f16c")]
        fn $name(
            out: &mut [[f32; FLOAT_GROUP]],
            w: &[$t],
            n: usize,
            x: &[[f32; BLOCK]],
            prefetch: bool,
        ) -> usize {
            stream_float!(@loop prefetching, "prefetcht0", $t, $stride, [$($line)*], $row, $tail);
            stream_float!(@loop plain, "#", $t, $stride, [$($line)*], $row, $tail);
            if prefetch {
                prefetching(out, w, n, x)
            } else {
                plain(out, w, n, x)
            }
        }
    };
    (@loop $name:ident, $pf:literal, $t:ty, $stride:literal, [$($line:literal)*], $row:ident,
     $tail:ident) => {
        #[inline]
        #[target_feature(enable = "avx2,fma,f16c")]
        fn $name(
            out: &mut [[f32; FLOAT_GROUP]],
            w: &[$t],
            n: usize,
            x: &[[f32; BLOCK]],
        ) -> usize {
            let full = (n / BLOCK).min(x.len());
            let tail = n - full * BLOCK;
            let groups = streamable_groups(w.len(), out.len(), FLOAT_GROUP, n, full);
            let mask = KEEP.get(KEEP.len() / 2 - tail.min(BLOCK) * size_of::<$t>()..);
            let Some(mask) = mask.filter(|m| m.len() >= BLOCK * size_of::<$t>()) else {
                return 0;
            };
            if groups == 0 || (tail > 0 && x.len() <= full) || n > MAX_WIDTH {
                return 0;
            }
            #[allow(unsafe_code)]
            // SAFETY: group `g` reads `w` from `g * 6 * n` on: its `full` blocks of 6 x 16
            // values, then (with a tail) 16 values at each of its 6 tails, with 16 values of
            // the mask (checked above); `streamable_groups` checked that every read of the
            // first `groups` groups stays inside `w`. Of `x` it reads `full` blocks and, with
            // a tail, one more (checked above), by unaligned loads (`Input` aligns them
            // anyway); of `out` it writes 24 bytes per group, and `groups <= out.len()`. It
            // writes only those, its register operands and the flags. Compiled for, and only
            // called on, AVX2 + FMA + F16C CPUs.
            unsafe {
                core::arch::asm!(
                    "vpxor {t1:x}, {t1:x}, {t1:x}",
                    "2:",
                    "vxorps {a0:x}, {a0:x}, {a0:x}",
                    "vxorps {a1:x}, {a1:x}, {a1:x}",
                    "vxorps {a2:x}, {a2:x}, {a2:x}",
                    "vxorps {a3:x}, {a3:x}, {a3:x}",
                    "vxorps {a4:x}, {a4:x}, {a4:x}",
                    "vxorps {a5:x}, {a5:x}, {a5:x}",
                    "vxorps {a6:x}, {a6:x}, {a6:x}",
                    "vxorps {a7:x}, {a7:x}, {a7:x}",
                    "vxorps {a8:x}, {a8:x}, {a8:x}",
                    "vxorps {a9:x}, {a9:x}, {a9:x}",
                    "vxorps {a10:x}, {a10:x}, {a10:x}",
                    "vxorps {a11:x}, {a11:x}, {a11:x}",
                    "mov {xp}, {xb}",
                    "mov {k}, {full}",
                    "test {k}, {k}",
                    "jz 4f",
                    "3:",
                    $(concat!($pf, " [{wp} + {ahead} + 64*", $line, "]"),)*
                    "vmovups {x0}, ymmword ptr [{xp}]",
                    "vmovups {x1}, ymmword ptr [{xp} + 32]",
                    $row!(a0, a1, 0),
                    $row!(a2, a3, 1),
                    $row!(a4, a5, 2),
                    $row!(a6, a7, 3),
                    $row!(a8, a9, 4),
                    $row!(a10, a11, 5),
                    concat!("add {wp}, ", $stride),
                    "add {xp}, 64",
                    "dec {k}",
                    "jnz 3b",
                    "4:",
                    "test {ts}, {ts}",
                    "jz 5f",
                    "vmovups {x0}, ymmword ptr [{xp}]",
                    "vmovups {x1}, ymmword ptr [{xp} + 32]",
                    $tail!(a0, a1),
                    $tail!(a2, a3),
                    $tail!(a4, a5),
                    $tail!(a6, a7),
                    $tail!(a8, a9),
                    $tail!(a10, a11),
                    "5:",
                    "vaddps {a0}, {a0}, {a1}",
                    "vaddps {a2}, {a2}, {a3}",
                    "vaddps {a4}, {a4}, {a5}",
                    "vaddps {a6}, {a6}, {a7}",
                    "vaddps {a8}, {a8}, {a9}",
                    "vaddps {a10}, {a10}, {a11}",
                    "vhaddps {a0}, {a0}, {a2}",
                    "vhaddps {a4}, {a4}, {a6}",
                    "vhaddps {a0}, {a0}, {a4}",
                    "vextractf128 {x0:x}, {a0}, 1",
                    "vaddps {a0:x}, {a0:x}, {x0:x}",
                    "vmovups xmmword ptr [{op}], {a0:x}",
                    // Rows 4 and 5 as `sum4` with two zero rows: lanes 0 and 1 whatever the
                    // other operand.
                    "vhaddps {a8}, {a8}, {a10}",
                    "vhaddps {a8}, {a8}, {a8}",
                    "vextractf128 {x0:x}, {a8}, 1",
                    "vaddps {a8:x}, {a8:x}, {x0:x}",
                    "vmovlps qword ptr [{op} + 16], {a8:x}",
                    "add {op}, 24",
                    "dec {g}",
                    "jnz 2b",
                    a0 = out(ymm_reg) _,
                    a1 = out(ymm_reg) _,
                    a2 = out(ymm_reg) _,
                    a3 = out(ymm_reg) _,
                    a4 = out(ymm_reg) _,
                    a5 = out(ymm_reg) _,
                    a6 = out(ymm_reg) _,
                    a7 = out(ymm_reg) _,
                    a8 = out(ymm_reg) _,
                    a9 = out(ymm_reg) _,
                    a10 = out(ymm_reg) _,
                    a11 = out(ymm_reg) _,
                    x0 = out(ymm_reg) _,
                    x1 = out(ymm_reg) _,
                    t0 = out(ymm_reg) _,
                    t1 = out(ymm_reg) _,
                    wp = inout(reg) w.as_ptr() => _,
                    xp = out(reg) _,
                    xb = in(reg) x.as_ptr(),
                    k = out(reg) _,
                    full = in(reg) full,
                    ts = in(reg) tail * size_of::<$t>(),
                    mp = in(reg) mask.as_ptr(),
                    op = inout(reg) out.as_mut_ptr() => _,
                    g = inout(reg) groups => _,
                    ahead = const PREFETCH_AHEAD,
                    options(nostack),
                );
            }
            groups
        }
    };
}

/// f32 row `r` of a block: two FMAs from memory.
#[rustfmt::skip]
macro_rules! f32_row {
    ($e:ident, $o:ident, $r:literal) => {
        concat!(
            "vfmadd231ps {", stringify!($e), "}, {x0}, ymmword ptr [{wp} + 64*", $r, "]\n",
            "vfmadd231ps {", stringify!($o), "}, {x1}, ymmword ptr [{wp} + 64*", $r, " + 32]"
        )
    };
}

/// f32 row tail: two masked loads, two FMAs.
#[rustfmt::skip]
macro_rules! f32_tail {
    ($e:ident, $o:ident) => {
        concat!(
            "vmovups {t0}, ymmword ptr [{wp}]\n",
            "vandps {t0}, {t0}, ymmword ptr [{mp}]\n",
            "vmovups {t1}, ymmword ptr [{wp} + 32]\n",
            "vandps {t1}, {t1}, ymmword ptr [{mp} + 32]\n",
            "vfmadd231ps {", stringify!($e), "}, {x0}, {t0}\n",
            "vfmadd231ps {", stringify!($o), "}, {x1}, {t1}\n",
            "add {wp}, {ts}"
        )
    };
}

/// f16 row `r` of a block: each 8 values widened by F16C, then an FMA.
#[rustfmt::skip]
macro_rules! f16_row {
    ($e:ident, $o:ident, $r:literal) => {
        concat!(
            "vcvtph2ps {t0}, xmmword ptr [{wp} + 32*", $r, "]\n",
            "vfmadd231ps {", stringify!($e), "}, {x0}, {t0}\n",
            "vcvtph2ps {t1}, xmmword ptr [{wp} + 32*", $r, " + 16]\n",
            "vfmadd231ps {", stringify!($o), "}, {x1}, {t1}"
        )
    };
}

/// f16 row tail: one masked 32-byte load, its halves widened.
#[rustfmt::skip]
macro_rules! f16_tail {
    ($e:ident, $o:ident) => {
        concat!(
            "vmovdqu {t0}, ymmword ptr [{wp}]\n",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]\n",
            "vcvtph2ps {t1}, {t0:x}\n",
            "vfmadd231ps {", stringify!($e), "}, {x0}, {t1}\n",
            "vextracti128 {t0:x}, {t0}, 1\n",
            "vcvtph2ps {t0}, {t0:x}\n",
            "vfmadd231ps {", stringify!($o), "}, {x1}, {t0}\n",
            "add {wp}, {ts}"
        )
    };
}

/// bf16 row `r` of a block: each half unpacked against zero (`{t1}`) from memory, then an FMA
/// ([`bf16_block`]; `x` is stored in its order).
#[rustfmt::skip]
macro_rules! bf16_row {
    ($e:ident, $o:ident, $r:literal) => {
        concat!(
            "vpunpcklwd {t0}, {t1}, ymmword ptr [{wp} + 32*", $r, "]\n",
            "vfmadd231ps {", stringify!($e), "}, {x0}, {t0}\n",
            "vpunpckhwd {t0}, {t1}, ymmword ptr [{wp} + 32*", $r, "]\n",
            "vfmadd231ps {", stringify!($o), "}, {x1}, {t0}"
        )
    };
}

/// bf16 row tail: the masked load, unpacked as [`bf16_row`]; loaded and masked once per half,
/// since `{t1}` must stay zero and no third scratch register is free.
#[rustfmt::skip]
macro_rules! bf16_tail {
    ($e:ident, $o:ident) => {
        concat!(
            "vmovdqu {t0}, ymmword ptr [{wp}]\n",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]\n",
            "vpunpcklwd {t0}, {t1}, {t0}\n",
            "vfmadd231ps {", stringify!($e), "}, {x0}, {t0}\n",
            "vmovdqu {t0}, ymmword ptr [{wp}]\n",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]\n",
            "vpunpckhwd {t0}, {t1}, {t0}\n",
            "vfmadd231ps {", stringify!($o), "}, {x1}, {t0}\n",
            "add {wp}, {ts}"
        )
    };
}

stream_float!(
    /// [`stream_float`] for f32 weights.
    stream_f32(f32), 384, [0 1 2 3 4 5], f32_row, f32_tail
);
stream_float!(
    /// [`stream_float`] for f16 weights.
    stream_f16(u16), 192, [0 1 2], f16_row, f16_tail
);
stream_float!(
    /// [`stream_float`] for bf16 weights.
    stream_bf16(u16), 192, [0 1 2], bf16_row, bf16_tail
);

/// int8 slab `k` of a pair of inputs ([`Grouping::pairs`](super::Grouping)): its 16 rows'
/// 32 weights loaded once (`$load`, with `{{k}}` the slab's number), multiply-added against
/// the two broadcast codes as they are (the even rows' sums, plus 256 times the odd rows' and
/// the offset's) and shifted right by 8 (the odd rows' bytes, sign-extended), into the slab's
/// even-row lanes `$lo` and odd-row lanes `$hi`.
#[rustfmt::skip]
macro_rules! i8_slab {
    ($lo:ident, $hi:ident, $load:literal) => {
        concat!(
            $load, "\n",
            "vpmaddwd {u}, {t}, {c}\n",
            "vpaddd {", stringify!($lo), "}, {", stringify!($lo), "}, {u}\n",
            "vpsraw {t}, {t}, 8\n",
            "vpmaddwd {t}, {t}, {c}\n",
            "vpaddd {", stringify!($hi), "}, {", stringify!($hi), "}, {t}"
        )
    };
}

/// [`i8_slab`] on AVX-VNNI: each `vpmaddwd` and the add after it fused into one `vpdpwssd`
/// (the same wrapping i32 sums), three vector micro-ops per 32 weights besides the load where
/// [`i8_slab`] takes five. `{vex}` for the reason `avx_vnni::dpbusd` gives.
#[rustfmt::skip]
macro_rules! i8_slab_vnni {
    ($lo:ident, $hi:ident, $load:literal) => {
        concat!(
            $load, "\n",
            "{{vex}} vpdpwssd {", stringify!($lo), "}, {t}, {c}\n",
            "vpsraw {t}, {t}, 8\n",
            "{{vex}} vpdpwssd {", stringify!($hi), "}, {t}, {c}"
        )
    };
}

/// A slab's 16 row sums from its lanes: the odd rows' sums times 256 and the offset `{off}`
/// taken off the even rows' lanes, modulo 2^32 (no `vpmaddwd` pair overflows: a word is at
/// least -32768 and a code at most 32767 in size), which leaves each even row's sum exactly,
/// since it fits in an i32; then even and odd lanes interleaved (`LANE_PAIR` puts the rows in
/// order) and stored as rows `16k..16k + 16` of the group.
#[rustfmt::skip]
macro_rules! i8_slab_out {
    ($lo:ident, $hi:ident, $k:literal) => {
        concat!(
            "vpslld {t}, {", stringify!($hi), "}, 8\n",
            "vpsubd {", stringify!($lo), "}, {", stringify!($lo), "}, {t}\n",
            "vpsubd {", stringify!($lo), "}, {", stringify!($lo), "}, {off}\n",
            "vpunpckldq {t}, {", stringify!($lo), "}, {", stringify!($hi), "}\n",
            "vpunpckhdq {u}, {", stringify!($lo), "}, {", stringify!($hi), "}\n",
            "vmovdqu ymmword ptr [{op} + 64*", $k, "], {t}\n",
            "vmovdqu ymmword ptr [{op} + 64*", $k, " + 32], {u}"
        )
    };
}

/// Makes the int8 grouped kernel, calling the stream loop `$stream`: a macro rather than a
/// generic so that each copy is compiled for its own target features (the AVX-VNNI one for
/// `avxvnni` too, which the AVX2 token does not prove).
macro_rules! dense_i8_grouped_fn {
    ($(#[$doc:meta])* $vis:vis $name:ident, $features:literal, $stream:ident) => {
$(#[$doc])*
#[target_feature(enable = $features)]
$vis fn $name(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32], prefetch: bool) {
    const R: usize = INT_GROUP;
    let mut xq = ActivationsI16::empty();
    xq.fill(x);
    let n = xq.len();
    let codes = xq.padded_codes();
    let used = &codes[..n.div_ceil(BLOCK).min(codes.len())];
    let out = y.len();
    let (groups, _) = y.as_chunks_mut::<R>();
    let grouped = groups.len() * R;
    let streamed = $stream(groups, q, n, used, pair_offset(used), prefetch);
    let (scales, _) = scale.as_chunks::<R>();
    let (biases, _) = b.as_chunks::<R>();
    let mut all = groups.iter_mut().zip(scales).zip(biases).enumerate();
    for (_, ((ys, sc), bs)) in all.by_ref().take(streamed) {
        let (ys, _) = ys.as_chunks_mut::<4>();
        let (sc, bs) = (sc.as_chunks::<4>().0, bs.as_chunks::<4>().0);
        for ((y4, s4), b4) in ys.iter_mut().zip(sc).zip(bs) {
            *y4 = finish4(bytemuck::cast(*y4), xq.scale(), s4, b4);
        }
    }
    // Groups the loop refused (storage shorter than the layout, which `load_into` never
    // makes): each row gathered back to row-major order.
    let g = super::Grouping::AVX2_I8;
    for (k, ((ys, sc), bs)) in all {
        for (r, yo) in ys.iter_mut().enumerate() {
            let o = k * R + r;
            let mut row = [0i8; MAX_WIDTH];
            for (i, v) in row.iter_mut().enumerate().take(n) {
                *v = g.load_i8(o, out, q.get(g.index(o, i, n, out)).copied().unwrap_or(0));
            }
            *yo = xq.finish(int_sums::<1>([&row[..n]], n, codes)[0], sc[r], bs[r]);
        }
    }
    let (rest, at) = (q.get(grouped * n..).unwrap_or(&[]), grouped);
    int_rows(&xq, rest, &scale[at..], &b[at..], &mut y[at..], codes);
}
    };
}

dense_i8_grouped_fn!(
    /// [`dense_i8`] on the layout `Grouping::AVX2_I8`: per group of 64 rows, per pair of inputs,
    /// the two codes broadcast once and per 16-row slab one load of its 32 weights ([`i8_slab`]):
    /// two `vpmaddwd` (of the words as they are and shifted right by 8) and two adds, five vector
    /// micro-ops per 32 weights where widening each row by `vpmovsxbw` took six, and every row's
    /// sum in its own lane, so no horizontal reduction (`arithmetic_floor` times the loops). Then
    /// [`i8_slab_out`]'s correction and [`finish4`]. The sums are exact, so the same bits. All
    /// groups go through one loop over the whole matrix ([`stream_i8`]); the rows after the last
    /// group are row-major.
    dense_i8_grouped, "avx2,fma,f16c", stream_i8
);
dense_i8_grouped_fn!(
    /// [`dense_i8_grouped`] with the AVX-VNNI loop ([`i8_slab_vnni`]): the same sums, so
    /// the same bits; `AvxVnni::dense_i8_grouped` calls it.
    pub(super) dense_i8_grouped_vnni, "avx2,fma,f16c,avxvnni", stream_i8_vnni
);

/// The offset that [`i8_slab_out`] takes off each even row's sum: 128 times the sum of the
/// codes (wrapping, as the sums it corrects).
#[inline]
fn pair_offset(codes: &[[i16; BLOCK]]) -> i32 {
    let sum = codes
        .iter()
        .flatten()
        .fold(0i32, |s, &c| s.wrapping_add(i32::from(c)));
    sum.wrapping_mul(128)
}

/// The loop of [`stream_i8`], with the prefetches (`$pf` `prefetcht0`) or without them (`#`),
/// as `stream_float!` builds its loops.
macro_rules! stream_i8_loop {
    ($name:ident, $pf:literal, $slab:ident, $features:literal) => {
#[inline]
#[target_feature(enable = $features)]
fn $name(
    out: &mut [[f32; INT_GROUP]],
    w: &[i8],
    n: usize,
    codes: &[[i16; BLOCK]],
    offset: i32,
) -> usize {
    let groups = out.len().min(w.len() / (INT_GROUP * n.max(1)));
    // The odd input's codes are read as a pair with the zero code after it.
    if groups == 0 || n > MAX_WIDTH || codes.len() * BLOCK < n.next_multiple_of(2) {
        return 0;
    }
    #[allow(unsafe_code)]
    // SAFETY: group `g` reads exactly its `64 * n` bytes of `w`, from `g * 64 * n` on (`n / 2`
    // input pairs of 4 x 32 bytes, then for an odd `n` 4 x 16 bytes), and `groups * 64 * n <=
    // w.len()`. Of `codes` it reads `2 * n.next_multiple_of(2)` bytes from the start (checked
    // above); of `out` it writes 256 bytes per group, and `groups <= out.len()`. It writes
    // only those, its register operands and the flags. Compiled for, and only called on,
    // AVX2 + FMA + F16C CPUs.
    unsafe {
        core::arch::asm!(
            "vmovd {off:x}, {offset:e}",
            "vpbroadcastd {off}, {off:x}",
            "2:",
            "vpxor {a0:x}, {a0:x}, {a0:x}",
            "vpxor {a1:x}, {a1:x}, {a1:x}",
            "vpxor {a2:x}, {a2:x}, {a2:x}",
            "vpxor {a3:x}, {a3:x}, {a3:x}",
            "vpxor {a4:x}, {a4:x}, {a4:x}",
            "vpxor {a5:x}, {a5:x}, {a5:x}",
            "vpxor {a6:x}, {a6:x}, {a6:x}",
            "vpxor {a7:x}, {a7:x}, {a7:x}",
            "mov {cp}, {c0}",
            "mov {k}, {pairs}",
            "test {k}, {k}",
            "jz 4f",
            "3:",
            concat!($pf, " [{wp} + {ahead}]"),
            concat!($pf, " [{wp} + {ahead} + 64]"),
            "vpbroadcastd {c}, dword ptr [{cp}]",
            $slab!(a0, a1, "vmovdqu {t}, ymmword ptr [{wp}]"),
            $slab!(a2, a3, "vmovdqu {t}, ymmword ptr [{wp} + 32]"),
            $slab!(a4, a5, "vmovdqu {t}, ymmword ptr [{wp} + 64]"),
            $slab!(a6, a7, "vmovdqu {t}, ymmword ptr [{wp} + 96]"),
            "add {wp}, 128",
            "add {cp}, 4",
            "dec {k}",
            "jnz 3b",
            "4:",
            "test {odd}, {odd}",
            "jz 5f",
            // The last input and the zero code after it; each lane's word zero-extended, so
            // the lane's second product is 0 x 0.
            "vpbroadcastd {c}, dword ptr [{cp}]",
            $slab!(a0, a1, "vpmovzxwd {t}, xmmword ptr [{wp}]"),
            $slab!(a2, a3, "vpmovzxwd {t}, xmmword ptr [{wp} + 16]"),
            $slab!(a4, a5, "vpmovzxwd {t}, xmmword ptr [{wp} + 32]"),
            $slab!(a6, a7, "vpmovzxwd {t}, xmmword ptr [{wp} + 48]"),
            "add {wp}, 64",
            "5:",
            i8_slab_out!(a0, a1, 0),
            i8_slab_out!(a2, a3, 1),
            i8_slab_out!(a4, a5, 2),
            i8_slab_out!(a6, a7, 3),
            "add {op}, 256",
            "dec {g}",
            "jnz 2b",
            a0 = out(ymm_reg) _,
            a1 = out(ymm_reg) _,
            a2 = out(ymm_reg) _,
            a3 = out(ymm_reg) _,
            a4 = out(ymm_reg) _,
            a5 = out(ymm_reg) _,
            a6 = out(ymm_reg) _,
            a7 = out(ymm_reg) _,
            c = out(ymm_reg) _,
            t = out(ymm_reg) _,
            u = out(ymm_reg) _,
            off = out(ymm_reg) _,
            wp = inout(reg) w.as_ptr() => _,
            cp = out(reg) _,
            c0 = in(reg) codes.as_ptr(),
            k = out(reg) _,
            pairs = in(reg) n / 2,
            odd = in(reg) n % 2,
            offset = in(reg) offset,
            op = inout(reg) out.as_mut_ptr() => _,
            g = inout(reg) groups => _,
            ahead = const PREFETCH_AHEAD,
            options(nostack),
        );
    }
    groups
}
    };
}

/// Makes a stream function: [`stream_i8_loop`]'s two loops (prefetching and not) with the slab
/// macro `$slab`, compiled for `$features`, and the choice between them.
macro_rules! stream_i8_fn {
    ($(#[$doc:meta])* $name:ident, $slab:ident, $features:literal) => {
$(#[$doc])*
#[inline]
#[target_feature(enable = $features)]
fn $name(
    out: &mut [[f32; INT_GROUP]],
    w: &[i8],
    n: usize,
    codes: &[[i16; BLOCK]],
    offset: i32,
    prefetch: bool,
) -> usize {
    stream_i8_loop!(prefetching, "prefetcht0", $slab, $features);
    stream_i8_loop!(plain, "#", $slab, $features);
    if prefetch {
        prefetching(out, w, n, codes, offset)
    } else {
        plain(out, w, n, codes, offset)
    }
}
    };
}

stream_i8_fn!(
    /// The exact i32 sums of the first groups of an int8 matrix on `Grouping::AVX2_I8` (`n`
    /// inputs, `codes` its input's codes in blocks, the last zero-padded; `offset` from
    /// [`pair_offset`]), stored as the `i32` bits of `out[g]`, rows in order: one `asm!` loop over
    /// all the groups that `w` holds (per input pair the two codes broadcast, then per slab
    /// [`i8_slab`]; for an odd `n` the last input the same on its words zero-extended to lanes),
    /// then per slab [`i8_slab_out`]. Returns the number of groups done. With `prefetch` the loop
    /// prefetches every weight line [`PREFETCH_AHEAD`] bytes ahead.
    stream_i8, i8_slab, "avx2,fma,f16c"
);
stream_i8_fn!(
    /// [`stream_i8`] with [`i8_slab_vnni`] for [`i8_slab`].
    stream_i8_vnni, i8_slab_vnni, "avx2,fma,f16c,avxvnni"
);

#[cfg(test)]
mod tests {
    use super::prefetches;

    #[test]
    fn prefetching_is_chosen_for_zen_1_to_3_only() {
        for (family, model) in [
            (0x17, 0x01),
            (0x17, 0x31),
            (0x19, 0x01),
            (0x19, 0x21),
            (0x19, 0x50),
        ] {
            assert!(prefetches(family, model), "{family:#x} {model:#x}");
        }
        for (family, model) in [
            (0x19, 0x11),
            (0x19, 0x61),
            (0x19, 0xa0),
            (0x1a, 0x02),
            (0x15, 0x30),
        ] {
            assert!(!prefetches(family, model), "{family:#x} {model:#x}");
        }
    }
}
