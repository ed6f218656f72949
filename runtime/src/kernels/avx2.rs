//! AVX2 dense kernels (with FMA and F16C), chosen at run time on x86_64 CPUs without AVX-512:
//! AMD Zen 1 to 4, Intel client cores, most industrial PCs.
//!
//! Compiled with `#[target_feature]` and reached only through an [`Avx2`] token, so a build for
//! baseline x86_64 runs them too. Every float row is summed in two 8-lane registers (its 16-value
//! blocks, then a zero-padded tail block), four rows at a time so that each block of `x` is loaded
//! once for all four and eight independent FMA chains are in flight. int8 rows widen their
//! weights to 16 bits (`vpmovsxbw`) and multiply-add them against the 16-bit activation codes
//! (`vpmaddwd`): an exact i32 sum, so the same bits as every other kernel set.

use core::arch::x86_64::{
    __cpuid_count, __m128, __m128i, __m256, __m256i, _mm_add_epi32, _mm_add_ps, _mm256_add_epi32,
    _mm256_add_ps, _mm256_and_si256, _mm256_castps256_ps128, _mm256_castsi256_ps,
    _mm256_castsi256_si128, _mm256_cvtepi8_epi16, _mm256_cvtph_ps, _mm256_extractf128_ps,
    _mm256_extracti128_si256, _mm256_fmadd_ps, _mm256_hadd_epi32, _mm256_hadd_ps,
    _mm256_madd_epi16, _mm256_set1_epi32, _mm256_setzero_ps, _mm256_setzero_si256,
    _mm256_slli_epi32,
};

use super::{ActivationsI16, BLOCK};
use crate::blob::MAX_WIDTH;

/// Proof that this CPU runs AVX2, FMA and F16C code and the OS saves `ymm` registers; only
/// [`Avx2::detect`] makes one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx2(());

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
        avx2.then_some(Avx2(()))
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
    /// [`super::dense_bf16_grouped`] on AVX2: the same sums as [`Avx2::dense_bf16`] on the
    /// row-major matrix (a model loaded grouped for AVX-512 and switched to these kernels).
    fn dense_bf16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_bf16_grouped;
    /// [`super::dense_i8`] on AVX2.
    fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_i8;
});

/// A layer input in 16-value blocks as the float kernels read it, the last block zero-padded:
/// in order for f32 and f16, each block's even values then its odd values for bf16 (whose
/// weights are widened into even and odd registers).
#[repr(C, align(64))]
struct Input {
    blocks: [[f32; BLOCK]; MAX_BLOCKS],
    /// Blocks in use: `ceil(len / 16)`.
    used: usize,
}

impl Input {
    #[inline(always)]
    fn new(x: &[f32], even_odd: bool) -> Input {
        let x = &x[..x.len().min(MAX_WIDTH)];
        let mut input = Input {
            blocks: [[0.0; BLOCK]; MAX_BLOCKS],
            used: x.len().div_ceil(BLOCK),
        };
        for (blk, xb) in input.blocks.iter_mut().zip(x.chunks(BLOCK)) {
            if even_odd {
                for (i, v) in xb.iter().enumerate() {
                    blk[(i % 2) * (BLOCK / 2) + i / 2] = *v;
                }
            } else {
                blk[..xb.len()].copy_from_slice(xb);
            }
        }
        input
    }
}

/// The sums of `R` rows (`rows[r]` holds `n` values) against `x`: [`block_sums`] on their
/// row-major blocks.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn float_sums<const R: usize, T: Copy + Default>(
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
        |r| rows[r].get(full * BLOCK..).unwrap_or(&[]),
        x,
        widen,
    )
}

