//! `value-states`, `plot-values`, `value-map`, `value`, `trajectories` and `kendall`: the
//! inputs, numbers and plots of value analysis.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use lavl_datafiles::npy;
use sim_harness::env::{Env, EnvSpec, default_assets_dir};
use sim_harness::expert::AntGait;
use sim_harness::maze::Maze;
use sim_harness::policy::check_model_meta;
use sim_harness::{valueplot, values};

use super::common::{PolicyFile, bar};

/// The states a value is evaluated at: a grid over the maze's free cells, for one task's goal.
#[derive(Args, Debug)]
pub(crate) struct GridArgs {
    /// Evaluation task (1..=5) whose goal cell is the fixed goal.
    #[arg(long, default_value_t = 1)]
    task: usize,
    /// Grid points per world unit (a maze cell is 4 units).
    #[arg(long, default_value_t = 2.0)]
    resolution: f64,
    /// Seed of the goal observation's reset noise and random actions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Args, Debug)]
pub(crate) struct ValueStatesArgs {
    /// Env id, e.g. antmaze-large or pointmaze-medium-navigate-v0.
    #[arg(long)]
    env: String,
    #[command(flatten)]
    grid: GridArgs,
    /// Output .npz.
    #[arg(long)]
    out: PathBuf,
    /// Directory with the OGBench agent XMLs.
    #[arg(long)]
    assets: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub(crate) struct PlotValuesArgs {
    /// Env id; must be the agent and maze the states were made for (default: the stored one).
    #[arg(long)]
    env: Option<String>,
    /// States file written by `value-states`.
    #[arg(long)]
    states: PathBuf,
    /// Values .npy, one per state ([n] or [n, 1], float32/float64); repeat for more panels.
    #[arg(long, required = true)]
    values: Vec<PathBuf>,
    /// Panel title, one per --values in the same order (default: the file stem).
    #[arg(long)]
    label: Vec<String>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
pub(crate) struct ValueMapArgs {
    /// LAVL blob exported with `lavl-export --with-value`.
    #[arg(long)]
    policy: PathBuf,
    /// Env id (default: the blob's).
    #[arg(long)]
    env: Option<String>,
    /// Accept a blob trained on another maze of the same agent.
    #[arg(long)]
    any_maze: bool,
    #[command(flatten)]
    grid: GridArgs,
    /// Panel title.
    #[arg(long, default_value = "LAVL")]
    label: String,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Also write the states (.npz, as `value-states`).
    #[arg(long)]
    states_out: Option<PathBuf>,
    /// Also write the values (.npy, float32 [n]).
    #[arg(long)]
    values_out: Option<PathBuf>,
    /// Directory with the OGBench agent XMLs.
    #[arg(long)]
    assets: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub(crate) struct ValueArgs {
    /// LAVL blob exported with `lavl-export --with-value`.
    #[arg(long)]
    policy: PathBuf,
    /// `value-states` or `trajectories` file: `observations` [n, D] and `goal` [D] or `goals` [n, D].
    #[arg(long)]
    states: PathBuf,
    /// Output .npy, float32 [n].
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
pub(crate) struct TrajArgs {
    /// Env id (pointmaze or antmaze).
    #[arg(long)]
    env: String,
    /// Episodes per task.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed (episode e of task t: the stream evaluation uses, so starts and goals match
    /// `--expert --seed S`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Only these tasks (1..=5, comma separated).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<usize>,
    /// Expert action noise std (default 0: the noise-free expert, closest to optimal).
    #[arg(long, default_value_t = 0.0)]
    sigma: f64,
    /// The ant expert's gait: `reflex` (the default) or `trot`.
    #[arg(long, value_enum, default_value_t = AntGait::Reflex)]
    gait: AntGait,
    /// Episode cap (default: OGBench's eval cap).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Output .npz.
    #[arg(long)]
    out: PathBuf,
    /// Directory with the OGBench agent XMLs.
    #[arg(long)]
    assets: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
pub(crate) struct KendallArgs {
    /// A `sim-harness trajectories` file.
    #[arg(long)]
    trajectories: PathBuf,
    /// Values .npy, one per trajectory row ([n] or [n, 1], float32/float64), as `sim-harness
    /// value` or `lavl-train value` writes them for that file.
    #[arg(long)]
    values: PathBuf,
    /// Output JSON: kendall_mean, kendall_std, kendall_min, kendall_max, episodes, trajectories.
    #[arg(long)]
    out: PathBuf,
}

pub(crate) fn run_value_states(a: ValueStatesArgs) -> Result<()> {
    let spec = EnvSpec::parse(&a.env)?;
    let mut env = Env::new(spec, &a.assets.unwrap_or_else(default_assets_dir))?;
    let vs = values::value_states(&mut env, a.grid.task, a.grid.resolution, a.grid.seed)?;
    vs.write_npz(&a.out)?;
    println!(
        "{} task {}: {} states on a {} x {} grid ({} per unit), goal xy ({}, {}) -> {}",
        vs.env_id,
        vs.task,
        vs.len(),
        vs.grid.ny,
        vs.grid.nx,
        vs.grid.resolution,
        vs.goal_xy[0],
        vs.goal_xy[1],
        a.out.display()
    );
    Ok(())
}

pub(crate) fn run_plot_values(a: PlotValuesArgs) -> Result<()> {
    let states = values::StatesFile::read(&a.states)?;
    let stored = states
        .spec()
        .with_context(|| format!("{}: env_id", a.states.display()))?;
    let spec = match &a.env {
        Some(e) => {
            let s = EnvSpec::parse(e)?;
            if (s.body, s.maze) != (stored.body, stored.maze) {
                bail!(
                    "--env {} does not match the states file {}, made for {}",
                    s.id(),
                    a.states.display(),
                    stored.id()
                );
            }
            s
        }
        None => stored,
    };
    if !a.label.is_empty() && a.label.len() != a.values.len() {
        bail!(
            "--label: expected one per --values ({}), found {}",
            a.values.len(),
            a.label.len()
        );
    }
    let n = states.grid.xy.len();
    let vals: Vec<Vec<f64>> = a
        .values
        .iter()
        .map(|p| values::read_values(p, n))
        .collect::<Result<_, _>>()?;
    let labels: Vec<String> = if a.label.is_empty() {
        a.values
            .iter()
            .map(|p| {
                p.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            })
            .collect()
    } else {
        a.label.clone()
    };
    let panels: Vec<valueplot::ValuePanel<'_>> = labels
        .iter()
        .zip(&vals)
        .map(|(l, v)| valueplot::ValuePanel {
            label: l,
            values: v,
        })
        .collect();
    let maze = Maze::new(spec.maze);
    valueplot::plot_values(&a.out, &maze, &states.grid, states.goal_xy, &panels)?;
    println!("plot: {} ({} panels)", a.out.display(), panels.len());
    Ok(())
}

pub(crate) fn run_value_map(a: ValueMapArgs) -> Result<()> {
    let mut file = PolicyFile::read(&a.policy)?;
    let model = file.model()?;
    let meta = model.meta();
    require_value(&meta, &a.policy)?;
    let env_id = a.env.clone().unwrap_or_else(|| meta.env_id().to_string());
    let spec = EnvSpec::parse(&env_id)?;
    check_model_meta(&meta, &spec, a.any_maze).context("refusing to map this policy's value")?;
    let mut env = Env::new(spec, &a.assets.clone().unwrap_or_else(default_assets_dir))?;
    let vs = values::value_states(&mut env, a.grid.task, a.grid.resolution, a.grid.seed)?;
    let mut policy = lavl_runtime::Policy::new(&model);
    // A model of xy goals reads the goal observation's first coordinates.
    let goal: Vec<f32> = vs.goal[..meta.goal_dim].iter().map(|&x| x as f32).collect();
    let mut obs = vec![0.0f32; vs.obs_dim];
    let mut v = Vec::with_capacity(vs.len());
    for row in vs.observations.chunks_exact(vs.obs_dim) {
        for (d, s) in obs.iter_mut().zip(row) {
            *d = *s as f32;
        }
        let x = policy
            .value(&obs, &goal)
            .map_err(|e| anyhow::anyhow!("V at row {}: {e}", v.len()))?;
        v.push(x as f64);
    }
    if let Some(p) = &a.states_out {
        vs.write_npz(p)?;
        println!("states: {}", p.display());
    }
    if let Some(p) = &a.values_out {
        let arr = npy::Array {
            shape: vec![v.len()],
            data: npy::Data::F32(v.iter().map(|&x| x as f32).collect()),
        };
        npy::write_npy(p, &arr)?;
        println!("values: {}", p.display());
    }
    let panel = valueplot::ValuePanel {
        label: &a.label,
        values: &v,
    };
    valueplot::plot_values(&a.out, env.maze(), &vs.grid, vs.goal_xy, &[panel])?;
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    println!(
        "{} task {}: V over {} states in [{lo:.3}, {hi:.3}] -> {}",
        vs.env_id,
        vs.task,
        v.len(),
        a.out.display()
    );
    Ok(())
}

pub(crate) fn run_value(a: ValueArgs) -> Result<()> {
    let mut file = PolicyFile::read(&a.policy)?;
    let model = file.model()?;
    let meta = model.meta();
    require_value(&meta, &a.policy)?;
    // The files hold goal observations; a model of xy goals reads their first coordinates.
    let rows = lavl_datafiles::rows::RowsWithGoals::read(&a.states, meta.obs_dim)?;
    let mut policy = lavl_runtime::Policy::new(&model);
    let mut v = Vec::with_capacity(rows.len());
    for k in 0..rows.len() {
        let x = policy
            .value(rows.observation(k), &rows.goal(k)[..meta.goal_dim])
            .map_err(|e| anyhow::anyhow!("V at row {k}: {e}"))?;
        v.push(x);
    }
    let arr = npy::Array {
        shape: vec![v.len()],
        data: npy::Data::F32(v),
    };
    npy::write_npy(&a.out, &arr)?;
    println!("{} values -> {}", rows.len(), a.out.display());
    Ok(())
}

pub(crate) fn run_trajectories(a: TrajArgs) -> Result<()> {
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    if !(a.sigma.is_finite() && a.sigma >= 0.0) {
        bail!("--sigma must be a non-negative number, found {}", a.sigma);
    }
    let spec = EnvSpec::parse(&a.env)?;
    let mut env = Env::new(spec, &a.assets.clone().unwrap_or_else(default_assets_dir))?;
    let cfg = values::TrajConfig {
        episodes: a.episodes,
        seed: a.seed,
        tasks: a.tasks.clone(),
        sigma: a.sigma,
        max_steps: a.max_steps,
        gait: a.gait,
    };
    let n_tasks = if a.tasks.is_empty() { 5 } else { a.tasks.len() };
    let pb = bar((n_tasks * a.episodes) as u64, a.quiet, &spec.id());
    let mut progress = || pb.inc(1);
    let t = values::trajectories(&mut env, &cfg, &mut progress)?;
    pb.finish_and_clear();
    t.write_npz(&a.out, &spec.id())?;
    let ok = t.success.iter().filter(|&&s| s).count();
    println!(
        "{}: {} episodes ({} reached the goal), {} rows -> {}",
        spec.id(),
        t.episodes(),
        ok,
        t.xy.len(),
        a.out.display()
    );
    Ok(())
}

pub(crate) fn run_kendall(a: KendallArgs) -> Result<()> {
    let k = values::kendall_summary(&a.trajectories, &a.values)?;
    let report = serde_json::json!({
        "kendall_mean": k.mean,
        "kendall_std": k.std,
        "kendall_min": k.min,
        "kendall_max": k.max,
        "episodes": k.episodes,
        "trajectories": a.trajectories.display().to_string(),
    });
    let text = serde_json::to_string_pretty(&report)? + "\n";
    lavl_datafiles::write_atomic(&a.out, text.as_bytes())
        .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "Kendall {:.4} +- {:.4} over {} successful episodes -> {}",
        k.mean,
        k.std,
        k.episodes,
        a.out.display()
    );
    Ok(())
}

/// Refuses a policy blob exported without its value networks.
fn require_value(meta: &lavl_runtime::Meta<'_>, policy: &std::path::Path) -> Result<()> {
    if !meta.has_value {
        bail!(
            "policy {} has no value networks: export the LAVL checkpoint with `lavl-export --with-value` (HIQL/GCIVL values come from `lavl-train value` and `plot-values`)",
            policy.display()
        );
    }
    Ok(())
}
