//! The model blob: wire format (see `FORMAT.md`, section 2), bounds-checked reader and writer.
//!
//! ```text
//! offset  size  field
//! 0       8     magic  b"LAVLBLOB"
//! 8       2     format version (u16 LE) = 1
//! 10      2     reserved, 0
//! 12      4     header_len (u32 LE): bytes of the postcard header
//! 16      4     data_len   (u32 LE): bytes of the weight section
//! 20      4     crc32 (u32 LE, CRC-32/ISO-HDLC) of every byte from offset 24 to the end
//! 24      ..    header: postcard encoding of [`Header`]
//! ..      ..    zero padding up to data_offset = align_up(24 + header_len, 64)
//! data    ..    weight section: tensors, each at a 64-byte aligned offset, little-endian
//! ```

use heapless::{String, Vec};
use serde::{Deserialize, Serialize};

use crate::error::LoadError;
use crate::names::Net;

/// First 8 bytes of every blob.
pub const MAGIC: [u8; 8] = *b"LAVLBLOB";
/// The format version this runtime reads and writes.
pub const VERSION: u16 = 1;
/// Length of the fixed prelude before the header.
pub const PRELUDE_LEN: usize = 24;
/// Alignment of the weight section and of every tensor within it, in bytes.
pub const TENSOR_ALIGN: usize = 64;
/// Size cap for a whole blob (64 MiB): larger inputs are refused before any CRC work.
pub const MAX_BLOB_BYTES: usize = 64 << 20;
/// Size cap for the postcard header.
pub const MAX_HEADER_BYTES: usize = 16 << 10;
/// Most networks in one blob.
pub const MAX_NETS: usize = 6;
/// Most dense layers in one network.
pub const MAX_LAYERS: usize = 8;
/// Widest layer (and widest input) the fixed scratch buffers hold.
pub const MAX_WIDTH: usize = 1024;
/// Largest observation, goal, action, subgoal or latent dimension.
pub const MAX_DIM: usize = 256;
/// Capacity of the per-dimension action bound lists.
pub const MAX_ACTION_DIM: usize = 64;

/// Element type of a stored tensor. Weights may be any of the four; biases, LayerNorm
/// parameters and `I8` scales are always `F32`. Activations are f32 whatever the weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum DType {
    /// IEEE 754 binary32, little-endian.
    F32,
    /// IEEE 754 binary16, little-endian.
    F16,
    /// bfloat16, little-endian.
    BF16,
    /// Signed 8-bit, symmetric, with per-output-row f32 scales (`LayerSpec::weight_scale`).
    I8,
}

impl DType {
    /// Every dtype, in wire order.
    pub const ALL: [DType; 4] = [DType::F32, DType::F16, DType::BF16, DType::I8];

    /// The lower-case name the command-line tools use: `f32`, `f16`, `bf16`, `i8`.
    pub const fn name(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::F16 => "f16",
            DType::BF16 => "bf16",
            DType::I8 => "i8",
        }
    }

    /// Bytes per element.
    pub const fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 | DType::BF16 => 2,
            DType::I8 => 1,
        }
    }
}

impl core::str::FromStr for DType {
    type Err = &'static str;

    fn from_str(s: &str) -> Result<DType, Self::Err> {
        DType::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or("expected one of f32, f16, bf16, i8")
    }
}

impl core::fmt::Display for DType {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Hidden-layer activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    /// `0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3)))`, JAX's default `nn.gelu`.
    GeluTanh,
}

/// Where a tensor lies in the weight section.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TensorRef {
    /// Element type.
    pub dtype: DType,
    /// Byte offset from the start of the weight section; a multiple of [`TENSOR_ALIGN`].
    pub offset: u32,
    /// Number of elements.
    pub len: u32,
}

/// LayerNorm parameters of a hidden layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerNormRef {
    /// Scale, `[out]`.
    pub gamma: TensorRef,
    /// Shift, `[out]`.
    pub beta: TensorRef,
}

