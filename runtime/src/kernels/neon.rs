//! NEON dense kernels for aarch64 (Jetson Orin, Raspberry Pi 5, i.MX 8/9, Apple and Graviton
//! cores): every dtype, four rows at a time so that each block of `x` is loaded once for all of
//! them.
//!
//! The same bits as the portable kernels, by construction: each row's sum is the portable
//! kernel's arithmetic lane for lane (16 partial sums, a multiply then an add per weight, no
//! fused multiply-add; the same halving tree; the row's last `n % 16` products summed one by one
//! and added last), f16 widened by the portable bit conversion in integer lanes, and int8 an
//! exact i32 sum (`smlal` of sign-extended weights against the 16-bit codes). NEON is part of
//! every aarch64 CPU the `aarch64-unknown-linux-gnu` target runs on, so no detection is needed
//! beyond the build's `neon` feature; the dot-product (`sdot`) and FP16 extensions are not used.

use core::arch::aarch64::{
    float32x4_t, int16x8_t, int32x4_t, uint16x4_t, uint32x4_t, vaddq_f32, vaddvq_s32, vandq_u32,
    vdupq_n_f32, vdupq_n_s32, vdupq_n_u32, vget_high_s16, vget_low_s16, vmlal_s16, vmovl_s8,
    vmovl_u16, vmulq_f32, vorrq_u32, vreinterpretq_f32_u32, vshll_n_u16, vshlq_n_u32,
};

use super::{ActivationsI16, BLOCK, F16_REBIAS, f16_to_f32};

/// Proof that the build targets NEON; only [`Neon::detect`] makes one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Neon(());

/// Rows per group: 4 rows x 4 registers of partial sums, 16 of the 32 `v` registers.
const ROWS: usize = 4;

/// Four lanes per register, four registers per 16-value block.
const LANES: usize = 4;

impl Neon {
    /// The token when the build targets NEON (every `aarch64-unknown-linux-gnu` build does;
    /// `aarch64-unknown-none-softfloat` does not).
    pub(crate) fn detect() -> Option<Neon> {
        cfg!(target_feature = "neon").then_some(Neon(()))
    }
}

// SAFETY: the token exists only in builds that target NEON (`detect`).
token_kernels!(Neon {
    /// [`super::dense`] on NEON.
    fn dense(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f32;
    /// [`super::dense_f16`] on NEON.
    fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_f16;
    /// [`super::dense_bf16`] on NEON.
    fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) => dense_bf16;
    /// [`super::dense_i8`] on NEON.
    fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_i8;
});

#[target_feature(enable = "neon")]
fn dense_f32(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    dense_float(w, b, x, y, |blk| bytemuck::cast(*blk), |v| v);
}

#[target_feature(enable = "neon")]
fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    dense_float(w, b, x, y, |blk| widen_f16(blk), f16_to_f32);
}

#[target_feature(enable = "neon")]
fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    dense_float(w, b, x, y, |blk| widen_bf16(blk), super::bf16_to_f32);
}

#[target_feature(enable = "neon")]
fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let xq = ActivationsI16::quantise(x);
    let n = xq.len();
    let codes = xq.codes();
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[i8]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = q.get((o + r) * n..(o + r + 1) * n).unwrap_or(&[]);
        }
        let sums = int_sums(rows, codes);
        for r in 0..ROWS {
            ys[r] = xq.finish(sums[r], scale[o + r], b[o + r]);
        }
        o += ROWS;
    }
    for yo in rest {
        let row = q.get(o * n..(o + 1) * n).unwrap_or(&[]);
        *yo = xq.finish(int_sums([row], codes)[0], scale[o], b[o]);
        o += 1;
    }
}

/// A 16-value block as four 4-lane registers.
type Block = [float32x4_t; LANES];

/// binary16 block -> f32 by the portable conversion ([`f16_to_f32`]) in integer lanes: sign and
/// the other 15 bits moved to their f32 places, then one multiply by 2^112. The same operations,
/// hence the same bits.
#[inline]
#[target_feature(enable = "neon")]
fn widen_f16(blk: &[u16; BLOCK]) -> Block {
    let h: [uint16x4_t; LANES] = bytemuck::cast(*blk);
    let mut out = [vdupq_n_f32(0.0); LANES];
    for j in 0..LANES {
        let v: uint32x4_t = vmovl_u16(h[j]);
        let sign = vshlq_n_u32::<16>(vandq_u32(v, vdupq_n_u32(0x8000)));
        let rest = vshlq_n_u32::<13>(vandq_u32(v, vdupq_n_u32(0x7fff)));
        out[j] = vmulq_f32(
            vreinterpretq_f32_u32(vorrq_u32(sign, rest)),
            vdupq_n_f32(F16_REBIAS),
        );
    }
    out
}

/// bfloat16 block -> f32: each value shifted into the top half of a 32-bit lane (exact).
#[inline]
#[target_feature(enable = "neon")]
fn widen_bf16(blk: &[u16; BLOCK]) -> Block {
    let h: [uint16x4_t; LANES] = bytemuck::cast(*blk);
    let mut out = [vdupq_n_f32(0.0); LANES];
    for j in 0..LANES {
        out[j] = vreinterpretq_f32_u32(vshll_n_u16::<16>(h[j]));
    }
    out
}

