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
    __cpuid_count, __m128, __m128i, __m256, __m256i, _mm_add_epi32, _mm_add_ps, _mm_cvtepi32_ps,
    _mm_mul_ps, _mm_set1_ps, _mm256_add_epi32, _mm256_add_ps, _mm256_and_si256,
    _mm256_castps256_ps128, _mm256_castsi256_ps, _mm256_castsi256_si128, _mm256_cvtepi8_epi16,
    _mm256_cvtph_ps, _mm256_extractf128_ps, _mm256_extracti128_si256, _mm256_fmadd_ps,
    _mm256_hadd_epi32, _mm256_hadd_ps, _mm256_madd_epi16, _mm256_set1_epi32, _mm256_setzero_ps,
    _mm256_setzero_si256, _mm256_slli_epi32,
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
    /// [`Avx2::dense`] on the layout `Grouping::AVX2_FLOAT`: the same bits.
    fn dense_grouped(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f32_grouped;
    /// [`Avx2::dense_f16`] on the layout `Grouping::AVX2_FLOAT`: the same bits.
    fn dense_f16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f16_grouped;
    /// [`Avx2::dense_bf16`] on the layout `Grouping::AVX2_FLOAT`: the same bits.
    fn dense_bf16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_bf16_grouped;
    /// [`super::dense_i8`] on AVX2.
    fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_i8;
    /// [`Avx2::dense_i8`] on the layout `Grouping::AVX2_I8`: the same bits.
    fn dense_i8_grouped(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_i8_grouped;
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
    let input = Input::new(x, false);
    dense_float(w, b, &input, x.len(), y, |blk| bytemuck::cast(*blk));
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let input = Input::new(x, false);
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

/// Rows per group of `Grouping::AVX2_FLOAT`.
const FLOAT_GROUP: usize = 6;
/// Rows per group of `Grouping::AVX2_I8`.
const INT_GROUP: usize = 4;
const _: () = {
    assert!(super::Grouping::AVX2_FLOAT.rows == FLOAT_GROUP);
    assert!(super::Grouping::AVX2_FLOAT.block == BLOCK);
    assert!(super::Grouping::AVX2_I8.rows == INT_GROUP);
    assert!(super::Grouping::AVX2_I8.block == BLOCK);
};

/// `y = W x + b` on the layout `Grouping::AVX2_FLOAT`: each group's blocks read in storage
/// order, one sequential stream, then its rows' tails (each one masked load, [`tail_block`]);
/// each row summed with the operations of [`block_sums`] (two accumulators, block by block, the
/// zero-padded tail block last, [`reduce`]), so the same bits as [`dense_float`] on the
/// row-major matrix. The rows after the last group are row-major.
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn dense_float_grouped<T: bytemuck::Pod + Default>(
    w: &[T],
    b: &[f32],
    x: &Input,
    n: usize,
    y: &mut [f32],
    widen: impl Fn(&[T; BLOCK]) -> [__m256; 2] + Copy,
    group: impl Fn(
        &mut [[__m256; 2]; FLOAT_GROUP],
        &[[[T; BLOCK]; FLOAT_GROUP]],
        &[[f32; BLOCK]],
        Option<Tails<'_, T>>,
    ),
) {
    const R: usize = FLOAT_GROUP;
    let full = (n / BLOCK).min(x.used);
    let tail = n - full * BLOCK;
    let (groups, _) = y.as_chunks_mut::<R>();
    let grouped = groups.len() * R;
    let (biases, _) = b.as_chunks::<R>();
    let xs = &x.blocks[..x.used.min(MAX_BLOCKS)];
    for (g, ys) in groups.iter_mut().enumerate() {
        let values = w.get(g * R * n..).unwrap_or(&[]);
        let (blocks, _) = values.as_chunks::<BLOCK>();
        let (blocks, _) = blocks.as_chunks::<R>();
        let blocks = &blocks[..full.min(blocks.len())];
        let tails = values.get(R * full * BLOCK..).unwrap_or(&[]);
        let fast = Tails::new(tails, tail, R);
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        group(&mut acc, blocks, xs, fast);
        if tail > 0
            && fast.is_none()
            && let Some(xb) = x.blocks.get(full)
        {
            let xv: [__m256; 2] = bytemuck::cast(*xb);
            for (r, acc) in acc.iter_mut().enumerate() {
                let wt = tail_block(tails.get(r * tail..).unwrap_or(&[]), tail);
                let [w0, w1] = widen(&wt);
                acc[0] = _mm256_fmadd_ps(w0, xv[0], acc[0]);
                acc[1] = _mm256_fmadd_ps(w1, xv[1], acc[1]);
            }
        }
        if let Some(bs) = biases.get(g) {
            let sums = reduce(acc);
            for ((yo, s), bo) in ys.iter_mut().zip(sums).zip(bs) {
                *yo = s + bo;
            }
        }
    }
    let rest = w.get(grouped * n..).unwrap_or(&[]);
    dense_float(rest, &b[grouped..], x, n, &mut y[grouped..], widen);
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f32_grouped(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let input = Input::new(x, false);
    dense_float_grouped(
        w,
        b,
        &input,
        x.len(),
        y,
        |blk| bytemuck::cast(*blk),
        |a, w, x, t| group_f32(a, w, x, t),
    );
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_f16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let input = Input::new(x, false);
    dense_float_grouped(
        w,
        b,
        &input,
        x.len(),
        y,
        |blk| f16_block(blk),
        |a, w, x, t| group_f16(a, w, x, t),
    );
}

#[target_feature(enable = "avx2,fma,f16c")]
fn dense_bf16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let input = Input::new(x, true);
    dense_float_grouped(
        w,
        b,
        &input,
        x.len(),
        y,
        |blk| bf16_even_odd(blk),
        |a, w, x, t| group_bf16(a, w, x, t),
    );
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
            let wt = tail_block(rows[r].get(full * BLOCK..).unwrap_or(&[]), n - full * BLOCK);
            let wv = _mm256_cvtepi8_epi16(bytemuck::cast::<[i8; BLOCK], __m128i>(wt));
            acc[r] = _mm256_add_epi32(acc[r], _mm256_madd_epi16(wv, cv));
        }
    }
    let all = int_sum4(acc);
    let mut out = [0i32; R];
    out.copy_from_slice(&all[..R]);
    out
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
    let xq = ActivationsI16::quantise(x);
    let (codes, _) = xq.padded_codes().as_chunks::<BLOCK>();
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

/// The row tails of one group (`n % 16` values per row, stored one after another after the
/// group's blocks) as the asm group loops read them: each row's tail by one 16-value load that
/// runs into the next rows' values, ANDed with `mask` (the tail's bytes kept, the rest zeroed:
/// the zero-padded tail block of [`block_sums`]).
#[derive(Clone, Copy)]
struct Tails<'a, T> {
    values: &'a [T],
    len: usize,
    mask: &'a [u8],
}

