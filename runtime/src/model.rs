//! A validated model: the blob's header plus typed views of every weight tensor.

use heapless::Vec;

use crate::blob::{self, DType, Header, LayerSpec, MAX_DIM, MAX_LAYERS, MAX_WIDTH, TensorRef};
use crate::error::LoadError;
use crate::kernels::{self, Avx2, Avx512, AvxVnni, Grouping, Layout, Neon, NeonDot, Simd};
use crate::names::{Net, Param};

/// The values of a weight matrix `[out][in]` in its stored dtype (row-major unless a
/// [`Matrix`] says otherwise).
#[derive(Clone, Copy, Debug)]
pub(crate) enum Weights<'a> {
    F32(&'a [f32]),
    /// IEEE binary16 bit patterns.
    F16(&'a [u16]),
    /// bfloat16 bit patterns.
    Bf16(&'a [u16]),
    /// Symmetric int8 with one f32 scale per output row.
    I8 {
        q: &'a [i8],
        scale: &'a [f32],
    },
}

impl Weights<'_> {
    /// Elements (`out * in`).
    pub(crate) fn len(&self) -> usize {
        match self {
            Weights::F32(w) => w.len(),
            Weights::F16(w) | Weights::Bf16(w) => w.len(),
            Weights::I8 { q, .. } => q.len(),
        }
    }

    /// The dtype of the values.
    fn dtype(&self) -> DType {
        match self {
            Weights::F32(_) => DType::F32,
            Weights::F16(_) => DType::F16,
            Weights::Bf16(_) => DType::BF16,
            Weights::I8 { .. } => DType::I8,
        }
    }

    /// Bytes stored (int8: codes and row scales).
    pub(crate) fn bytes(&self) -> usize {
        match self {
            Weights::F32(w) => 4 * w.len(),
            Weights::F16(w) | Weights::Bf16(w) => 2 * w.len(),
            Weights::I8 { q, scale } => q.len() + 4 * scale.len(),
        }
    }

    /// Byte offsets `(start, end)` of the matrix (int8: its codes) from address `base`.
    fn span(&self, base: usize) -> (usize, usize) {
        let p = match *self {
            Weights::F32(v) => v.as_ptr() as usize,
            Weights::F16(v) | Weights::Bf16(v) => v.as_ptr() as usize,
            Weights::I8 { q, .. } => q.as_ptr() as usize,
        };
        let bytes = match *self {
            Weights::I8 { q, .. } => q.len(),
            _ => self.bytes(),
        };
        (p - base, p - base + bytes)
    }

    /// Output rows `r0..r1` of a row-major matrix with `n` inputs (`r0 <= r1 <= out`).
    #[cfg(feature = "two-core")]
    fn rows(&self, r0: usize, r1: usize, n: usize) -> Self {
        let (a, b) = (r0 * n, r1 * n);
        match *self {
            Weights::F32(w) => Weights::F32(&w[a..b]),
            Weights::F16(w) => Weights::F16(&w[a..b]),
            Weights::Bf16(w) => Weights::Bf16(&w[a..b]),
            Weights::I8 { q, scale } => Weights::I8 {
                q: &q[a..b],
                scale: &scale[r0..r1],
            },
        }
    }

    /// `y = W x + b` for a row-major matrix in this dtype's kernel, on the run-time kernel set
    /// `simd` where it has one for the dtype, else the generic one.
    #[inline]
    // A token of another architecture is uninhabited, so its arms cannot run.
    #[allow(unreachable_code)]
    pub(crate) fn dense(&self, simd: Option<Simd>, b: &[f32], x: &[f32], y: &mut [f32]) {
        match (simd, *self) {
            (Some(Simd::Avx512(k)), Weights::F32(w)) => k.dense(w, b, x, y),
            (Some(Simd::Avx512(k)), Weights::F16(w)) => k.dense_f16(w, b, x, y),
            (Some(Simd::Avx512(k)), Weights::Bf16(w)) => k.dense_bf16(w, b, x, y),
            (Some(Simd::Avx512(k)), Weights::I8 { q, scale }) => k.dense_i8(q, scale, b, x, y),
            (Some(Simd::AvxVnni(k)), Weights::I8 { q, scale }) => k.dense_i8(q, scale, b, x, y),
            (Some(Simd::AvxVnni(k)), w) => w.dense(Some(Simd::Avx2(k.avx2())), b, x, y),
            (Some(Simd::NeonDot(k)), Weights::I8 { q, scale }) => k.dense_i8(q, scale, b, x, y),
            (Some(Simd::NeonDot(k)), w) => w.dense(Some(Simd::Neon(k.neon())), b, x, y),
            (Some(Simd::Avx2(k)), Weights::F32(w)) => k.dense(w, b, x, y),
            (Some(Simd::Avx2(k)), Weights::F16(w)) => k.dense_f16(w, b, x, y),
            (Some(Simd::Avx2(k)), Weights::Bf16(w)) => k.dense_bf16(w, b, x, y),
            (Some(Simd::Avx2(k)), Weights::I8 { q, scale }) => k.dense_i8(q, scale, b, x, y),
            (Some(Simd::Neon(k)), Weights::F32(w)) => k.dense(w, b, x, y),
            (Some(Simd::Neon(k)), Weights::F16(w)) => k.dense_f16(w, b, x, y),
            (Some(Simd::Neon(k)), Weights::Bf16(w)) => k.dense_bf16(w, b, x, y),
            (Some(Simd::Neon(k)), Weights::I8 { q, scale }) => k.dense_i8(q, scale, b, x, y),
            (_, Weights::F32(w)) => kernels::dense(w, b, x, y),
            (_, Weights::F16(w)) => kernels::dense_f16(w, b, x, y),
            (_, Weights::Bf16(w)) => kernels::dense_bf16(w, b, x, y),
            (_, Weights::I8 { q, scale }) => kernels::dense_i8(q, scale, b, x, y),
        }
    }
}

/// A matrix that [`Model::load_into`] stores grouped: byte offset of its values from the
/// storage's start, shape, dtype and layout.
#[derive(Clone, Copy, Debug)]
struct GroupedMatrix {
    start: usize,
    out: usize,
    n: usize,
    dtype: DType,
    grouping: Grouping,
}

/// A weight matrix: its values and where they lie ([`Layout`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Matrix<'a> {
    pub(crate) values: Weights<'a>,
    pub(crate) layout: Layout,
}