/// `y[o] = sum_i widen(w[o][i]) * x[i] + b[o]`, 4 rows at a time, each row as the portable
/// kernel sums it (see the module doc); `conv` widens one tail value.
#[inline]
#[target_feature(enable = "neon")]
fn dense_float<T: Copy>(
    w: &[T],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    widen: impl Fn(&[T; BLOCK]) -> Block + Copy,
    conv: impl Fn(T) -> f32 + Copy,
) {
    let n = x.len();
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[T]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = w.get((o + r) * n..(o + r + 1) * n).unwrap_or(&[]);
        }
        let sums = float_sums(rows, x, widen, conv);
        for r in 0..ROWS {
            ys[r] = sums[r] + b[o + r];
        }
        o += ROWS;
    }
    for yo in rest {
        let row = w.get(o * n..(o + 1) * n).unwrap_or(&[]);
        *yo = float_sums([row], x, widen, conv)[0] + b[o];
        o += 1;
    }
}

/// The sums of `R` rows against `x`, the portable kernel's arithmetic per row.
#[inline]
#[target_feature(enable = "neon")]
fn float_sums<const R: usize, T: Copy>(
    rows: [&[T]; R],
    x: &[f32],
    widen: impl Fn(&[T; BLOCK]) -> Block,
    conv: impl Fn(T) -> f32,
) -> [f32; R] {
    let (xc, xr) = x.as_chunks::<BLOCK>();
    let mut full = xc.len();
    for row in rows {
        full = full.min(row.as_chunks::<BLOCK>().0.len());
    }
    // Exactly `full` whole blocks per row (rows hold `x.len()` values), so the loop indexes
    // them without a check per block.
    let mut blocks: [&[[T; BLOCK]]; R] = [&[]; R];
    for r in 0..R {
        blocks[r] = &rows[r].as_chunks::<BLOCK>().0[..full];
    }
    let mut acc = [[vdupq_n_f32(0.0); LANES]; R];
    for (k, xb) in xc[..full].iter().enumerate() {
        let xv: Block = bytemuck::cast(*xb);
        for r in 0..R {
            let wv = widen(&blocks[r][k]);
            for j in 0..LANES {
                // A multiply and an add, as the portable `acc[i] += a[i] * x[i]`.
                acc[r][j] = vaddq_f32(acc[r][j], vmulq_f32(wv[j], xv[j]));
            }
        }
    }
    let mut out = [0.0f32; R];
    for r in 0..R {
        let mut tail_sum = 0.0f32;
        for (a, v) in rows[r].get(full * BLOCK..).unwrap_or(&[]).iter().zip(xr) {
            tail_sum += conv(*a) * v;
        }
        // The portable halving tree: lanes i + (i + 8), then i + (i + 4), i + (i + 2), i + (i + 1).
        let a = acc[r];
        let h8 = [vaddq_f32(a[0], a[2]), vaddq_f32(a[1], a[3])];
        let h4: [f32; LANES] = bytemuck::cast(vaddq_f32(h8[0], h8[1]));
        let (s0, s1) = (h4[0] + h4[2], h4[1] + h4[3]);
        out[r] = (s0 + s1) + tail_sum;
    }
    out
}

/// `w . codes` of `R` int8 rows, exact in i32: per 8 weights one sign extension to 16 bits and
/// two widening multiply-adds (`smlal`, `smlal2`) against the codes, loaded once for the `R`
/// rows; the last `n % 8` products one by one. No partial sum overflows
/// (`super::activation_code_max`).
#[inline]
#[target_feature(enable = "neon")]
fn int_sums<const R: usize>(rows: [&[i8]; R], codes: &[i16]) -> [i32; R] {
    let (cc, _) = codes.as_chunks::<8>();
    let mut full = cc.len();
    for row in rows {
        full = full.min(row.as_chunks::<8>().0.len());
    }
    let mut blocks: [&[[i8; 8]]; R] = [&[]; R];
    for r in 0..R {
        blocks[r] = &rows[r].as_chunks::<8>().0[..full];
    }
    let mut acc: [int32x4_t; R] = [vdupq_n_s32(0); R];
    for (k, cb) in cc[..full].iter().enumerate() {
        let cv: int16x8_t = bytemuck::cast(*cb);
        for r in 0..R {
            let wv: int16x8_t = vmovl_s8(bytemuck::cast(blocks[r][k]));
            acc[r] = vmlal_s16(acc[r], vget_low_s16(wv), vget_low_s16(cv));
            acc[r] = vmlal_s16(acc[r], vget_high_s16(wv), vget_high_s16(cv));
        }
    }
    let mut out = [0i32; R];
    for r in 0..R {
        let mut sum = vaddvq_s32(acc[r]);
        let tail = rows[r].get(full * 8..).unwrap_or(&[]);
        for (a, c) in tail.iter().zip(&codes[full * 8..]) {
            sum = sum.wrapping_add(*a as i32 * *c as i32);
        }
        out[r] = sum;
    }
    out
}
