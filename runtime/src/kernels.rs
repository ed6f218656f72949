//! The arithmetic of one network layer: dense, tanh-GELU, LayerNorm, length normalisation.
//!
//! Every function does the same work for the same shapes, whatever the values: no data-dependent
//! branches, so a step's latency depends on the architecture only.

use crate::blob::MAX_WIDTH;

/// A detection token's safe methods, each a call of one `#[target_feature]` kernel with the
/// method's arguments. Defined before the kernel modules, which invoke it.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
macro_rules! token_kernels {
    ($token:ident { $($(#[$doc:meta])* fn $m:ident($($a:ident: $t:ty),*) => $kernel:ident
                     $(with self.$field:ident)?;)* }) => {
        impl $token {
            $(
                $(#[$doc])*
                pub(crate) fn $m(self, $($a: $t),*) {
                    #[allow(unsafe_code)]
                    // SAFETY: only `detect` makes a token, after finding the features the
                    // kernels are compiled for (the invocation's SAFETY note names them).
                    unsafe {
                        $kernel($($a,)* $(self.$field)?)
                    }
                }
            )*
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod avx_vnni;
#[cfg(target_arch = "x86_64")]
mod bytes;
#[cfg(target_arch = "x86_64")]
mod cpu;
#[cfg(target_arch = "aarch64")]
mod neon;
#[cfg(target_arch = "x86_64")]
pub(crate) use avx_vnni::AvxVnni;
#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::Avx2;
#[cfg(target_arch = "x86_64")]
pub(crate) use avx512::Avx512;
#[cfg(target_arch = "aarch64")]
pub(crate) use neon::{Neon, NeonDot};

/// A kernel set chosen at run time, holding the token that proves this CPU runs it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Simd {
    /// Every dtype on AVX-512.
    Avx512(Avx512),
    /// int8 on AVX-VNNI; the other dtypes on the AVX2 kernels.
    AvxVnni(AvxVnni),
    /// Every dtype on AVX2 + FMA + F16C.
    Avx2(Avx2),
    /// int8 on aarch64's dot-product extension; the other dtypes on the NEON kernels.
    NeonDot(NeonDot),
    /// Every dtype on aarch64's NEON, the portable kernels' bits.
    Neon(Neon),
}

/// The token types of kernel sets that this architecture cannot run: uninhabited enums with
/// every set's methods (each set's dispatch calls only its own, hence `dead_code`), so the
/// dispatch in `crate::model` compiles everywhere and its arms for other architectures are
/// unreachable.
macro_rules! absent_kernels {
    ($($name:ident),+) => {$(
        #[doc = concat!("No ", stringify!($name), " on this architecture: the token cannot be made.")]
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub(crate) enum $name {}

        #[allow(dead_code)]
        impl $name {
            pub(crate) fn detect() -> Option<$name> {
                None
            }
            pub(crate) fn avx2(self) -> Avx2 {
                match self {}
            }
            pub(crate) fn neon(self) -> Neon {
                match self {}
            }
            pub(crate) fn dense(self, _: &[f32], _: &[f32], _: &[f32], _: &mut [f32]) {
                match self {}
            }
            pub(crate) fn dense_f16(self, _: &[u16], _: &[f32], _: &[f32], _: &mut [f32]) {
                match self {}
            }
            pub(crate) fn dense_bf16(self, _: &[u16], _: &[f32], _: &[f32], _: &mut [f32]) {
                match self {}
            }
            pub(crate) fn dense_grouped(self, _: &[f32], _: &[f32], _: &[f32], _: &mut [f32]) {
                match self {}
            }
            pub(crate) fn dense_f16_grouped(self, _: &[u16], _: &[f32], _: &[f32], _: &mut [f32]) {
                match self {}
            }
            pub(crate) fn dense_bf16_grouped(self, _: &[u16], _: &[f32], _: &[f32], _: &mut [f32]) {
                match self {}
            }
            pub(crate) fn dense_i8(self, _: &[i8], _: &[f32], _: &[f32], _: &[f32], _: &mut [f32]) {
                match self {}
            }
            pub(crate) fn dense_i8_grouped(self, _: &[i8], _: &[f32], _: &[f32], _: &[f32], _: &mut [f32]) {
                match self {}
            }
            pub(crate) fn gelu_in_place(self, _: &mut [f32]) {
                match self {}
            }
        }
    )+};
}

#[cfg(not(target_arch = "aarch64"))]
absent_kernels!(Neon, NeonDot);

#[cfg(not(target_arch = "x86_64"))]
absent_kernels!(Avx2, AvxVnni, Avx512);

/// LayerNorm epsilon (flax default).
pub const LN_EPS: f32 = 1e-6;

/// `a . b` over the common length, with `BLOCK` partial sums added in a fixed tree order (the
/// dense kernels' per-row summation).
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let mut y = [0.0f32];
    rows_with::<1, f32>(&a[..n], &b[..n], &mut y, 0, |c| *c, |v| v, |_, d| d);
    y[0]
}

/// `y = W x + b` with `W` row-major `[y.len()][x.len()]`.
// Not inlined: inside the per-network loop LLVM vectorised the block loop only 2 wide.
#[inline(never)]
pub fn dense(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    debug_assert_eq!(w.len(), x.len() * y.len());
    debug_assert_eq!(b.len(), y.len());
    dense_with(w, x, y, |c| *c, |v| v, |o, d| d + b[o]);
}

/// Rows computed together by the dense kernels: each block of `x` is loaded once for all of
/// them, and their `ROWS x BLOCK` partial sums are independent add chains. 4 x 16 lanes fill 8 of
/// the 16 AVX2 registers (faster than one row of 32 lanes, no slower than 8 x 8 or 2 x 32:
/// benches/README.md, "Kernel design measurements"). Without AVX2 (SSE, Cortex-M) one row at a
/// time, since 64 partial sums would not fit in registers.
const ROWS: usize = if cfg!(target_feature = "avx2") { 4 } else { 1 };

/// Lanes per partial-sum block in the dense kernels: 16 (two AVX2 or four SSE registers).
const BLOCK: usize = 16;

/// `y[o] = finish(o, sum_i conv(w[o][i]) * x[i])` for every row `o`, `ROWS` rows at a time; each
/// row's sum has `BLOCK` partial sums added in a fixed tree order plus a sequential tail, so
/// a row's result does not depend on which rows it was computed with.
#[inline(always)]
fn dense_with<T: Copy>(
    w: &[T],
    x: &[f32],
    y: &mut [f32],
    widen: impl Fn(&[T; BLOCK]) -> [f32; BLOCK] + Copy,
    conv: impl Fn(T) -> f32 + Copy,
    finish: impl Fn(usize, f32) -> f32 + Copy,
) {
    let n = x.len();
    let (groups, rest) = y.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for ys in groups {
        rows_with::<ROWS, T>(&w[o * n..(o + ROWS) * n], x, ys, o, widen, conv, finish);
        o += ROWS;
    }
    for yo in rest {
        rows_with::<1, T>(
            &w[o * n..(o + 1) * n],
            x,
            core::slice::from_mut(yo),
            o,
            widen,
            conv,
            finish,
        );
        o += 1;
    }
}

/// `R` consecutive rows (`w` holds exactly `R` rows of `x.len()`), the first being row `o0`.
#[inline(always)]
fn rows_with<const R: usize, T: Copy>(
    w: &[T],
    x: &[f32],
    ys: &mut [f32],
    o0: usize,
    widen: impl Fn(&[T; BLOCK]) -> [f32; BLOCK],
    conv: impl Fn(T) -> f32,
    finish: impl Fn(usize, f32) -> f32,
) {
    let n = x.len();
    let full = n / BLOCK;
    // Each row's blocks, cut to exactly `full` so the indexing needs no bounds checks.
    let rows: [&[T]; R] = core::array::from_fn(|r| &w[r * n..(r + 1) * n]);
    let blocks: [&[[T; BLOCK]]; R] = core::array::from_fn(|r| {
        let c = rows[r].as_chunks::<BLOCK>().0;
        &c[..full.min(c.len())]
    });
    sums_with::<R, T>(
        |r, k| &blocks[r][k],
        |r| &rows[r][full * BLOCK..],
        x,
        ys,
        o0,
        widen,
        conv,
        finish,
    );
}

/// The arithmetic of [`rows_with`] for `R` rows whose `k`-th 16-value block is `block(r, k)`
/// and whose last `x.len() % 16` values are `tail(r)`, wherever they are stored: the same
/// operations in the same order for any storage, hence the same bits.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn sums_with<'w, const R: usize, T: Copy + 'w>(
    block: impl Fn(usize, usize) -> &'w [T; BLOCK],
    tail: impl Fn(usize) -> &'w [T],
    x: &[f32],
    ys: &mut [f32],
    o0: usize,
    widen: impl Fn(&[T; BLOCK]) -> [f32; BLOCK],
    conv: impl Fn(T) -> f32,
    finish: impl Fn(usize, f32) -> f32,
) {
    let (xc, xr) = x.as_chunks::<BLOCK>();
    let mut acc = [[0.0f32; BLOCK]; R];
    for (k, xb) in xc.iter().enumerate() {
        for (r, acc) in acc.iter_mut().enumerate() {
            multiply_add(acc, &widen(block(r, k)), xb);
        }
    }
    for (r, acc) in acc.iter_mut().enumerate() {
        let mut tail_sum = 0.0f32;
        for (a, b) in tail(r).iter().zip(xr) {
            tail_sum += conv(*a) * b;
        }
        let mut width = BLOCK;
        while width > 1 {
            width /= 2;
            for i in 0..width {
                acc[i] += acc[i + width];
            }
        }
        if let Some(y) = ys.get_mut(r) {
            *y = finish(o0 + r, acc[0] + tail_sum);
        }
    }
}

/// `acc += a * x` lane by lane: fused (one rounding, one instruction per 8 lanes) when the build
/// targets FMA, which LLVM does not do on its own (Rust does not contract `a * b + c`); a
/// multiply and an add otherwise (a software `fmaf` would be far slower than the two).
#[inline(always)]
fn multiply_add(acc: &mut [f32; BLOCK], a: &[f32; BLOCK], x: &[f32; BLOCK]) {
    #[cfg(all(target_arch = "x86_64", target_feature = "fma", target_feature = "avx"))]
    {
        #[allow(unsafe_code)]
        // SAFETY: compiled only when the whole build targets AVX and FMA (`cfg` above), so
        // every CPU this binary runs on has them.
        unsafe {
            fma::fma16(acc, a, x)
        };
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "fma", target_feature = "avx")))]
    for i in 0..BLOCK {
        acc[i] += a[i] * x[i];
    }
}

