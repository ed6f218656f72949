//! AVX-512 dense kernels, chosen at run time (cpuid) on x86_64 CPUs that have them.
//!
//! A build for generic x86_64 (the workspace targets x86-64-v3) cannot assume AVX-512, so these
//! functions are compiled with `#[target_feature]` and reached only through an [`Avx512`] token,
//! which [`Avx512::detect`] hands out after checking the CPU and the OS (cpuid and XCR0, in
//! `core`: `super::cpu`). One `zmm` register holds a 16-lane block, so each row's sum is one
//! register, reduced in the same order whichever group the row is in: rows are independent of
//! how they are grouped (the two-core step relies on this), and a row's tail is a zero-padded
//! block.
//!
//! Weights (64-byte aligned in the blob, and by [`crate::Model::load_into`] in its storage) and
//! activations (cache-line aligned buffers) are read in whole cache lines: a 64-byte load that
//! straddles two lines costs two, and storage at `malloc`'s 16-byte alignment made every load
//! of the antmaze step straddle (benches/README.md, "Kernel design measurements").

use core::arch::x86_64::{
    __cpuid_count, __m256i, __m512, __m512i, _mm_add_ps, _mm_cvtepi32_ps, _mm_mul_ps,
    _mm_set1_epi32, _mm_set1_ps, _mm_sub_epi32, _mm512_add_epi32, _mm512_add_ps, _mm512_and_si512,
    _mm512_castsi512_ps, _mm512_castsi512_si128, _mm512_cvtph_ps, _mm512_fmadd_ps,
    _mm512_maskz_loadu_epi8, _mm512_permutex2var_ps, _mm512_permutexvar_epi32,
    _mm512_permutexvar_ps, _mm512_reduce_add_epi32, _mm512_reduce_add_ps, _mm512_set1_epi8,
    _mm512_set1_epi32, _mm512_setr_epi32, _mm512_setzero_ps, _mm512_setzero_si512,
    _mm512_shuffle_epi32, _mm512_shuffle_f32x4, _mm512_shuffle_i32x4, _mm512_shuffle_ps,
    _mm512_slli_epi32, _mm512_xor_si512,
};

use core::mem::MaybeUninit;

use super::bytes::{ActivationBytes, BYTE_BLOCK};
use super::cpu::os_saves;
use super::{BLOCK, int8_output};
use crate::blob::MAX_WIDTH;

/// Proof that this CPU runs AVX-512 F and BW code (and whether it has VNNI); only
/// [`Avx512::detect`] makes one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx512 {
    vnni: bool,
}

/// Rows per group: each 16-lane block of `x` is loaded once for 8 rows (8 of the 32 `zmm`
/// registers as sums), faster than 4 rows for f16 and bf16.
const ROWS: usize = 8;

impl Avx512 {
    /// The token when the CPU has AVX-512 F and BW and the OS saves their registers.
    pub(crate) fn detect() -> Option<Avx512> {
        // SSE, AVX, opmask, ZMM0-15 upper halves, ZMM16-31: all saved by the OS.
        if !os_saves(0b1110_0110, 0) {
            return None;
        }
        let leaf7 = __cpuid_count(7, 0);
        let f = leaf7.ebx & (1 << 16) != 0;
        let bw = leaf7.ebx & (1 << 30) != 0;
        let vnni = leaf7.ecx & (1 << 11) != 0;
        (f && bw).then_some(Avx512 { vnni })
    }

    /// [`super::dense_i8`] with AVX-512 VNNI's `vpdpbusd` (the generic kernel on CPUs without
    /// VNNI, Skylake-SP): the same codes and integer sums, so bit-identical results.
    pub(crate) fn dense_i8(self, q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
        if !self.vnni {
            return super::dense_i8(q, scale, b, x, y);
        }
        #[allow(unsafe_code)]
        // SAFETY: `detect` found AVX-512 F and BW and read VNNI from cpuid.
        unsafe {
            dense_i8_vnni(q, scale, b, x, y)
        }
    }
}

