//! Errors of loading a blob and of running a step.
//!
//! Both enums are `Copy` and carry only plain data so that a `no_std` controller can log or
//! forward them without an allocator. `Display` names what was expected and what was found.

use core::fmt;

use crate::blob::DType;
use crate::names::{Net, Param};

/// Why a model blob was refused. Every malformed blob maps to exactly one variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoadError {
    /// The blob has no bytes at all.
    Empty,
    /// The blob ends before a section it announces.
    Truncated {
        /// Which section was cut off.
        section: &'static str,
        /// Bytes the blob needs up to the end of that section.
        expected: usize,
        /// Bytes present.
        found: usize,
    },
    /// The first 8 bytes are not [`crate::blob::MAGIC`].
    BadMagic {
        /// The first bytes found (zero-padded when fewer than 8).
        found: [u8; 8],
    },
    /// The format version is not one this runtime reads.
    UnsupportedVersion {
        /// The version this runtime reads.
        supported: u16,
        /// The version in the blob.
        found: u16,
    },
    /// The blob (or a section) is larger than the size cap.
    TooLarge {
        /// Which size.
        what: &'static str,
        /// The cap.
        max: usize,
        /// The size found.
        found: usize,
    },
    /// The CRC-32 of the payload differs from the one in the prelude.
    CrcMismatch {
        /// CRC stored in the blob.
        expected: u32,
        /// CRC computed over the payload.
        found: u32,
    },
    /// Bytes follow the end of the weight section.
    TrailingBytes {
        /// The blob length the prelude implies.
        expected: usize,
        /// The length found.
        found: usize,
    },
    /// A reserved prelude field or header padding is not zero.
    NonZeroReserved {
        /// Byte offset of the first non-zero reserved byte.
        offset: usize,
    },
    /// The postcard header does not decode.
    MalformedHeader {
        /// What the decoder reported.
        reason: &'static str,
    },
    /// The header decodes but does not use exactly its announced length.
    HeaderLength {
        /// The length in the prelude.
        expected: usize,
        /// The length postcard consumed.
        found: usize,
    },
    /// A dimension or count exceeds a compile-time capacity of this runtime.
    Capacity {
        /// The field.
        field: &'static str,
        /// The largest value supported.
        max: usize,
        /// The value found.
        found: usize,
    },
    /// A dimension is zero or does not agree with another one.
    DimMismatch {
        /// The network.
        net: Net,
        /// Layer index, or `u8::MAX` for a network-level dimension.
        layer: u8,
        /// The dimension.
        field: &'static str,
        /// What the rest of the blob implies.
        expected: u32,
        /// What the blob says.
        found: u32,
    },
    /// A network appears twice.
    DuplicateNetwork {
        /// The network.
        net: Net,
    },
    /// The blob lacks a network the model kind needs.
    MissingNetwork {
        /// The network.
        net: Net,
    },
    /// A tensor's element count does not match its layer's shape.
    TensorSize {
        /// The network.
        net: Net,
        /// Layer index.
        layer: u8,
        /// Which parameter.
        param: Param,
        /// Elements the shape needs.
        expected: u32,
        /// Elements the tensor reference declares.
        found: u32,
    },
    /// A tensor lies (partly) outside the weight section.
    TensorOutOfBounds {
        /// The network.
        net: Net,
        /// Layer index.
        layer: u8,
        /// Which parameter.
        param: Param,
        /// End offset of the tensor in bytes.
        end: usize,
        /// Length of the weight section in bytes.
        data_len: usize,
    },
    /// A tensor offset is not a multiple of [`crate::blob::TENSOR_ALIGN`].
    MisalignedTensor {
        /// The network.
        net: Net,
        /// Layer index.
        layer: u8,
        /// Which parameter.
        param: Param,
        /// The offset found.
        offset: u32,
    },
    /// A tensor has a dtype this runtime cannot compute with.
    UnsupportedDtype {
        /// The network.
        net: Net,
        /// Layer index.
        layer: u8,
        /// Which parameter.
        param: Param,
        /// What this parameter may be.
        expected: &'static str,
        /// The dtype found.
        found: DType,
    },
    /// A weight is NaN or infinite.
    NonFiniteWeight {
        /// The network.
        net: Net,
        /// Layer index.
        layer: u8,
        /// Which parameter.
        param: Param,
        /// Element index within the tensor.
        index: u32,
    },
    /// Action bounds are not finite or low > high.
    BadActionBounds {
        /// Action dimension index.
        index: u8,
    },
    /// A scalar header field is out of its valid range.
    BadField {
        /// The field.
        field: &'static str,
        /// What is accepted.
        expected: &'static str,
    },
    /// Zero-copy loading needs the blob's weight section 4-byte aligned in memory.
    UnalignedBuffer {
        /// Required alignment in bytes.
        required: usize,
        /// Address of the weight section modulo `required`.
        found: usize,
    },
    /// The caller-provided storage is too small for the weights.
    StorageTooSmall {
        /// f32 slots needed ([`crate::Model::weights_len`]).
        expected: usize,
        /// f32 slots provided.
        found: usize,
    },
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use LoadError::*;
        match *self {
            Empty => f.write_str("model blob is empty (0 bytes)"),
            Truncated {
                section,
                expected,
                found,
            } => write!(
                f,
                "model blob truncated in the {section}: expected at least {expected} bytes, found {found}"
            ),
            BadMagic { found } => write!(
                f,
                "not a lavl model blob: expected magic {:?}, found {:?}",
                crate::blob::MAGIC,
                found
            ),
            UnsupportedVersion { supported, found } => write!(
                f,
                "unsupported blob format version: expected {supported}, found {found}"
            ),
            TooLarge { what, max, found } => {
                write!(
                    f,
                    "{what} over the size cap: at most {max} bytes, found {found}"
                )
            }
            CrcMismatch { expected, found } => write!(
                f,
                "payload CRC-32 mismatch: expected {expected:#010x}, found {found:#010x} (corrupted blob)"
            ),
            TrailingBytes { expected, found } => write!(
                f,
                "trailing bytes after the weight section: expected {expected} bytes in all, found {found}"
            ),
            NonZeroReserved { offset } => {
                write!(
                    f,
                    "reserved byte at offset {offset}: expected 0, found non-zero"
                )
            }
            MalformedHeader { reason } => write!(f, "malformed blob header: {reason}"),
            HeaderLength { expected, found } => write!(
                f,
                "header length: the prelude says {expected} bytes, the header decodes from {found}"
            ),
            Capacity { field, max, found } => write!(
                f,
                "{field}: at most {max} supported by this runtime build, found {found}"
            ),
            DimMismatch {
                net,
                layer,
                field,
                expected,
                found,
            } => {
                if layer == u8::MAX {
                    write!(f, "{net}: {field}: expected {expected}, found {found}")
                } else {
                    write!(
                        f,
                        "{net} layer {layer}: {field}: expected {expected}, found {found}"
                    )
                }
            }
            DuplicateNetwork { net } => write!(f, "network {net} appears twice"),
            MissingNetwork { net } => write!(f, "network {net} is required but absent"),
            TensorSize {
                net,
                layer,
                param,
                expected,
                found,
            } => write!(
                f,
                "{net} layer {layer} {param}: expected {expected} elements, found {found}"
            ),
            TensorOutOfBounds {
                net,
                layer,
                param,
                end,
                data_len,
            } => write!(
                f,
                "{net} layer {layer} {param}: ends at byte {end}, past the {data_len}-byte weight section"
            ),
            MisalignedTensor {
                net,
                layer,
                param,
                offset,
            } => write!(
                f,
                "{net} layer {layer} {param}: offset expected a multiple of {}, found {offset}",
                crate::blob::TENSOR_ALIGN
            ),
            UnsupportedDtype {
                net,
                layer,
                param,
                expected,
                found,
            } => write!(
                f,
                "{net} layer {layer} {param}: dtype expected {expected}, found {found:?}"
            ),
            NonFiniteWeight {
                net,
                layer,
                param,
                index,
            } => write!(
                f,
                "{net} layer {layer} {param}[{index}]: expected a finite weight, found NaN or infinity"
            ),
            BadActionBounds { index } => {
                write!(f, "action bounds [{index}]: expected finite low <= high")
            }
            BadField { field, expected } => write!(f, "{field}: expected {expected}"),
            UnalignedBuffer { required, found } => write!(
                f,
                "zero-copy load: weight section expected {required}-byte aligned in memory, found address % {required} = {found} (use include_model! or Model::load_into)"
            ),
            StorageTooSmall { expected, found } => write!(
                f,
                "weight storage: expected at least {expected} f32 slots, found {found}"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for LoadError {}

/// Which input of a step was wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    /// The observation.
    Observation,
    /// The goal observation.
    Goal,
    /// The subgoal passed to [`crate::Policy::action`].
    Subgoal,
    /// The output buffer.
    Output,
}

impl fmt::Display for Input {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Input::Observation => "observation",
            Input::Goal => "goal",
            Input::Subgoal => "subgoal",
            Input::Output => "output buffer",
        })
    }
}