impl<'a> Matrix<'a> {
    /// Output rows `r0..r1` of a matrix with `n` inputs (`r0 <= r1 <= out`; for a grouped
    /// matrix `r0` on a group boundary and `r1` too or at `out`, see [`Matrix::granule`]). The
    /// rows of a grouped matrix from a group boundary to `out` are the same layout for
    /// `out - r0` rows, since `out - r0` leaves the same rest.
    #[cfg(feature = "two-core")]
    pub(crate) fn rows(&self, r0: usize, r1: usize, n: usize) -> Self {
        debug_assert!(r0.is_multiple_of(self.granule()));
        Matrix {
            values: self.values.rows(r0, r1, n),
            layout: self.layout,
        }
    }

    /// The row count that [`Matrix::rows`] may split at multiples of.
    #[cfg(feature = "two-core")]
    pub(crate) fn granule(&self) -> usize {
        match self.layout {
            Layout::RowMajor => 1,
            Layout::Grouped(g) => g.rows,
        }
    }

    /// `y = W x + b`: the row-major kernels ([`Weights::dense`]), or the kernel of `simd` for
    /// this layout, or (a kernel set switched to after loading, or a layout forced in tests)
    /// each row copied out to row-major order and run by the row-major kernel, which gives each
    /// row the same bits whichever rows it is computed with.
    #[inline]
    // A token of another architecture is uninhabited, so its arms cannot run.
    #[allow(unreachable_code)]
    pub(crate) fn dense(&self, simd: Option<Simd>, b: &[f32], x: &[f32], y: &mut [f32]) {
        let Layout::Grouped(g) = self.layout else {
            return self.values.dense(simd, b, x, y);
        };
        match (simd, self.values) {
            (Some(Simd::Avx512(k)), Weights::Bf16(w)) if g == Grouping::AVX512_BF16 => {
                k.dense_bf16_grouped(w, b, x, y)
            }
            (Some(Simd::Avx512(k)), Weights::F16(w)) if g == Grouping::AVX512_F16 => {
                k.dense_f16_grouped(w, b, x, y)
            }
            (Some(Simd::AvxVnni(k)), Weights::I8 { q, scale }) if g == Grouping::AVX2_I8 => {
                k.dense_i8_grouped(q, scale, b, x, y)
            }
            (
                Some(Simd::AvxVnni(k)),
                w @ (Weights::F32(_) | Weights::F16(_) | Weights::Bf16(_)),
            ) => Matrix {
                values: w,
                layout: self.layout,
            }
            .dense(Some(Simd::Avx2(k.avx2())), b, x, y),
            (Some(Simd::Avx2(k)), Weights::F32(w)) if g == Grouping::AVX2_FLOAT => {
                k.dense_grouped(w, b, x, y)
            }
            (Some(Simd::Avx2(k)), Weights::F16(w)) if g == Grouping::AVX2_FLOAT => {
                k.dense_f16_grouped(w, b, x, y)
            }
            (Some(Simd::Avx2(k)), Weights::Bf16(w)) if g == Grouping::AVX2_FLOAT => {
                k.dense_bf16_grouped(w, b, x, y)
            }
            (Some(Simd::Avx2(k)), Weights::I8 { q, scale }) if g == Grouping::AVX2_I8 => {
                k.dense_i8_grouped(q, scale, b, x, y)
            }
            (_, values) => dense_row_by_row(simd, values, g, b, x, y),
        }
    }
}