/// One dense layer. Weights are stored row-major `[out][in]` (one output row contiguous), so a
/// row is one dot product and output rows can be split between cores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerSpec {
    /// Output width.
    pub out_dim: u16,
    /// `[out][in]` kernel.
    pub weight: TensorRef,
    /// `[out]` bias.
    pub bias: TensorRef,
    /// LayerNorm after the activation (hidden layers only).
    pub layer_norm: Option<LayerNormRef>,
    /// `[out]` f32 scales: present exactly when `weight` is `I8` (row `o` is `scale[o] * q`).
    pub weight_scale: Option<TensorRef>,
}

/// One network: hidden layers `Dense -> activation -> [LayerNorm]`, last layer linear.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetSpec {
    /// Which network.
    pub net: Net,
    /// Input width.
    pub input_dim: u16,
    /// Dense layers in order.
    pub layers: Vec<LayerSpec, MAX_LAYERS>,
}

/// Where the weights came from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Agent that trained the policy (`lavl`, `hiql`, `gcivl`).
    pub agent: String<16>,
    /// Dataset name.
    pub dataset: String<128>,
    /// Gradient steps trained.
    pub train_steps: u64,
    /// Trainer revision (`git describe`).
    pub trainer_revision: String<64>,
}

/// Everything but the weights. Its postcard encoding is the blob header.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// OGBench environment id the policy was trained for.
    pub env_id: String<64>,
    /// Observation dimension.
    pub obs_dim: u16,
    /// Goal dimension.
    pub goal_dim: u16,
    /// Action dimension.
    pub action_dim: u16,
    /// Subgoal (phi) dimension; 0 for a flat policy without `rep`.
    pub subgoal_dim: u16,
    /// LAN latent dimension; 0 without value networks.
    pub latent_dim: u16,
    /// Subgoal steps k used in training.
    pub subgoal_steps: u32,
    /// Discount gamma used in training.
    pub discount: f32,
    /// Hidden activation of every network.
    pub activation: Activation,
    /// Per-dimension lower action bound.
    pub action_low: Vec<f32, MAX_ACTION_DIM>,
    /// Per-dimension upper action bound.
    pub action_high: Vec<f32, MAX_ACTION_DIM>,
    /// Provenance.
    pub provenance: Provenance,
    /// The networks, each at most once.
    pub nets: Vec<NetSpec, MAX_NETS>,
}

impl Header {
    /// The `(input, output)` widths each network must have under this header's dimensions
    /// (FORMAT.md section 1): the one definition that loader and exporter both check against.
    pub fn net_io(&self, net: Net) -> (usize, usize) {
        let (obs, goal, act) = (
            self.obs_dim as usize,
            self.goal_dim as usize,
            self.action_dim as usize,
        );
        let (sub, lat) = (self.subgoal_dim as usize, self.latent_dim as usize);
        match net {
            Net::HighActor => (obs + goal, sub),
            Net::LowActor => (obs + sub, act),
            Net::Actor => (obs + goal, act),
            Net::Rep => (goal, sub),
            Net::ValueState => (obs, lat),
            Net::ValueGoal => (sub, lat),
        }
    }
}

/// A blob whose framing, CRC and header decoded; tensors not yet checked.
#[derive(Debug)]
pub struct RawBlob<'a> {
    /// The decoded header.
    pub header: Header,
    /// The weight section.
    pub data: &'a [u8],
    /// Offset of the weight section in the blob.
    pub data_offset: usize,
    /// The CRC-32 stored (and verified).
    pub crc: u32,
}

/// The CRC-32 variant of the prelude (the common zlib / PNG one).
pub const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Rounds `n` up to a multiple of [`TENSOR_ALIGN`].
pub const fn align_up(n: usize) -> usize {
    n.div_ceil(TENSOR_ALIGN) * TENSOR_ALIGN
}

