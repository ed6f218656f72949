//! The int8 kernels on AVX-VNNI (VEX-encoded, 256-bit registers), chosen at run time on x86_64
//! CPUs that have it but not AVX-512 (Intel's client cores since Alder Lake, its E-core Xeons).
//! The other dtypes run on the AVX2 kernels (`super::avx2`), which every AVX-VNNI CPU has.
//!
//! On the blob's row-major layout (`Model::from_bytes`): `vpdpbusd`, the same arithmetic as
//! the AVX-512 VNNI kernel (see `int_sums` there), activation codes split into bytes
//! (`super::bytes`). On the grouped layout that `Model::load_into` gives int8 matrices here
//! (`Grouping::AVX2_I8`, the AVX2 set's): the AVX2 grouped kernel with each `vpmaddwd` and its
//! add fused into a `vpdpwssd` (`super::avx2`), the faster of the two (the runtime README's
//! Zen 5 section). Both exact wrapping i32 sums, then the portable
//! kernel's [`int8_output`], so the same bits as every other kernel set.

use core::arch::x86_64::{
    __cpuid_count, __m256i, _mm_add_epi32, _mm_cvtsi128_si32, _mm_shuffle_epi32, _mm256_add_epi32,
    _mm256_castsi256_si128, _mm256_extracti128_si256, _mm256_set1_epi8, _mm256_setzero_si256,
    _mm256_slli_epi32, _mm256_xor_si256,
};

use super::Avx2;
use super::avx2::dense_i8_grouped_vnni;
use super::bytes::ActivationBytes;
use super::int8_output;

/// Proof that this CPU runs AVX2, FMA, F16C and AVX-VNNI code and the OS saves `ymm` registers;
/// only [`AvxVnni::detect`] makes one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct AvxVnni(Avx2);

/// Bytes per block: 32 weights fill one 256-bit register.
const YMM_BYTES: usize = 32;

/// Rows per group: 8 independent `vpdpbusd` sums in flight, as in the AVX-512 kernel.
const ROWS: usize = 4;

impl AvxVnni {
    /// The token when the CPU has the AVX2 kernels' features ([`Avx2::detect`]) and AVX-VNNI.
    pub(crate) fn detect() -> Option<AvxVnni> {
        let avx2 = Avx2::detect()?;
        let avx_vnni = __cpuid_count(7, 1).eax & (1 << 4) != 0;
        avx_vnni.then_some(AvxVnni(avx2))
    }

    /// The AVX2 kernels, for the dtypes other than int8.
    pub(crate) fn avx2(self) -> Avx2 {
        self.0
    }

    /// The same token with the AVX2 token's prefetching forced ([`Avx2::with_prefetch`]).
    #[cfg(test)]
    pub(crate) fn with_prefetch(self, prefetch: bool) -> AvxVnni {
        AvxVnni(self.0.with_prefetch(prefetch))
    }

    /// [`super::dense_i8`] on the layout `Grouping::AVX2_I8`, the AVX2 kernel's
    /// (`Avx2::dense_i8_grouped`) with each `vpmaddwd` and its add fused into a `vpdpwssd`:
    /// the same sums, so the same bits.
    pub(crate) fn dense_i8_grouped(
        self,
        q: &[i8],
        scale: &[f32],
        b: &[f32],
        x: &[f32],
        y: &mut [f32],
    ) {
        #[allow(unsafe_code)]
        // SAFETY: the token exists only on CPUs with AVX2, FMA, F16C and AVX-VNNI (`detect`).
        unsafe {
            dense_i8_grouped_vnni(q, scale, b, x, y, self.0.prefetch())
        }
    }
}

// SAFETY: the token exists only on CPUs with AVX2, FMA and AVX-VNNI (`detect`).
token_kernels!(AvxVnni {
    /// [`super::dense_i8`] on AVX-VNNI.
    fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) => dense_i8_vnni;
});