/// [`Matrix::dense`] of a grouped matrix one row at a time: row `o` gathered into a row-major
/// buffer on the stack and run by the row-major kernel. Slow (an int8 row requantises the
/// input), but the same bits as the row-major matrix on every kernel set.
#[inline(never)]
fn dense_row_by_row(
    simd: Option<Simd>,
    values: Weights<'_>,
    g: Grouping,
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
) {
    let (n, out) = (x.len(), y.len());
    fn gather<T: Copy + Default>(
        w: &[T],
        g: Grouping,
        o: usize,
        n: usize,
        out: usize,
    ) -> [T; MAX_WIDTH] {
        let mut row = [T::default(); MAX_WIDTH];
        for (i, v) in row.iter_mut().enumerate().take(n) {
            *v = w[g.index(o, i, n, out)];
        }
        row
    }
    for o in 0..out {
        let (bo, yo) = (&b[o..o + 1], &mut y[o..o + 1]);
        match values {
            Weights::F32(w) => Weights::F32(&gather(w, g, o, n, out)[..n]).dense(simd, bo, x, yo),
            Weights::F16(w) => Weights::F16(&gather(w, g, o, n, out)[..n]).dense(simd, bo, x, yo),
            Weights::Bf16(w) => Weights::Bf16(&gather(w, g, o, n, out)[..n]).dense(simd, bo, x, yo),
            Weights::I8 { q, scale } => Weights::I8 {
                q: &gather(q, g, o, n, out).map(|v| g.load_i8(o, out, v))[..n],
                scale: &scale[o..o + 1],
            }
            .dense(simd, bo, x, yo),
        }
    }
}

/// One dense layer, ready for the kernels.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Layer<'a> {
    pub(crate) in_dim: usize,
    pub(crate) out_dim: usize,
    pub(crate) weight: Matrix<'a>,
    pub(crate) bias: &'a [f32],
    pub(crate) layer_norm: Option<(&'a [f32], &'a [f32])>,
}

impl Layer<'_> {
    /// Byte spans, from address `base`, of every tensor the layer reads.
    fn spans(&self, base: usize) -> Vec<(usize, usize), 5> {
        let floats = |t: &[f32]| {
            let p = t.as_ptr() as usize - base;
            (p, p + 4 * t.len())
        };
        // At most weight, bias, gamma, beta and int8 scales: the capacity, so no push fails.
        let mut spans = Vec::new();
        let _ = spans.push(self.weight.values.span(base));
        let _ = spans.push(floats(self.bias));
        if let Some((g, b)) = self.layer_norm {
            let _ = spans.push(floats(g));
            let _ = spans.push(floats(b));
        }
        if let Weights::I8 { scale, .. } = self.weight.values {
            let _ = spans.push(floats(scale));
        }
        spans
    }
}

/// One network's layers.
#[derive(Clone, Debug)]
pub(crate) struct Network<'a> {
    pub(crate) input_dim: usize,
    pub(crate) layers: Vec<Layer<'a>, MAX_LAYERS>,
    /// The run-time kernel set when the model uses one ([`Kernels::Avx512`],
    /// [`Kernels::AvxVnni`], [`Kernels::Avx2`]).
    pub(crate) simd: Option<Simd>,
}

impl Network<'_> {
    pub(crate) fn output_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.out_dim)
    }
}

/// The dense kernels a model runs on. Every set computes the same function to within float
/// rounding (int8: bit for bit); they differ in speed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernels {
    /// The build's own code: portable Rust, with the AVX2 / FMA / F16C paths when the build
    /// targets them (this workspace builds for x86-64-v3), scalar on Cortex-M.
    Generic,
    /// AVX-512 F + BW (and VNNI for int8 when present), chosen at run time: what
    /// [`Model::from_bytes`] picks on x86_64 CPUs that have it, whatever the build targets.
    Avx512,
    /// AVX-VNNI for int8 layers, the AVX2 kernels for the other dtypes: what
    /// [`Model::from_bytes`] picks on x86_64 CPUs that have it but not AVX-512.
    AvxVnni,
    /// AVX2 + FMA + F16C for every dtype, chosen at run time: what [`Model::from_bytes`] picks
    /// on x86_64 CPUs with neither AVX-512 nor AVX-VNNI (AMD Zen 1 to 4, older Intel cores).
    Avx2,
    /// The dot-product extension (`sdot`) for int8 layers, the NEON kernels for the other
    /// dtypes: what [`Model::from_bytes`] picks on aarch64 CPUs that have it (Armv8.2 DotProd:
    /// Cortex-A55 and A76 on, Neoverse, Apple), detected at run time with the `std` feature
    /// and taken from the build's target features without it.
    NeonDot,
    /// NEON for every dtype on aarch64, the same bits as [`Kernels::Generic`]: what
    /// [`Model::from_bytes`] picks on aarch64 builds that target NEON (all Linux ones) when the
    /// CPU has no DotProd.
    Neon,
}

impl Kernels {
    /// The grouped layout this set's kernels read fastest for `dtype`, if any
    /// ([`Model::load_into`] stores the matrices that fit it so).
    pub(crate) fn grouping(self, dtype: DType) -> Option<Grouping> {
        match (self, dtype) {
            (Kernels::Avx512, DType::BF16) => Some(Grouping::AVX512_BF16),
            (Kernels::Avx512, DType::F16) => Some(Grouping::AVX512_F16),
            (Kernels::Avx2 | Kernels::AvxVnni, DType::F32 | DType::F16 | DType::BF16) => {
                Some(Grouping::AVX2_FLOAT)
            }
            (Kernels::Avx2 | Kernels::AvxVnni, DType::I8) => Some(Grouping::AVX2_I8),
            _ => None,
        }
    }