fn read_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn read_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Checks the framing (magic, version, sizes, CRC) and decodes the header.
///
/// Cheap checks run before the CRC so that a wrong file is named for what it is.
pub fn parse(bytes: &[u8]) -> Result<RawBlob<'_>, LoadError> {
    if bytes.is_empty() {
        return Err(LoadError::Empty);
    }
    let magic_len = bytes.len().min(MAGIC.len());
    if bytes[..magic_len] != MAGIC[..magic_len] {
        let mut found = [0u8; 8];
        found[..magic_len].copy_from_slice(&bytes[..magic_len]);
        return Err(LoadError::BadMagic { found });
    }
    if bytes.len() < PRELUDE_LEN {
        return Err(LoadError::Truncated {
            section: "prelude",
            expected: PRELUDE_LEN,
            found: bytes.len(),
        });
    }
    let version = read_u16(bytes, 8);
    if version != VERSION {
        return Err(LoadError::UnsupportedVersion {
            supported: VERSION,
            found: version,
        });
    }
    if read_u16(bytes, 10) != 0 {
        return Err(LoadError::NonZeroReserved { offset: 10 });
    }
    let header_len = read_u32(bytes, 12) as usize;
    let data_len = read_u32(bytes, 16) as usize;
    let crc = read_u32(bytes, 20);
    if header_len > MAX_HEADER_BYTES {
        return Err(LoadError::TooLarge {
            what: "header",
            max: MAX_HEADER_BYTES,
            found: header_len,
        });
    }
    let data_offset = align_up(PRELUDE_LEN + header_len);
    // No overflow: header_len is capped, and data_len is compared before adding it.
    if data_len > MAX_BLOB_BYTES - data_offset {
        return Err(LoadError::TooLarge {
            what: "blob",
            max: MAX_BLOB_BYTES,
            found: data_offset.saturating_add(data_len),
        });
    }
    let total = data_offset + data_len;
    if bytes.len() < total {
        let section = if bytes.len() < PRELUDE_LEN + header_len {
            "header"
        } else if bytes.len() < data_offset {
            "header padding"
        } else {
            "weight section"
        };
        return Err(LoadError::Truncated {
            section,
            expected: total,
            found: bytes.len(),
        });
    }
    if bytes.len() > total {
        return Err(LoadError::TrailingBytes {
            expected: total,
            found: bytes.len(),
        });
    }
    let computed = CRC.checksum(&bytes[PRELUDE_LEN..]);
    if computed != crc {
        return Err(LoadError::CrcMismatch {
            expected: crc,
            found: computed,
        });
    }
    let header_bytes = &bytes[PRELUDE_LEN..PRELUDE_LEN + header_len];
    let (header, rest) = postcard::take_from_bytes::<Header>(header_bytes).map_err(|e| {
        LoadError::MalformedHeader {
            reason: postcard_reason(&e),
        }
    })?;
    if !rest.is_empty() {
        return Err(LoadError::HeaderLength {
            expected: header_len,
            found: header_len - rest.len(),
        });
    }
    if let Some(i) = bytes[PRELUDE_LEN + header_len..data_offset]
        .iter()
        .position(|&b| b != 0)
    {
        return Err(LoadError::NonZeroReserved {
            offset: PRELUDE_LEN + header_len + i,
        });
    }
    Ok(RawBlob {
        header,
        data: &bytes[data_offset..],
        data_offset,
        crc,
    })
}

fn postcard_reason(e: &postcard::Error) -> &'static str {
    use postcard::Error as E;
    match e {
        E::DeserializeUnexpectedEnd => "header ends early",
        E::DeserializeBadVarint => "bad varint",
        E::DeserializeBadBool => "bad bool",
        E::DeserializeBadChar => "bad char",
        E::DeserializeBadUtf8 => "string is not UTF-8",
        E::DeserializeBadOption => "bad option tag",
        E::DeserializeBadEnum => "unknown enum variant (network, dtype or activation)",
        E::DeserializeBadEncoding => "bad encoding",
        _ => "a field is out of range or over its capacity",
    }
}

/// Builds blobs. Lives in the runtime so that the format has exactly one writer.
#[cfg(feature = "std")]
pub mod write {
    extern crate std;
    use std::vec::Vec as StdVec;

    use super::*;