#[cfg(all(target_arch = "x86_64", target_feature = "fma", target_feature = "avx"))]
mod fma {
    use core::arch::x86_64::{__m256, _mm256_fmadd_ps};

    /// `acc = a * x + acc` on 16 lanes with two `vfmadd` instructions.
    #[inline]
    #[target_feature(enable = "avx,fma")]
    pub(super) fn fma16(acc: &mut [f32; 16], a: &[f32; 16], x: &[f32; 16]) {
        let v: [__m256; 2] = bytemuck::cast(*acc);
        let av: [__m256; 2] = bytemuck::cast(*a);
        let xv: [__m256; 2] = bytemuck::cast(*x);
        *acc = bytemuck::cast([
            _mm256_fmadd_ps(av[0], xv[0], v[0]),
            _mm256_fmadd_ps(av[1], xv[1], v[1]),
        ]);
    }
}

/// Applies a per-element conversion to a block (LLVM vectorises the loop).
#[inline(always)]
fn widen_each<T: Copy>(a: &[T; BLOCK], conv: impl Fn(T) -> f32) -> [f32; BLOCK] {
    let mut out = [0.0f32; BLOCK];
    for i in 0..BLOCK {
        out[i] = conv(a[i]);
    }
    out
}

/// binary16 block -> f32 with the F16C instruction `vcvtph2ps` (8 values per instruction)
/// when the build targets it (about 3x faster than the portable conversion on a 512 x 512 layer,
/// measured on the project machine); the portable bit conversion otherwise.
#[inline(always)]
fn widen_f16(a: &[u16; BLOCK]) -> [f32; BLOCK] {
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "f16c",
        target_feature = "avx"
    ))]
    {
        let mut out = [0.0f32; BLOCK];
        for (o, h) in out
            .as_chunks_mut::<8>()
            .0
            .iter_mut()
            .zip(a.as_chunks::<8>().0)
        {
            #[allow(unsafe_code)]
            // SAFETY: this code is compiled only when the whole build targets AVX and F16C
            // (`cfg(target_feature)` above), so every CPU this binary runs on has them.
            let v = unsafe { f16c::cvt8(*h) };
            *o = v;
        }
        out
    }
    #[cfg(not(all(
        target_arch = "x86_64",
        target_feature = "f16c",
        target_feature = "avx"
    )))]
    {
        widen_each(a, f16_to_f32)
    }
}

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "f16c",
    target_feature = "avx"
))]
mod f16c {
    use core::arch::x86_64::{__m128i, __m256, _mm256_cvtph_ps};

    /// Eight binary16 values to f32 (exact for every finite value, like [`super::f16_to_f32`]).
    #[inline]
    #[target_feature(enable = "avx,f16c")]
    pub(super) fn cvt8(h: [u16; 8]) -> [f32; 8] {
        let v: __m128i = bytemuck::cast(h);
        bytemuck::cast::<__m256, [f32; 8]>(_mm256_cvtph_ps(v))
    }
}

/// bfloat16 bits -> f32 (exact: bf16 is the top half of an f32).
#[inline(always)]
pub fn bf16_to_f32(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// IEEE binary16 bits -> f32, exact for every finite value (normal and subnormal) with two
/// shifts and one multiply: sign, exponent and mantissa moved to their f32 places read as
/// `±2^(e-127) * 1.m` (or an f32 subnormal when `e = 0`), and `2^112` rebiases the exponent from
/// 15 to 127. Infinity and NaN are not handled: the loader rejects them.
#[inline(always)]
pub fn f16_to_f32(h: u16) -> f32 {
    let h = h as u32;
    f32::from_bits(((h & 0x8000) << 16) | ((h & 0x7fff) << 13)) * F16_REBIAS
}

/// 2^112, exactly: rebiases a binary16 exponent moved into an f32 from 15 to 127.
pub(crate) const F16_REBIAS: f32 = f32::from_bits((112 + 127) << 23);

/// [`dense`] for binary16 weights.
// Not inlined: inside the per-network loop LLVM vectorised the block loop only 2 wide.
#[inline(never)]
pub fn dense_f16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    dense_with(w, x, y, widen_f16, f16_to_f32, |o, d| d + b[o]);
}

/// [`dense`] for bfloat16 weights.
// Not inlined: inside the per-network loop LLVM vectorised the block loop only 2 wide.
#[inline(never)]
pub fn dense_bf16(w: &[u16], b: &[f32], x: &[f32], y: &mut [f32]) {
    dense_with(
        w,
        x,
        y,
        |c| widen_each(c, bf16_to_f32),
        bf16_to_f32,
        |o, d| d + b[o],
    );
}

/// Where the elements of a `[out][n]` weight matrix lie in memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Layout {
    /// Row after row, as the blob stores it.
    RowMajor,
    /// In groups of rows whose blocks are stored in the order one kernel reads them.
    Grouped(Grouping),
}

