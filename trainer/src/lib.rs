//! `lavl-trainer`: offline goal-conditioned RL training (LAVL, HIQL, GCIVL) on burn's `flex` CPU
//! backend, writing checkpoints in the naming convention of `lavl-runtime` (FORMAT.md section 1).
//!
//! Main entry points: [`train::Trainer`] (training loop), [`forward::forward_checkpoint`]
//! (inference from a checkpoint, for parity tests), [`data::Dataset::load_npz`] (OGBench data).
//! [`fused`] holds the element-wise layers and optimizer updates written as single `flex` ops.

pub mod agent;
pub mod bench;
pub mod checkpoint;
pub mod data;
pub mod error;
pub mod forward;
pub mod fused;
pub mod nn;
pub mod rng;
pub mod sampler;
pub mod synthetic;
pub mod train;
pub mod value_arch;
pub mod values;

/// The run configuration (its own crate, `lavl-train-config`, so that it builds without burn).
pub use lavl_train_config as config;

pub use checkpoint::{write_random_checkpoint, write_random_checkpoint_with_config};
pub use error::{Result, TrainerError};
pub use forward::{ForwardModel, ForwardOut, forward_checkpoint};
