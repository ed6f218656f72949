//! OGBench `.npz` datasets with compact-dataset semantics (docs/ogbench.md 2.3).
//!
//! All rows are kept; a row is *valid* (may be a batch index) when its `terminals` flag is 0, i.e.
//! every row except the last of each episode. Row `t + 1` is the next observation of row `t`.

use std::path::{Path, PathBuf};

use lavl_datafiles::{NpyError, Npz};

use crate::error::{Result, TrainerError};

/// An offline dataset held in host memory.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// Row-major observations `(rows, obs_dim)`.
    pub observations: Vec<f32>,
    /// Row-major actions `(rows, action_dim)`.
    pub actions: Vec<f32>,
    /// Observation (= goal) dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Rows that may be drawn as batch indices (`terminals == 0`).
    pub valid_rows: Vec<u32>,
    /// For each row, the last valid row of its episode (`F(idx)` in docs/ogbench.md 4.2).
    pub final_valid_row: Vec<u32>,
    /// Where the data came from (file name or a synthetic label).
    pub source: String,
}

pub(crate) fn dataset_err(
    path: &Path,
    field: &str,
    expected: impl Into<String>,
    found: impl std::fmt::Display,
) -> TrainerError {
    TrainerError::Dataset {
        path: path.to_path_buf(),
        field: field.to_string(),
        expected: expected.into(),
        found: found.to_string(),
    }
}

impl Dataset {
    /// Number of rows (including the invalid last row of each episode).
    pub fn rows(&self) -> usize {
        self.final_valid_row.len()
    }

