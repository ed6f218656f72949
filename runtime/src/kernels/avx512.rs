//! AVX-512 dense kernels, chosen at run time (cpuid) on x86_64 CPUs that have them.
//!
//! A build for generic x86_64 (the workspace targets x86-64-v3) cannot assume AVX-512, so these
//! functions are compiled with `#[target_feature]` and reached only through an [`Avx512`] token,
//! which [`Avx512::detect`] hands out after checking the CPU and the OS (cpuid and XCR0, as
//! `std::is_x86_feature_detected!` does, but in `core`). One `zmm` register holds a 16-lane
//! block, so each row's sum is one register: rows are independent of how they are grouped
//! (the two-core step relies on this), and a row's tail is a zero-padded block.

use core::arch::x86_64::{
    __cpuid, __cpuid_count, __m256i, __m512, __m512i, _mm512_and_si512, _mm512_castsi512_ps,
    _mm512_cvtepi8_epi16, _mm512_cvtph_ps, _mm512_fmadd_ps, _mm512_reduce_add_epi32,
    _mm512_reduce_add_ps, _mm512_set1_epi32, _mm512_setzero_ps, _mm512_setzero_si512,
    _mm512_slli_epi32, _xgetbv,
};

use super::{ActivationsI16, BLOCK, I8_BLOCK};
use crate::blob::MAX_WIDTH;

/// Proof that this CPU runs AVX-512 F and BW code (and whether it has VNNI); only
/// [`Avx512::detect`] makes one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx512 {
    vnni: bool,
}

/// Rows per group: each 16-lane block of `x` is loaded once for 8 rows (8 of the 32 `zmm`
/// registers as sums). Against 4 rows: f16 63 -> 60 us, bf16 71 -> 68 on the antmaze step.
const ROWS: usize = 8;

impl Avx512 {
    /// The token when the CPU has AVX-512 F and BW and the OS saves their registers.
    pub(crate) fn detect() -> Option<Avx512> {
        if __cpuid(0).eax < 7 {
            return None;
        }
        let leaf1 = __cpuid(1);
        let osxsave = leaf1.ecx & (1 << 27) != 0;
        if !osxsave {
            return None;
        }
        #[allow(unsafe_code)]
        // SAFETY: OSXSAVE (cpuid 1, ecx bit 27) says the CPU has XSAVE/XGETBV and the OS has
        // enabled it.
        let xcr0 = unsafe { _xgetbv(0) };
        // SSE, AVX, opmask, ZMM0-15 upper halves, ZMM16-31: all saved by the OS.
        const ZMM_STATE: u64 = 0b1110_0110;
        if xcr0 & ZMM_STATE != ZMM_STATE {
            return None;
        }
        let leaf7 = __cpuid_count(7, 0);
        let f = leaf7.ebx & (1 << 16) != 0;
        let bw = leaf7.ebx & (1 << 30) != 0;
        let vnni = leaf7.ecx & (1 << 11) != 0;
        (f && bw).then_some(Avx512 { vnni })
    }

    /// [`super::dense`] on AVX-512.
    pub(crate) fn dense(self, w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
        #[allow(unsafe_code)]
        // SAFETY: `self` exists only where `detect` found AVX-512 F and BW.
        unsafe {
            dense_f32(w, b, x, y)
        }
    }

    /// [`super::dense_f16`] on AVX-512.
    pub(crate) fn dense_f16(self, w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
        #[allow(unsafe_code)]
        // SAFETY: as in `dense`.
        unsafe {
            dense_f16(w, b, x, y)
        }
    }

    /// [`super::dense_bf16`] on AVX-512.
    pub(crate) fn dense_bf16(self, w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
        #[allow(unsafe_code)]
        // SAFETY: as in `dense`.
        unsafe {
            dense_bf16(w, b, x, y)
        }
    }