impl<'a, T> Tails<'a, T> {
    /// The tails of length `len` (1 to 15) of a group of `rows` from `values`, where every
    /// row's 16-value read stays inside it (not so for the last group of a matrix that ends
    /// there: [`tail_block`] copies those).
    fn new(values: &'a [T], len: usize, rows: usize) -> Option<Tails<'a, T>> {
        let fits = (1..BLOCK).contains(&len) && values.len() >= (rows - 1) * len + BLOCK;
        let keep = KEEP.get(KEEP.len() / 2 - len * size_of::<T>()..)?;
        // A 16-value mask (up to 64 bytes) lies inside KEEP for every len.
        (fits && keep.len() >= BLOCK * size_of::<T>()).then_some(Tails {
            values,
            len,
            mask: keep,
        })
    }

    /// Bytes from one row's tail to the next's.
    fn stride_bytes(&self) -> usize {
        self.len * size_of::<T>()
    }
}

/// One group of `Grouping::AVX2_FLOAT` (f32) added into `acc`: its whole blocks against `x`'s,
/// then (where `tails` is given) each row's tail against `x`'s next block ([`Tails`]).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn group_f32(
    acc: &mut [[__m256; 2]; FLOAT_GROUP],
    w: &[[[f32; BLOCK]; FLOAT_GROUP]],
    x: &[[f32; BLOCK]],
    tails: Option<Tails<'_, f32>>,
) {
    // `x` holds the blocks and, with tails, one more: so it is made by the caller; were it
    // shorter, fewer blocks and no tails (wrong sums, never a read out of bounds).
    let blocks = w.len().min(x.len());
    let tails = tails.filter(|_| x.len() > blocks);
    let (tp, ts, mp) = match tails {
        Some(t) => (t.values.as_ptr(), t.stride_bytes(), t.mask.as_ptr()),
        None => (core::ptr::null(), 0, core::ptr::null()),
    };
    let [[a0, a1], [a2, a3], [a4, a5], [a6, a7], [a8, a9], [a10, a11]] = acc;
    #[allow(unsafe_code)]
    // SAFETY: the loop reads `blocks` blocks of `w` and of `x` (both at least that long), the
    // tails part (only with `tails`) `x`'s next block (`Tails::new` checked it exists) and 16
    // values at each of the 6 row offsets of `tails.values` with their mask (`Tails::new`
    // checked both lengths). `x`'s
    // blocks are 64-byte aligned ([`Input`]) for `vmovaps`. It writes only its register
    // operands and the flags. Compiled for, and only called on, AVX2 + FMA + F16C CPUs.
    unsafe {
        core::arch::asm!(
            "test {k}, {k}",
            "jz 3f",
            "2:",
            "vmovaps {x0}, ymmword ptr [{xp}]",
            "vmovaps {x1}, ymmword ptr [{xp} + 32]",
            "vfmadd231ps {a0}, {x0}, ymmword ptr [{wp} + 0]",
            "vfmadd231ps {a1}, {x1}, ymmword ptr [{wp} + 32]",
            "vfmadd231ps {a2}, {x0}, ymmword ptr [{wp} + 64]",
            "vfmadd231ps {a3}, {x1}, ymmword ptr [{wp} + 96]",
            "vfmadd231ps {a4}, {x0}, ymmword ptr [{wp} + 128]",
            "vfmadd231ps {a5}, {x1}, ymmword ptr [{wp} + 160]",
            "vfmadd231ps {a6}, {x0}, ymmword ptr [{wp} + 192]",
            "vfmadd231ps {a7}, {x1}, ymmword ptr [{wp} + 224]",
            "vfmadd231ps {a8}, {x0}, ymmword ptr [{wp} + 256]",
            "vfmadd231ps {a9}, {x1}, ymmword ptr [{wp} + 288]",
            "vfmadd231ps {a10}, {x0}, ymmword ptr [{wp} + 320]",
            "vfmadd231ps {a11}, {x1}, ymmword ptr [{wp} + 352]",
            "add {wp}, 384",
            "add {xp}, 64",
            "dec {k}",
            "jnz 2b",
            "3:",
            "test {ts}, {ts}",
            "jz 4f",
            "vmovaps {x0}, ymmword ptr [{xp}]",
            "vmovaps {x1}, ymmword ptr [{xp} + 32]",
            "vmovups {t0}, ymmword ptr [{tp}]",
            "vandps {t0}, {t0}, ymmword ptr [{mp}]",
            "vmovups {t1}, ymmword ptr [{tp} + 32]",
            "vandps {t1}, {t1}, ymmword ptr [{mp} + 32]",
            "vfmadd231ps {a0}, {x0}, {t0}",
            "vfmadd231ps {a1}, {x1}, {t1}",
            "add {tp}, {ts}",
            "vmovups {t0}, ymmword ptr [{tp}]",
            "vandps {t0}, {t0}, ymmword ptr [{mp}]",
            "vmovups {t1}, ymmword ptr [{tp} + 32]",
            "vandps {t1}, {t1}, ymmword ptr [{mp} + 32]",
            "vfmadd231ps {a2}, {x0}, {t0}",
            "vfmadd231ps {a3}, {x1}, {t1}",
            "add {tp}, {ts}",
            "vmovups {t0}, ymmword ptr [{tp}]",
            "vandps {t0}, {t0}, ymmword ptr [{mp}]",
            "vmovups {t1}, ymmword ptr [{tp} + 32]",
            "vandps {t1}, {t1}, ymmword ptr [{mp} + 32]",
            "vfmadd231ps {a4}, {x0}, {t0}",
            "vfmadd231ps {a5}, {x1}, {t1}",
            "add {tp}, {ts}",
            "vmovups {t0}, ymmword ptr [{tp}]",
            "vandps {t0}, {t0}, ymmword ptr [{mp}]",
            "vmovups {t1}, ymmword ptr [{tp} + 32]",
            "vandps {t1}, {t1}, ymmword ptr [{mp} + 32]",
            "vfmadd231ps {a6}, {x0}, {t0}",
            "vfmadd231ps {a7}, {x1}, {t1}",
            "add {tp}, {ts}",
            "vmovups {t0}, ymmword ptr [{tp}]",
            "vandps {t0}, {t0}, ymmword ptr [{mp}]",
            "vmovups {t1}, ymmword ptr [{tp} + 32]",
            "vandps {t1}, {t1}, ymmword ptr [{mp} + 32]",
            "vfmadd231ps {a8}, {x0}, {t0}",
            "vfmadd231ps {a9}, {x1}, {t1}",
            "add {tp}, {ts}",
            "vmovups {t0}, ymmword ptr [{tp}]",
            "vandps {t0}, {t0}, ymmword ptr [{mp}]",
            "vmovups {t1}, ymmword ptr [{tp} + 32]",
            "vandps {t1}, {t1}, ymmword ptr [{mp} + 32]",
            "vfmadd231ps {a10}, {x0}, {t0}",
            "vfmadd231ps {a11}, {x1}, {t1}",
            "add {tp}, {ts}",
            "4:",
            a0 = inout(ymm_reg) *a0,
            a1 = inout(ymm_reg) *a1,
            a2 = inout(ymm_reg) *a2,
            a3 = inout(ymm_reg) *a3,
            a4 = inout(ymm_reg) *a4,
            a5 = inout(ymm_reg) *a5,
            a6 = inout(ymm_reg) *a6,
            a7 = inout(ymm_reg) *a7,
            a8 = inout(ymm_reg) *a8,
            a9 = inout(ymm_reg) *a9,
            a10 = inout(ymm_reg) *a10,
            a11 = inout(ymm_reg) *a11,
            x0 = out(ymm_reg) _,
            x1 = out(ymm_reg) _,
            t0 = out(ymm_reg) _,
            t1 = out(ymm_reg) _,
            wp = inout(reg) w.as_ptr() => _,
            xp = inout(reg) x.as_ptr() => _,
            k = inout(reg) blocks => _,
            tp = inout(reg) tp => _,
            ts = in(reg) ts,
            mp = in(reg) mp,
            options(nostack, readonly),
        );
    }
}

