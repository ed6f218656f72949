#![no_std]
//! `no_std`, no-heap inference for LAVL goal-conditioned hierarchical policies: validate a model
//! blob once ([`Model`]), then compute a subgoal and an action every control step ([`Policy`])
//! with no allocation, no I/O, no locking and the same work every call.
//!
//! The blob is the flat file `lavl-export` writes (its wire format: `FORMAT.md` beside this
//! crate); loading checks every byte of it and refuses what does not fit with a [`LoadError`]
//! that names the field. A step refuses a non-finite input with a [`StepError`] and leaves the
//! output untouched, so the caller's last action stays in place. The dense kernels (portable,
//! and AVX2, AVX-VNNI, AVX-512, NEON or NEON with DotProd chosen at run time: [`Kernels`]) and
//! the latency tables are described in the crate's README.
//!
//! ```rust
//! use lavl_runtime::{Model, Policy, StepError};
//!
//! # let blob = lavl_runtime::random::RandomArch::antmaze().blob(7).unwrap();
//! // Once, at start-up: validate and copy the weights into storage we own.
//! let mut storage = vec![0.0f32; Model::weights_len(&blob)?];
//! let model = Model::load_into(&blob, &mut storage)?;
//! assert_eq!(model.meta().env_id, "antmaze-medium-navigate-v0");
//! let mut policy = Policy::new(&model);
//!
//! // Every control step.
//! let (obs, goal) = ([0.1f32; 29], [0.5f32; 29]);
//! let mut action = [0.0f32; 8];
//! policy.step(&obs, &goal, &mut action)?;
//! assert!(action.iter().all(|a| (-1.0..=1.0).contains(a)));
//! let steps_to_goal = -policy.value(&obs, &goal)?;
//! assert!(steps_to_goal > 0.0);
//!
//! // A NaN observation is refused and the previous action stays as it was.
//! let before = action;
//! let mut bad = obs;
//! bad[3] = f32::NAN;
//! assert!(matches!(
//!     policy.step(&bad, &goal, &mut action),
//!     Err(StepError::NonFinite { index: 3, .. })
//! ));
//! assert_eq!(action, before);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
// `unsafe` lives only in `kernels`, each use with a SAFETY note: the F16C conversion and the FMA
// multiply-add (compiled only for builds that target them); the XGETBV read of run-time
// detection (`kernels/cpu.rs`); in `kernels/avx512.rs`, `kernels/avx_vnni.rs`,
// `kernels/avx2.rs` and `kernels/neon.rs` the calls into `#[target_feature]` kernels behind the
// tokens that detection hands out (most of them written once, by `token_kernels!` in
// `kernels.rs`); one `vpdpbusd` each in `asm!` (AVX-512, AVX-VNNI); and the masked load of a
// row's last partial block in `kernels/avx512.rs`.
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