    /// [`super::dense_i8`] with AVX-512 VNNI's `vpdpwssd` (the generic kernel on CPUs without
    /// VNNI, Skylake-SP): the same integer sums, so bit-identical results.
    pub(crate) fn dense_i8(self, q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
        if !self.vnni {
            return super::dense_i8(q, scale, b, x, y);
        }
        let xq = ActivationsI16::quantise(x);
        #[allow(unsafe_code)]
        // SAFETY: as in `dense`, and `detect` read VNNI from cpuid.
        unsafe {
            dense_i8_vnni(q, scale, b, &xq, y)
        }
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
        let c = rows[r].as_chunks::<BLOCK>().0;
        blocks[r] = &c[..xc.len().min(c.len())];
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
    let mut sums = [0.0f32; R];
    for r in 0..R {
        sums[r] = _mm512_reduce_add_ps(acc[r]);
    }
    sums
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

#[target_feature(enable = "avx512f,avx512bw")]
fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    dense_float(w, b, x, y, |h| {
        _mm512_cvtph_ps(bytemuck::cast::<[u16; BLOCK], __m256i>(*h))
    });
}

/// `x` split for the bf16 kernel: per 32-element block, the even and the odd elements.
struct EvenOdd {
    blocks: [[[f32; BLOCK]; 2]; MAX_WIDTH / (2 * BLOCK)],
    /// The last partial block moved to the end of a block (zeros before it), split likewise.
    tail: [[f32; BLOCK]; 2],
    len: usize,
}

impl EvenOdd {
    #[inline(always)]
    fn split(x: &[f32]) -> EvenOdd {
        let len = x.len().min(MAX_WIDTH);
        let mut e = EvenOdd {
            blocks: [[[0.0; BLOCK]; 2]; MAX_WIDTH / (2 * BLOCK)],
            tail: [[0.0; BLOCK]; 2],
            len,
        };
        let (full, rest) = x[..len].as_chunks::<{ 2 * BLOCK }>();
        for (blk, xb) in e.blocks.iter_mut().zip(full) {
            for j in 0..BLOCK {
                blk[0][j] = xb[2 * j];
                blk[1][j] = xb[2 * j + 1];
            }
        }
        let mut end = [0.0f32; 2 * BLOCK];
        end[2 * BLOCK - rest.len()..].copy_from_slice(rest);
        if len < 2 * BLOCK {
            end = [0.0; 2 * BLOCK];
            end[..rest.len()].copy_from_slice(rest);
        }
        for j in 0..BLOCK {
            e.tail[0][j] = end[2 * j];
            e.tail[1][j] = end[2 * j + 1];
        }
        e
    }
}

/// The sums of `R` bf16 rows. A 32-value block read as 16 u32 lanes holds two bf16 per lane:
/// shifted left 16 bits the even one is an f32, masked to the top half the odd one, so a
/// block costs a shift, an AND and two FMAs against `x`'s even and odd elements, where a
/// widening move and a shift per 16 values cost a third more (antmaze bf16 step 68 -> 62.5 us).
#[inline]
#[target_feature(enable = "avx512f,avx512bw")]
fn bf16_sums<const R: usize>(rows: [&[u16]; R], xs: &EvenOdd) -> [f32; R] {
    const PAIR: usize = 2 * BLOCK;
    let n_full = xs.len / PAIR;
    let mut full: [&[[u16; PAIR]]; R] = [&[]; R];
    for r in 0..R {
        let c = rows[r].as_chunks::<PAIR>().0;
        full[r] = &c[..n_full.min(c.len())];
    }
    let high = _mm512_set1_epi32(0xffff_0000u32 as i32);
    let mut acc = [_mm512_setzero_ps(); R];
    let fma2 = |acc: &mut __m512, wb: [u16; PAIR], xe: __m512, xo: __m512| {
        let v: __m512i = bytemuck::cast(wb);
        let even = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(v));
        let odd = _mm512_castsi512_ps(_mm512_and_si512(v, high));
        *acc = _mm512_fmadd_ps(odd, xo, _mm512_fmadd_ps(even, xe, *acc));
    };
    for k in 0..n_full.min(xs.blocks.len()) {
        let xe = f32x16(&xs.blocks[k][0]);
        let xo = f32x16(&xs.blocks[k][1]);
        for r in 0..R {
            let wb = match full[r].get(k) {
                Some(b) => *b,
                None => [0; PAIR],
            };
            fma2(&mut acc[r], wb, xe, xo);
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
            fma2(&mut acc[r], wb, xe, xo);
        }
    }
    let mut sums = [0.0f32; R];
    for r in 0..R {
        sums[r] = _mm512_reduce_add_ps(acc[r]);
    }
    sums
}

#[target_feature(enable = "avx512f,avx512bw")]
fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    let xs = EvenOdd::split(x);
    let n = xs.len;
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[u16]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = &w[(o + r) * n..(o + r + 1) * n];
        }
        let sums = bf16_sums::<ROWS>(rows, &xs);
        for r in 0..ROWS {
            ys[r] = sums[r] + b[o + r];
        }
        o += ROWS;
    }
    for yo in rest {
        *yo = bf16_sums::<1>([&w[o * n..(o + 1) * n]], &xs)[0] + b[o];
        o += 1;
    }
}

