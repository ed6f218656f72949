//! NEON dense kernels for aarch64 (Jetson Orin, Raspberry Pi 5, i.MX 8/9, Apple and Graviton
//! cores): every dtype, four rows at a time so that each block of `x` is loaded once for all of
//! them; and [`NeonDot`], int8 layers by the dot-product extension (`sdot`, Armv8.2's DotProd:
//! Cortex-A55/A76 on, Neoverse, Apple), chosen at run time where the CPU has it.
//!
//! The same bits as the portable kernels, by construction: each row's sum is the portable
//! kernel's arithmetic lane for lane (16 partial sums, a multiply then an add per weight, no
//! fused multiply-add; the same halving tree; the row's last `n % 16` products summed one by one
//! and added last), f16 widened by `fcvtl` (exact for every finite binary16, and the loader
//! rejects the others), bf16 by a shift, and int8 an exact i32 sum (`smlal` of sign-extended
//! weights against the 16-bit codes, or `sdot` against the codes cut into three 8-bit parts).
//! NEON is part of every aarch64 CPU the `aarch64-unknown-linux-gnu` target runs on, so it
//! needs no detection beyond the build's `neon` feature; DotProd is detected at run time with
//! the `std` feature (`is_aarch64_feature_detected!`), and without it taken from the build's
//! target features (`-C target-feature=+dotprod`). The FP16 arithmetic extension is not used:
//! a binary16 multiply-add rounds differently from the portable f32 one.

use core::arch::aarch64::{
    float32x4_t, int8x16_t, int16x8_t, int32x4_t, uint16x4_t, uint16x8_t, vaddq_f32, vaddvq_s32,
    vdupq_n_f32, vdupq_n_s32, vget_high_s16, vget_low_s16, vmlal_s16, vmovl_s8, vmulq_f32,
    vreinterpretq_f32_u32, vshll_n_u16,
};
use core::mem::MaybeUninit;

use super::{ActivationsI16, BLOCK, f16_to_f32};
use crate::blob::MAX_WIDTH;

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

/// Proof that the CPU runs NEON and the dot-product extension; only [`NeonDot::detect`] makes
/// one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct NeonDot(());

impl NeonDot {
    /// The token when the build targets NEON and the CPU has DotProd: asked of the OS with the
    /// `std` feature (`is_aarch64_feature_detected!`, which reads the kernel's hwcaps), else
    /// known only when the build targets it.
    pub(crate) fn detect() -> Option<NeonDot> {
        #[cfg(feature = "std")]
        let dot = std::arch::is_aarch64_feature_detected!("dotprod");
        #[cfg(not(feature = "std"))]
        let dot = cfg!(target_feature = "dotprod");
        (dot && Neon::detect().is_some()).then_some(NeonDot(()))
    }

