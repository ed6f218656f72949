//! Output of `lavl-train value`: V(s, g) of a checkpoint for every row of a `sim-harness
//! value-states` or `sim-harness trajectories` file, whose contract is
//! [`lavl_datafiles::rows::RowsWithGoals`].

use std::path::Path;

use lavl_datafiles::npy::{self, Array, Data, NpyError};
use lavl_datafiles::rows::RowsWithGoals;

use crate::error::{Result, TrainerError};

/// Reads the rows of `path` for a model of `obs_dim`-wide observations; errors name the array,
/// what was expected and what was found.
pub fn read_rows(path: &Path, obs_dim: usize) -> Result<RowsWithGoals> {
    RowsWithGoals::read(path, obs_dim).map_err(|e| input_err(path, e))
}

/// The shared reader's error as the trainer's, naming the array; `Input` rather than `Dataset`,
/// since a states file is not a dataset.
fn input_err(path: &Path, e: NpyError) -> TrainerError {
    match crate::data::from_npy(path, e) {
        TrainerError::Dataset {
            path,
            field,
            expected,
            found,
        } => TrainerError::Input {
            path,
            field,
            expected,
            found,
        },
        other => other,
    }
}

/// Writes `values` as a float32 `[n]` `.npy`, atomically.
pub fn write_npy_f32(path: &Path, values: &[f32]) -> Result<()> {
    npy::write_npy(path, &Array::vector(Data::F32(values.to_vec()))).map_err(|e| input_err(path, e))
}