    /// Observation of row `i`.
    pub fn obs(&self, i: usize) -> &[f32] {
        &self.observations[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Action of row `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.actions[i * self.action_dim..(i + 1) * self.action_dim]
    }

    /// Builds a dataset from raw arrays, validating shapes and episode boundaries.
    ///
    /// `path` is used only in error messages.
    pub fn from_arrays(
        path: &Path,
        observations: Vec<f32>,
        obs_dim: usize,
        actions: Vec<f32>,
        action_dim: usize,
        terminals: Vec<bool>,
    ) -> Result<Dataset> {
        let rows = terminals.len();
        if rows < 2 {
            return Err(dataset_err(
                path,
                "terminals",
                "at least 2 rows",
                format!("{rows} rows"),
            ));
        }
        if obs_dim == 0 || observations.len() != rows * obs_dim {
            return Err(dataset_err(
                path,
                "observations",
                format!("shape ({rows}, obs_dim > 0)"),
                format!("{} values with obs_dim {obs_dim}", observations.len()),
            ));
        }
        if action_dim == 0 || actions.len() != rows * action_dim {
            return Err(dataset_err(
                path,
                "actions",
                format!("shape ({rows}, action_dim > 0)"),
                format!("{} values with action_dim {action_dim}", actions.len()),
            ));
        }
        if let Some(i) = observations.iter().position(|x| !x.is_finite()) {
            return Err(dataset_err(
                path,
                "observations",
                "finite values",
                format!("{} at row {}", observations[i], i / obs_dim),
            ));
        }
        if let Some(i) = actions.iter().position(|x| !x.is_finite()) {
            return Err(dataset_err(
                path,
                "actions",
                "finite values",
                format!("{} at row {}", actions[i], i / action_dim),
            ));
        }
        if !terminals[rows - 1] {
            return Err(dataset_err(
                path,
                "terminals",
                "the last row to end an episode (terminals[-1] = True)",
                "False",
            ));
        }
        // An episode needs at least one transition, so two terminal rows may not be adjacent
        // and row 0 may not be terminal.
        let mut start = 0usize;
        for (i, &t) in terminals.iter().enumerate() {
            if t {
                if i == start {
                    return Err(dataset_err(
                        path,
                        "terminals",
                        "episodes of at least 2 rows",
                        format!("an episode of 1 row at row {i}"),
                    ));
                }
                start = i + 1;
            }
        }
        // Compact terminals: 1 on the last valid row and on the invalid row of each episode.
        let mut final_valid_row = vec![0u32; rows];
        let mut next_final = (rows - 2) as u32;
        for i in (0..rows).rev() {
            if terminals[i] {
                next_final = i as u32 - 1;
                final_valid_row[i] = i as u32;
            } else {
                final_valid_row[i] = next_final;
            }
        }
        let valid_rows = (0..rows as u32)
            .filter(|&i| !terminals[i as usize])
            .collect();
        Ok(Dataset {
            observations,
            actions,
            obs_dim,
            action_dim,
            valid_rows,
            final_valid_row,
            source: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| path.display().to_string()),
        })
    }

    /// Loads an OGBench `np.savez_compressed` file. Extra arrays are ignored; `qpos`/`qvel`, when
    /// present, must have one row per observation.
    pub fn load_npz(path: &Path) -> Result<Dataset> {
        let mut npz = Npz::open(path).map_err(|e| from_npy(path, e))?;
        let (observations, obs_shape) = npz
            .f32_array("observations", 2)
            .map_err(|e| from_npy(path, e))?;
        let (actions, act_shape) = npz.f32_array("actions", 2).map_err(|e| from_npy(path, e))?;
        let (terminals, term_shape) = npz
            .bool_array("terminals", 1)
            .map_err(|e| from_npy(path, e))?;
        let rows = obs_shape[0];
        if act_shape[0] != rows {
            return Err(dataset_err(
                path,
                "actions",
                format!("{rows} rows (as observations)"),
                format!("{} rows", act_shape[0]),
            ));
        }
        if term_shape[0] != rows {
            return Err(dataset_err(
                path,
                "terminals",
                format!("shape ({rows},) (as observations)"),
                format!("shape ({},)", term_shape[0]),
            ));
        }
        for optional in ["qpos", "qvel"] {
            if npz.has(optional) {
                let shape = npz.shape(optional).map_err(|e| from_npy(path, e))?;
                if shape.len() != 2 || shape[0] != rows {
                    return Err(dataset_err(
                        path,
                        optional,
                        format!("shape ({rows}, n)"),
                        format!("shape {shape:?}"),
                    ));
                }
            }
        }
        Dataset::from_arrays(
            path,
            observations,
            obs_shape[1],
            actions,
            act_shape[1],
            terminals,
        )
    }

    /// The validation file beside a training file: `X.npz` -> `X-val.npz`.
    pub fn val_path(train: &Path) -> PathBuf {
        let stem = train
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        train.with_file_name(format!("{stem}-val.npz"))
    }
}

/// A dataset error of the shared reader, as the trainer's error that names the field.
pub(crate) fn from_npy(path: &Path, e: NpyError) -> TrainerError {
    match e {
        NpyError::Field {
            field,
            expected,
            found,
            ..
        } => dataset_err(path, &field, expected, found),
        NpyError::Missing { name, present, .. } => dataset_err(
            path,
            &name,
            "a required array",
            format!("missing (arrays in file: {present})"),
        ),
        NpyError::Format { array, why, .. } => dataset_err(
            path,
            array.as_deref().unwrap_or("(file)"),
            "a readable .npy array",
            why,
        ),
        NpyError::Archive { why, .. } => dataset_err(path, "(file)", "a .npz (zip) archive", why),
        NpyError::Io { source, .. } => TrainerError::io(path, source),
    }
}

/// Per-coordinate observation standardisation (`normalize_obs`): networks read
/// `(x[j] - mean[j]) / std[j]`, goals (an observation's first coordinates) likewise. Stored in
/// checkpoints as `lavl_runtime::names::obs_norm` and folded into the first layers by the
/// exporter (runtime/FORMAT.md section 1).
#[derive(Clone, Debug, PartialEq)]
pub struct ObsNorm {
    /// `[obs_dim]` means.
    pub mean: Vec<f32>,
    /// `[obs_dim]` scales, positive.
    pub std: Vec<f32>,
}

impl ObsNorm {
    /// The smallest scale: a coordinate that hardly varies in the data is not blown up.
    pub const MIN_STD: f64 = 1e-3;

    /// Mean and standard deviation (population, in f64) of every coordinate over all rows.
    /// With `shared_xy` the first two coordinates get one scale, the root of their mean
    /// variance, so that a direction or distance in standardised xy is the world's up to one
    /// factor (what `subgoals = "xy_direction"` needs).
    pub fn of(data: &Dataset, shared_xy: bool) -> ObsNorm {
        let d = data.obs_dim;
        let n = data.rows().max(1) as f64;
        let mut sum = vec![0.0f64; d];
        for row in data.observations.chunks_exact(d) {
            for (s, &x) in sum.iter_mut().zip(row) {
                *s += x as f64;
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let mut var = vec![0.0f64; d];
        for row in data.observations.chunks_exact(d) {
            for ((v, &x), m) in var.iter_mut().zip(row).zip(&mean) {
                *v += (x as f64 - m).powi(2);
            }
        }
        let mut var: Vec<f64> = var.iter().map(|v| v / n).collect();
        if shared_xy && d >= 2 {
            let shared = (var[0] + var[1]) / 2.0;
            var[0] = shared;
            var[1] = shared;
        }
        ObsNorm {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: var
                .iter()
                .map(|v| v.sqrt().max(Self::MIN_STD) as f32)
                .collect(),
        }
    }

    /// The identity for `dim` coordinates.
    pub fn identity(dim: usize) -> ObsNorm {
        ObsNorm {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Standardises row-major rows of `width <= obs_dim` coordinates (observations, or goals:
    /// an observation's prefix) in place.
    pub fn apply(&self, rows: &mut [f32], width: usize) {
        for row in rows.chunks_exact_mut(width) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = (*x - m) / s;
            }
        }
    }
}