    /// The fastest set this CPU runs (cpuid; call once, not per step: in a VM cpuid traps).
    pub fn best() -> Kernels {
        Kernels::ALL[1..]
            .iter()
            .copied()
            .find(|k| k.available())
            .unwrap_or(Kernels::Generic)
    }

    /// Every kernel set, whether or not this CPU runs it: the generic one, then the run-time
    /// ones fastest first (the order [`Kernels::best`] tries them in).
    pub const ALL: [Kernels; 6] = [
        Kernels::Generic,
        Kernels::Avx512,
        Kernels::AvxVnni,
        Kernels::Avx2,
        Kernels::NeonDot,
        Kernels::Neon,
    ];

    /// Lower-case name for logs and benches: `generic`, `avx512`, `avxvnni`, `avx2`, `neondot`,
    /// `neon`.
    pub fn name(self) -> &'static str {
        match self {
            Kernels::Generic => "generic",
            Kernels::Avx512 => "avx512",
            Kernels::AvxVnni => "avxvnni",
            Kernels::Avx2 => "avx2",
            Kernels::NeonDot => "neondot",
            Kernels::Neon => "neon",
        }
    }

    /// Whether this CPU runs the set (cpuid; the generic set runs everywhere).
    pub fn available(self) -> bool {
        self.simd().is_some()
    }

    /// The set's token from detection (`Some(None)` for the generic set, which needs none);
    /// `None` when this CPU cannot run it.
    pub(crate) fn simd(self) -> Option<Option<Simd>> {
        Some(match self {
            Kernels::Generic => None,
            Kernels::Avx512 => Some(Simd::Avx512(Avx512::detect()?)),
            Kernels::AvxVnni => Some(Simd::AvxVnni(AvxVnni::detect()?)),
            Kernels::Avx2 => Some(Simd::Avx2(Avx2::detect()?)),
            Kernels::NeonDot => Some(Simd::NeonDot(NeonDot::detect()?)),
            Kernels::Neon => Some(Simd::Neon(Neon::detect()?)),
        })
    }
}

/// `generic`, `avx512`, `avxvnni`, `avx2`, `neondot`, `neon`, or `best` for [`Kernels::best`] (what command-line flags
/// take).
impl core::str::FromStr for Kernels {
    type Err = &'static str;

    fn from_str(s: &str) -> Result<Kernels, Self::Err> {
        match s {
            "best" => Ok(Kernels::best()),
            "generic" => Ok(Kernels::Generic),
            "avx512" => Ok(Kernels::Avx512),
            "avxvnni" => Ok(Kernels::AvxVnni),
            "avx2" => Ok(Kernels::Avx2),
            "neondot" => Ok(Kernels::NeonDot),
            "neon" => Ok(Kernels::Neon),
            _ => Err("expected one of best, generic, avx512, avxvnni, avx2, neondot, neon"),
        }
    }
}

impl core::fmt::Display for Kernels {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the policy networks of a model are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PolicyKind {
    /// `high_actor` picks a subgoal, `low_actor` acts towards it (LAVL, HIQL).
    Hierarchical,
    /// One `actor` acts towards the goal (GCIVL).
    Flat,
}

/// A loaded, validated model. Borrows its weights from the blob (zero-copy) or from
/// caller-provided storage; holds no heap memory.
#[derive(Clone, Debug)]
pub struct Model<'a> {
    header: Header,
    kind: PolicyKind,
    nets: [Option<Network<'a>>; 6],
    crc: u32,
}

fn net_slot(net: Net) -> usize {
    match net {
        Net::HighActor => 0,
        Net::LowActor => 1,
        Net::Actor => 2,
        Net::Rep => 3,
        Net::ValueState => 4,
        Net::ValueGoal => 5,
    }
}

fn check_dim(field: &'static str, v: u16, allow_zero: bool) -> Result<usize, LoadError> {
    let v = v as usize;
    if v > MAX_DIM {
        return Err(LoadError::Capacity {
            field,
            max: MAX_DIM,
            found: v,
        });
    }
    if v == 0 && !allow_zero {
        return Err(LoadError::BadField {
            field,
            expected: "a dimension of at least 1",
        });
    }
    Ok(v)
}

impl<'a> Model<'a> {
    /// Loads a blob without copying: the weights are read in place.
    ///
    /// The weight section must be 4-byte aligned in memory, which [`crate::include_model!`] and
    /// any allocation of `u32`/`f32` guarantee. Otherwise use [`Model::load_into`].
    #[cfg(target_endian = "little")]
    pub fn from_bytes(blob: &'a [u8]) -> Result<Model<'a>, LoadError> {
        let raw = blob::parse(blob)?;
        let required = core::mem::align_of::<f32>();
        let data: &'a [f32] = match bytemuck::try_cast_slice(&raw.data[..raw.data.len() / 4 * 4]) {
            Ok(d) => d,
            Err(_) => {
                return Err(LoadError::UnalignedBuffer {
                    required,
                    found: raw.data.as_ptr() as usize % required,
                });
            }
        };
        Self::build(raw.header, raw.crc, raw.data.len(), data)
    }