/// A grouped layout: the matrix's first `out / rows * rows` rows in groups of `rows`, each
/// group's whole `block`-value blocks in reading order (block 0 of every row of the group, then
/// block 1 of every row, ...), then (where `n` is not a multiple of `block`) the group's row
/// tails one after the other; the remaining rows row-major after the groups. A kernel that
/// computes a group's rows together then reads its weights as one sequential stream, which the
/// L2 streamer prefetches, where `rows` interleaved row streams that each end after `n` values
/// defeat it (benches `weight_layout`; the runtime README's tables).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Grouping {
    /// Rows per group.
    pub(crate) rows: usize,
    /// Values per block.
    pub(crate) block: usize,
    /// Whether the layout takes only whole groups and whole blocks (no row-major rest, no
    /// tails).
    pub(crate) whole: bool,
    /// int8 only: whether the group is stored in row pairs across vector lanes instead of
    /// blocks (`rows` a multiple of 16, `block` 2): for each pair of inputs `2q, 2q + 1`, the
    /// group's rows in slabs of 16 (32 bytes each), lane `i` (4 bytes) of slab `k` holding rows
    /// `16k + 2p` and `16k + 2p + 1`, `p` = [`LANE_PAIR`]`[i]`, as two little-endian 16-bit
    /// words, one per input, each word's low byte the even row's weight offset by 128
    /// ([`Grouping::store_i8`]) and its high byte the odd row's; an odd `n`'s last input
    /// after the pairs, in slabs of 16 bytes, one word per lane. A kernel then takes 32
    /// weights of 16 rows from one load, multiplies them against one broadcast pair of codes
    /// (a word times a code is `256 * hi + lo + 128` times it, and the word shifted right by 8
    /// is `hi`), and ends with each row's sum in its own lane: no horizontal reduction.
    pub(crate) pairs: bool,
}

/// The row pair (of 8 in a 16-row slab) that each 32-bit lane of a [`Grouping::pairs`] slab
/// holds: the order in which interleaving the even rows' lanes with the odd rows'
/// (`vpunpckldq`, then `vpunpckhdq`) gives the slab's 16 rows in order.
pub(crate) const LANE_PAIR: [usize; 8] = [0, 1, 4, 5, 2, 3, 6, 7];

impl Grouping {
    /// The AVX-512 bf16 kernel's layout: 8 rows, 32-value (64-byte) blocks, whole groups and
    /// blocks only.
    pub(crate) const AVX512_BF16: Grouping = Grouping {
        rows: 8,
        block: 32,
        whole: true,
        pairs: false,
    };
    /// The AVX-512 f16 kernel's layout: 8 rows, 16-value (32-byte) blocks, whole groups and
    /// blocks only.
    pub(crate) const AVX512_F16: Grouping = Grouping {
        rows: 8,
        block: BLOCK,
        whole: true,
        pairs: false,
    };
    /// The AVX2 float kernels' layout (f32, f16, bf16): 6 rows of 16-value blocks, whose two
    /// 8-lane sums each, the input's two registers and two for the widened weights take all 16
    /// `ymm` registers.
    pub(crate) const AVX2_FLOAT: Grouping = Grouping {
        rows: 6,
        block: BLOCK,
        whole: false,
        pairs: false,
    };
    /// The AVX2 int8 kernel's layout: 64 rows in pairs across lanes (4 slabs of 16 rows),
    /// two inputs at a time.
    pub(crate) const AVX2_I8: Grouping = Grouping {
        rows: 64,
        block: 2,
        whole: false,
        pairs: true,
    };

    /// Whether an `out x n` matrix can be stored this way: at least one group, and whole
    /// groups and blocks where the layout asks for them.
    pub(crate) fn fits(self, out: usize, n: usize) -> bool {
        n > 0
            && out >= self.rows
            && (!self.whole || (n.is_multiple_of(self.block) && out.is_multiple_of(self.rows)))
    }

    /// Rows stored in groups (the rest are row-major after them).
    pub(crate) fn grouped_rows(self, out: usize) -> usize {
        out / self.rows * self.rows
    }

    /// Row `o`'s int8 weight `q` as an `out`-row matrix in this layout stores it: with
    /// [`Grouping::pairs`], offset by 128 (its sign bit flipped, so `-128..=127` becomes
    /// `0..=255` read unsigned) in the even rows of the groups, as is elsewhere.
    pub(crate) fn store_i8(self, o: usize, out: usize, q: i8) -> i8 {
        if self.pairs && o < self.grouped_rows(out) && o.is_multiple_of(2) {
            q ^ i8::MIN
        } else {
            q
        }
    }

    /// The weight that [`Grouping::store_i8`] stored as `stored` (the offset is its own
    /// inverse).
    pub(crate) fn load_i8(self, o: usize, out: usize, stored: i8) -> i8 {
        self.store_i8(o, out, stored)
    }

    /// Where row-major element `(o, i)` of an `out x n` matrix is stored.
    pub(crate) fn index(self, o: usize, i: usize, n: usize, out: usize) -> usize {
        if o >= self.grouped_rows(out) {
            return o * n + i;
        }
        let (g, r) = (o / self.rows, o % self.rows);
        let group = g * self.rows * n;
        if self.pairs {
            let (slab, lane) = (r / 16, LANE_PAIR[r % 16 / 2]);
            // LANE_PAIR is its own inverse: the lane of pair `p` is `LANE_PAIR[p]`.
            let byte = r % 2;
            let pairs = n / 2;
            return if i < 2 * pairs {
                let (q, h) = (i / 2, i % 2);
                group + q * 2 * self.rows + slab * 32 + lane * 4 + h * 2 + byte
            } else {
                group + pairs * 2 * self.rows + slab * 16 + lane * 2 + byte
            };
        }
        let whole = n / self.block * self.block;
        if i < whole {
            let (k, j) = (i / self.block, i % self.block);
            group + (k * self.rows + r) * self.block + j
        } else {
            group + self.rows * whole + r * (n - whole) + (i - whole)
        }
    }
}

/// [`dense`] for symmetric int8 weights: `y[o] = scale[o] * s_x * (q[o] . q_x) + b[o]`, where
/// `q_x` is `x` quantised to 16 bits per step (see [`quantise_activations`]) and the dot
/// product is an exact i32 sum, so every kernel set gives the same result bit for bit.
// Not inlined: inside the per-network loop LLVM vectorised the block loop only 2 wide.
#[inline(never)]
pub fn dense_i8(q: &[i8], scale: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let mut xq = ActivationsI16::empty();
    xq.fill(x);
    let n = xq.len();
    let codes = xq.codes();
    for (o, (yo, row)) in y.iter_mut().zip(q.chunks_exact(n.max(1))).enumerate() {
        *yo = xq.finish(int_dot(row, codes), scale[o], b[o]);
    }
}

/// The largest activation code for an `n`-input int8 layer: 32767 (16 bits), lowered for
/// `n > 512` so that `n * 128 * code` fits in an i32 and no partial sum can overflow, whatever
/// the weights (the loader accepts -128).
#[inline(always)]
pub fn activation_code_max(n: usize) -> i32 {
    let bound = (i32::MAX as usize) / (128 * n.max(1));
    bound.min(i16::MAX as usize) as i32
}

/// `x` quantised for the int8 kernel: `x[i] ~ scale * code[i]`, symmetric, one scale per vector
/// (`max |x| / activation_code_max(n)`, rounded to nearest). Its error, half a step per element
/// plus the f32 rounding of `x / scale` (at most 0.533 steps: 2^-16 of the largest
/// activation for layers up to 512 inputs, 2^-15 up to 1024), is some 256 times smaller than
/// that of the int8 weights, whose codes have 8 bits; it lets each multiply-add be an i16 x i8
/// integer product, summed exactly in i32 (`vpmaddwd`, or VNNI's `vpdpbusd` on its two bytes).
pub fn quantise_activations(x: &[f32], code: &mut [i16]) -> f32 {
    let q = ActivationScale::of(x);
    for (c, v) in code.iter_mut().zip(x) {
        *c = q.code(*v);
    }
    q.scale
}

/// The scale of [`quantise_activations`] for one input vector, and its rounding of one element
/// (shared by every kernel set, so all of them see the same codes).
#[derive(Clone, Copy)]
pub(crate) struct ActivationScale {
    qmax: i32,
    inv: f32,
    /// `x ~ scale * code`.
    pub(crate) scale: f32,
}