/// The sums of `R` rows whose `k`-th 16-value block is `block(r, k)` (for `k < full`) and whose
/// last values are `tail(r)`, wherever they are stored: per row two accumulators, its whole
/// blocks in order, then its zero-padded tail block; the same operations for any storage, hence
/// the same bits.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn block_sums<'w, const R: usize, T: Copy + Default + 'w>(
    full: usize,
    block: impl Fn(usize, usize) -> &'w [T; BLOCK],
    tail: impl Fn(usize) -> &'w [T],
    x: &Input,
    widen: impl Fn(&[T; BLOCK]) -> [__m256; 2],
) -> [f32; R] {
    let full = full.min(x.used);
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    for (k, xb) in x.blocks[..full].iter().enumerate() {
        let xv: [__m256; 2] = bytemuck::cast(*xb);
        for (r, acc) in acc.iter_mut().enumerate() {
            let [w0, w1] = widen(block(r, k));
            acc[0] = _mm256_fmadd_ps(w0, xv[0], acc[0]);
            acc[1] = _mm256_fmadd_ps(w1, xv[1], acc[1]);
        }
    }
    if full < x.used {
        let xv: [__m256; 2] = bytemuck::cast(x.blocks[full]);
        for (r, acc) in acc.iter_mut().enumerate() {
            let mut wt = [T::default(); BLOCK];
            for (o, v) in wt.iter_mut().zip(tail(r)) {
                *o = *v;
            }
            let [w0, w1] = widen(&wt);
            acc[0] = _mm256_fmadd_ps(w0, xv[0], acc[0]);
            acc[1] = _mm256_fmadd_ps(w1, xv[1], acc[1]);
        }
    }
    let mut s = [_mm256_setzero_ps(); 4];
    for r in 0..R {
        s[r] = _mm256_add_ps(acc[r][0], acc[r][1]);
    }
    let sums = sum4(s);
    let mut out = [0.0f32; R];
    out.copy_from_slice(&sums[..R]);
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
fn dense_float<T: Copy + Default>(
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
            *row = w.get((o + r) * n..(o + r + 1) * n).unwrap_or(&[]);
        }
        let sums = float_sums::<ROWS, T>(rows, n, x, widen);
        for r in 0..ROWS {
            ys[r] = sums[r] + b[o + r];
        }
        o += ROWS;
    }
    for yo in rest {
        let row = w.get(o * n..(o + 1) * n).unwrap_or(&[]);
        *yo = float_sums::<1, T>([row], n, x, widen)[0] + b[o];
        o += 1;
    }
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f32(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let input = Input::new(x, false);
    dense_float(w, b, &input, x.len(), y, |blk| bytemuck::cast(*blk));
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let input = Input::new(x, false);
    // `vcvtph2ps`, 8 values per instruction (exact, like `super::f16_to_f32`).
    dense_float(w, b, &input, x.len(), y, |blk| {
        let (h, _) = blk.as_chunks::<8>();
        [
            _mm256_cvtph_ps(bytemuck::cast::<[u16; 8], __m128i>(h[0])),
            _mm256_cvtph_ps(bytemuck::cast::<[u16; 8], __m128i>(h[1])),
        ]
    });
}

/// A 16-value bf16 block read as 8 u32 lanes: shifted left 16 bits each lane's even value is an
/// f32, masked to its top half the odd one (two instructions per 16 values, where a widening
/// move and a shift take two per 8).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn bf16_even_odd(blk: &[u16; BLOCK]) -> [__m256; 2] {
    let v: __m256i = bytemuck::cast(*blk);
    let even = _mm256_castsi256_ps(_mm256_slli_epi32::<16>(v));
    let odd = _mm256_castsi256_ps(_mm256_and_si256(
        v,
        _mm256_set1_epi32(0xffff_0000u32 as i32),
    ));
    [even, odd]
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let input = Input::new(x, true);
    dense_float(w, b, &input, x.len(), y, |blk| bf16_even_odd(blk));
}

