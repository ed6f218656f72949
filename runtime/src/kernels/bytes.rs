//! A layer input quantised into bytes for the `vpdpbusd` int8 kernels (AVX-512 VNNI and
//! AVX-VNNI): shared so that both compute the same codes, offset and scale.

use super::ActivationScale;
use crate::blob::MAX_WIDTH;

/// Bytes per block of the activation arrays: 64, one 512-bit register (two 256-bit ones).
pub(crate) const BYTE_BLOCK: usize = 64;

/// A layer input's codes split into bytes for `vpdpbusd` (unsigned x signed bytes): `code =
/// 256 hi + lo`, `hi = code >> 8` signed (-128..=127), `lo = code & 255` unsigned, zero-padded to
/// whole blocks.
#[repr(C, align(64))]
pub(crate) struct ActivationBytes {
    pub(crate) hi: [[i8; BYTE_BLOCK]; MAX_WIDTH / BYTE_BLOCK],
    pub(crate) lo: [[u8; BYTE_BLOCK]; MAX_WIDTH / BYTE_BLOCK],
    /// `32768 sum(hi)` (wrapping): the weights' +128 offset in the high-byte sums, times 256.
    pub(crate) offset: i32,
    pub(crate) len: usize,
    /// `x ~ scale * code`.
    pub(crate) scale: f32,
}

impl ActivationBytes {
    /// `x` quantised as [`super::quantise_activations`] does (at most `MAX_WIDTH` elements
    /// are read; the loader bounds every width), straight into bytes.
    #[inline(always)]
    pub(crate) fn quantise(x: &[f32]) -> ActivationBytes {
        let x = &x[..x.len().min(MAX_WIDTH)];
        let q = ActivationScale::of(x);
        let mut a = ActivationBytes {
            hi: [[0; BYTE_BLOCK]; MAX_WIDTH / BYTE_BLOCK],
            lo: [[0; BYTE_BLOCK]; MAX_WIDTH / BYTE_BLOCK],
            offset: 0,
            len: x.len(),
            scale: q.scale,
        };
        let mut hi_sum = 0i32;
        for ((h, l), v) in
            a.hi.as_flattened_mut()
                .iter_mut()
                .zip(a.lo.as_flattened_mut().iter_mut())
                .zip(x)
        {
            let c = q.code(*v);
            *h = (c >> 8) as i8;
            *l = c as u8;
            hi_sum += (c >> 8) as i32;
        }
        a.offset = hi_sum.wrapping_mul(32768);
        a
    }
}