/// One group of `Grouping::AVX2_FLOAT` (f16) added into `acc`: its whole blocks against `x`'s,
/// then (where `tails` is given) each row's tail against `x`'s next block ([`Tails`]).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn group_f16(
    acc: &mut [[__m256; 2]; FLOAT_GROUP],
    w: &[[[u16; BLOCK]; FLOAT_GROUP]],
    x: &[[f32; BLOCK]],
    tails: Option<Tails<'_, u16>>,
) {
    // `x` holds the blocks and, with tails, one more: so it is made by the caller; were it
    // shorter, fewer blocks and no tails (wrong sums, never a read out of bounds).
    let blocks = w.len().min(x.len());
    let tails = tails.filter(|_| x.len() > blocks);
    let (tp, ts, mp) = match tails {
        Some(t) => (t.values.as_ptr(), t.stride_bytes(), t.mask.as_ptr()),
        None => (core::ptr::null(), 0, core::ptr::null()),
    };
    let [[a0, a1], [a2, a3], [a4, a5], [a6, a7], [a8, a9], [a10, a11]] = acc;
    #[allow(unsafe_code)]
    // SAFETY: the loop reads `blocks` blocks of `w` and of `x` (both at least that long), the
    // tails part (only with `tails`) `x`'s next block (`Tails::new` checked it exists) and 16
    // values at each of the 6 row offsets of `tails.values` with their mask (`Tails::new`
    // checked both lengths). `x`'s
    // blocks are 64-byte aligned ([`Input`]) for `vmovaps`. It writes only its register
    // operands and the flags. Compiled for, and only called on, AVX2 + FMA + F16C CPUs.
    unsafe {
        core::arch::asm!(
            "test {k}, {k}",
            "jz 3f",
            "2:",
            "vmovaps {x0}, ymmword ptr [{xp}]",
            "vmovaps {x1}, ymmword ptr [{xp} + 32]",
            "vcvtph2ps {t0}, xmmword ptr [{wp} + 0]",
            "vfmadd231ps {a0}, {x0}, {t0}",
            "vcvtph2ps {t1}, xmmword ptr [{wp} + 16]",
            "vfmadd231ps {a1}, {x1}, {t1}",
            "vcvtph2ps {t0}, xmmword ptr [{wp} + 32]",
            "vfmadd231ps {a2}, {x0}, {t0}",
            "vcvtph2ps {t1}, xmmword ptr [{wp} + 48]",
            "vfmadd231ps {a3}, {x1}, {t1}",
            "vcvtph2ps {t0}, xmmword ptr [{wp} + 64]",
            "vfmadd231ps {a4}, {x0}, {t0}",
            "vcvtph2ps {t1}, xmmword ptr [{wp} + 80]",
            "vfmadd231ps {a5}, {x1}, {t1}",
            "vcvtph2ps {t0}, xmmword ptr [{wp} + 96]",
            "vfmadd231ps {a6}, {x0}, {t0}",
            "vcvtph2ps {t1}, xmmword ptr [{wp} + 112]",
            "vfmadd231ps {a7}, {x1}, {t1}",
            "vcvtph2ps {t0}, xmmword ptr [{wp} + 128]",
            "vfmadd231ps {a8}, {x0}, {t0}",
            "vcvtph2ps {t1}, xmmword ptr [{wp} + 144]",
            "vfmadd231ps {a9}, {x1}, {t1}",
            "vcvtph2ps {t0}, xmmword ptr [{wp} + 160]",
            "vfmadd231ps {a10}, {x0}, {t0}",
            "vcvtph2ps {t1}, xmmword ptr [{wp} + 176]",
            "vfmadd231ps {a11}, {x1}, {t1}",
            "add {wp}, 192",
            "add {xp}, 64",
            "dec {k}",
            "jnz 2b",
            "3:",
            "test {ts}, {ts}",
            "jz 4f",
            "vmovaps {x0}, ymmword ptr [{xp}]",
            "vmovaps {x1}, ymmword ptr [{xp} + 32]",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vcvtph2ps {t1}, {t0:x}",
            "vfmadd231ps {a0}, {x0}, {t1}",
            "vextracti128 {t0:x}, {t0}, 1",
            "vcvtph2ps {t0}, {t0:x}",
            "vfmadd231ps {a1}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vcvtph2ps {t1}, {t0:x}",
            "vfmadd231ps {a2}, {x0}, {t1}",
            "vextracti128 {t0:x}, {t0}, 1",
            "vcvtph2ps {t0}, {t0:x}",
            "vfmadd231ps {a3}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vcvtph2ps {t1}, {t0:x}",
            "vfmadd231ps {a4}, {x0}, {t1}",
            "vextracti128 {t0:x}, {t0}, 1",
            "vcvtph2ps {t0}, {t0:x}",
            "vfmadd231ps {a5}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vcvtph2ps {t1}, {t0:x}",
            "vfmadd231ps {a6}, {x0}, {t1}",
            "vextracti128 {t0:x}, {t0}, 1",
            "vcvtph2ps {t0}, {t0:x}",
            "vfmadd231ps {a7}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vcvtph2ps {t1}, {t0:x}",
            "vfmadd231ps {a8}, {x0}, {t1}",
            "vextracti128 {t0:x}, {t0}, 1",
            "vcvtph2ps {t0}, {t0:x}",
            "vfmadd231ps {a9}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vcvtph2ps {t1}, {t0:x}",
            "vfmadd231ps {a10}, {x0}, {t1}",
            "vextracti128 {t0:x}, {t0}, 1",
            "vcvtph2ps {t0}, {t0:x}",
            "vfmadd231ps {a11}, {x1}, {t0}",
            "add {tp}, {ts}",
            "4:",
            a0 = inout(ymm_reg) *a0,
            a1 = inout(ymm_reg) *a1,
            a2 = inout(ymm_reg) *a2,
            a3 = inout(ymm_reg) *a3,
            a4 = inout(ymm_reg) *a4,
            a5 = inout(ymm_reg) *a5,
            a6 = inout(ymm_reg) *a6,
            a7 = inout(ymm_reg) *a7,
            a8 = inout(ymm_reg) *a8,
            a9 = inout(ymm_reg) *a9,
            a10 = inout(ymm_reg) *a10,
            a11 = inout(ymm_reg) *a11,
            x0 = out(ymm_reg) _,
            x1 = out(ymm_reg) _,
            t0 = out(ymm_reg) _,
            t1 = out(ymm_reg) _,
            wp = inout(reg) w.as_ptr() => _,
            xp = inout(reg) x.as_ptr() => _,
            k = inout(reg) blocks => _,
            tp = inout(reg) tp => _,
            ts = in(reg) ts,
            mp = in(reg) mp,
            options(nostack, readonly),
        );
    }
}