    /// The number of f32 slots that [`Model::load_into`] needs for this blob: the weight
    /// section plus [`Model::ALIGN_SLACK`], so the copy can start on a 64-byte boundary.
    pub fn weights_len(blob: &[u8]) -> Result<usize, LoadError> {
        let raw = blob::parse(blob)?;
        Ok(raw.data.len().div_ceil(4) + Self::ALIGN_SLACK)
    }

    /// The f32 slots [`Model::load_into`] may skip at the start of its storage so that the
    /// weights start on a cache line (64 bytes) whatever the storage's address: the kernels
    /// load 64 bytes at a time, and a load that straddles two lines costs two.
    pub const ALIGN_SLACK: usize = blob::TENSOR_ALIGN / 4 - 1;

    /// Loads a blob by copying its weights into `storage` (any alignment of `blob` works; on
    /// big-endian targets this converts from the little-endian blob).
    ///
    /// The copy is not byte for byte where [`Kernels::best`] has a grouped layout for a dtype:
    /// those matrices are stored in the order its kernels read them (AVX-512: bf16 in 8-row
    /// groups of 32-value blocks, f16 in 8-row groups of 16-value blocks; AVX2: f32, f16 and bf16 in 6-row groups of 16-value
    /// blocks, int8 in 64-row groups of row pairs across lanes; [`Model::grouped_matrices`]
    /// counts them), with the same results bit for bit.
    pub fn load_into(blob: &[u8], storage: &'a mut [f32]) -> Result<Model<'a>, LoadError> {
        Self::load_into_for(blob, storage, Kernels::best())
    }

    /// [`Model::load_into`] with the layouts of the kernel set `layouts` (whether or not this
    /// CPU runs it; the model runs on [`Kernels::best`] either way): to time one set on its own
    /// layout, and for tests of every layout on any CPU.
    #[doc(hidden)]
    pub fn load_into_for(
        blob: &[u8],
        storage: &'a mut [f32],
        layouts: Kernels,
    ) -> Result<Model<'a>, LoadError> {
        let raw = blob::parse(blob)?;
        let need = raw.data.len().div_ceil(4);
        if storage.len() < need + Self::ALIGN_SLACK {
            return Err(LoadError::StorageTooSmall {
                expected: need + Self::ALIGN_SLACK,
                found: storage.len(),
            });
        }
        // Slots up to the next 64-byte boundary: at most ALIGN_SLACK for a 4-byte aligned slice
        // (`align_offset` may also answer usize::MAX, "cannot", which the min catches).
        let skip = storage.as_ptr().align_offset(blob::TENSOR_ALIGN);
        let storage = &mut storage[skip.min(Self::ALIGN_SLACK)..];
        let (words, tail) = raw.data.as_chunks::<4>();
        for (s, w) in storage.iter_mut().zip(words) {
            *s = f32::from_le_bytes(*w);
        }
        if !tail.is_empty() {
            let mut w = [0u8; 4];
            w[..tail.len()].copy_from_slice(tail);
            storage[words.len()] = f32::from_le_bytes(w);
        }
        let data_len = raw.data.len();
        // Validate first, on the plain copy, and pick the matrices to group.
        let grouped = {
            let model: Model<'_> =
                Model::build(raw.header.clone(), raw.crc, data_len, &storage[..need])?;
            model.groupable(storage.as_ptr() as usize, layouts)
        };
        // Each picked matrix copied again from the blob, element by element to its place.
        let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut storage[..need]);
        for m in &grouped {
            let (size, g) = (m.dtype.size(), m.grouping);
            for o in 0..m.out {
                for i in 0..m.n {
                    let from = m.start + size * (o * m.n + i);
                    let to = m.start + size * g.index(o, i, m.n, m.out);
                    bytes[to..to + size].copy_from_slice(&raw.data[from..from + size]);
                    if m.dtype == DType::I8 {
                        bytes[to] = g.store_i8(o, m.out, bytes[to] as i8) as u8;
                    }
                }
            }
        }
        let data: &'a [f32] = &storage[..need];
        let mut model = Self::build(raw.header, raw.crc, data_len, data)?;
        model.tag_grouped(data.as_ptr() as usize, &grouped);
        Ok(model)
    }

    /// The matrices to store grouped for the kernel set `kernels` ([`Kernels::grouping`]):
    /// those whose shape fits the layout, and that share no byte with any other tensor (a blob
    /// may point two tensors at the same bytes; rewriting them for one would change the
    /// other): its span overlaps exactly one tensor's, its own.
    fn groupable(&self, base: usize, kernels: Kernels) -> Vec<GroupedMatrix, { 6 * MAX_LAYERS }> {
        let layers = || self.nets.iter().flatten().flat_map(|n| n.layers.iter());
        let overlaps = |(a0, a1): (usize, usize), (b0, b1): (usize, usize)| a0 < b1 && b0 < a1;
        let mut picked = Vec::new();
        for layer in layers() {
            let dtype = layer.weight.values.dtype();
            let Some(grouping) = kernels.grouping(dtype) else {
                continue;
            };
            if !grouping.fits(layer.out_dim, layer.in_dim) {
                continue;
            }
            let mine = layer.weight.values.span(base);
            let overlapping = layers()
                .flat_map(|other| other.spans(base))
                .filter(|&s| overlaps(mine, s))
                .count();
            if overlapping == 1 {
                // Capacity is every layer of every network: cannot overflow.
                let _ = picked.push(GroupedMatrix {
                    start: mine.0,
                    out: layer.out_dim,
                    n: layer.in_dim,
                    dtype,
                    grouping,
                });
            }
        }
        picked
    }

