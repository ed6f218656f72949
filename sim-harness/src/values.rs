//! Inputs for value-function analysis: a grid of states over the maze's xy plane for a fixed
//! goal (value landscapes, the paper's Figure 2) and expert trajectories (Kendall order
//! consistency, the paper's appendix "Optimization Stability of LAN").
//!
//! Both are written as `.npz` files whose layout is the contract with the trainer's
//! `lavl-train value` (see the crate README, "Value landscapes and trajectories").

use std::path::Path;

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::env::{Body, Env, EnvError, EnvSpec};
use crate::expert::{AntGait, Expert, oracle_direction};
use crate::generate::episode_rng;
use crate::maze::Maze;
use lavl_datafiles::npy::{self, Array, Data, NpyError};

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum ValuesError {
    /// Env failure.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Reading or writing arrays failed.
    #[error(transparent)]
    Npy(#[from] NpyError),
    /// A setting is out of range.
    #[error("{field}: expected {expected}, found {found}")]
    Setting {
        /// Option name.
        field: &'static str,
        /// What is accepted.
        expected: String,
        /// What was given.
        found: String,
    },
}

/// A regular grid over the maze's bounding box with the points that lie in free cells.
#[derive(Clone, Debug, PartialEq)]
pub struct GridLayout {
    /// Grid points per world unit along each axis.
    pub resolution: f64,
    /// Columns (x).
    pub nx: usize,
    /// Rows (y).
    pub ny: usize,
    /// `[x_min, x_max, y_min, y_max]` of the whole grid (the maze's bounds, walls included).
    pub extent: [f64; 4],
    /// Row-major index `iy * nx + ix` of every kept point, increasing.
    pub index: Vec<usize>,
    /// xy of every kept point: the centre of its grid square.
    pub xy: Vec<[f64; 2]>,
}

impl GridLayout {
    /// Grid squares of side `1 / resolution` tiling the maze's bounds; a point is kept when its
    /// centre lies in a free maze cell.
    pub fn new(maze: &Maze, resolution: f64) -> Result<Self, ValuesError> {
        if !(resolution.is_finite() && resolution > 0.0 && resolution <= 16.0) {
            return Err(ValuesError::Setting {
                field: "--resolution",
                expected: "grid points per world unit in (0, 16]".into(),
                found: resolution.to_string(),
            });
        }
        let (x0, x1, y0, y1) = maze.bounds();
        let nx = ((x1 - x0) * resolution).round().max(1.0) as usize;
        let ny = ((y1 - y0) * resolution).round().max(1.0) as usize;
        let (dx, dy) = ((x1 - x0) / nx as f64, (y1 - y0) / ny as f64);
        let mut index = Vec::new();
        let mut xy = Vec::new();
        for iy in 0..ny {
            for ix in 0..nx {
                let p = [x0 + (ix as f64 + 0.5) * dx, y0 + (iy as f64 + 0.5) * dy];
                let (i, j) = Maze::xy_to_ij(p);
                if maze.is_free(i, j) {
                    index.push(iy * nx + ix);
                    xy.push(p);
                }
            }
        }
        Ok(GridLayout {
            resolution,
            nx,
            ny,
            extent: [x0, x1, y0, y1],
            index,
            xy,
        })
    }

    /// Side of one grid square along x and y.
    pub fn cell_size(&self) -> [f64; 2] {
        let [x0, x1, y0, y1] = self.extent;
        [(x1 - x0) / self.nx as f64, (y1 - y0) / self.ny as f64]
    }
}

/// The states of a value landscape: every free grid point, for one goal.
#[derive(Clone, Debug)]
pub struct ValueStates {
    /// Env id (canonical).
    pub env_id: String,
    /// 1-based evaluation task whose goal is used.
    pub task: usize,
    /// The grid.
    pub grid: GridLayout,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Observations, row-major `[n, obs_dim]`, row k at `grid.xy[k]`.
    pub observations: Vec<f64>,
    /// The goal observation.
    pub goal: Vec<f64>,
    /// xy of the goal (the task's goal-cell centre).
    pub goal_xy: [f64; 2],
}

/// Builds the value-landscape states for evaluation task `task` (1..=5) of `env`.
///
/// The goal is the centre of the task's goal cell (no xy noise, so the landscape has a fixed
/// goal) and its observation is built as OGBench builds goal observations: a base reset with
/// the agent's reset noise, the agent's random actions (5 point/ant, 40 humanoid; from the
/// ChaCha8 stream of `seed`), then the agent moved to the goal xy. For the point that is the
/// goal xy itself. Every state is the agent's noise-free reset pose (`qpos0`, zero velocity)
/// moved to the grid point's xy.
pub fn value_states(
    env: &mut Env,
    task: usize,
    resolution: f64,
    seed: u64,
) -> Result<ValueStates, ValuesError> {
    let tasks = env.maze().tasks();
    let (_, goal_cell) = *tasks
        .get(task.wrapping_sub(1))
        .ok_or_else(|| ValuesError::Setting {
            field: "--task",
            expected: "an evaluation task id in 1..=5".into(),
            found: task.to_string(),
        })?;
    let grid = GridLayout::new(env.maze(), resolution)?;
    let goal_xy = Maze::ij_to_xy(goal_cell);
    let mut rng = episode_rng(seed, task as u64);
    env.base_reset(&mut rng)?;
    let na = env.action_dim();
    let actions: Vec<Vec<f64>> = (0..env.spec().body.goal_random_actions())
        .map(|_| (0..na).map(|_| rng.random_range(-1.0..=1.0)).collect())
        .collect();
    let goal = env.goal_obs_after(&actions, goal_xy)?;
    env.reset_physics();
    let mut observations = Vec::with_capacity(grid.xy.len() * env.obs_dim());
    let mut ob = Vec::with_capacity(env.obs_dim());
    for &p in &grid.xy {
        env.set_xy(p);
        env.observe(&mut ob);
        observations.extend_from_slice(&ob);
    }
    Ok(ValueStates {
        env_id: env.spec().id(),
        task,
        obs_dim: env.obs_dim(),
        grid,
        observations,
        goal,
        goal_xy,
    })
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

fn i64_array(v: &[usize]) -> Array {
    Array {
        shape: vec![v.len()],
        data: Data::I64(v.iter().map(|&x| x as i64).collect()),
    }
}

fn f32_1d(v: &[f64]) -> Array {
    Array {
        shape: vec![v.len()],
        data: Data::F32(f32s(v)),
    }
}

/// The env id as UTF-8 bytes in an int64 array (the `.npy` writer has no string dtype):
/// `bytes(arr.astype('u1')).decode()` in NumPy.
fn id_array(id: &str) -> Array {
    Array {
        shape: vec![id.len()],
        data: Data::I64(id.bytes().map(i64::from).collect()),
    }
}

impl ValueStates {
    /// Number of states.
    pub fn len(&self) -> usize {
        self.grid.xy.len()
    }

    /// True when no grid point is free (never for the OGBench mazes).
    pub fn is_empty(&self) -> bool {
        self.grid.xy.is_empty()
    }

    /// Writes the `.npz` (layout in the crate README).
    pub fn write_npz(&self, path: &Path) -> Result<(), ValuesError> {
        let n = self.len();
        let xy: Vec<f64> = self.grid.xy.iter().flatten().copied().collect();
        let obs = Array::f32_2d(n, self.obs_dim, f32s(&self.observations));
        let goal = f32_1d(&self.goal);
        let xy = Array::f32_2d(n, 2, f32s(&xy));
        let goal_xy = f32_1d(&self.goal_xy);
        let grid_shape = i64_array(&[self.grid.ny, self.grid.nx]);
        let grid_index = i64_array(&self.grid.index);
        let extent = f32_1d(&self.grid.extent);
        let resolution = f32_1d(&[self.grid.resolution]);
        let task = i64_array(&[self.task]);
        let env_id = id_array(&self.env_id);
        npy::write_npz(
            path,
            &[
                ("observations", &obs),
                ("goal", &goal),
                ("xy", &xy),
                ("goal_xy", &goal_xy),
                ("grid_shape", &grid_shape),
                ("grid_index", &grid_index),
                ("extent", &extent),
                ("resolution", &resolution),
                ("task", &task),
                ("env_id", &env_id),
            ],
        )?;
        Ok(())
    }
}

/// What a plot needs from a value-states file.
#[derive(Clone, Debug)]
pub struct StatesFile {
    /// Env id stored in the file.
    pub env_id: String,
    /// The grid (from `grid_shape`, `extent`, `resolution`, `grid_index`, `xy`).
    pub grid: GridLayout,
    /// Goal xy.
    pub goal_xy: [f64; 2],
}

fn bad(
    path: &Path,
    name: &str,
    expected: impl Into<String>,
    found: impl Into<String>,
) -> ValuesError {
    ValuesError::Npy(NpyError::field(path, name, expected, found.into()))
}

fn shape_str(a: &Array) -> String {
    format!("shape {:?}", a.shape)
}

impl StatesFile {
    /// Reads a file written by [`ValueStates::write_npz`], checking the arrays agree.
    pub fn read(path: &Path) -> Result<Self, ValuesError> {
        let arrays = npy::read_npz(path)?;
        let get = |name: &str| npy::get(path, &arrays, name);
        let ints = |name: &str| -> Result<Vec<i64>, ValuesError> {
            match &get(name)?.data {
                Data::I64(v) => Ok(v.clone()),
                _ => Err(bad(path, name, "dtype int64", "another dtype")),
            }
        };
        let shape = ints("grid_shape")?;
        let [ny, nx] = shape[..] else {
            return Err(bad(
                path,
                "grid_shape",
                "2 entries [ny, nx]",
                format!("{shape:?}"),
            ));
        };
        if ny <= 0 || nx <= 0 {
            return Err(bad(
                path,
                "grid_shape",
                "positive sizes",
                format!("{shape:?}"),
            ));
        }
        let (ny, nx) = (ny as usize, nx as usize);
        let extent = get("extent")?.to_f64();
        let [x0, x1, y0, y1] = extent[..] else {
            return Err(bad(
                path,
                "extent",
                "4 entries",
                format!("{} entries", extent.len()),
            ));
        };
        let resolution = get("resolution")?.to_f64();
        let resolution = *resolution
            .first()
            .ok_or_else(|| bad(path, "resolution", "1 entry", "0 entries"))?;
        let index = ints("grid_index")?;
        let xy_a = get("xy")?;
        let n = index.len();
        if xy_a.shape != [n, 2] {
            return Err(bad(
                path,
                "xy",
                format!("shape [{n}, 2] (one row per grid_index)"),
                shape_str(xy_a),
            ));
        }
        let obs = get("observations")?;
        if obs.shape.first() != Some(&n) {
            return Err(bad(
                path,
                "observations",
                format!("{n} rows"),
                shape_str(obs),
            ));
        }
        let mut idx = Vec::with_capacity(n);
        for &k in &index {
            if k < 0 || k as usize >= nx * ny {
                return Err(bad(
                    path,
                    "grid_index",
                    format!("entries in 0..{}", nx * ny),
                    k.to_string(),
                ));
            }
            idx.push(k as usize);
        }
        let xy_f = xy_a.to_f64();
        let xy = xy_f.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        let g = get("goal_xy")?.to_f64();
        let [gx, gy] = g[..] else {
            return Err(bad(
                path,
                "goal_xy",
                "2 entries",
                format!("{} entries", g.len()),
            ));
        };
        let env_id = ints("env_id")?
            .iter()
            .map(|&b| u8::try_from(b).map(char::from))
            .collect::<Result<String, _>>()
            .map_err(|_| bad(path, "env_id", "UTF-8 bytes", "values outside 0..=255"))?;
        Ok(StatesFile {
            env_id,
            grid: GridLayout {
                resolution,
                nx,
                ny,
                extent: [x0, x1, y0, y1],
                index: idx,
                xy,
            },
            goal_xy: [gx, gy],
        })
    }

    /// The env spec of the stored id.
    pub fn spec(&self) -> Result<EnvSpec, EnvError> {
        EnvSpec::parse(&self.env_id)
    }
}

/// Reads a values `.npy` (`[n]` or `[n, 1]`, float32 or float64) that must have `n` rows; every
/// value must be finite.
pub fn read_values(path: &Path, n: usize) -> Result<Vec<f64>, ValuesError> {
    let a = npy::read_npy(path)?;
    let ok_shape = a.shape == [n] || a.shape == [n, 1];
    if !ok_shape {
        return Err(bad(
            path,
            "values",
            format!("shape [{n}] or [{n}, 1] (one value per state)"),
            shape_str(&a),
        ));
    }
    if !matches!(a.data, Data::F32(_) | Data::F64(_)) {
        return Err(bad(
            path,
            "values",
            "dtype float32 or float64",
            "another dtype",
        ));
    }
    let v = a.to_f64();
    if let Some(k) = v.iter().position(|x| !x.is_finite()) {
        return Err(bad(
            path,
            "values",
            "finite values",
            format!("{} at row {k}", v[k]),
        ));
    }
    Ok(v)
}

/// Expert trajectories for Kendall order consistency.
#[derive(Clone, Debug, Default)]
pub struct Trajectories {
    /// Observation dimension.
    pub obs_dim: usize,
    /// Every episode's observations `s_0 .. s_T`, concatenated, row-major.
    pub observations: Vec<f64>,
    /// xy of every row.
    pub xy: Vec<[f64; 2]>,
    /// Row offsets: episode e is rows `offsets[e] .. offsets[e + 1]`.
    pub offsets: Vec<usize>,
    /// Goal observation of every episode, row-major `[episodes, obs_dim]`.
    pub goals: Vec<f64>,
    /// Goal xy of every episode.
    pub goal_xy: Vec<[f64; 2]>,
    /// 1-based task of every episode.
    pub task: Vec<usize>,
    /// Whether the episode reached its goal (then its last row is within the success radius).
    pub success: Vec<bool>,
}

/// Trajectory settings.
#[derive(Clone, Debug)]
pub struct TrajConfig {
    /// Episodes per task.
    pub episodes: usize,
    /// Seed: episode e of task t uses the ChaCha8 stream `t * 1_000_000 + e`, as evaluation does,
    /// so start and goal equal those of `--expert --seed S`.
    pub seed: u64,
    /// Tasks (1-based); empty = all five.
    pub tasks: Vec<usize>,
    /// Expert action noise (0 = the noise-free expert, the default of the command).
    pub sigma: f64,
    /// Step cap (default: the env's evaluation cap).
    pub max_steps: Option<usize>,
    /// The ant expert's gait.
    pub gait: AntGait,
}

/// The point's oracle, aiming at the goal point itself inside the goal cell (as the ant expert
/// does): OGBench's data-collection oracle aims at the goal cell's centre, which misses goals
/// that the xy noise put more than the success radius away from it.
fn point_towards_goal<R: Rng>(env: &Env, sigma: f64, rng: &mut R, out: &mut [f64]) {
    let (xy, goal) = (env.xy(), env.goal_xy());
    let d = if Maze::xy_to_ij(xy) == Maze::xy_to_ij(goal) {
        let v = [goal[0] - xy[0], goal[1] - xy[1]];
        let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
        // Full speed far away, no overshoot close by (the action moves the point 0.2 per unit).
        let s = (n / 0.2).min(1.0) / (n + 1e-6);
        [v[0] * s, v[1] * s]
    } else {
        oracle_direction(env.maze(), xy, goal)
    };
    out[..2].copy_from_slice(&d);
    if sigma > 0.0 {
        for a in out.iter_mut() {
            let z: f64 = StandardNormal.sample(rng);
            *a += sigma * z;
        }
    }
}

/// Runs the scripted expert on the evaluation tasks and records every episode: the observation
/// before each action and the one after the last, until success or the cap. The ant uses the
/// dataset expert (its gait aims at the goal point inside the goal cell); the point uses the
/// oracle direction, aiming at the goal point inside the goal cell.
pub fn trajectories(
    env: &mut Env,
    cfg: &TrajConfig,
    progress: &mut dyn FnMut(),
) -> Result<Trajectories, ValuesError> {
    let agent = env.spec().body;
    let mut expert = Expert::for_body(agent)
        .ok_or_else(|| ValuesError::Setting {
            field: "--env",
            expected: "a pointmaze or antmaze env (the humanoid has no scripted expert)".into(),
            found: env.spec().id(),
        })?
        .with_sigma(cfg.sigma)
        .with_gait(cfg.gait);
    let ids: Vec<usize> = if cfg.tasks.is_empty() {
        (1..=5).collect()
    } else {
        cfg.tasks.clone()
    };
    let tasks = env.maze().tasks();
    let cap = cfg.max_steps.unwrap_or(env.spec().eval_cap());
    let mut out = Trajectories {
        obs_dim: env.obs_dim(),
        offsets: vec![0],
        ..Default::default()
    };
    let mut action = vec![0.0; env.action_dim()];
    let mut ob = Vec::with_capacity(env.obs_dim());
    for &tid in &ids {
        let (init, goal_cell) =
            *tasks
                .get(tid.wrapping_sub(1))
                .ok_or_else(|| ValuesError::Setting {
                    field: "--tasks",
                    expected: "task ids in 1..=5".into(),
                    found: tid.to_string(),
                })?;
        for e in 0..cfg.episodes {
            let mut rng = episode_rng(cfg.seed, (tid as u64) * 1_000_000 + e as u64);
            let (o, goal) = env.reset_task(init, goal_cell, &mut rng)?;
            ob.clone_from(&o);
            expert.reset(&mut rng);
            let mut success = false;
            out.observations.extend_from_slice(&ob);
            out.xy.push(env.xy());
            for _ in 0..cap {
                if agent == Body::Point {
                    point_towards_goal(env, cfg.sigma, &mut rng, &mut action);
                } else {
                    expert.act(env, &mut rng, &mut action);
                }
                for a in action.iter_mut() {
                    *a = a.clamp(-1.0, 1.0);
                }
                let info = env.step(&action)?;
                env.observe(&mut ob);
                out.observations.extend_from_slice(&ob);
                out.xy.push(env.xy());
                if info.success {
                    success = true;
                    break;
                }
            }
            out.offsets.push(out.xy.len());
            out.goals.extend_from_slice(&goal);
            out.goal_xy.push(env.goal_xy());
            out.task.push(tid);
            out.success.push(success);
            progress();
        }
    }
    Ok(out)
}

impl Trajectories {
    /// Number of episodes.
    pub fn episodes(&self) -> usize {
        self.task.len()
    }

    /// Writes the `.npz` (layout in the crate README).
    pub fn write_npz(&self, path: &Path, env_id: &str) -> Result<(), ValuesError> {
        let rows = self.xy.len();
        let eps = self.episodes();
        let d = self.obs_dim;
        let mut terminals = vec![false; rows];
        let mut episode = Vec::with_capacity(rows);
        let mut row_goals = Vec::with_capacity(rows * d);
        for e in 0..eps {
            let (a, b) = (self.offsets[e], self.offsets[e + 1]);
            terminals[b - 1] = true;
            for _ in a..b {
                episode.push(e);
                row_goals.extend_from_slice(&self.goals[e * d..(e + 1) * d]);
            }
        }
        let flat = |v: &[[f64; 2]]| -> Vec<f64> { v.iter().flatten().copied().collect() };
        let obs = Array::f32_2d(rows, d, f32s(&self.observations));
        let goals = Array::f32_2d(rows, d, f32s(&row_goals));
        let ep_goals = Array::f32_2d(eps, d, f32s(&self.goals));
        let xy = Array::f32_2d(rows, 2, f32s(&flat(&self.xy)));
        let goal_xy = Array::f32_2d(eps, 2, f32s(&flat(&self.goal_xy)));
        let terminals = Array {
            shape: vec![rows],
            data: Data::Bool(terminals),
        };
        let offsets = i64_array(&self.offsets);
        let episode = i64_array(&episode);
        let task = i64_array(&self.task);
        let success = Array {
            shape: vec![eps],
            data: Data::Bool(self.success.clone()),
        };
        let env_id = id_array(env_id);
        npy::write_npz(
            path,
            &[
                ("observations", &obs),
                ("goals", &goals),
                ("terminals", &terminals),
                ("episode", &episode),
                ("episode_offsets", &offsets),
                ("episode_goals", &ep_goals),
                ("xy", &xy),
                ("goal_xy", &goal_xy),
                ("task", &task),
                ("success", &success),
                ("env_id", &env_id),
            ],
        )?;
        Ok(())
    }
}

/// Kendall order consistency of `values` (one per row of the trajectories file `trajectories`)
/// over its successful episodes: the file's `episode_offsets` split the rows into episodes, and
/// episodes whose `success` is false are left out (the metric is defined on trajectories that
/// reach their goal).
pub fn kendall_summary(
    trajectories: &Path,
    values: &Path,
) -> Result<lavl_datafiles::kendall::Summary, ValuesError> {
    let mut npz = lavl_datafiles::Npz::open(trajectories)?;
    let offsets = match npz.array("episode_offsets")?.data {
        Data::I64(v) if v.first() == Some(&0) && v.windows(2).all(|w| w[0] <= w[1]) => v,
        _ => {
            return Err(bad(
                trajectories,
                "episode_offsets",
                "int64 offsets from 0, non-decreasing",
                "another array",
            ));
        }
    };
    let offsets: Vec<usize> = offsets.iter().map(|&o| o as usize).collect();
    let Data::Bool(success) = npz.array("success")?.data else {
        return Err(bad(trajectories, "success", "dtype bool", "another dtype"));
    };
    if success.len() + 1 != offsets.len() {
        return Err(bad(
            trajectories,
            "success",
            format!("{} entries (one per episode)", offsets.len() - 1),
            format!("{}", success.len()),
        ));
    }
    let rows = *offsets.last().unwrap_or(&0);
    let v = read_values(values, rows)?;
    lavl_datafiles::kendall::summarise(&v, &offsets, &success).ok_or_else(|| {
        bad(
            trajectories,
            "success",
            "a successful episode with two or more rows",
            "none",
        )
    })
}