/// One group of `Grouping::AVX2_FLOAT` (bf16) added into `acc`: its whole blocks against `x`'s,
/// then (where `tails` is given) each row's tail against `x`'s next block ([`Tails`]).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn group_bf16(
    acc: &mut [[__m256; 2]; FLOAT_GROUP],
    w: &[[[u16; BLOCK]; FLOAT_GROUP]],
    x: &[[f32; BLOCK]],
    tails: Option<Tails<'_, u16>>,
) {
    // `x` holds the blocks and, with tails, one more: so it is made by the caller; were it
    // shorter, fewer blocks and no tails (wrong sums, never a read out of bounds).
    let blocks = w.len().min(x.len());
    let tails = tails.filter(|_| x.len() > blocks);
    let (tp, ts, mp) = match tails {
        Some(t) => (t.values.as_ptr(), t.stride_bytes(), t.mask.as_ptr()),
        None => (core::ptr::null(), 0, core::ptr::null()),
    };
    let [[a0, a1], [a2, a3], [a4, a5], [a6, a7], [a8, a9], [a10, a11]] = acc;
    #[allow(unsafe_code)]
    // SAFETY: the loop reads `blocks` blocks of `w` and of `x` (both at least that long), the
    // tails part (only with `tails`) `x`'s next block (`Tails::new` checked it exists) and 16
    // values at each of the 6 row offsets of `tails.values` with their mask (`Tails::new`
    // checked both lengths), and the 32-byte odd-value mask. `x`'s
    // blocks are 64-byte aligned ([`Input`]) for `vmovaps`. It writes only its register
    // operands and the flags. Compiled for, and only called on, AVX2 + FMA + F16C CPUs.
    unsafe {
        core::arch::asm!(
            "test {k}, {k}",
            "jz 3f",
            "2:",
            "vmovaps {x0}, ymmword ptr [{xp}]",
            "vmovaps {x1}, ymmword ptr [{xp} + 32]",
            "vmovdqu {t0}, ymmword ptr [{wp} + 0]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a0}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a1}, {x1}, {t0}",
            "vmovdqu {t0}, ymmword ptr [{wp} + 32]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a2}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a3}, {x1}, {t0}",
            "vmovdqu {t0}, ymmword ptr [{wp} + 64]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a4}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a5}, {x1}, {t0}",
            "vmovdqu {t0}, ymmword ptr [{wp} + 96]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a6}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a7}, {x1}, {t0}",
            "vmovdqu {t0}, ymmword ptr [{wp} + 128]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a8}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a9}, {x1}, {t0}",
            "vmovdqu {t0}, ymmword ptr [{wp} + 160]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a10}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a11}, {x1}, {t0}",
            "add {wp}, 192",
            "add {xp}, 64",
            "dec {k}",
            "jnz 2b",
            "3:",
            "test {ts}, {ts}",
            "jz 4f",
            "vmovaps {x0}, ymmword ptr [{xp}]",
            "vmovaps {x1}, ymmword ptr [{xp} + 32]",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a0}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a1}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a2}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a3}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a4}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a5}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a6}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a7}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a8}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a9}, {x1}, {t0}",
            "add {tp}, {ts}",
            "vmovdqu {t0}, ymmword ptr [{tp}]",
            "vpand {t0}, {t0}, ymmword ptr [{mp}]",
            "vpslld {t1}, {t0}, 16",
            "vfmadd231ps {a10}, {x0}, {t1}",
            "vpand {t0}, {t0}, ymmword ptr [{odd}]",
            "vfmadd231ps {a11}, {x1}, {t0}",
            "add {tp}, {ts}",
            "4:",
            a0 = inout(ymm_reg) *a0,
            a1 = inout(ymm_reg) *a1,
            a2 = inout(ymm_reg) *a2,
            a3 = inout(ymm_reg) *a3,
            a4 = inout(ymm_reg) *a4,
            a5 = inout(ymm_reg) *a5,
            a6 = inout(ymm_reg) *a6,
            a7 = inout(ymm_reg) *a7,
            a8 = inout(ymm_reg) *a8,
            a9 = inout(ymm_reg) *a9,
            a10 = inout(ymm_reg) *a10,
            a11 = inout(ymm_reg) *a11,
            x0 = out(ymm_reg) _,
            x1 = out(ymm_reg) _,
            t0 = out(ymm_reg) _,
            t1 = out(ymm_reg) _,
            wp = inout(reg) w.as_ptr() => _,
            xp = inout(reg) x.as_ptr() => _,
            k = inout(reg) blocks => _,
            tp = inout(reg) tp => _,
            ts = in(reg) ts,
            mp = in(reg) mp,
            odd = in(reg) ODD_MASK.0.as_ptr(),
            options(nostack, readonly),
        );
    }
}