    /// A dense layer's f32 parameters, weight row-major `[out][in]`.
    #[derive(Clone, Debug)]
    pub struct LayerF32<'w> {
        /// `[out * in]`, row-major.
        pub weight: &'w [f32],
        /// `[out]`.
        pub bias: &'w [f32],
        /// `(gamma, beta)`, each `[out]`.
        pub layer_norm: Option<(&'w [f32], &'w [f32])>,
    }

    /// Why a blob could not be built.
    #[derive(Clone, Debug, PartialEq)]
    pub enum WriteError {
        /// A list or string exceeds its header capacity.
        Capacity(&'static str),
        /// A weight slice length is not a multiple of its bias length.
        Shape {
            /// The network.
            net: Net,
            /// The layer.
            layer: usize,
        },
        /// The blob would exceed [`MAX_BLOB_BYTES`].
        TooLarge(usize),
        /// A weight does not fit the requested dtype.
        Range {
            /// The network.
            net: Net,
            /// The layer.
            layer: usize,
            /// The offending value.
            value: f32,
            /// The dtype asked for.
            dtype: DType,
        },
    }

    impl core::fmt::Display for WriteError {
        fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
            match self {
                WriteError::Capacity(what) => write!(f, "{what}: over the header capacity"),
                WriteError::Shape { net, layer } => write!(
                    f,
                    "{net} layer {layer}: weight length is not out_dim x in_dim"
                ),
                WriteError::TooLarge(n) => {
                    write!(f, "blob of {n} bytes over the {MAX_BLOB_BYTES}-byte cap")
                }
                WriteError::Range {
                    net,
                    layer,
                    value,
                    dtype,
                } => write!(
                    f,
                    "{net} layer {layer} weight: expected a value representable as {dtype:?}, found {value}"
                ),
            }
        }
    }

    impl std::error::Error for WriteError {}

    /// Collects networks, then [`BlobWriter::finish`] lays out the blob.
    #[derive(Debug)]
    pub struct BlobWriter {
        header: Header,
        data: StdVec<u8>,
        dtype: DType,
    }

    /// f32 -> bfloat16, round to nearest even (finite inputs).
    pub fn bf16_from_f32(x: f32) -> u16 {
        let b = x.to_bits();
        ((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16
    }

    /// Symmetric per-row int8: `scale = max |w| / 127` (1 for an all-zero row) and
    /// `q = round(w / scale)`, so that every row uses the full range.
    pub fn quantize_i8(row: &[f32]) -> (StdVec<i8>, f32) {
        let max = row.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let scale = if max > 0.0 { max / 127.0 } else { 1.0 };
        let q = row
            .iter()
            .map(|v| (v / scale).round().clamp(-127.0, 127.0) as i8)
            .collect();
        (q, scale)
    }

    impl BlobWriter {
        /// Starts a blob; `header.nets` is ignored and filled by [`BlobWriter::add_net`].
        /// Weights are stored as f32 unless [`BlobWriter::with_dtype`] says otherwise.
        pub fn new(mut header: Header) -> Self {
            header.nets.clear();
            BlobWriter {
                header,
                data: StdVec::new(),
                dtype: DType::F32,
            }
        }

        /// Stores the weight matrices of every network added from now on as `dtype` (biases,
        /// LayerNorm parameters and scales stay f32).
        pub fn with_dtype(mut self, dtype: DType) -> Self {
            self.dtype = dtype;
            self
        }

        fn push_bytes(
            &mut self,
            dtype: DType,
            len: usize,
            bytes: impl Iterator<Item = u8>,
        ) -> TensorRef {
            let offset = align_up(self.data.len());
            self.data.resize(offset, 0);
            self.data.extend(bytes);
            TensorRef {
                dtype,
                offset: offset as u32,
                len: len as u32,
            }
        }

        fn push_tensor(&mut self, values: &[f32]) -> TensorRef {
            self.push_bytes(
                DType::F32,
                values.len(),
                values.iter().flat_map(|v| v.to_le_bytes()),
            )
        }

        /// Pushes a `[out][in]` weight in the writer's dtype; returns it and, for I8, the scales.
        fn push_weight(
            &mut self,
            net: Net,
            layer: usize,
            w: &[f32],
            out: usize,
        ) -> Result<(TensorRef, Option<TensorRef>), WriteError> {
            let n = w.len();
            Ok(match self.dtype {
                DType::F32 => (self.push_tensor(w), None),
                DType::BF16 => {
                    let it = w.iter().flat_map(|&v| bf16_from_f32(v).to_le_bytes());
                    (self.push_bytes(DType::BF16, n, it), None)
                }
                DType::F16 => {
                    if let Some(v) = w.iter().find(|v| v.abs() > f32::from(half::f16::MAX)) {
                        return Err(WriteError::Range {
                            net,
                            layer,
                            value: *v,
                            dtype: DType::F16,
                        });
                    }
                    let it = w
                        .iter()
                        .flat_map(|&v| half::f16::from_f32(v).to_bits().to_le_bytes());
                    (self.push_bytes(DType::F16, n, it), None)
                }
                DType::I8 => {
                    let mut q = StdVec::with_capacity(n);
                    let mut scales = StdVec::with_capacity(out);
                    for row in w.chunks_exact(n / out) {
                        let (qr, s) = quantize_i8(row);
                        q.extend(qr.into_iter().map(|v| v as u8));
                        scales.push(s);
                    }
                    let weight = self.push_bytes(DType::I8, n, q.into_iter());
                    (weight, Some(self.push_tensor(&scales)))
                }
            })
        }

        /// Appends a network. `input_dim` is the width of its first layer's input.
        pub fn add_net(
            &mut self,
            net: Net,
            input_dim: usize,
            layers: &[LayerF32<'_>],
        ) -> Result<&mut Self, WriteError> {
            let mut specs = Vec::new();
            let mut in_dim = input_dim;
            for (i, l) in layers.iter().enumerate() {
                let out = l.bias.len();
                if out == 0 || l.weight.len() != out * in_dim {
                    return Err(WriteError::Shape { net, layer: i });
                }
                let (weight, weight_scale) = self.push_weight(net, i, l.weight, out)?;
                let bias = self.push_tensor(l.bias);
                let layer_norm = l.layer_norm.map(|(g, b)| LayerNormRef {
                    gamma: self.push_tensor(g),
                    beta: self.push_tensor(b),
                });
                specs
                    .push(LayerSpec {
                        out_dim: out as u16,
                        weight,
                        bias,
                        layer_norm,
                        weight_scale,
                    })
                    .map_err(|_| WriteError::Capacity("layers"))?;
                in_dim = out;
            }
            self.header
                .nets
                .push(NetSpec {
                    net,
                    input_dim: input_dim as u16,
                    layers: specs,
                })
                .map_err(|_| WriteError::Capacity("nets"))?;
            Ok(self)
        }

        /// Lays out prelude, header, padding and weights, and fills in the CRC.
        pub fn finish(&self) -> Result<StdVec<u8>, WriteError> {
            assemble(&self.header, &self.data)
        }
    }

    /// Lays out a blob from a header and a weight section (tensor offsets already in the header).
    /// Tools and tests use it to rewrite a header on purpose.
    pub fn assemble(header: &Header, data: &[u8]) -> Result<StdVec<u8>, WriteError> {
        let header = postcard::to_allocvec(header).map_err(|_| WriteError::Capacity("header"))?;
        assemble_raw(&header, data)
    }

    /// [`assemble`] for an already-encoded header.
    pub fn assemble_raw(header: &[u8], data: &[u8]) -> Result<StdVec<u8>, WriteError> {
        if header.len() > MAX_HEADER_BYTES {
            return Err(WriteError::Capacity("header"));
        }
        let data_offset = align_up(PRELUDE_LEN + header.len());
        let total = data_offset + data.len();
        if total > MAX_BLOB_BYTES {
            return Err(WriteError::TooLarge(total));
        }
        let mut out = StdVec::with_capacity(total);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        out.extend_from_slice(header);
        out.resize(data_offset, 0);
        out.extend_from_slice(data);
        reseal(&mut out);
        Ok(out)
    }

    /// Recomputes the CRC of a blob in place (for tools and tests that edit a blob on purpose).
    pub fn reseal(blob: &mut [u8]) {
        if blob.len() >= PRELUDE_LEN {
            let crc = CRC.checksum(&blob[PRELUDE_LEN..]);
            blob[20..24].copy_from_slice(&crc.to_le_bytes());
        }
    }
}