    /// The NEON token, for the dtypes this set leaves to the NEON kernels.
    pub(crate) fn neon(self) -> Neon {
        Neon(())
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

// SAFETY: the token exists only where the CPU has NEON and DotProd (`NeonDot::detect`).
token_kernels!(NeonDot {
    /// [`super::dense_i8`] by `sdot`.
    fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_i8_dot;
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
    let mut xq = ActivationsI16::empty();
    xq.fill(x);
    let codes = xq.codes();
    int8_rows(
        &xq,
        q,
        scale,
        b,
        y,
        |rows| int_sums(rows, codes),
        |row| int_sums([row], codes)[0],
    );
}

/// The outputs of a row-major int8 matrix `q`, `ROWS` rows at a time by `sums` and the rest
/// one by one by `sum` (each row's exact integer sum against `xq`'s codes), finished by
/// [`ActivationsI16::finish`].
#[inline]
#[target_feature(enable = "neon")]
fn int8_rows(
    xq: &ActivationsI16,
    q: &[i8],
    scale: &[f32],
    b: &[f32],
    y: &mut [f32],
    sums: impl Fn([&[i8]; ROWS]) -> [i32; ROWS],
    sum: impl Fn(&[i8]) -> i32,
) {
    let n = xq.len();
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        let mut rows: [&[i8]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = q.get((o + r) * n..(o + r + 1) * n).unwrap_or(&[]);
        }
        let s = sums(rows);
        for r in 0..ROWS {
            ys[r] = xq.finish(s[r], scale[o + r], b[o + r]);
        }
        o += ROWS;
    }
    for yo in rest {
        let row = q.get(o * n..(o + 1) * n).unwrap_or(&[]);
        *yo = xq.finish(sum(row), scale[o], b[o]);
        o += 1;
    }
}

/// A 16-value block as four 4-lane registers.
type Block = [float32x4_t; LANES];

/// binary16 block -> f32 by `fcvtl`/`fcvtl2`: exact for every finite value (subnormals
/// included), so the portable conversion's bits ([`f16_to_f32`]; the loader rejects infinities
/// and NaNs, whose payloads `fcvtl` would quieten).
#[inline]
#[target_feature(enable = "neon")]
fn widen_f16(blk: &[u16; BLOCK]) -> Block {
    let h: [uint16x8_t; 2] = bytemuck::cast(*blk);
    let mut out = [vdupq_n_f32(0.0); LANES];
    for (j, h) in h.into_iter().enumerate() {
        let (lo, hi): (float32x4_t, float32x4_t);
        #[allow(unsafe_code)]
        // SAFETY: two conversions between registers; NEON (with its half-precision
        // conversions, part of Armv8.0) is what the enclosing function is compiled for.
        unsafe {
            core::arch::asm!(
                "fcvtl {lo:v}.4s, {h:v}.4h",
                "fcvtl2 {hi:v}.4s, {h:v}.8h",
                h = in(vreg) h,
                lo = out(vreg) lo,
                hi = out(vreg) hi,
                options(pure, nomem, nostack),
            );
        }
        out[2 * j] = lo;
        out[2 * j + 1] = hi;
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

/// The codes of a layer input cut into three signed 8-bit parts for `sdot`:
/// `code = 256 * high + 2 * mid + bit` with `high = code >> 8` (-128 to 127), `mid` the low
/// byte's top 7 bits (0 to 127) and `bit` its lowest (0 or 1). Only the input's whole 16-code
/// blocks are cut (`dot_sums` takes the rest one product at a time), and only those are
/// written: zeroing all three 1 KiB arrays was a fixed cost per int8 layer.
struct DotCodes {
    high: [MaybeUninit<[i8; BLOCK]>; MAX_WIDTH / BLOCK],
    mid: [MaybeUninit<[i8; BLOCK]>; MAX_WIDTH / BLOCK],
    bit: [MaybeUninit<[i8; BLOCK]>; MAX_WIDTH / BLOCK],
    /// Blocks written in each array.
    full: usize,
}

impl DotCodes {
    #[inline]
    fn of(codes: &[i16]) -> DotCodes {
        // `const` blocks: rustc 1.95 zeroes `[MaybeUninit::uninit(); N]`.
        let mut d = DotCodes {
            high: [const { MaybeUninit::uninit() }; MAX_WIDTH / BLOCK],
            mid: [const { MaybeUninit::uninit() }; MAX_WIDTH / BLOCK],
            bit: [const { MaybeUninit::uninit() }; MAX_WIDTH / BLOCK],
            full: 0,
        };
        let (whole, _) = codes.as_chunks::<BLOCK>();
        let parts = d.high.iter_mut().zip(&mut d.mid).zip(&mut d.bit);
        for (((h, m), b), c) in parts.zip(whole) {
            h.write(c.map(|c| (c >> 8) as i8));
            m.write(c.map(|c| ((c & 0xff) >> 1) as i8));
            b.write(c.map(|c| (c & 1) as i8));
            d.full += 1;
        }
        d
    }

    /// The written blocks of `high`, `mid` and `bit`.
    #[inline(always)]
    fn blocks(&self) -> [&[[i8; BLOCK]]; 3] {
        let n = self.full.min(MAX_WIDTH / BLOCK);
        #[allow(unsafe_code)]
        // SAFETY: `of` wrote blocks `0..full` of each array.
        unsafe {
            [
                self.high[..n].assume_init_ref(),
                self.mid[..n].assume_init_ref(),
                self.bit[..n].assume_init_ref(),
            ]
        }
    }
}

/// `acc + a . b` in each 32-bit lane over its four bytes (`sdot`).
#[inline]
#[target_feature(enable = "neon,dotprod")]
fn sdot(acc: int32x4_t, a: int8x16_t, b: int8x16_t) -> int32x4_t {
    let mut acc = acc;
    #[allow(unsafe_code)]
    // SAFETY: one instruction between registers, of DotProd, which the function is compiled
    // for (so only DotProd code, reached through a `NeonDot` token, calls it).
    unsafe {
        core::arch::asm!(
            ".arch_extension dotprod",
            "sdot {acc:v}.4s, {a:v}.16b, {b:v}.16b",
            acc = inout(vreg) acc,
            a = in(vreg) a,
            b = in(vreg) b,
            options(pure, nomem, nostack),
        );
    }
    acc
}

#[target_feature(enable = "neon,dotprod")]
fn dense_i8_dot(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let mut xq = ActivationsI16::empty();
    xq.fill(x);
    let codes = xq.codes();
    let parts = DotCodes::of(codes);
    int8_rows(
        &xq,
        q,
        scale,
        b,
        y,
        |rows| dot_sums(rows, codes, &parts),
        |row| dot_sums([row], codes, &parts)[0],
    );
}

/// `w . codes` of `R` int8 rows, exact in i32: per 16 weights three `sdot`s against the
/// codes' parts ([`DotCodes`]), loaded once for the `R` rows, combined as
/// `256 * high + 2 * mid + bit` (wrapping: the lanes' partial sums fit, and so does the exact
/// total, `super::activation_code_max`); the last `n % 16` products one by one.
#[inline]
#[target_feature(enable = "neon,dotprod")]
fn dot_sums<const R: usize>(rows: [&[i8]; R], codes: &[i16], parts: &DotCodes) -> [i32; R] {
    let [high, mid, bit] = parts.blocks();
    let mut full = (codes.len() / BLOCK).min(high.len());
    for row in rows {
        full = full.min(row.as_chunks::<BLOCK>().0.len());
    }
    let mut blocks: [&[[i8; BLOCK]]; R] = [&[]; R];
    for r in 0..R {
        blocks[r] = &rows[r].as_chunks::<BLOCK>().0[..full];
    }
    let mut acc = [[vdupq_n_s32(0); 3]; R];
    let blocks_of_parts = high.iter().zip(mid).zip(bit);
    for (k, ((h, m), t)) in blocks_of_parts.take(full).enumerate() {
        let h: int8x16_t = bytemuck::cast(*h);
        let m: int8x16_t = bytemuck::cast(*m);
        let t: int8x16_t = bytemuck::cast(*t);
        for r in 0..R {
            let w: int8x16_t = bytemuck::cast(blocks[r][k]);
            acc[r][0] = sdot(acc[r][0], w, h);
            acc[r][1] = sdot(acc[r][1], w, m);
            acc[r][2] = sdot(acc[r][2], w, t);
        }
    }
    let mut out = [0i32; R];
    for r in 0..R {
        let [h, m, t] = [
            vaddvq_s32(acc[r][0]),
            vaddvq_s32(acc[r][1]),
            vaddvq_s32(acc[r][2]),
        ];
        let mut sum = h
            .wrapping_mul(256)
            .wrapping_add(m.wrapping_mul(2))
            .wrapping_add(t);
        let tail = rows[r].get(full * BLOCK..).unwrap_or(&[]);
        for (a, c) in tail.iter().zip(codes.get(full * BLOCK..).unwrap_or(&[])) {
            sum = sum.wrapping_add(*a as i32 * *c as i32);
        }
        out[r] = sum;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fcvtl_widens_every_finite_f16_as_the_portable_conversion() {
        for bits in 0..=u16::MAX {
            if bits & 0x7c00 == 0x7c00 {
                continue; // infinities and NaNs: the loader rejects them
            }
            let blk = [bits; BLOCK];
            #[allow(unsafe_code)]
            // SAFETY: aarch64 Linux builds target NEON.
            let got: [f32; BLOCK] = bytemuck::cast(unsafe { widen_f16(&blk) });
            let want = f16_to_f32(bits);
            for g in got {
                assert_eq!(g.to_bits(), want.to_bits(), "f16 bits {bits:#06x}");
            }
        }
    }

    #[test]
    fn dot_codes_recombine_to_every_code() {
        for c in -32767i16..=32767 {
            let d = DotCodes::of(&[c; BLOCK]);
            let [h, m, b] = d.blocks();
            for j in 0..BLOCK {
                let got = 256 * h[0][j] as i32 + 2 * m[0][j] as i32 + b[0][j] as i32;
                assert_eq!(got, c as i32, "code {c}");
            }
        }
    }

    #[test]
    fn best_is_the_dotprod_set_exactly_where_the_cpu_has_dotprod() {
        // The order of `Kernels::ALL` and the detection wiring: NeonDot where the OS reports
        // DotProd (QEMU's default CPU), plain NEON where it does not (QEMU_CPU=cortex-a53).
        let want = if std::arch::is_aarch64_feature_detected!("dotprod") {
            crate::Kernels::NeonDot
        } else {
            crate::Kernels::Neon
        };
        assert_eq!(crate::Kernels::best(), want);
        assert_eq!(
            crate::Kernels::NeonDot.available(),
            want == crate::Kernels::NeonDot
        );
    }
}