/// The odd-value mask of [`bf16_even_odd`] in memory, for the `vpand` of the bf16 group loop
/// (a register for it would be the 17th).
#[repr(C, align(32))]
struct OddMask([u32; 8]);
static ODD_MASK: OddMask = OddMask([0xffff_0000; 8]);

/// [`dense_i8`] on the layout `Grouping::AVX2_I8`: per group of 4 rows, its blocks in storage
/// order (one sequential stream), then its rows' tails, each widened and multiply-added as
/// [`int_sums`] does ([`group_i8`]); exact, so the same bits. The rows after the last group are
/// row-major.
#[target_feature(enable = "avx2,fma,f16c")]
fn dense_i8_grouped(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    const R: usize = INT_GROUP;
    let xq = ActivationsI16::quantise(x);
    let n = xq.len();
    let (codes, _) = xq.padded_codes().as_chunks::<BLOCK>();
    let full = (n / BLOCK).min(codes.len());
    let tail = n - full * BLOCK;
    let used = &codes[..n.div_ceil(BLOCK).min(codes.len())];
    let (groups, _) = y.as_chunks_mut::<R>();
    let grouped = groups.len() * R;
    let (scales, _) = scale.as_chunks::<R>();
    let (biases, _) = b.as_chunks::<R>();
    for (g, ((ys, sc), bs)) in groups.iter_mut().zip(scales).zip(biases).enumerate() {
        let values = q.get(g * R * n..).unwrap_or(&[]);
        let (blocks, _) = values.as_chunks::<BLOCK>();
        let (blocks, _) = blocks.as_chunks::<R>();
        let blocks = &blocks[..full.min(blocks.len())];
        let tails = values.get(R * full * BLOCK..).unwrap_or(&[]);
        let fast = Tails::new(tails, tail, R);
        let mut acc = [_mm256_setzero_si256(); R];
        group_i8(&mut acc, blocks, used, fast);
        if tail > 0
            && fast.is_none()
            && let Some(cb) = codes.get(full)
        {
            let cv: __m256i = bytemuck::cast(*cb);
            for (r, acc) in acc.iter_mut().enumerate() {
                let wt = tail_block(tails.get(r * tail..).unwrap_or(&[]), tail);
                let wv = _mm256_cvtepi8_epi16(bytemuck::cast::<[i8; BLOCK], __m128i>(wt));
                *acc = _mm256_add_epi32(*acc, _mm256_madd_epi16(wv, cv));
            }
        }
        *ys = finish4(int_sum4(acc), xq.scale(), sc, bs);
    }
    let (rest, at) = (q.get(grouped * n..).unwrap_or(&[]), grouped);
    int_rows(&xq, rest, &scale[at..], &b[at..], &mut y[at..], codes);
}

