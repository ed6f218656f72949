#![no_std]
#![doc = include_str!("../README.md")]
// `unsafe` lives only in `kernels`, each use with a SAFETY note: the F16C conversion and the FMA
// multiply-add (compiled only for builds that target them); the XGETBV read of run-time
// detection (`kernels/cpu.rs`); in `kernels/avx512.rs`, `kernels/avx_vnni.rs`,
// `kernels/avx2.rs` and `kernels/neon.rs` the calls into `#[target_feature]` kernels behind the tokens that detection
// hands out; one `vpdpbusd` each in `asm!` (AVX-512, AVX-VNNI); and the masked load of a row's
// last partial block in `kernels/avx512.rs`.
#![deny(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod blob;
pub mod error;
pub mod kernels;
mod model;
pub mod names;
mod policy;
#[cfg(feature = "std")]
pub mod random;
#[cfg(feature = "two-core")]
pub mod two_core;

pub use error::{Input, LoadError, StepError};
pub use model::{Kernels, Meta, Model, PolicyKind};
pub use policy::{LAN_EPS, Policy};

/// Embeds a model blob with the 64-byte alignment that [`Model::from_bytes`] reads in place.
///
/// ```ignore
/// static BLOB: &[u8] = lavl_runtime::include_model!("antmaze.bin");
/// let model = lavl_runtime::Model::from_bytes(BLOB)?;
/// ```
#[macro_export]
macro_rules! include_model {
    ($path:expr) => {{
        #[repr(C, align(64))]
        struct Aligned<T: ?Sized>(T);
        static ALIGNED: &Aligned<[u8]> = &Aligned(*include_bytes!($path));
        &ALIGNED.0
    }};
}