    /// Marks the matrices `load_into` stored grouped (`grouped`, from [`Model::groupable`]).
    fn tag_grouped(&mut self, base: usize, grouped: &[GroupedMatrix]) {
        for net in self.nets.iter_mut().flatten() {
            for layer in net.layers.iter_mut() {
                let start = layer.weight.values.span(base).0;
                if let Some(m) = grouped.iter().find(|m| m.start == start) {
                    layer.weight.layout = Layout::Grouped(m.grouping);
                }
            }
        }
    }

    /// How many weight matrices are stored in a grouped layout (see [`Model::load_into`]); 0
    /// for a model read in place.
    pub fn grouped_matrices(&self) -> usize {
        self.nets
            .iter()
            .flatten()
            .flat_map(|n| n.layers.iter())
            .filter(|l| l.weight.layout != Layout::RowMajor)
            .count()
    }

    fn build(
        header: Header,
        crc: u32,
        data_len: usize,
        data: &'a [f32],
    ) -> Result<Model<'a>, LoadError> {
        check_dim("obs_dim", header.obs_dim, false)?;
        check_dim("goal_dim", header.goal_dim, false)?;
        let act = check_dim("action_dim", header.action_dim, false)?;
        let sub = check_dim("subgoal_dim", header.subgoal_dim, true)?;
        check_dim("latent_dim", header.latent_dim, true)?;
        if !(header.discount > 0.0 && header.discount <= 1.0) {
            return Err(LoadError::BadField {
                field: "discount",
                expected: "a number in (0, 1]",
            });
        }
        if header.subgoal_steps == 0 {
            return Err(LoadError::BadField {
                field: "subgoal_steps",
                expected: "at least 1",
            });
        }
        for (field, list) in [
            ("action_low", &header.action_low),
            ("action_high", &header.action_high),
        ] {
            if list.len() != act {
                return Err(LoadError::DimMismatch {
                    net: Net::Actor,
                    layer: u8::MAX,
                    field,
                    expected: act as u32,
                    found: list.len() as u32,
                });
            }
        }
        for (i, (lo, hi)) in header
            .action_low
            .iter()
            .zip(header.action_high.iter())
            .enumerate()
        {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(LoadError::BadActionBounds { index: i as u8 });
            }
        }

        let mut nets: [Option<Network<'a>>; 6] = Default::default();
        for spec in header.nets.iter() {
            let slot = net_slot(spec.net);
            if nets[slot].is_some() {
                return Err(LoadError::DuplicateNetwork { net: spec.net });
            }
            let (want_in, want_out) = header.net_io(spec.net);
            let net = Self::network(spec.net, spec.input_dim, &spec.layers, data, data_len)?;
            for (field, expected, found) in [
                ("input_dim", want_in, net.input_dim),
                ("output_dim", want_out, net.output_dim()),
            ] {
                if expected != found {
                    return Err(LoadError::DimMismatch {
                        net: spec.net,
                        layer: u8::MAX,
                        field,
                        expected: expected as u32,
                        found: found as u32,
                    });
                }
            }
            nets[slot] = Some(net);
        }

        let has = |n: Net| nets[net_slot(n)].is_some();
        let kind = match (has(Net::HighActor), has(Net::LowActor), has(Net::Actor)) {
            (true, true, false) => PolicyKind::Hierarchical,
            (false, false, true) => PolicyKind::Flat,
            (false, true, _) => {
                return Err(LoadError::MissingNetwork {
                    net: Net::HighActor,
                });
            }
            (true, false, _) => return Err(LoadError::MissingNetwork { net: Net::LowActor }),
            (true, true, true) => return Err(LoadError::DuplicateNetwork { net: Net::Actor }),
            (false, false, false) => return Err(LoadError::MissingNetwork { net: Net::Actor }),
        };
        if kind == PolicyKind::Hierarchical && sub == 0 {
            return Err(LoadError::BadField {
                field: "subgoal_dim",
                expected: "at least 1 for a hierarchical policy",
            });
        }
        // The LAN value needs all three of its networks.
        let value_nets = [Net::Rep, Net::ValueState, Net::ValueGoal];
        if (has(Net::ValueState) || has(Net::ValueGoal))
            && let Some(&net) = value_nets.iter().find(|&&n| !has(n))
        {
            return Err(LoadError::MissingNetwork { net });
        }
        let mut model = Model {
            header,
            kind,
            nets,
            crc,
        };
        let _ = model.use_kernels(Kernels::best());
        Ok(model)
    }

    /// The kernels this model runs on ([`Kernels::best`] unless changed by
    /// [`Model::use_kernels`]).
    pub fn kernels(&self) -> Kernels {
        // Every network holds the same token (set together by `use_kernels`).
        match self.nets.iter().flatten().next().and_then(|n| n.simd) {
            Some(Simd::Avx512(_)) => Kernels::Avx512,
            Some(Simd::AvxVnni(_)) => Kernels::AvxVnni,
            Some(Simd::Avx2(_)) => Kernels::Avx2,
            Some(Simd::NeonDot(_)) => Kernels::NeonDot,
            Some(Simd::Neon(_)) => Kernels::Neon,
            None => Kernels::Generic,
        }
    }

    /// Switches to another kernel set (to compare them, or to pin one for reproducibility);
    /// returns `false` and changes nothing when this CPU cannot run it.
    #[must_use]
    pub fn use_kernels(&mut self, kernels: Kernels) -> bool {
        let Some(simd) = kernels.simd() else {
            return false;
        };
        for net in self.nets.iter_mut().flatten() {
            net.simd = simd;
        }
        true
    }

    fn network(
        net: Net,
        input_dim: u16,
        specs: &[LayerSpec],
        data: &'a [f32],
        data_len: usize,
    ) -> Result<Network<'a>, LoadError> {
        let input_dim = input_dim as usize;
        if input_dim == 0 || input_dim > MAX_WIDTH {
            return Err(LoadError::Capacity {
                field: "network input width",
                max: MAX_WIDTH,
                found: input_dim,
            });
        }
        if specs.is_empty() {
            return Err(LoadError::DimMismatch {
                net,
                layer: u8::MAX,
                field: "layer count",
                expected: 1,
                found: 0,
            });
        }
        let mut layers = Vec::new();
        let mut in_dim = input_dim;
        for (i, s) in specs.iter().enumerate() {
            let out = s.out_dim as usize;
            if out == 0 || out > MAX_WIDTH {
                return Err(LoadError::Capacity {
                    field: "layer width",
                    max: MAX_WIDTH,
                    found: out,
                });
            }
            let last = i + 1 == specs.len();
            // `specs` holds at most MAX_LAYERS (a header capacity), so `i` fits a u8.
            let at = LayerAt {
                net,
                layer: i as u8,
                data,
                data_len,
            };
            let weight = at.weights(s, out * in_dim)?;
            let bias = at.tensor(Param::Bias, &s.bias, out)?;
            let layer_norm = match &s.layer_norm {
                Some(_) if last => {
                    return Err(LoadError::BadField {
                        field: "layer_norm",
                        expected: "none on a network's output layer",
                    });
                }
                Some(ln) => Some((
                    at.tensor(Param::LnGamma, &ln.gamma, out)?,
                    at.tensor(Param::LnBeta, &ln.beta, out)?,
                )),
                None => None,
            };
            // Capacity is MAX_LAYERS, the same as the header list, so this cannot overflow.
            let _ = layers.push(Layer {
                in_dim,
                out_dim: out,
                weight: Matrix {
                    values: weight,
                    layout: Layout::RowMajor,
                },
                bias,
                layer_norm,
            });
            in_dim = out;
        }
        Ok(Network {
            input_dim,
            layers,
            simd: None,
        })
    }

    /// The blob header: dimensions, bounds, provenance, architecture.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Shorthand for the dimensions a controller needs.
    pub fn meta(&self) -> Meta<'_> {
        let h = &self.header;
        Meta {
            env_id: h.env_id.as_str(),
            obs_dim: h.obs_dim as usize,
            goal_dim: h.goal_dim as usize,
            action_dim: h.action_dim as usize,
            subgoal_dim: h.subgoal_dim as usize,
            subgoal_steps: h.subgoal_steps,
            has_value: self.net(Net::ValueState).is_some(),
            kind: self.kind,
        }
    }

    /// Hierarchical or flat.
    pub fn kind(&self) -> PolicyKind {
        self.kind
    }

    /// The CRC-32 of the payload (identifies the blob in logs).
    pub fn crc(&self) -> u32 {
        self.crc
    }

    /// Whether the blob holds this network.
    pub fn has(&self, net: Net) -> bool {
        self.net(net).is_some()
    }

    /// Parameter count of the networks that `step` runs.
    pub fn step_params(&self) -> usize {
        self.step_sum(|l| {
            l.weight.values.len()
                + l.bias.len()
                + l.layer_norm.map_or(0, |(g, b)| g.len() + b.len())
        })
    }

    /// Bytes of parameters that `step` reads (weights as stored, f32 biases and LayerNorm
    /// parameters): what has to stay in cache for a hot step.
    pub fn step_bytes(&self) -> usize {
        self.step_sum(|l| {
            l.weight.values.bytes()
                + 4 * (l.bias.len() + l.layer_norm.map_or(0, |(g, b)| g.len() + b.len()))
        })
    }

    /// `per_layer` summed over the layers of the networks that `step` runs.
    fn step_sum(&self, per_layer: impl Fn(&Layer<'a>) -> usize) -> usize {
        let count = |n: Net| {
            self.net(n)
                .map_or(0, |net| net.layers.iter().map(&per_layer).sum::<usize>())
        };
        match self.kind {
            PolicyKind::Hierarchical => count(Net::HighActor) + count(Net::LowActor),
            PolicyKind::Flat => count(Net::Actor),
        }
    }

    pub(crate) fn net(&self, net: Net) -> Option<&Network<'a>> {
        self.nets[net_slot(net)].as_ref()
    }

    /// Hidden widths of a network (for `inspect`-style reporting).
    pub fn layer_widths(&self, net: Net) -> Option<Vec<usize, MAX_LAYERS>> {
        self.net(net)
            .map(|n| n.layers.iter().map(|l| l.out_dim).collect())
    }
}

