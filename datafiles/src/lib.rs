//! The files lavl's tools exchange, implemented once for the trainer, the harness and the
//! exporter (none of which this crate depends on: no burn, no MuJoCo).
//!
//! - [`npy`]: `.npy` and `.npz` arrays (NumPy format, C order, little endian) through `npyz`;
//!   `.npz` files are deflate-compressed zip archives as `np.savez_compressed` writes them, so
//!   `np.load` and OGBench's `load_dataset` read what this writes.
//! - [`rows`]: the contract of `sim-harness value-states` and `sim-harness trajectories` files,
//!   observations with one goal per row or one goal for all rows.
//! - [`kendall`]: Kendall order consistency of values along trajectories (the LAVL paper's
//!   metric, docs/lavl.md).
//! - [`atomic`]: writing a file so that no reader ever sees it partial.

pub mod atomic;
pub mod kendall;
pub mod npy;
pub mod rows;

pub use atomic::{write_atomic, write_atomic_with};
pub use npy::{Array, Data, NpyError, Npz};