impl ActivationScale {
    #[inline(always)]
    pub(crate) fn of(x: &[f32]) -> Self {
        let qmax = activation_code_max(x.len());
        // The largest |x| as integer bits: for non-negative floats the order of the bits is
        // the order of the values, and an integer max vectorises without the NaN handling of
        // `f32::max`. A floor keeps an all-zero input finite (codes 0) instead of dividing by
        // zero; a NaN input (bits above infinity's) gives garbage codes, as it would anyway.
        let bits = x.iter().fold(0u32, |m, v| m.max(v.to_bits() & 0x7fff_ffff));
        let amax = f32::from_bits(bits).max(1e-30);
        ActivationScale {
            qmax,
            inv: qmax as f32 / amax,
            scale: amax / qmax as f32,
        }
    }

    /// `v / scale` rounded to the nearest code (ties to even), clamped to `±qmax`.
    #[inline(always)]
    pub(crate) fn code(&self, v: f32) -> i16 {
        // Round to nearest even with the 1.5 * 2^23 trick: adding it leaves the integer in the
        // low mantissa bits (|x * inv| <= 32767 < 2^22). Plain bit arithmetic, so the loop
        // vectorises, where `as i32` (saturating, NaN-checked) ran one element at a time.
        const MAGIC: f32 = 12_582_912.0;
        let q = (v * self.inv + MAGIC).to_bits() as i32 - MAGIC.to_bits() as i32;
        q.clamp(-self.qmax, self.qmax) as i16
    }
}

/// A layer input quantised for the int8 kernels, in 16-code blocks, the last zero-padded. Only
/// the blocks in use are written, in place ([`ActivationsI16::empty`], then
/// [`ActivationsI16::fill`]): zeroing all 1024 codes every int8 layer was a fixed cost of the
/// step whatever the width.
#[repr(C, align(32))]
pub(crate) struct ActivationsI16 {
    codes: [core::mem::MaybeUninit<i16>; MAX_WIDTH],
    /// Codes written: `len` rounded up to a whole block.
    written: usize,
    len: usize,
    scale: f32,
}

impl ActivationsI16 {
    /// No codes, to [`ActivationsI16::fill`] in place. The `const` block matters: rustc
    /// 1.95 zeroes `[MaybeUninit::uninit(); N]` (a 2 KiB `memset` per call).
    #[inline(always)]
    pub(crate) fn empty() -> ActivationsI16 {
        ActivationsI16 {
            codes: [const { core::mem::MaybeUninit::uninit() }; MAX_WIDTH],
            written: 0,
            len: 0,
            scale: 0.0,
        }
    }

    /// Quantises `x` as [`quantise_activations`] does (at most `MAX_WIDTH` elements are read;
    /// the loader bounds every width).
    #[inline(always)]
    pub(crate) fn fill(&mut self, x: &[f32]) {
        let x = &x[..x.len().min(MAX_WIDTH)];
        let q = ActivationScale::of(x);
        // Two flat loops, which vectorise as `quantise_activations`' does (a loop per block
        // did not).
        let written = x.len().next_multiple_of(BLOCK).min(MAX_WIDTH);
        let (codes, pad) = self.codes[..written].split_at_mut(x.len());
        for (c, v) in codes.iter_mut().zip(x) {
            c.write(q.code(*v));
        }
        for c in pad {
            c.write(0);
        }
        self.written = written;
        self.len = x.len();
        self.scale = q.scale;
    }

    /// Elements quantised.
    #[inline(always)]
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// The codes, `len` of them.
    #[inline(always)]
    pub(crate) fn codes(&self) -> &[i16] {
        &self.written_codes()[..self.len.min(self.written)]
    }

    /// The codes in blocks of 16: the `len` of the input, then zeros to the end of its last
    /// block.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) fn padded_codes(&self) -> &[[i16; BLOCK]] {
        self.written_codes().as_chunks::<BLOCK>().0
    }

    #[inline(always)]
    fn written_codes(&self) -> &[i16] {
        let written = &self.codes[..self.written.min(MAX_WIDTH)];
        #[allow(unsafe_code)]
        // SAFETY: `fill` wrote codes `0..written` (and `empty` none).
        unsafe {
            written.assume_init_ref()
        }
    }

    /// The scale of the codes (`x ~ scale * code`).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) fn scale(&self) -> f32 {
        self.scale
    }

    /// One output of [`int8_output`].
    #[inline(always)]
    pub(crate) fn finish(&self, sum: i32, row_scale: f32, bias: f32) -> f32 {
        int8_output(sum, self.scale, row_scale, bias)
    }
}

/// One int8 layer output from its exact integer sum: `sum * (s_x * row_scale) + bias`.
#[inline(always)]
pub(crate) fn int8_output(sum: i32, x_scale: f32, row_scale: f32, bias: f32) -> f32 {
    sum as f32 * (x_scale * row_scale) + bias
}

/// The exact integer sum `w . codes` of one int8 row. A plain widening multiply-add
/// reduction, the form LLVM turns into `vpmaddwd` (16 products per instruction with AVX2); the
/// order it adds in cannot change an exact integer sum.
#[inline(always)]
fn int_dot(w: &[i8], codes: &[i16]) -> i32 {
    let mut sum = 0i32;
    for (a, b) in w.iter().zip(codes) {
        // |w| <= 128 and |code| <= activation_code_max(n): no partial sum overflows.
        sum += *a as i16 as i32 * *b as i32;
    }
    sum
}

/// Index of the first element whose bits under `mask` are all ones (a non-finite f16/bf16
/// when `mask` is the exponent field). Scans the whole slice.
#[inline]
pub fn first_all_ones(x: &[u16], mask: u16) -> Option<usize> {
    x.iter().position(|&v| v & mask == mask)
}

/// `tanh` as a 13/6 rational function on [-7.9053, 7.9053] (saturating outside), the
/// approximation Eigen and XLA use for f32. Max abs error about 1e-7 (tested against f64), and
/// branch-free: about 10x cheaper than libm's `tanhf`.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const A1: f32 = 4.893_524_6e-3;
    const A3: f32 = 6.372_619_3e-4;
    const A5: f32 = 1.485_722_4e-5;
    const A7: f32 = 5.122_297e-8;
    const A9: f32 = -8.604_672e-11;
    const A11: f32 = 2.000_188e-13;
    const A13: f32 = -2.760_768_5e-16;
    const B0: f32 = 4.893_525e-3;
    const B2: f32 = 2.268_434_7e-3;
    const B4: f32 = 1.185_347_1e-4;
    const B6: f32 = 1.198_258_4e-6;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = A13;
    p = p * x2 + A11;
    p = p * x2 + A9;
    p = p * x2 + A7;
    p = p * x2 + A5;
    p = p * x2 + A3;
    p = p * x2 + A1;
    p *= x;
    let mut q = B6;
    q = q * x2 + B4;
    q = q * x2 + B2;
    q = q * x2 + B0;
    p / q
}

/// tanh-approximate GELU (JAX `nn.gelu(approximate=True)`).
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    const SQRT_2_OVER_PI: f32 = 0.797_884_6;
    0.5 * x * (1.0 + tanh(SQRT_2_OVER_PI * (x + 0.044_715 * x * x * x)))
}

/// Applies [`gelu`] to every element.
#[inline]
pub fn gelu_in_place(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = gelu(*v);
    }
}

/// [`gelu_in_place`] on the AVX-512 kernels when `simd` is theirs (the same bits).
#[inline]
pub(crate) fn gelu_with(simd: Option<Simd>, x: &mut [f32]) {
    match simd {
        Some(Simd::Avx512(k)) => k.gelu_in_place(x),
        _ => gelu_in_place(x),
    }
}