/// The grouped bf16 layout (`super::GROUP_ROWS`; whole blocks only), 4 rows at a time: each
/// row's 16-value block `k` found where the layout put it and summed by [`block_sums`], as the
/// row-major kernel does, so the same bits.
#[target_feature(enable = "avx2,fma,f16c")]
fn dense_bf16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    const HALVES: usize = super::GROUP_BLOCK / BLOCK;
    const _: () = assert!(super::GROUP_ROWS.is_multiple_of(ROWS));
    let input = Input::new(x, true);
    let n = x.len();
    let full = n / BLOCK;
    let (groups, _) = y.as_chunks_mut::<{ super::GROUP_ROWS }>();
    for (g, ys) in groups.iter_mut().enumerate() {
        let span = g * super::GROUP_ROWS * n..(g + 1) * super::GROUP_ROWS * n;
        let group = w.get(span).unwrap_or(&[]).as_chunks::<BLOCK>().0;
        let o0 = g * super::GROUP_ROWS;
        for (part, ys) in ys.chunks_exact_mut(ROWS).enumerate() {
            let r0 = part * ROWS;
            // 16-value block k of row r0 + r: half k % 2 of the group's block k / 2 of it.
            let block = |r: usize, k: usize| {
                let at = ((k / HALVES) * super::GROUP_ROWS + r0 + r) * HALVES + k % HALVES;
                group.get(at).unwrap_or(&[0; BLOCK])
            };
            let sums =
                block_sums::<ROWS, u16>(full, block, |_| &[], &input, |blk| bf16_even_odd(blk));
            for (r, yo) in ys.iter_mut().enumerate() {
                *yo = sums[r] + b[o0 + r0 + r];
            }
        }
    }
}

/// `w . codes` of `R` int8 rows (`n` weights each), exact in i32: per 16 weights one
/// `vpmovsxbw` and one `vpmaddwd` (16 products summed in pairs into 8 i32 lanes), the codes
/// loaded once for the `R` rows. The padded codes are zero, so a row's zero-padded tail block
/// adds nothing else. No partial sum overflows (`super::activation_code_max`).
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
    let mut acc = [_mm256_setzero_si256(); 4];
    for (k, cb) in codes[..full].iter().enumerate() {
        let cv: __m256i = bytemuck::cast(*cb);
        for r in 0..R {
            let wv = _mm256_cvtepi8_epi16(bytemuck::cast::<[i8; BLOCK], __m128i>(blocks[r][k]));
            acc[r] = _mm256_add_epi32(acc[r], _mm256_madd_epi16(wv, cv));
        }
    }
    if !n.is_multiple_of(BLOCK)
        && let Some(cb) = codes.get(full)
    {
        let cv: __m256i = bytemuck::cast(*cb);
        for r in 0..R {
            let mut wt = [0i8; BLOCK];
            for (o, v) in wt
                .iter_mut()
                .zip(rows[r].get(full * BLOCK..).unwrap_or(&[]))
            {
                *o = *v;
            }
            let wv = _mm256_cvtepi8_epi16(bytemuck::cast::<[i8; BLOCK], __m128i>(wt));
            acc[r] = _mm256_add_epi32(acc[r], _mm256_madd_epi16(wv, cv));
        }
    }
    // Four rows' lane sums in one register (wrapping i32: exact, since the true sums fit).
    let h = _mm256_hadd_epi32(
        _mm256_hadd_epi32(acc[0], acc[1]),
        _mm256_hadd_epi32(acc[2], acc[3]),
    );
    let v = _mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h));
    let all: [i32; 4] = bytemuck::cast(v);
    let mut out = [0i32; R];
    out.copy_from_slice(&all[..R]);
    out
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    // Quantised here, in 8-lane registers: the same codes as every kernel set.
    let xq = ActivationsI16::quantise(x);
    let n = xq.len();
    let (codes, _) = xq.padded_codes().as_chunks::<BLOCK>();
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[i8]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = q.get((o + r) * n..(o + r + 1) * n).unwrap_or(&[]);
        }
        let sums = int_sums::<ROWS>(rows, n, codes);
        for r in 0..ROWS {
            ys[r] = xq.finish(sums[r], scale[o + r], b[o + r]);
        }
        o += ROWS;
    }
    for yo in rest {
        let row = q.get(o * n..(o + 1) * n).unwrap_or(&[]);
        *yo = xq.finish(int_sums::<1>([row], n, codes)[0], scale[o], b[o]);
        o += 1;
    }
}