/// One group of `Grouping::AVX2_I8` added into `acc`: per block the codes loaded once, then per
/// row `vpmovsxbw` of its 16 weights, `vpmaddwd` against the codes and `vpaddd`; then (with
/// `tails`) each row's tail against the codes' next block by a 16-weight load that runs into
/// the next rows' tails: the codes past the input are zero, so those weights add nothing (no
/// mask needed: integer products are exact).
#[inline]
#[target_feature(enable = "avx2,fma,f16c")]
fn group_i8(
    acc: &mut [__m256i; INT_GROUP],
    w: &[[[i8; BLOCK]; INT_GROUP]],
    codes: &[[i16; BLOCK]],
    tails: Option<Tails<'_, i8>>,
) {
    // `codes` holds the blocks and, with tails, one more; were it shorter, fewer blocks and no
    // tails (wrong sums, never a read out of bounds).
    let blocks = w.len().min(codes.len());
    let tails = tails.filter(|_| codes.len() > blocks);
    let (tp, ts) = match tails {
        Some(t) => (t.values.as_ptr(), t.stride_bytes()),
        None => (core::ptr::null(), 0),
    };
    let [a0, a1, a2, a3] = acc;
    #[allow(unsafe_code)]
    // SAFETY: the loop reads `blocks` blocks of `w` and of `codes` (both at least that long),
    // the tails part (only with `tails`) the codes' next block (checked above) and 16 bytes at
    // each of the 4 row offsets of `tails.values` (`Tails::new` checked the length). It writes
    // only its register operands and the flags. Compiled for, and only called on, AVX2 + FMA +
    // F16C CPUs.
    unsafe {
        core::arch::asm!(
            "test {k}, {k}",
            "jz 3f",
            "2:",
            "vmovdqu {c}, ymmword ptr [{cp}]",
            "vpmovsxbw {t}, xmmword ptr [{wp}]",
            "vpmaddwd {t}, {t}, {c}",
            "vpaddd {a0}, {a0}, {t}",
            "vpmovsxbw {t}, xmmword ptr [{wp} + 16]",
            "vpmaddwd {t}, {t}, {c}",
            "vpaddd {a1}, {a1}, {t}",
            "vpmovsxbw {t}, xmmword ptr [{wp} + 32]",
            "vpmaddwd {t}, {t}, {c}",
            "vpaddd {a2}, {a2}, {t}",
            "vpmovsxbw {t}, xmmword ptr [{wp} + 48]",
            "vpmaddwd {t}, {t}, {c}",
            "vpaddd {a3}, {a3}, {t}",
            "add {wp}, 64",
            "add {cp}, 32",
            "dec {k}",
            "jnz 2b",
            "3:",
            "test {ts}, {ts}",
            "jz 4f",
            "vmovdqu {c}, ymmword ptr [{cp}]",
            "vpmovsxbw {t}, xmmword ptr [{tp}]",
            "vpmaddwd {t}, {t}, {c}",
            "vpaddd {a0}, {a0}, {t}",
            "add {tp}, {ts}",
            "vpmovsxbw {t}, xmmword ptr [{tp}]",
            "vpmaddwd {t}, {t}, {c}",
            "vpaddd {a1}, {a1}, {t}",
            "add {tp}, {ts}",
            "vpmovsxbw {t}, xmmword ptr [{tp}]",
            "vpmaddwd {t}, {t}, {c}",
            "vpaddd {a2}, {a2}, {t}",
            "add {tp}, {ts}",
            "vpmovsxbw {t}, xmmword ptr [{tp}]",
            "vpmaddwd {t}, {t}, {c}",
            "vpaddd {a3}, {a3}, {t}",
            "4:",
            a0 = inout(ymm_reg) *a0,
            a1 = inout(ymm_reg) *a1,
            a2 = inout(ymm_reg) *a2,
            a3 = inout(ymm_reg) *a3,
            c = out(ymm_reg) _,
            t = out(ymm_reg) _,
            wp = inout(reg) w.as_ptr() => _,
            cp = inout(reg) codes.as_ptr() => _,
            k = inout(reg) blocks => _,
            tp = inout(reg) tp => _,
            ts = in(reg) ts,
            options(nostack, readonly),
        );
    }
}
