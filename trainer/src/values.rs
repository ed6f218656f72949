//! Inputs and output of `lavl-train value`: V(s, g) of a checkpoint for every row of a
//! `sim-harness value-states` or `sim-harness trajectories` file (sim-harness/README.md).

use std::path::Path;

use npyz::npz::NpzArchive;

use crate::data::{dataset_err, read_f32};
use crate::error::{Result, TrainerError};

/// Rows with their goals, read from a states or trajectories `.npz`.
#[derive(Clone, Debug, PartialEq)]
pub struct ValueRows {
    /// Row-major observations `[n, dim]`.
    pub observations: Vec<f32>,
    /// Row-major goals `[n, dim]` (the states file's one `goal` repeated for every row).
    pub goals: Vec<f32>,
    /// Observation (= goal) dimension.
    pub dim: usize,
    /// True when the file had one goal per row (`goals`, a trajectories file).
    pub per_row_goals: bool,
}

impl ValueRows {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.observations.len() / self.dim
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.observations.is_empty()
    }

    /// Reads `observations` float32 `[n, obs_dim]` and either `goals` float32 `[n, obs_dim]`
    /// (`sim-harness trajectories`, row-aligned) or `goal` float32 `[obs_dim]`
    /// (`sim-harness value-states`, broadcast to every row); `goals` wins when both exist.
    /// Errors name the array, what was expected and what was found.
    pub fn read(path: &Path, obs_dim: usize) -> Result<ValueRows> {
        Self::read_inner(path, obs_dim).map_err(|e| match e {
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
        })
    }

    fn read_inner(path: &Path, obs_dim: usize) -> Result<ValueRows> {
        let mut archive = NpzArchive::open(path).map_err(|e| TrainerError::io(path, e))?;
        let names: Vec<String> = archive.array_names().map(str::to_string).collect();
        let (observations, shape) = read_f32(&mut archive, path, "observations", 2, &names)?;
        if shape[1] != obs_dim {
            return Err(dataset_err(
                path,
                "observations",
                format!("shape [n, {obs_dim}] (the checkpoint's obs_dim)"),
                format!("shape {shape:?}"),
            ));
        }
        let n = shape[0];
        let (goals, per_row_goals) = if names.iter().any(|a| a == "goals") {
            let (g, gshape) = read_f32(&mut archive, path, "goals", 2, &names)?;
            if gshape != [n, obs_dim] {
                return Err(dataset_err(
                    path,
                    "goals",
                    format!("shape [{n}, {obs_dim}] (one goal per observation row)"),
                    format!("shape {gshape:?}"),
                ));
            }
            (g, true)
        } else if names.iter().any(|a| a == "goal") {
            let (g, gshape) = read_f32(&mut archive, path, "goal", 1, &names)?;
            if gshape != [obs_dim] {
                return Err(dataset_err(
                    path,
                    "goal",
                    format!("shape [{obs_dim}] (the checkpoint's goal_dim)"),
                    format!("shape {gshape:?}"),
                ));
            }
            (g.repeat(n), false)
        } else {
            return Err(dataset_err(
                path,
                "goals/goal",
                "`goals` [n, D] (trajectories file) or `goal` [D] (value-states file)",
                format!("neither (arrays in file: {})", names.join(", ")),
            ));
        };
        for (field, v) in [("observations", &observations), ("goals", &goals)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                let field = if field == "goals" && !per_row_goals {
                    "goal"
                } else {
                    field
                };
                return Err(dataset_err(
                    path,
                    field,
                    "finite values",
                    format!("{} at row {}", v[i], i / obs_dim),
                ));
            }
        }
        Ok(ValueRows {
            observations,
            goals,
            dim: obs_dim,
            per_row_goals,
        })
    }
}

/// The bytes of a NumPy `.npy` file (format 1.0) holding `values` as float32 `[n]`.
pub fn npy_f32_bytes(values: &[f32]) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({},), }}",
        values.len()
    );
    // Magic (6) + version (2) + header length (2) + header, padded with spaces and ended by a
    // newline to a multiple of 64 bytes, as numpy writes it.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * values.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Writes `values` as a float32 `[n]` `.npy`, atomically.
pub fn write_npy_f32(path: &Path, values: &[f32]) -> Result<()> {
    crate::checkpoint::write_atomic(path, &npy_f32_bytes(values))
}