/// Why a step did not produce an output. On error the output buffer is left untouched, so no
/// NaN ever reaches an actuator: the caller decides what to command instead (hold, brake).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepError {
    /// An input slice has the wrong length.
    WrongLength {
        /// Which input.
        input: Input,
        /// The model's dimension.
        expected: usize,
        /// The slice length.
        found: usize,
    },
    /// An input holds NaN or infinity.
    NonFinite {
        /// Which input.
        input: Input,
        /// The first non-finite index.
        index: usize,
    },
    /// The network produced a non-finite value (inputs of extreme magnitude).
    NonFiniteOutput {
        /// Which network.
        net: Net,
    },
    /// The operation needs a network that this blob does not contain.
    MissingNetwork {
        /// The network.
        net: Net,
    },
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            StepError::WrongLength {
                input,
                expected,
                found,
            } => write!(f, "{input}: expected length {expected}, found {found}"),
            StepError::NonFinite { input, index } => write!(
                f,
                "{input}[{index}]: expected a finite number, found NaN or infinity"
            ),
            StepError::NonFiniteOutput { net } => write!(
                f,
                "{net}: produced a non-finite output (input magnitude out of range)"
            ),
            StepError::MissingNetwork { net } => write!(
                f,
                "this model has no {net} network (export it with the value networks to use this call)"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for StepError {}