/// One layer of one network being loaded, and the blob's weight section that its tensor
/// references point into (`data` its f32 words, `data_len` its length in bytes): what every
/// check of the layer's tensors reads, and what their errors name.
#[derive(Clone, Copy)]
struct LayerAt<'a> {
    net: Net,
    layer: u8,
    data: &'a [f32],
    data_len: usize,
}

impl<'a> LayerAt<'a> {
    /// Checks a tensor's size, alignment and bounds; returns the f32 words that hold it.
    fn span(self, param: Param, t: &TensorRef, len: usize) -> Result<&'a [f32], LoadError> {
        let (net, layer) = (self.net, self.layer);
        if t.len as usize != len {
            return Err(LoadError::TensorSize {
                net,
                layer,
                param,
                expected: len as u32,
                found: t.len,
            });
        }
        if !(t.offset as usize).is_multiple_of(blob::TENSOR_ALIGN) {
            return Err(LoadError::MisalignedTensor {
                net,
                layer,
                param,
                offset: t.offset,
            });
        }
        let start = t.offset as usize;
        let end = start + len * t.dtype.size();
        if end > self.data_len {
            return Err(LoadError::TensorOutOfBounds {
                net,
                layer,
                param,
                end,
                data_len: self.data_len,
            });
        }
        Ok(&self.data[start / 4..end.div_ceil(4)])
    }

    /// An f32 tensor (bias, LayerNorm, scales, or an f32 weight), checked finite.
    fn tensor(self, param: Param, t: &TensorRef, len: usize) -> Result<&'a [f32], LoadError> {
        let (net, layer) = (self.net, self.layer);
        if t.dtype != DType::F32 {
            return Err(LoadError::UnsupportedDtype {
                net,
                layer,
                param,
                expected: "F32",
                found: t.dtype,
            });
        }
        let values = self.span(param, t, len)?;
        if let Some(index) = kernels::first_non_finite(values) {
            return Err(LoadError::NonFiniteWeight {
                net,
                layer,
                param,
                index: index as u32,
            });
        }
        Ok(values)
    }

    /// A weight matrix in any dtype, checked finite, with its scales when it is `I8`.
    fn weights(self, spec: &LayerSpec, len: usize) -> Result<Weights<'a>, LoadError> {
        let (net, layer) = (self.net, self.layer);
        let t = &spec.weight;
        let bad_scale = |expected| LoadError::BadField {
            field: "weight_scale",
            expected,
        };
        if t.dtype != DType::I8 && spec.weight_scale.is_some() {
            return Err(bad_scale("absent unless the weight is I8"));
        }
        if t.dtype != DType::F32 && cfg!(target_endian = "big") {
            return Err(LoadError::UnsupportedDtype {
                net,
                layer,
                param: Param::Weight,
                expected: "F32 on a big-endian target",
                found: t.dtype,
            });
        }
        let non_finite = |index: usize| LoadError::NonFiniteWeight {
            net,
            layer,
            param: Param::Weight,
            index: index as u32,
        };
        match t.dtype {
            DType::F32 => self.tensor(Param::Weight, t, len).map(Weights::F32),
            DType::F16 | DType::BF16 => {
                let words = self.span(Param::Weight, t, len)?;
                let bits: &'a [u16] = &bytemuck::cast_slice(words)[..len];
                // All-ones exponent = infinity or NaN.
                let exp_mask = if t.dtype == DType::F16 {
                    0x7c00
                } else {
                    0x7f80
                };
                if let Some(i) = kernels::first_all_ones(bits, exp_mask) {
                    return Err(non_finite(i));
                }
                Ok(if t.dtype == DType::F16 {
                    Weights::F16(bits)
                } else {
                    Weights::Bf16(bits)
                })
            }
            DType::I8 => {
                let words = self.span(Param::Weight, t, len)?;
                let q: &'a [i8] = &bytemuck::cast_slice(words)[..len];
                let s = spec
                    .weight_scale
                    .as_ref()
                    .ok_or(bad_scale("present for an I8 weight"))?;
                let out = spec.out_dim as usize;
                let scale = self.tensor(Param::WeightScale, s, out)?;
                Ok(Weights::I8 { q, scale })
            }
        }
    }
}

/// The dimensions and kind of a model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Meta<'m> {
    /// OGBench environment id.
    pub env_id: &'m str,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Goal dimension.
    pub goal_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Subgoal dimension (0 for a flat policy without `rep`).
    pub subgoal_dim: usize,
    /// Subgoal steps k.
    pub subgoal_steps: u32,
    /// Whether [`crate::Policy::value`] is available.
    pub has_value: bool,
    /// Hierarchical or flat.
    pub kind: PolicyKind,
}

impl Meta<'_> {
    /// Returns the env id (same as the field; for call sites that prefer a method).
    pub fn env_id(&self) -> &str {
        self.env_id
    }
}