// SAFETY: the token exists only where `detect` found AVX-512 F and BW.
token_kernels!(Avx512 {
    /// [`super::dense`] on AVX-512.
    fn dense(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f32;
    /// [`super::dense_f16`] on AVX-512.
    fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f16;
    /// [`super::dense_bf16`] on AVX-512.
    fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_bf16;
    /// [`Avx512::dense_f16`] on the layout `Grouping::AVX512_F16`: the same sums as on the
    /// row-major matrix, read as one sequential stream.
    fn dense_f16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f16_grouped;
    /// [`Avx512::dense_bf16`] on the layout `Grouping::AVX512_BF16`: the same sums as on
    /// the row-major matrix, read as one sequential stream.
    fn dense_bf16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_bf16_grouped;
    /// [`super::gelu_in_place`] in 16-lane registers: the same operations per element (no
    /// fused multiply-add), so the same bits as the portable loop, which the x86-64-v3 build
    /// vectorises only 8 lanes wide.
    fn gelu_in_place(x: &mut [f32]) => gelu_zmm;
});

#[target_feature(enable = "avx512f,avx512bw")]
fn gelu_zmm(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = super::gelu(*v);
    }
}

/// Loads a block as a vector (a plain move: LLVM folds it into the arithmetic's memory operand).
#[inline(always)]
fn f32x16(a: &[f32; BLOCK]) -> __m512 {
    bytemuck::cast(*a)
}

/// A row's last `n % 16` elements, zero-padded to a block.
#[inline(always)]
fn tail_block<T: Copy + Default, const N: usize>(rest: &[T]) -> [T; N] {
    let mut out = [T::default(); N];
    for (o, v) in out.iter_mut().zip(rest) {
        *o = *v;
    }
    out
}

/// The sums of `R` rows (`rows[r]` holds `x.len()` elements), one `zmm` per row: its blocks in
/// order, then its zero-padded tail block.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn float_sums<const R: usize, T: Copy + Default>(
    rows: [&[T]; R],
    x: &[f32],
    widen: impl Fn(&[T; BLOCK]) -> __m512,
) -> [f32; R] {
    let (xc, xr) = x.as_chunks::<BLOCK>();
    // Loops rather than `array::from_fn` closures: a closure is compiled without this
    // function's target features and then not inlined.
    let mut blocks: [&[[T; BLOCK]]; R] = [&[]; R];
    for r in 0..R {
        blocks[r] = &rows[r].as_chunks::<BLOCK>().0[..xc.len()];
    }
    let mut acc = [_mm512_setzero_ps(); R];
    for (k, xb) in xc.iter().enumerate() {
        let xv = f32x16(xb);
        for r in 0..R {
            acc[r] = _mm512_fmadd_ps(widen(&blocks[r][k]), xv, acc[r]);
        }
    }
    if !xr.is_empty() {
        let n = x.len();
        if n >= BLOCK {
            // The row's last full-width block, overlapping the one before; the overlap is
            // zeroed in `x` so it counts once. A plain load, where a zero-padded copy of the
            // tail stalled on store forwarding.
            let mut xt = [0.0f32; BLOCK];
            xt[BLOCK - xr.len()..].copy_from_slice(xr);
            let xv = f32x16(&xt);
            for r in 0..R {
                if let Some(wt) = rows[r].last_chunk::<BLOCK>() {
                    acc[r] = _mm512_fmadd_ps(widen(wt), xv, acc[r]);
                }
            }
        } else {
            let xv = f32x16(&tail_block(xr));
            for r in 0..R {
                let wt: [T; BLOCK] = tail_block(rows[r]);
                acc[r] = _mm512_fmadd_ps(widen(&wt), xv, acc[r]);
            }
        }
    }
    sums(acc)
}

/// Two registers' halves added: lanes `i + (i + 8)`, `x`'s in the low half.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn half(x: __m512, y: __m512) -> __m512 {
    _mm512_add_ps(
        _mm512_shuffle_f32x4::<0b01_00_01_00>(x, y),
        _mm512_shuffle_f32x4::<0b11_10_11_10>(x, y),
    )
}

/// Two outputs of [`half`] folded again: lanes `i + (i + 4)` of each row, one 4-lane part
/// per row.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn quarter(x: __m512, y: __m512) -> __m512 {
    _mm512_add_ps(
        _mm512_shuffle_f32x4::<0b10_00_10_00>(x, y),
        _mm512_shuffle_f32x4::<0b11_01_11_01>(x, y),
    )
}