/// `acc + sums of four u8 x i8 products` (`x` unsigned, `w` signed, into i32 lanes, wrapping).
/// `{vex}` forces the AVX-VNNI encoding: without it the assembler may pick the EVEX (AVX-512)
/// one, which CPUs without AVX-512 do not run. `asm!` also for the reason the AVX-512 kernel
/// gives (LLVM splits the intrinsic when tuning for generic x86-64).
#[inline]
#[target_feature(enable = "avx2,fma,avxvnni")]
fn dpbusd(acc: __m256i, x: __m256i, w: __m256i) -> __m256i {
    let mut acc = acc;
    #[allow(unsafe_code)]
    // SAFETY: the instruction reads and writes only these three registers (no memory, no
    // flags), and this function is compiled for, and only called on, AVX-VNNI CPUs.
    unsafe {
        core::arch::asm!(
            "{{vex}} vpdpbusd {acc}, {x}, {w}",
            acc = inout(ymm_reg) acc,
            x = in(ymm_reg) x,
            w = in(ymm_reg) w,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    acc
}

/// The bytes of `row` from `at` (fewer than 32), zero-padded to a block.
#[inline(always)]
fn tail_block(row: &[i8], at: usize) -> __m256i {
    let rest = row.get(at..).unwrap_or(&[]);
    let n = rest.len().min(YMM_BYTES);
    let mut b = [0i8; YMM_BYTES];
    b[..n].copy_from_slice(&rest[..n]);
    bytemuck::cast(b)
}

/// The sum of a register's 8 i32 lanes (wrapping).
#[inline]
#[target_feature(enable = "avx2,fma,avxvnni")]
fn lane_sum(v: __m256i) -> i32 {
    let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s)
}

/// `w . code + 32768 sum(hi)` of `R` rows of `xb.len` weights (wrapping i32): per 32-weight block, one `vpdpbusd`
/// of the weights offset to unsigned (`w XOR 0x80`) against the signed high bytes and one of
/// the unsigned low bytes against the weights.
#[inline]
#[target_feature(enable = "avx2,fma,avxvnni")]
fn int_sums<const R: usize>(rows: [&[i8]; R], xb: &ActivationBytes) -> [i32; R] {
    let (xh_blocks, _) = xb.hi.as_flattened().as_chunks::<YMM_BYTES>();
    let (xl_blocks, _) = xb.lo.as_flattened().as_chunks::<YMM_BYTES>();
    let n_full = (xb.len / YMM_BYTES).min(xh_blocks.len());
    // Each row's whole blocks, exactly `n_full` of them (rows hold `xb.len` weights), so the
    // loop below indexes them without a check per block.
    let mut full: [&[[i8; YMM_BYTES]]; R] = [&[]; R];
    for r in 0..R {
        full[r] = &rows[r].as_chunks::<YMM_BYTES>().0[..n_full];
    }
    let sign = _mm256_set1_epi8(i8::MIN);
    let mut hi = [_mm256_setzero_si256(); R];
    let mut lo = [_mm256_setzero_si256(); R];
    for k in 0..n_full {
        let xh: __m256i = bytemuck::cast(xh_blocks[k]);
        let xl: __m256i = bytemuck::cast(xl_blocks[k]);
        for r in 0..R {
            let wv: __m256i = bytemuck::cast(full[r][k]);
            hi[r] = dpbusd(hi[r], _mm256_xor_si256(wv, sign), xh);
            lo[r] = dpbusd(lo[r], xl, wv);
        }
    }
    if !xb.len.is_multiple_of(YMM_BYTES) && n_full < xh_blocks.len() {
        // Padded codes are zero, so the padded weights add nothing.
        let xh: __m256i = bytemuck::cast(xh_blocks[n_full]);
        let xl: __m256i = bytemuck::cast(xl_blocks[n_full]);
        for r in 0..R {
            let wv = tail_block(rows[r], n_full * YMM_BYTES);
            hi[r] = dpbusd(hi[r], _mm256_xor_si256(wv, sign), xh);
            lo[r] = dpbusd(lo[r], xl, wv);
        }
    }
    let mut sums = [0i32; R];
    for r in 0..R {
        sums[r] = lane_sum(_mm256_add_epi32(_mm256_slli_epi32::<8>(hi[r]), lo[r]));
    }
    sums
}

/// The int8 kernel, `ROWS` rows at a time.
#[target_feature(enable = "avx2,fma,avxvnni")]
fn dense_i8_vnni(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    // Quantised here, in 8-lane registers.
    let xb = &ActivationBytes::quantise(x);
    let n = xb.len;
    let mut o = 0;
    while o + ROWS <= y.len() {
        let mut rows: [&[i8]; ROWS] = [&[]; ROWS];
        for (r, row) in rows.iter_mut().enumerate() {
            *row = q.get((o + r) * n..(o + r + 1) * n).unwrap_or(&[]);
        }
        let sums = int_sums::<ROWS>(rows, xb);
        for r in 0..ROWS {
            let sum = sums[r].wrapping_sub(xb.offset);
            y[o + r] = int8_output(sum, xb.scale, scale[o + r], b[o + r]);
        }
        o += ROWS;
    }
    while o < y.len() {
        let row = q.get(o * n..(o + 1) * n).unwrap_or(&[]);
        let sum = int_sums::<1>([row], xb)[0].wrapping_sub(xb.offset);
        y[o] = int8_output(sum, xb.scale, scale[o], b[o]);
        o += 1;
    }
}
