//! The rows of a `sim-harness value-states` or `sim-harness trajectories` file: observations
//! with their goals, the input of `lavl-train value` and `sim-harness value`.
//!
//! Contract: `observations` float32 or float64 `[n, D]`, and either `goals` `[n, D]` (a
//! trajectories file, one goal observation per row) or `goal` `[D]` (a states file, one goal
//! for every row); `goals` wins when both exist. Every value is finite. `D` is the model's
//! observation width: goals are whole goal observations, and a model of xy goals reads their
//! first two coordinates.

use std::path::Path;

use crate::npy::{Array, NpyError, Npz};

/// Observations and their goals, as float32.
#[derive(Clone, Debug, PartialEq)]
pub struct RowsWithGoals {
    dim: usize,
    observations: Vec<f32>,
    goals: Vec<f32>,
    per_row_goals: bool,
}

fn f32s(path: &Path, name: &str, a: Array) -> Result<Vec<f32>, NpyError> {
    let v = a.to_f32().ok_or_else(|| {
        NpyError::field(
            path,
            name,
            "dtype float32 or float64",
            format!("dtype '{}'", a.data.descr()),
        )
    })?;
    let width = a.shape.last().copied().unwrap_or(1).max(1);
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(NpyError::field(
            path,
            name,
            "finite values",
            format!("{} at row {}", v[i], i / width),
        ));
    }
    Ok(v)
}

impl RowsWithGoals {
    /// Reads `path` for a model whose observations are `dim` wide; errors name the array, what
    /// was expected and what was found.
    pub fn read(path: &Path, dim: usize) -> Result<Self, NpyError> {
        Self::from_npz(&mut Npz::open(path)?, dim)
    }

    /// [`RowsWithGoals::read`] from an open archive.
    pub fn from_npz<R: std::io::Read + std::io::Seek>(
        npz: &mut Npz<R>,
        dim: usize,
    ) -> Result<Self, NpyError> {
        let path = &npz.path().to_path_buf();
        let obs = npz.array("observations")?;
        if obs.shape.len() != 2 || obs.shape[1] != dim {
            return Err(NpyError::field(
                path,
                "observations",
                format!("shape [n, {dim}] (the model's obs_dim)"),
                format!("shape {:?}", obs.shape),
            ));
        }
        let n = obs.shape[0];
        let observations = f32s(path, "observations", obs)?;
        let (goals, per_row_goals) = if npz.has("goals") {
            let g = npz.array("goals")?;
            if g.shape != [n, dim] {
                return Err(NpyError::field(
                    path,
                    "goals",
                    format!("shape [{n}, {dim}] (one goal per observation row)"),
                    format!("shape {:?}", g.shape),
                ));
            }
            (f32s(path, "goals", g)?, true)
        } else if npz.has("goal") {
            let g = npz.array("goal")?;
            if g.shape != [dim] {
                return Err(NpyError::field(
                    path,
                    "goal",
                    format!("shape [{dim}] (the model's obs_dim)"),
                    format!("shape {:?}", g.shape),
                ));
            }
            (f32s(path, "goal", g)?, false)
        } else {
            return Err(NpyError::field(
                path,
                "goals/goal",
                "`goals` [n, D] (trajectories file) or `goal` [D] (value-states file)",
                format!("neither (arrays in file: {})", npz.names().join(", ")),
            ));
        };
        Ok(RowsWithGoals {
            dim,
            observations,
            goals,
            per_row_goals,
        })
    }

    /// Rows.
    pub fn len(&self) -> usize {
        self.observations.len() / self.dim
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.observations.is_empty()
    }

    /// Observation width (= goal width).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// True when the file had one goal per row (`goals`, a trajectories file).
    pub fn per_row_goals(&self) -> bool {
        self.per_row_goals
    }

    /// Every observation, row-major `[n, dim]`.
    pub fn observations(&self) -> &[f32] {
        &self.observations
    }

    /// Observation of row `k`.
    pub fn observation(&self, k: usize) -> &[f32] {
        &self.observations[k * self.dim..(k + 1) * self.dim]
    }

    /// Goal of row `k`.
    pub fn goal(&self, k: usize) -> &[f32] {
        let k = if self.per_row_goals { k } else { 0 };
        &self.goals[k * self.dim..(k + 1) * self.dim]
    }
}