/// The integer sums of `R` int8 rows against the i16 activations: 32 weights sign-extended to
/// i16 per block, multiplied and summed in pairs into 16 i32 lanes by VNNI's `vpdpwssd`.
/// Exact, so any order gives the same result as the portable kernel.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn int_sums<const R: usize>(rows: [&[i8]; R], xq: &ActivationsI16) -> [i32; R] {
    let xb = xq.blocks();
    let n_full = xb.len().min(xq.len() / I8_BLOCK);
    let mut full: [&[[i8; I8_BLOCK]]; R] = [&[]; R];
    for r in 0..R {
        let c = rows[r].as_chunks::<I8_BLOCK>().0;
        full[r] = &c[..n_full.min(c.len())];
    }
    let mut acc = [_mm512_setzero_si512(); R];
    for (k, xk) in xb[..n_full].iter().enumerate() {
        let xv: __m512i = bytemuck::cast(*xk);
        for r in 0..R {
            let wb = match full[r].get(k) {
                Some(b) => *b,
                None => [0; I8_BLOCK],
            };
            let wv = _mm512_cvtepi8_epi16(bytemuck::cast::<[i8; I8_BLOCK], __m256i>(wb));
            acc[r] = dpwssd(acc[r], wv, xv);
        }
    }
    if let Some(xk) = xb.get(n_full) {
        // As in `float_sums`: the row's last full-width block against the tail codes moved to
        // the end of a block (zeros over the overlap); a zero-padded copy for short rows.
        let ends = xq.len() >= I8_BLOCK;
        let xv: __m512i = bytemuck::cast(if ends { xq.tail_at_end() } else { *xk });
        for r in 0..R {
            let wb: [i8; I8_BLOCK] = match rows[r].last_chunk::<I8_BLOCK>() {
                Some(c) if ends => *c,
                _ => tail_block(rows[r]),
            };
            let wv = _mm512_cvtepi8_epi16(bytemuck::cast::<[i8; I8_BLOCK], __m256i>(wb));
            acc[r] = dpwssd(acc[r], wv, xv);
        }
    }
    let mut sums = [0i32; R];
    for r in 0..R {
        sums[r] = _mm512_reduce_add_epi32(acc[r]);
    }
    sums
}

/// `acc + pairwise sums of w * x` (i16 lanes into i32) in one `vpdpwssd`. Written as `asm!`
/// because LLVM, tuning for generic x86-64, splits the intrinsic into `vpmaddwd` + `vpaddd`,
/// which took the antmaze int8 step from 36.7 to 29.0 us (`latency --random antmaze --dtype i8`).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn dpwssd(acc: __m512i, w: __m512i, x: __m512i) -> __m512i {
    let mut acc = acc;
    #[allow(unsafe_code)]
    // SAFETY: the instruction reads and writes only these three registers (no memory, no
    // flags), and this function is compiled for, and only called on, AVX-512 VNNI CPUs.
    unsafe {
        core::arch::asm!(
            "vpdpwssd {acc}, {w}, {x}",
            acc = inout(zmm_reg) acc,
            w = in(zmm_reg) w,
            x = in(zmm_reg) x,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    acc
}

/// Rows per group of the int8 kernel: `vpdpwssd` has a latency of 5 cycles, so 8 independent
/// sums keep it busy where 4 left it half idle.
const I8_ROWS: usize = 8;

/// The int8 kernel, `I8_ROWS` rows at a time.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn dense_i8_vnni(q: &[i8], scale: &[f32], b: &[f32], xq: &ActivationsI16, y: &mut [f32]) {
    let n = xq.len();
    let (groups, rest) = y.as_chunks_mut::<I8_ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[i8]; I8_ROWS] = [&[]; I8_ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = &q[(o + r) * n..(o + r + 1) * n];
        }
        let sums = int_sums::<I8_ROWS>(rows, xq);
        for r in 0..I8_ROWS {
            ys[r] = xq.finish(sums[r], scale[o + r], b[o + r]);
        }
        o += I8_ROWS;
    }
    for yo in rest {
        *yo = xq.finish(
            int_sums::<1>([&q[o * n..(o + 1) * n]], xq)[0],
            scale[o],
            b[o],
        );
        o += 1;
    }
}