/// Each of 8 registers summed, the sums in order: the additions of `_mm512_reduce_add_ps` in
/// the same order for every row (so a row's bits do not depend on its group), with the
/// shuffles shared by 8 rows (17 for 8 sums, against 4 per sum alone).
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn sums8(a: [__m512; 8]) -> [f32; 8] {
    // Rows 0-3 and 4-7, one 4-lane part per row.
    let lo = quarter(half(a[0], a[1]), half(a[2], a[3]));
    let hi = quarter(half(a[4], a[5]), half(a[6], a[7]));
    // (t0 + t2, t1 + t3) per part, then their sum.
    let w = _mm512_add_ps(
        _mm512_shuffle_ps::<0b01_00_01_00>(lo, hi),
        _mm512_shuffle_ps::<0b11_10_11_10>(lo, hi),
    );
    let z = _mm512_add_ps(
        _mm512_shuffle_ps::<0b10_00_10_00>(w, w),
        _mm512_shuffle_ps::<0b11_01_11_01>(w, w),
    );
    // Part j holds row j at element 0 and row j + 4 at element 1.
    let order = _mm512_setr_epi32(0, 4, 8, 12, 1, 5, 9, 13, 0, 0, 0, 0, 0, 0, 0, 0);
    let v: [f32; 16] = bytemuck::cast(_mm512_permutexvar_ps(order, z));
    let mut out = [0.0f32; 8];
    out.copy_from_slice(&v[..8]);
    out
}

/// `R` registers summed: [`sums8`] for a group of 8, one by one otherwise.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn sums<const R: usize>(acc: [__m512; R]) -> [f32; R] {
    let mut out = [0.0f32; R];
    if let (Ok(a), Ok(o)) = (
        <[__m512; 8]>::try_from(&acc[..]),
        <&mut [f32; 8]>::try_from(&mut out[..]),
    ) {
        *o = sums8(a);
    } else {
        for r in 0..R {
            out[r] = _mm512_reduce_add_ps(acc[r]);
        }
    }
    out
}

/// `y[o] = sum_i widen(w[o][i]) * x[i] + b[o]`, `ROWS` rows at a time.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn dense_float<T: Copy + Default>(
    w: &[T],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    widen: impl Fn(&[T; BLOCK]) -> __m512 + Copy,
) {
    let n = x.len();
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[T]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = &w[(o + r) * n..(o + r + 1) * n];
        }
        let sums = float_sums::<ROWS, T>(rows, x, widen);
        for r in 0..ROWS {
            ys[r] = sums[r] + b[o + r];
        }
        o += ROWS;
    }
    for yo in rest {
        *yo = float_sums::<1, T>([&w[o * n..(o + 1) * n]], x, widen)[0] + b[o];
        o += 1;
    }
}

#[target_feature(enable = "avx512f,avx512bw")]
fn dense_f32(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    dense_float(w, b, x, y, f32x16);
}

/// A 16-value f16 block widened by one `vcvtph2ps` (exact, like `super::f16_to_f32`).
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn f16x16(h: &[u16; BLOCK]) -> __m512 {
    _mm512_cvtph_ps(bytemuck::cast::<[u16; BLOCK], __m256i>(*h))
}

#[target_feature(enable = "avx512f,avx512bw")]
fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    dense_float(w, b, x, y, |h| f16x16(h));
}

/// The grouped f16 kernel: per group of 8 rows, its 16-value blocks in storage order (block `k`
/// of rows 0..8, then block `k + 1`), each row's sum built block by block with the operations of
/// [`float_sums`] on the row-major matrix (whole blocks and groups only: `Grouping::fits`), so
/// the same bits. A group's weights are one sequential stream, where the row-major kernel reads
/// 8 streams that each end after a row.
#[target_feature(enable = "avx512f,avx512bw")]
fn dense_f16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    const G: super::Grouping = super::Grouping::AVX512_F16;
    const _: () = assert!(BLOCK == G.block && ROWS == G.rows && G.whole);
    debug_assert!(w.len() == x.len() * y.len() && G.fits(y.len(), x.len()));
    let (x_blocks, _) = x.as_chunks::<BLOCK>();
    let (blocks, _) = w.as_chunks::<BLOCK>();
    grouped_sums(
        blocks.as_chunks::<ROWS>().0,
        x_blocks,
        b,
        y,
        f32x16,
        |acc, blk, xv| _mm512_fmadd_ps(f16x16(blk), *xv, acc),
    );
}