/// LayerNorm over the whole slice: `(x - mean) / sqrt(var + eps) * gamma + beta`, two-pass
/// variance (biased, as flax).
#[inline]
pub fn layer_norm_in_place(x: &mut [f32], gamma: &[f32], beta: &[f32]) {
    let n = x.len() as f32;
    let mean = x.iter().sum::<f32>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    let inv = 1.0 / libm::sqrtf(var + LN_EPS);
    for ((v, g), b) in x.iter_mut().zip(gamma).zip(beta) {
        *v = (*v - mean) * inv * g + b;
    }
}

/// Rescales `x` to Euclidean length `sqrt(x.len())` (OGBench's length normalisation).
///
/// A zero vector stays zero instead of becoming NaN (the reference would divide by zero).
#[inline]
pub fn length_normalise(x: &mut [f32]) {
    let norm = libm::sqrtf(dot(x, x));
    let scale = libm::sqrtf(x.len() as f32) / norm.max(f32::MIN_POSITIVE);
    for v in x.iter_mut() {
        *v *= scale;
    }
}

/// Index of the first non-finite element, if any. Scans the whole slice every call.
#[inline]
pub fn first_non_finite(x: &[f32]) -> Option<usize> {
    let mut first = usize::MAX;
    for (i, v) in x.iter().enumerate().rev() {
        if !v.is_finite() {
            first = i;
        }
    }
    (first != usize::MAX).then_some(first)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;

    /// Kernel tolerance against the f64 reference, relative to the size of the terms summed.
    const TOL: f64 = 1e-6;

    #[test]
    fn tanh_matches_f64_everywhere() {
        let mut worst = 0.0f64;
        let mut x = -12.0f32;
        while x <= 12.0 {
            let e = (tanh(x) as f64 - (x as f64).tanh()).abs();
            worst = worst.max(e);
            x += 1.0e-3;
        }
        assert!(worst < 5e-7, "max abs error {worst}");
    }

    #[test]
    fn gelu_known_values() {
        // 0.5 x (1 + tanh(sqrt(2/pi)(x + 0.044715 x^3))) evaluated in f64 by hand-checked formula.
        for (x, want) in [
            (0.0f64, 0.0f64),
            (1.0, 0.841_191_990_607_743),
            (-1.0, -0.158_808_009_392_257),
            (3.0, 2.996_362_722_017_65),
            (-3.0, -0.003_637_277_982_35),
        ] {
            assert!((gelu(x as f32) as f64 - want).abs() < 1e-6, "gelu({x})");
        }
    }

    /// `convert` gives `half`'s f32 for every bit pattern of the half type `H` that is finite.
    fn exact_for_every_finite_value<H>(from_bits: fn(u16) -> H, convert: fn(u16) -> f32)
    where
        f32: From<H>,
    {
        for h in 0..=u16::MAX {
            let want = f32::from(from_bits(h));
            if want.is_finite() {
                assert_eq!(convert(h).to_bits(), want.to_bits(), "bits {h:#06x}");
            }
        }
    }

    #[test]
    fn f16_conversion_is_exact_for_every_finite_value() {
        exact_for_every_finite_value(half::f16::from_bits, f16_to_f32);
    }

    #[test]
    fn block_f16_conversion_equals_the_portable_one() {
        // Covers the F16C path when the build targets it (x86-64-v3 in this workspace).
        let finite: std::vec::Vec<u16> = (0..=u16::MAX)
            .filter(|&h| half::f16::from_bits(h).is_finite())
            .collect();
        for block in finite.chunks_exact(BLOCK) {
            let got = widen_f16(block.try_into().unwrap());
            for (g, &h) in got.iter().zip(block) {
                assert_eq!(g.to_bits(), f16_to_f32(h).to_bits(), "bits {h:#06x}");
            }
        }
    }

    #[test]
    fn bf16_conversion_is_exact_for_every_finite_value() {
        exact_for_every_finite_value(half::bf16::from_bits, bf16_to_f32);
    }

    #[test]
    fn non_finite_half_patterns_are_found() {
        let v = [0x3c00u16, 0x0001, 0x7c00, 0xfe00];
        assert_eq!(first_all_ones(&v, 0x7c00), Some(2));
        assert_eq!(first_all_ones(&v[..2], 0x7c00), None);
        assert_eq!(first_all_ones(&[0x7f80u16], 0x7f80), Some(0));
    }

    use crate::model::{Kernels, Matrix, Weights};

    /// Every kernel set this CPU runs: the generic one, and those of [`Kernels::ALL`] that
    /// detection finds, the AVX2 and AVX-VNNI sets twice (their grouped loops prefetching and
    /// not, whichever this CPU gets: the token decides by CPU vendor, family and model).
    fn kernel_sets() -> std::vec::Vec<Option<Simd>> {
        Kernels::ALL
            .into_iter()
            .filter_map(|k| {
                let simd = k.simd();
                if simd.is_none() {
                    std::eprintln!("no {k:?} on this CPU: its kernels are not tested");
                }
                simd
            })
            .flat_map(|simd| match simd {
                #[cfg(target_arch = "x86_64")]
                Some(Simd::Avx2(k)) => std::vec![
                    Some(Simd::Avx2(k.with_prefetch(false))),
                    Some(Simd::Avx2(k.with_prefetch(true))),
                ],
                #[cfg(target_arch = "x86_64")]
                Some(Simd::AvxVnni(k)) => std::vec![
                    Some(Simd::AvxVnni(k.with_prefetch(false))),
                    Some(Simd::AvxVnni(k.with_prefetch(true))),
                ],
                other => std::vec![other],
            })
            .collect()
    }

    /// `w` rounded to f16 and to bf16 bits.
    fn halves(w: &[f32]) -> (std::vec::Vec<u16>, std::vec::Vec<u16>) {
        let f16 = w.iter().map(|&v| half::f16::from_f32(v).to_bits());
        let bf16 = w.iter().map(|&v| half::bf16::from_f32(v).to_bits());
        (f16.collect(), bf16.collect())
    }

    /// `b + w . x` in f64, and the sum of its terms' magnitudes (what the tolerance scales
    /// with).
    fn f64_dot(b: f32, w: impl Iterator<Item = f64>, x: &[f32]) -> (f64, f64) {
        let (mut r, mut mag) = (b as f64, b.abs() as f64);
        for (wi, &xi) in w.zip(x) {
            r += wi * xi as f64;
            mag += (wi * xi as f64).abs();
        }
        (r, mag)
    }

    /// Shapes and values for the dense tests: `n` up to 140 covers rows shorter than one block,
    /// whole blocks and ragged tails of 16 (f32/f16) and 64 (int8, bf16) elements; `m` up to 20
    /// covers groups of 4 (int8) and 8 rows plus a remainder.
    fn dense_case() -> impl Strategy<
        Value = (
            usize,
            usize,
            std::vec::Vec<f32>,
            std::vec::Vec<f32>,
            std::vec::Vec<f32>,
        ),
    > {
        (1usize..140, 1usize..20).prop_flat_map(|(n, m)| {
            (
                Just(n),
                Just(m),
                proptest::collection::vec(-1.0f32..1.0, n * m),
                proptest::collection::vec(-1.0f32..1.0, m),
                proptest::collection::vec(-3.0f32..3.0, n),
            )
        })
    }

    /// Symmetric int8 codes of `w` (`m` rows) and their per-row scales, as the exporter makes them.
    fn int8_rows(w: &[f32], m: usize) -> (std::vec::Vec<i8>, std::vec::Vec<f32>) {
        let n = w.len() / m;
        let mut q = std::vec::Vec::new();
        let mut scale = std::vec::Vec::new();
        for row in w.chunks(n) {
            let s = row.iter().fold(1e-12f32, |a, v| a.max(v.abs())) / 127.0;
            q.extend(row.iter().map(|v| (v / s).round() as i8));
            scale.push(s);
        }
        (q, scale)
    }

    #[test]
    fn grouped_index_is_a_permutation_in_reading_order() {
        for (g, out, n) in [
            (Grouping::AVX512_BF16, 16, 64),
            (Grouping::AVX512_F16, 16, 48),
            (Grouping::AVX2_FLOAT, 14, 48),
            (Grouping::AVX2_FLOAT, 14, 42),
            (Grouping::AVX2_I8, 65, 20),
            (Grouping::AVX2_I8, 64, 7),
            (Grouping::AVX2_I8, 131, 1),
            (Grouping::AVX2_I8, 64, 512),
        ] {
            let mut seen = std::vec![false; out * n];
            for o in 0..out {
                for i in 0..n {
                    let at = g.index(o, i, n, out);
                    assert!(!seen[at], "{g:?}: ({o}, {i}) -> {at} taken twice");
                    seen[at] = true;
                }
            }
        }
        // 16 x 64 in 8-row groups of 32-value blocks: block 0 of rows 0..8, then block 1 of
        // row 0; group 1 after all of group 0.
        let (g, n) = (Grouping::AVX512_BF16, 64);
        assert_eq!(g.index(0, 31, n, 16), 31);
        assert_eq!(g.index(1, 0, n, 16), 32);
        assert_eq!(g.index(7, 31, n, 16), 8 * 32 - 1);
        assert_eq!(g.index(0, 32, n, 16), 8 * 32);
        assert_eq!(g.index(8, 0, n, 16), 8 * 64);
        // 14 x 42 in 6-row groups of 16 (two whole blocks and a 10-value tail per row): the
        // tails of a group after its blocks, rows 12 and 13 row-major after the two groups.
        let (g, n) = (Grouping::AVX2_FLOAT, 42);
        assert_eq!(g.index(1, 0, n, 14), 16);
        assert_eq!(g.index(0, 16, n, 14), 6 * 16);
        assert_eq!(g.index(0, 32, n, 14), 6 * 32);
        assert_eq!(g.index(1, 32, n, 14), 6 * 32 + 10);
        assert_eq!(g.index(5, 41, n, 14), 6 * 42 - 1);
        assert_eq!(g.index(6, 0, n, 14), 6 * 42);
        assert_eq!(g.index(12, 5, n, 14), 12 * 42 + 5);
        assert!(g.fits(512, 512) && g.fits(10, 512) && g.fits(512, 58) && !g.fits(5, 512));
        // 65 x 5 in 64-row groups in pairs across lanes: per input pair 4 slabs of 16 rows,
        // lane i of a slab rows 2p and 2p + 1 (p = LANE_PAIR[i]), one word per input, the
        // even row's byte first; the odd fifth input after the pairs, a word per lane; row 64
        // row-major after the group.
        let (g, n) = (Grouping::AVX2_I8, 5);
        assert_eq!(g.index(0, 0, n, 65), 0);
        assert_eq!(g.index(1, 0, n, 65), 1);
        assert_eq!(g.index(0, 1, n, 65), 2);
        assert_eq!(g.index(1, 1, n, 65), 3);
        assert_eq!(g.index(2, 0, n, 65), 4);
        assert_eq!(g.index(4, 0, n, 65), 16);
        assert_eq!(g.index(8, 0, n, 65), 8);
        assert_eq!(g.index(16, 0, n, 65), 32);
        assert_eq!(g.index(63, 1, n, 65), 127);
        assert_eq!(g.index(0, 2, n, 65), 128);
        assert_eq!(g.index(0, 4, n, 65), 256);
        assert_eq!(g.index(1, 4, n, 65), 257);
        assert_eq!(g.index(2, 4, n, 65), 258);
        assert_eq!(g.index(63, 4, n, 65), 64 * 5 - 1);
        assert_eq!(g.index(64, 3, n, 65), 64 * 5 + 3);
        assert!(g.fits(64, 1) && g.fits(512, 39) && !g.fits(63, 512) && !g.fits(10, 512));
        // The even rows of the groups offset by 128, the odd rows and the rest not.
        assert_eq!(g.store_i8(0, 65, -128), 0);
        assert_eq!(g.store_i8(62, 65, 127), -1);
        assert_eq!(g.store_i8(6, 65, 0), i8::MIN);
        assert_eq!(g.store_i8(1, 65, -5), -5);
        assert_eq!(g.store_i8(64, 65, -5), -5);
        assert_eq!(Grouping::AVX2_FLOAT.store_i8(0, 9, -5), -5);
        for v in i8::MIN..=i8::MAX {
            assert_eq!(g.load_i8(4, 65, g.store_i8(4, 65, v)), v);
        }
        let g = Grouping::AVX512_BF16;
        assert!(g.fits(8, 32) && g.fits(512, 512));
        assert!(!g.fits(10, 512) && !g.fits(512, 58) && !g.fits(0, 32));
    }

    /// A matrix of `out x n` that `g` takes (where it allows them, a row-major rest of up to 3
    /// rows and row tails of up to 15 values) and its weights, biases and input.
    fn grouped_case(
        g: Grouping,
    ) -> impl Strategy<
        Value = (
            usize,
            std::vec::Vec<f32>,
            std::vec::Vec<f32>,
            std::vec::Vec<f32>,
        ),
    > {
        let (rest, tail) = if g.whole {
            (0..1usize, 0..1usize)
        } else {
            (0..4, 0..16)
        };
        (1usize..=3, rest, 0usize..=4, tail)
            .prop_filter_map("no inputs", move |(groups, rest, blocks, tail)| {
                let (out, n) = (groups * g.rows + rest, blocks * g.block + tail);
                (n > 0).then_some((out, n))
            })
            .prop_flat_map(|(out, n)| {
                (
                    Just(out),
                    proptest::collection::vec(-1.0f32..1.0, out * n),
                    proptest::collection::vec(-1.0f32..1.0, out),
                    proptest::collection::vec(-2.0f32..2.0, n),
                )
            })
    }

    /// `rows` (`out x n`, row-major) permuted into the layout `g`.
    fn grouped<T: Copy + Default>(g: Grouping, rows: &[T], out: usize) -> std::vec::Vec<T> {
        let n = rows.len() / out;
        let mut v = std::vec![T::default(); rows.len()];
        for o in 0..out {
            for i in 0..n {
                v[g.index(o, i, n, out)] = rows[o * n + i];
            }
        }
        v
    }

    /// int8 rows `q` (`out x n`, row-major) as `load_into` stores them in the layout `g`:
    /// [`grouped`], each weight as [`Grouping::store_i8`] stores it.
    fn grouped_i8(g: Grouping, q: &[i8], out: usize) -> std::vec::Vec<i8> {
        let n = q.len() / out;
        let stored: std::vec::Vec<i8> =
            (0..q.len()).map(|k| g.store_i8(k / n, out, q[k])).collect();
        grouped(g, &stored, out)
    }

    #[test]
    fn grouped_tails_read_past_a_row_are_masked_to_the_zero_padding() {
        // 12 rows of 17 inputs: one block and a one-value tail per row, so a kernel that loads
        // a whole block at a row's tail reads the next rows' tails. Every product is a negative
        // number too small for f32, -0, so each partial sum is -0 unless a +0 joins it: the
        // zero-padded tail lanes of the row-major kernels add +0 (and the generic tail sum is
        // +0), the next rows' weights times the zero-padded input would add -0, and with a -0
        // bias the two give +0 and -0.
        let (out, n) = (12, 17);
        let b = [-0.0f32; 12];
        let g = Grouping::AVX2_FLOAT;
        let f32s = std::vec![-1e-30f32; out * n];
        let bf16s = std::vec![half::bf16::from_f32(-1e-30).to_bits(); out * n];
        let f16s = std::vec![0x8001u16; out * n];
        for (rows, stored, x) in [
            (Weights::F32(&f32s), Weights::F32(&f32s), 1e-30f32),
            (Weights::Bf16(&bf16s), Weights::Bf16(&bf16s), 1e-30),
            (Weights::F16(&f16s), Weights::F16(&f16s), 1e-38),
        ] {
            let x = [x; 17];
            for k in kernel_sets() {
                let (mut want, mut got) = ([0.0f32; 12], [0.0f32; 12]);
                rows.dense(k, &b, &x, &mut want);
                Matrix {
                    values: stored,
                    layout: Layout::Grouped(g),
                }
                .dense(k, &b, &x, &mut got);
                // The AVX-512 row-major kernels read a row's tail as its last whole block, the
                // overlap zeroed in `x`, and those lanes add w * +0 = -0 here: for them the case
                // gives -0 whatever the layout, and only the equality below says something.
                if !matches!(k, Some(Simd::Avx512(_))) {
                    assert_eq!(want.map(f32::to_bits), [0; 12], "{k:?} {rows:?}: row-major");
                }
                assert_eq!(
                    got.map(f32::to_bits),
                    want.map(f32::to_bits),
                    "{k:?} {rows:?}"
                );
            }
        }
    }

    proptest! {
        #[test]
        fn grouped_storage_gives_the_row_major_bits_on_every_kernel_set(
            (g, (out, w, b, x)) in proptest::sample::select(std::vec![
                Grouping::AVX512_BF16,
                Grouping::AVX512_F16,
                Grouping::AVX2_FLOAT,
                Grouping::AVX2_I8,
            ])
            .prop_flat_map(|g| (Just(g), grouped_case(g)))
        ) {
            let (f16, bf16) = halves(&w);
            let (q, scale) = int8_rows(&w, out);
            let (gw, gf16, gbf16, gq) = (
                grouped(g, &w, out),
                grouped(g, &f16, out),
                grouped(g, &bf16, out),
                grouped_i8(g, &q, out),
            );
            let layout = Layout::Grouped(g);
            for k in kernel_sets() {
                for (rows, stored) in [
                    (Weights::F32(&w), Weights::F32(&gw)),
                    (Weights::F16(&f16), Weights::F16(&gf16)),
                    (Weights::Bf16(&bf16), Weights::Bf16(&gbf16)),
                    (Weights::I8 { q: &q, scale: &scale }, Weights::I8 { q: &gq, scale: &scale }),
                ] {
                    let (mut want, mut got) = (std::vec![0.0f32; out], std::vec![0.0f32; out]);
                    rows.dense(k, &b, &x, &mut want);
                    Matrix { values: stored, layout }.dense(k, &b, &x, &mut got);
                    for o in 0..out {
                        prop_assert_eq!(got[o].to_bits(), want[o].to_bits(), "{:?} {:?} {:?} row {}", g, k, rows, o);
                    }
                }
            }
        }

        #[test]
        #[cfg(target_arch = "aarch64")]
        fn neon_kernels_give_the_portable_bits((n, m, w, b, x) in dense_case()) {
            // Bit for bit, every dtype: the NEON kernels do the portable arithmetic per row.
            let neon = Some(Simd::Neon(Neon::detect().expect("aarch64 Linux builds target NEON")));
            let (f16, bf16) = halves(&w);
            let (q, scale) = int8_rows(&w, m);
            let _ = n;
            for weights in [
                Weights::F32(&w),
                Weights::F16(&f16),
                Weights::Bf16(&bf16),
                Weights::I8 { q: &q, scale: &scale },
            ] {
                let (mut want, mut got) = ([0.0f32; 20], [0.0f32; 20]);
                weights.dense(None, &b, &x, &mut want[..m]);
                weights.dense(neon, &b, &x, &mut got[..m]);
                for o in 0..m {
                    prop_assert_eq!(got[o].to_bits(), want[o].to_bits(), "{:?} row {}", weights, o);
                }
            }
        }

        #[test]
        fn dense_matches_f64_on_the_stored_values((n, m, w, b, x) in dense_case()) {
            // Each float kernel against an f64 dot over the values its dtype actually stores.
            let (f16, bf16) = halves(&w);
            // Widened by `half`, not by the conversions under test.
            let exact: std::vec::Vec<f64> = w.iter().map(|&v| v as f64).collect();
            let f16_values: std::vec::Vec<f64> = f16.iter().map(|&h| f32::from(half::f16::from_bits(h)) as f64).collect();
            let bf16_values: std::vec::Vec<f64> = bf16.iter().map(|&h| f32::from(half::bf16::from_bits(h)) as f64).collect();
            for k in kernel_sets() {
                for (dtype, weights, values) in [
                    ("f32", Weights::F32(&w), &exact),
                    ("f16", Weights::F16(&f16), &f16_values),
                    ("bf16", Weights::Bf16(&bf16), &bf16_values),
                ] {
                    let mut y = [0.0f32; 20];
                    weights.dense(k, &b, &x, &mut y[..m]);
                    for o in 0..m {
                        let (r, mag) = f64_dot(b[o], values[o * n..(o + 1) * n].iter().copied(), &x);
                        prop_assert!((y[o] as f64 - r).abs() <= TOL * mag.max(1.0), "{k:?} {dtype} row {o}: {} vs {r}", y[o]);
                    }
                }
            }
        }

        #[test]
        fn int8_dense_is_the_exact_integer_sum_on_every_kernel_set((n, m, w, b, x) in dense_case()) {
            // Reference: the quantised input's codes, an i64 dot product, the same final
            // multiply-add. Bit for bit, whichever kernels ran.
            let (q, scale) = int8_rows(&w, m);
            let mut codes = std::vec![0i16; n];
            let s_x = quantise_activations(&x, &mut codes);
            for k in kernel_sets() {
                let mut y = [0.0f32; 20];
                Weights::I8 { q: &q, scale: &scale }.dense(k, &b, &x, &mut y[..m]);
                for o in 0..m {
                    let sum: i64 = (0..n).map(|i| q[o * n + i] as i64 * codes[i] as i64).sum();
                    let want = sum as f32 * (s_x * scale[o]) + b[o];
                    prop_assert_eq!(y[o].to_bits(), want.to_bits(), "{:?} row {}: {} vs {}", k, o, y[o], want);
                }
            }
        }

        #[test]
        fn int8_dense_matches_f64_on_the_stored_weights((n, m, w, b, x) in dense_case()) {
            // Against the unquantised input: the only error beyond f32 rounding is the input's
            // 16-bit quantisation, about half a step (max |x| / code max) per element (0.533
            // steps at most with the rounding of the largest codes, as tested below).
            let (q, scale) = int8_rows(&w, m);
            let step = x.iter().fold(0.0f32, |a, v| a.max(v.abs())) as f64 / activation_code_max(n) as f64;
            for k in kernel_sets() {
                let mut y = [0.0f32; 20];
                Weights::I8 { q: &q, scale: &scale }.dense(k, &b, &x, &mut y[..m]);
                for o in 0..m {
                    let row = || q[o * n..(o + 1) * n].iter().map(|&c| scale[o] as f64 * c as f64);
                    let (r, mag) = f64_dot(b[o], row(), &x);
                    let wsum: f64 = row().map(f64::abs).sum();
                    let bound = TOL * mag.max(1.0) + wsum * step * 0.533;
                    prop_assert!((y[o] as f64 - r).abs() <= bound, "{k:?} row {o}: {} vs {r} (bound {bound})", y[o]);
                }
            }
        }

        #[test]
        fn activations_round_to_the_nearest_code(x in proptest::collection::vec(-1e3f32..1e3, 1..1025)) {
            let n = x.len();
            let qmax = activation_code_max(n);
            let mut codes = std::vec![0i16; n];
            let s = quantise_activations(&x, &mut codes) as f64;
            let amax = x.iter().fold(0.0f32, |a, v| a.max(v.abs()));
            for (i, (&c, &v)) in codes.iter().zip(&x).enumerate() {
                prop_assert!((c as i32).abs() <= qmax, "{i}: code {c} over {qmax}");
                // Half a step, plus the f32 rounding of `x * (1 / s)` (a few ulps of the code).
                let bound = s * (0.5 + 1e-6 * (c as f64).abs());
                prop_assert!((v as f64 - s * c as f64).abs() <= bound, "{i}: {v} -> {c} x {s}");
                if v.abs() == amax && amax > 0.0 {
                    prop_assert_eq!((c as i32).abs(), qmax);
                }
            }
        }
    }

    proptest! {
        #[test]
        fn layer_norm_matches_f64(x in proptest::collection::vec(-50.0f32..50.0, 2..300)) {
            let n = x.len();
            let g: std::vec::Vec<f32> = (0..n).map(|i| 0.5 + i as f32 / n as f32).collect();
            let b: std::vec::Vec<f32> = (0..n).map(|i| i as f32 * 0.01 - 1.0).collect();
            let mut y = x.clone();
            layer_norm_in_place(&mut y, &g, &b);
            let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
            let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
            for i in 0..n {
                let r = (x[i] as f64 - mean) / (var + 1e-6).sqrt() * g[i] as f64 + b[i] as f64;
                prop_assert!((y[i] as f64 - r).abs() < 1e-4, "{i}: {} vs {r}", y[i]);
            }
        }

        #[test]
        fn length_normalise_gives_sqrt_dim(x in proptest::collection::vec(-10.0f32..10.0, 1..64)) {
            prop_assume!(x.iter().any(|v| v.abs() > 1e-3));
            let mut y = x.clone();
            length_normalise(&mut y);
            let norm = y.iter().map(|&v| (v as f64).powi(2)).sum::<f64>().sqrt();
            prop_assert!((norm - (x.len() as f64).sqrt()).abs() < 1e-4);
        }
    }

    #[test]
    fn int8_sums_cannot_overflow_at_the_widest_layer() {
        // Every weight -128 against a constant input at the widest layer: the largest integer
        // sum the loader's bounds allow, which must stay below i32::MAX.
        let n = MAX_WIDTH;
        let q = std::vec![-128i8; n * 9];
        let scale = [0.5f32; 9];
        let b = [0.0f32; 9];
        for x0 in [-1.0f32, 1.0] {
            let x = std::vec![x0; n];
            for k in kernel_sets() {
                let mut y = [0.0f32; 9];
                Weights::I8 {
                    q: &q,
                    scale: &scale,
                }
                .dense(k, &b, &x, &mut y);
                for v in y {
                    let want = -128.0 * 0.5 * n as f64 * x0 as f64;
                    assert!(
                        (v as f64 - want).abs() <= 1e-6 * want.abs(),
                        "{k:?}: {v} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn int8_row_pairs_give_the_row_major_bits_at_the_extremes() {
        // The grouped AVX2 layout reads two rows per word and takes 256 times the odd row's
        // sum and an offset off the even row's, modulo 2^32: at the widest layer, with weights
        // at both ends of the loader's range and codes at +-qmax, those word sums wrap, and
        // every row must still come out with the row-major bits. 128 rows: two groups; 131: a
        // row-major rest too; 511 inputs: an odd last input.
        const OUT: usize = 131;
        let b = [0.25f32; OUT];
        let scale: std::vec::Vec<f32> = (0..OUT).map(|o| 0.5 + o as f32 / 256.0).collect();
        let g = Grouping::AVX2_I8;
        for (out, n) in [(128, MAX_WIDTH), (131, MAX_WIDTH), (128, 511), (131, 510)] {
            let (b, scale) = (&b[..out], &scale[..out]);
            let patterns: [fn(usize, usize) -> i8; 4] = [
                |_, _| -128,
                |o, _| if o % 2 == 0 { 127 } else { -128 },
                |o, _| if o % 2 == 0 { -128 } else { 127 },
                |o, i| [-128, 127, -127, 0, 1][(o * 7 + i * 3) % 5],
            ];
            for pattern in patterns {
                let q: std::vec::Vec<i8> = (0..out * n).map(|k| pattern(k / n, k % n)).collect();
                let stored = grouped_i8(g, &q, out);
                for x in [
                    std::vec![1.0f32; n],
                    std::vec![-1.0f32; n],
                    (0..n)
                        .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
                        .collect(),
                ] {
                    for k in kernel_sets() {
                        let (mut want, mut got) = ([0.0f32; OUT], [0.0f32; OUT]);
                        let rows = Weights::I8 { q: &q, scale };
                        rows.dense(k, b, &x, &mut want[..out]);
                        Matrix {
                            values: Weights::I8 { q: &stored, scale },
                            layout: Layout::Grouped(g),
                        }
                        .dense(k, b, &x, &mut got[..out]);
                        let bits = |v: [f32; OUT]| v.map(f32::to_bits);
                        assert_eq!(bits(got), bits(want), "{k:?}: {out} x {n}");
                    }
                }
            }
        }
    }

    #[test]
    fn int8_groups_the_avx2_loop_refuses_are_gathered_row_by_row() {
        // Storage one byte short of the layout (which `load_into` never makes): the AVX2 loop
        // takes no group, each row is gathered back with the missing byte as 0, and the rows
        // come out as those of a row-major matrix with that weight 0.
        let (out, n) = (64, 5);
        let q: std::vec::Vec<i8> = (0..out * n).map(|k| (k * 37 % 255) as i8).collect();
        let (scale, b) = ([0.01f32; 64], [0.5f32; 64]);
        let x = [0.3f32, -1.0, 2.0, 0.7, -0.2];
        let g = Grouping::AVX2_I8;
        let stored = grouped_i8(g, &q, out);
        let last = (0..out * n).find(|&k| g.index(k / n, k % n, n, out) == out * n - 1);
        let mut zeroed = q.clone();
        zeroed[last.unwrap()] = 0;
        let avx2 = kernel_sets()
            .into_iter()
            .filter(|k| matches!(k, Some(Simd::Avx2(_) | Simd::AvxVnni(_))));
        for k in avx2 {
            let (mut want, mut got) = ([0.0f32; 64], [0.0f32; 64]);
            Weights::I8 {
                q: &zeroed,
                scale: &scale,
            }
            .dense(k, &b, &x, &mut want);
            Matrix {
                values: Weights::I8 {
                    q: &stored[..out * n - 1],
                    scale: &scale,
                },
                layout: Layout::Grouped(g),
            }
            .dense(k, &b, &x, &mut got);
            assert_eq!(got.map(f32::to_bits), want.map(f32::to_bits), "{k:?}");
        }
    }

    #[test]
    fn gelu_is_the_same_bits_on_every_kernel_set() {
        // Every 97th f32 bit pattern of both signs (finite ones), through both loops.
        let x: std::vec::Vec<f32> = (0..u32::MAX / 97)
            .map(|i| f32::from_bits(i.wrapping_mul(97)))
            .filter(|v| v.is_finite())
            .collect();
        let mut want = x.clone();
        gelu_in_place(&mut want);
        for k in kernel_sets() {
            let mut got = x.clone();
            gelu_with(k, &mut got);
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(g.to_bits(), w.to_bits(), "{k:?}: gelu({})", x[i]);
            }
        }
    }

    #[test]
    fn all_zero_input_quantises_to_zero() {
        let mut c = [1i16; 40];
        let s = quantise_activations(&[0.0; 40], &mut c);
        assert!(s.is_finite() && c.iter().all(|&v| v == 0));
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn run_time_detection_agrees_with_std() {
        let std_says =
            std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bw");
        assert_eq!(Avx512::detect().is_some(), std_says);
        let std_says = std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma")
            && std::is_x86_feature_detected!("avxvnni");
        assert_eq!(AvxVnni::detect().is_some(), std_says);
    }

    #[test]
    fn zero_vector_stays_finite() {
        let mut z = [0.0f32; 10];
        length_normalise(&mut z);
        assert!(z.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn finds_first_non_finite() {
        assert_eq!(first_non_finite(&[1.0, 2.0]), None);
        assert_eq!(first_non_finite(&[1.0, f32::NAN, f32::INFINITY]), Some(1));
        assert_eq!(first_non_finite(&[f32::NEG_INFINITY]), Some(0));
    }
}