/// The group loop of the grouped kernels: per group of 8 rows (`blocks[k]` holds block `k` of
/// each, `x_blocks.len()` per group), each row's sum `acc = fma(acc, block, load(x block))`
/// block by block, the input block loaded once for the 8 rows, then [`sums8`] and the bias.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn grouped_sums<W, X, V>(
    blocks: &[[W; ROWS]],
    x_blocks: &[X],
    b: &[f32],
    y: &mut [f32],
    load: impl Fn(&X) -> V,
    fma: impl Fn(__m512, &W, &V) -> __m512,
) {
    let n_full = x_blocks.len();
    let (groups, _) = y.as_chunks_mut::<ROWS>();
    let (biases, _) = b.as_chunks::<ROWS>();
    for (g, (ys, bs)) in groups.iter_mut().zip(biases).enumerate() {
        let Some(group) = blocks.get(g * n_full..(g + 1) * n_full) else {
            return;
        };
        let mut acc = [_mm512_setzero_ps(); ROWS];
        for (blk, xb) in group.iter().zip(x_blocks) {
            let xv = load(xb);
            for r in 0..ROWS {
                acc[r] = fma(acc[r], &blk[r], &xv);
            }
        }
        let sums = sums8(acc);
        for r in 0..ROWS {
            ys[r] = sums[r] + bs[r];
        }
    }
}

/// `x` split for the bf16 kernel: per 32-element block, the even and the odd elements. Only the
/// blocks in use are written, each by two `vpermt2ps`, in place, rather than all 16 (4 KiB)
/// zeroed and then split element by element, as the AVX2 input is (no measurable change on
/// Zen 4: the runtime README, "On an AVX-512 CPU (Zen 4)").
#[repr(C, align(64))]
struct EvenOdd {
    blocks: [MaybeUninit<[[f32; BLOCK]; 2]>; MAX_WIDTH / (2 * BLOCK)],
    /// The last partial block moved to the end of a block (zeros before it), split likewise.
    tail: [[f32; BLOCK]; 2],
    len: usize,
}

impl EvenOdd {
    /// A split with no blocks in use, to [`EvenOdd::fill`] in place. The `const` block keeps
    /// rustc from zeroing the uninitialised array (a `memset`, as `avx2::Input` found).
    #[inline(always)]
    fn empty() -> EvenOdd {
        EvenOdd {
            blocks: [const { MaybeUninit::uninit() }; MAX_WIDTH / (2 * BLOCK)],
            tail: [[0.0; BLOCK]; 2],
            len: 0,
        }
    }

    /// Splits `x` (at most `MAX_WIDTH` values are read; the loader bounds every width).
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw")]
    fn fill(&mut self, x: &[f32]) {
        let len = x.len().min(MAX_WIDTH);
        let (full, rest) = x[..len].as_chunks::<{ 2 * BLOCK }>();
        for (blk, xb) in self.blocks.iter_mut().zip(full) {
            blk.write(even_and_odd(xb));
        }
        let mut end = [0.0f32; 2 * BLOCK];
        if len < 2 * BLOCK {
            end[..rest.len()].copy_from_slice(rest);
        } else {
            end[2 * BLOCK - rest.len()..].copy_from_slice(rest);
        }
        self.tail = even_and_odd(&end);
        self.len = len;
    }

    /// The whole blocks: `len / 32` of them, all written by `fill`.
    #[inline(always)]
    fn blocks(&self) -> &[[[f32; BLOCK]; 2]] {
        let used = &self.blocks[..(self.len / (2 * BLOCK)).min(self.blocks.len())];
        #[allow(unsafe_code)]
        // SAFETY: `fill` wrote blocks `0..len / 32` (and `empty` none, with `len` 0).
        unsafe {
            used.assume_init_ref()
        }
    }
}

/// A 32-value block's even values and its odd ones, each gathered from both halves by one
/// `vpermt2ps`.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn even_and_odd(xb: &[f32; 2 * BLOCK]) -> [[f32; BLOCK]; 2] {
    let [lo, hi]: [__m512; 2] = bytemuck::cast(*xb);
    let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    bytemuck::cast([
        _mm512_permutex2var_ps(lo, even, hi),
        _mm512_permutex2var_ps(lo, odd, hi),
    ])
}

/// The sums of `R` bf16 rows of `xs.len` values, a 32-value block at a time
/// ([`bf16_block_fma`]: a shift, an AND and two FMAs, where a widening move and a shift per 16
/// values cost a third more instructions and measured slower).
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn bf16_sums<const R: usize>(rows: [&[u16]; R], xs: &EvenOdd) -> [f32; R] {
    const PAIR: usize = 2 * BLOCK;
    let blocks = xs.blocks();
    let n_full = blocks.len();
    // Each row's whole blocks, exactly `n_full` of them (rows hold `xs.len` values), so the
    // loop indexes them without a check or a fallback per block.
    let mut full: [&[[u16; PAIR]]; R] = [&[]; R];
    for r in 0..R {
        full[r] = &rows[r].as_chunks::<PAIR>().0[..n_full];
    }
    let mut acc = [_mm512_setzero_ps(); R];
    for (k, [xe, xo]) in blocks.iter().enumerate() {
        let (xe, xo) = (f32x16(xe), f32x16(xo));
        for r in 0..R {
            acc[r] = bf16_block_fma(acc[r], full[r][k], xe, xo);
        }
    }
    if !xs.len.is_multiple_of(PAIR) {
        let xe = f32x16(&xs.tail[0]);
        let xo = f32x16(&xs.tail[1]);
        for r in 0..R {
            let wb: [u16; PAIR] = match rows[r].last_chunk::<PAIR>() {
                Some(c) if xs.len >= PAIR => *c,
                _ => tail_block(rows[r]),
            };
            acc[r] = bf16_block_fma(acc[r], wb, xe, xo);
        }
    }
    sums(acc)
}

/// `acc` plus one 32-value bf16 block times `x`'s even and odd elements: read as 16 u32 lanes,
/// shifted left 16 bits the even value of each lane is an f32, masked to the top half the odd
/// one. The one step both bf16 kernels (row-major and grouped) take per block, so their sums
/// are the same operations.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn bf16_block_fma(acc: __m512, wb: [u16; 2 * BLOCK], xe: __m512, xo: __m512) -> __m512 {
    let v: __m512i = bytemuck::cast(wb);
    let even = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(v));
    let odd = _mm512_castsi512_ps(_mm512_and_si512(
        v,
        _mm512_set1_epi32(0xffff_0000u32 as i32),
    ));
    _mm512_fmadd_ps(odd, xo, _mm512_fmadd_ps(even, xe, acc))
}

#[target_feature(enable = "avx512f,avx512bw")]
fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let mut xs = EvenOdd::empty();
    xs.fill(x);
    let xs = &xs;
    let n = xs.len;
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[u16]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = &w[(o + r) * n..(o + r + 1) * n];
        }
        let sums = bf16_sums::<ROWS>(rows, xs);
        for r in 0..ROWS {
            ys[r] = sums[r] + b[o + r];
        }
        o += ROWS;
    }
    for yo in rest {
        *yo = bf16_sums::<1>([&w[o * n..(o + 1) * n]], xs)[0] + b[o];
        o += 1;
    }
}

/// The grouped bf16 kernel: per group of 8 rows, its blocks in storage order (block `k` of
/// rows 0..8, then block `k + 1`), each row's sum built block by block in the same order as
/// [`bf16_sums`] on the row-major matrix (whole blocks and groups only: `Grouping::fits`), so the
/// same bits. A group's weights are one sequential run of memory.
#[target_feature(enable = "avx512f,avx512bw")]
fn dense_bf16_grouped(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    const PAIR: usize = 2 * BLOCK;
    const G: super::Grouping = super::Grouping::AVX512_BF16;
    const _: () = assert!(PAIR == G.block && ROWS == G.rows && G.whole);
    debug_assert!(w.len() == x.len() * y.len() && G.fits(y.len(), x.len()));
    let mut xs = EvenOdd::empty();
    xs.fill(x);
    let (blocks, _) = w.as_chunks::<PAIR>();
    grouped_sums(
        blocks.as_chunks::<ROWS>().0,
        xs.blocks(),
        b,
        y,
        |[xe, xo]| (f32x16(xe), f32x16(xo)),
        |acc, blk, &(xe, xo)| bf16_block_fma(acc, *blk, xe, xo),
    );
}

/// The first `bytes.len()` (< 64) bytes of a block, zeros after them, in one masked load.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn partial_block(bytes: &[i8]) -> __m512i {
    let len = bytes.len().min(BYTE_BLOCK - 1);
    let mask = (1u64 << len) - 1;
    #[allow(unsafe_code)]
    // SAFETY: the mask selects `bytes[..len]`, all in bounds; masked-off bytes are not read
    // and cannot fault.
    unsafe {
        _mm512_maskz_loadu_epi8(mask, bytes.as_ptr())
    }
}

/// The per-lane sums of `R` int8 rows (`xb.len` weights each) against the codes, `w . code + 32768 sum(hi)` once a
/// row's 16 lanes are added. Per 64-weight block, two `vpdpbusd` (64 byte products summed in
/// fours into 16 i32 lanes, unsigned x signed): the low bytes against the weights, and the
/// weights offset to unsigned (`w + 128`, an XOR of the sign bit) against the signed high
/// bytes, so that `w . code = 256 ((w + 128) . hi - 128 sum(hi)) + w . lo`, where the offset's
/// term depends on the input only. The weights are used as stored, where `vpmovsxbw` +
/// `vpdpwssd` took two instructions per 32 weights and the widening ran on one port. The lanes
/// wrap, but the true sum fits in an i32 (`activation_code_max`), so wrapping arithmetic gives
/// it exactly: the same bits as the portable kernel.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn int_sums<const R: usize>(rows: [&[i8]; R], xb: &ActivationBytes) -> [__m512i; R] {
    let n_full = (xb.len / BYTE_BLOCK).min(xb.hi.len());
    // Exactly `n_full` whole blocks per row (rows hold `xb.len` weights): no check or zero
    // fallback per block in the loop.
    let mut full: [&[[i8; BYTE_BLOCK]]; R] = [&[]; R];
    for r in 0..R {
        full[r] = &rows[r].as_chunks::<BYTE_BLOCK>().0[..n_full];
    }
    let sign = _mm512_set1_epi8(i8::MIN);
    let mut hi = [_mm512_setzero_si512(); R];
    let mut lo = [_mm512_setzero_si512(); R];
    for (k, (xh, xl)) in xb.hi[..n_full].iter().zip(&xb.lo[..n_full]).enumerate() {
        let xh: __m512i = bytemuck::cast(*xh);
        let xl: __m512i = bytemuck::cast(*xl);
        for r in 0..R {
            let wv: __m512i = bytemuck::cast(full[r][k]);
            hi[r] = dpbusd(hi[r], _mm512_xor_si512(wv, sign), xh);
            lo[r] = dpbusd(lo[r], xl, wv);
        }
    }
    if !xb.len.is_multiple_of(BYTE_BLOCK) && n_full < xb.hi.len() {
        // Padded codes are zero: whatever the (masked-off, offset) weights, the tail adds
        // nothing else.
        let xh: __m512i = bytemuck::cast(xb.hi[n_full]);
        let xl: __m512i = bytemuck::cast(xb.lo[n_full]);
        for r in 0..R {
            let wv = partial_block(rows[r].get(n_full * BYTE_BLOCK..).unwrap_or(&[]));
            hi[r] = dpbusd(hi[r], _mm512_xor_si512(wv, sign), xh);
            lo[r] = dpbusd(lo[r], xl, wv);
        }
    }
    let mut t = [_mm512_setzero_si512(); R];
    for r in 0..R {
        t[r] = _mm512_add_epi32(_mm512_slli_epi32::<8>(hi[r]), lo[r]);
    }
    t
}

/// Four rows' outputs from their sum registers, less `offset` (wrapping i32, so the order is
/// free): the shuffles shared by the 4 sums (14 instructions for all 4, where one sum alone
/// takes 9), and `sum * (s_x * row_scale) + bias` in one vector, the same operations as
/// [`int8_output`], so the same bits.
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn finish4(
    a: [__m512i; 4],
    offset: i32,
    x_scale: f32,
    scale: [f32; 4],
    bias: [f32; 4],
) -> [f32; 4] {
    let h01 = _mm512_add_epi32(
        _mm512_shuffle_i32x4::<0b01_00_01_00>(a[0], a[1]),
        _mm512_shuffle_i32x4::<0b11_10_11_10>(a[0], a[1]),
    );
    let h23 = _mm512_add_epi32(
        _mm512_shuffle_i32x4::<0b01_00_01_00>(a[2], a[3]),
        _mm512_shuffle_i32x4::<0b11_10_11_10>(a[2], a[3]),
    );
    // One 4-lane part per row, then each part summed within itself.
    let t = _mm512_add_epi32(
        _mm512_shuffle_i32x4::<0b10_00_10_00>(h01, h23),
        _mm512_shuffle_i32x4::<0b11_01_11_01>(h01, h23),
    );
    let t = _mm512_add_epi32(t, _mm512_shuffle_epi32::<0b01_00_11_10>(t));
    let t = _mm512_add_epi32(t, _mm512_shuffle_epi32::<0b10_11_00_01>(t));
    let order = _mm512_setr_epi32(0, 4, 8, 12, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0);
    let sums = _mm_sub_epi32(
        _mm512_castsi512_si128(_mm512_permutexvar_epi32(order, t)),
        _mm_set1_epi32(offset),
    );
    let row = _mm_mul_ps(_mm_set1_ps(x_scale), bytemuck::cast(scale));
    let y = _mm_add_ps(_mm_mul_ps(_mm_cvtepi32_ps(sums), row), bytemuck::cast(bias));
    bytemuck::cast(y)
}

/// `acc + sums of four u8 x i8 products` (`x` unsigned, `w` signed, into i32 lanes, wrapping)
/// in one `vpdpbusd`. Written as `asm!` because LLVM, tuning for generic x86-64, splits VNNI
/// intrinsics into two instructions.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn dpbusd(acc: __m512i, x: __m512i, w: __m512i) -> __m512i {
    let mut acc = acc;
    #[allow(unsafe_code)]
    // SAFETY: the instruction reads and writes only these three registers (no memory, no
    // flags), and this function is compiled for, and only called on, AVX-512 VNNI CPUs.
    unsafe {
        core::arch::asm!(
            "vpdpbusd {acc}, {x}, {w}",
            acc = inout(zmm_reg) acc,
            x = in(zmm_reg) x,
            w = in(zmm_reg) w,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    acc
}

/// Rows per group of the int8 kernel: 4 rows keep 8 independent `vpdpbusd` sums in flight
/// (latency 5 cycles, two per cycle) between their XORs; 8 rows measured no faster.
const I8_ROWS: usize = 4;

/// The int8 kernel, `I8_ROWS` rows at a time.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn dense_i8_vnni(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    // Quantised here, in 16-lane registers (the caller is compiled for the baseline target).
    let xb = &ActivationBytes::quantise(x);
    let n = xb.len;
    let (groups, rest) = y.as_chunks_mut::<I8_ROWS>();
    let (scales, _) = scale.as_chunks::<I8_ROWS>();
    let (biases, _) = b.as_chunks::<I8_ROWS>();
    let mut o = 0;
    for ((ys, sc), bs) in groups.iter_mut().zip(scales).zip(biases) {
        let mut rows: [&[i8]; I8_ROWS] = [&[]; I8_ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = &q[(o + r) * n..(o + r + 1) * n];
        }
        *ys = finish4(int_sums::<I8_ROWS>(rows, xb), xb.offset, xb.scale, *sc, *bs);
        o += I8_ROWS;
    }
    for yo in rest {
        let t = int_sums::<1>([&q[o * n..(o + 1) * n]], xb)[0];
        let sum = _mm512_reduce_add_epi32(t).wrapping_sub(xb.offset);
        *yo = int8_output(sum, xb.scale, scale[o], b[o]);
        o += 1;
    }
}
