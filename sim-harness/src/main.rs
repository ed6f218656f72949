//! `sim-harness`: evaluate LAVL policies (or the scripted experts) on OGBench locomaze tasks,
//! generate datasets in OGBench's layout, replay recorded actions, and write the inputs and plots
//! of value analysis (value landscapes, expert trajectories).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use lavl_datafiles::npy;
use sim_harness::env::{DatasetKind, Env, EnvSpec, default_assets_dir};
use sim_harness::eval::{self, Controller, EvalConfig, Report};
use sim_harness::expert::{AntGait, Expert};
use sim_harness::generate::{self, ActionLabel, GenConfig};
use sim_harness::maze::Maze;
use sim_harness::policy::{RuntimeController, Subgoals, check_model};
use sim_harness::{curves, plot, replay, valueplot, values};

#[derive(Parser, Debug)]
#[command(
    name = "sim-harness",
    version,
    about = "OGBench locomaze on MuJoCo: evaluate LAVL policies, generate datasets, replay actions, map values",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    eval: EvalArgs,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Generate a dataset (OGBench .npz layout) with the scripted expert.
    Generate(GenArgs),
    /// Replay actions from a recorded initial state and write the observations.
    Replay(ReplayArgs),
    /// Write a grid of states over the maze's xy plane and one task's goal (value landscapes).
    ValueStates(ValueStatesArgs),
    /// Plot value landscapes (one panel per --values file) over the maze.
    PlotValues(PlotValuesArgs),
    /// Value landscape of a LAVL blob exported --with-value: states, V and the plot in one call.
    ValueMap(ValueMapArgs),
    /// V(s, g) of a LAVL blob (exported --with-value) for every row of a states or trajectories
    /// file, as `lavl-train value` writes it for a checkpoint.
    Value(ValueArgs),
    /// Record scripted-expert trajectories on the evaluation tasks (Kendall order consistency).
    Trajectories(TrajArgs),
    /// Kendall order consistency of values along the successful episodes of a trajectories file.
    Kendall(KendallArgs),
    /// Plot training curves: success of evaluated checkpoints and logged losses, one line per run.
    PlotCurves(PlotCurvesArgs),
}

#[derive(Args, Debug)]
struct KendallArgs {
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

#[derive(Args, Debug)]
struct PlotCurvesArgs {
    /// A run as LABEL=RUN_DIR (its metrics.jsonl and curve/stepN.eval.json); repeat per run.
    #[arg(long, required = true)]
    run: Vec<curves::RunArg>,
    /// The final `--json` report of each run, in --run order (its step: the last logged one).
    #[arg(long = "final")]
    final_eval: Vec<PathBuf>,
    /// Figure title.
    #[arg(long, default_value = "training curves")]
    title: String,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct EvalArgs {
    /// Policy blob (lavl-runtime format) to evaluate.
    #[arg(long, conflicts_with = "expert")]
    policy: Option<PathBuf>,
    /// Drive the policy's low-level actor with the BFS oracle's subgoals instead of its own
    /// high-level actor (a diagnostic of the low level alone; LAVL blobs exported with
    /// --with-value, which carry `rep`, or flat blobs, given the subgoal as their goal): the
    /// subgoal is the point this far along the oracle's path (world units; 2.7 is the median
    /// 25-step displacement of the reflex ant dataset).
    #[arg(long, requires = "policy", value_name = "DISTANCE")]
    oracle_subgoals: Option<f64>,
    /// Inject a fault between the simulation and the controller, as KIND=LEVEL; repeat for
    /// several: obs-noise=SIGMA, obs-delay=STEPS, action-delay=STEPS, drop=PROBABILITY (the
    /// actuators hold the last applied action), nan=PROBABILITY (one sensor reads NaN or Inf;
    /// a refused reading makes the controller hold its last command, counted in the report),
    /// stuck=DIMENSIONS, saturation=LEVEL.
    #[arg(long, value_name = "KIND=LEVEL")]
    fault: Vec<sim_harness::faults::Fault>,
    /// Evaluate the scripted expert instead of a policy.
    #[arg(long)]
    expert: bool,
    /// Expert action noise std (default: the dataset's, 0.5 point / 0.2 ant).
    #[arg(long, requires = "expert")]
    expert_sigma: Option<f64>,
    /// The ant expert's gait: `reflex` (phase read from the joints, the default) or `trot`
    /// (phase from a hidden clock).
    #[arg(long, value_enum, default_value_t = AntGait::Reflex, requires = "expert")]
    gait: AntGait,
    /// Env id, e.g. antmaze-large-navigate-v0 or antmaze-large (default: the model's env id).
    #[arg(long)]
    env: Option<String>,
    /// Accept a blob trained on another maze (or dataset kind) of the same agent; the
    /// dimensions must still match.
    #[arg(long, requires = "policy")]
    any_maze: bool,
    /// Episodes per task.
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Only these tasks (1..=5, comma separated).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<usize>,
    /// Episode cap override (default: OGBench's eval cap).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Write the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write a top-down PNG with every episode's path.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Pace steps at the control period (or --rate) and count deadline misses.
    #[arg(long)]
    realtime: bool,
    /// Control rate in Hz for --realtime (default: the env's, 10 Hz point/ant, 40 Hz humanoid).
    #[arg(long, requires = "realtime")]
    rate: Option<f64>,
    /// Directory with the OGBench agent XMLs (default: third_party/ogbench/assets).
    #[arg(long)]
    assets: Option<PathBuf>,
    /// The runtime's dense kernels: what the model picks on this CPU, or one set. The sets
    /// differ in float rounding, which the ant's contacts amplify over an episode, so pin one
    /// to reproduce a figure measured on another CPU.
    #[arg(long, default_value = "best", requires = "policy")]
    kernels: lavl_runtime::Kernels,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum KindArg {
    Navigate,
    Stitch,
}

#[derive(Args, Debug)]
struct GenArgs {
    /// Env id, e.g. antmaze-medium (a kind in the id is overridden by --kind).
    #[arg(long)]
    env: String,
    /// Dataset kind (default: the one in the env id, else navigate).
    #[arg(long, value_enum)]
    kind: Option<KindArg>,
    /// Train episodes (default: OGBench's count); validation gets episodes / 10.
    #[arg(long)]
    episodes: Option<usize>,
    /// Rows per episode (default: OGBench's, e.g. 1001 navigate, 201 stitch).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output train file; the validation file gets a -val suffix.
    #[arg(long)]
    out: PathBuf,
    /// Worker threads (default: available cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Expert action noise std override.
    #[arg(long)]
    sigma: Option<f64>,
    /// The ant expert's gait: `reflex` (phase read from the joints, the default) or `trot`
    /// (phase from a hidden clock).
    #[arg(long, value_enum, default_value_t = AntGait::Reflex)]
    gait: AntGait,
    /// What `actions` records: `executed` (the noisy action applied, OGBench's datasets) or
    /// `expert` (the expert's noise-free action while the noisy one is applied, DART; the
    /// applied ones go to `executed_actions`).
    #[arg(long, value_enum, default_value_t = ActionLabel::Executed)]
    action_label: ActionLabel,
    /// Directory with the OGBench agent XMLs.
    #[arg(long)]
    assets: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct ReplayArgs {
    /// Env id.
    #[arg(long)]
    env: String,
    /// qpos .npy, (N, nq) or (1, nq); row 0 is the initial state.
    #[arg(long)]
    qpos: PathBuf,
    /// qvel .npy, (N, nv) or (1, nv).
    #[arg(long)]
    qvel: PathBuf,
    /// actions .npy, (N, action_dim).
    #[arg(long)]
    actions: PathBuf,
    /// Output observations .npy (N, obs_dim), row t = observation before action t.
    #[arg(long)]
    out: PathBuf,
    /// Directory with the OGBench agent XMLs.
    #[arg(long)]
    assets: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct ValueStatesArgs {
    /// Env id, e.g. antmaze-large or pointmaze-medium-navigate-v0.
    #[arg(long)]
    env: String,
    /// Evaluation task (1..=5) whose goal cell is the fixed goal.
    #[arg(long, default_value_t = 1)]
    task: usize,
    /// Grid points per world unit (a maze cell is 4 units).
    #[arg(long, default_value_t = 2.0)]
    resolution: f64,
    /// Seed of the goal observation's reset noise and random actions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output .npz.
    #[arg(long)]
    out: PathBuf,
    /// Directory with the OGBench agent XMLs.
    #[arg(long)]
    assets: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct PlotValuesArgs {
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
struct ValueMapArgs {
    /// LAVL blob exported with `lavl-export --with-value`.
    #[arg(long)]
    policy: PathBuf,
    /// Env id (default: the blob's).
    #[arg(long)]
    env: Option<String>,
    /// Accept a blob trained on another maze of the same agent.
    #[arg(long)]
    any_maze: bool,
    /// Evaluation task (1..=5) whose goal cell is the fixed goal.
    #[arg(long, default_value_t = 1)]
    task: usize,
    /// Grid points per world unit.
    #[arg(long, default_value_t = 2.0)]
    resolution: f64,
    /// Seed of the goal observation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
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
struct ValueArgs {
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
struct TrajArgs {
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

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Generate(a)) => run_generate(a),
        Some(Command::Replay(a)) => run_replay(a),
        Some(Command::ValueStates(a)) => run_value_states(a),
        Some(Command::PlotValues(a)) => run_plot_values(a),
        Some(Command::ValueMap(a)) => run_value_map(a),
        Some(Command::Value(a)) => run_value(a),
        Some(Command::Trajectories(a)) => run_trajectories(a),
        Some(Command::Kendall(a)) => run_kendall(a),
        Some(Command::PlotCurves(a)) => run_plot_curves(a),
        None => run_eval(cli.eval),
    }
}

fn bar(len: u64, quiet: bool, msg: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    let style = ProgressStyle::with_template(
        "{msg} [{bar:40}] {pos}/{len} episodes ({elapsed}, eta {eta})",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    pb.set_style(style);
    pb.set_message(msg.to_string());
    pb
}

/// A policy blob read from a file plus the weight storage its `Model` borrows: the one place
/// the commands below read and validate `--policy`.
struct PolicyFile {
    path: PathBuf,
    blob: Vec<u8>,
    storage: Vec<f32>,
}

impl PolicyFile {
    fn read(path: &std::path::Path) -> Result<PolicyFile> {
        let blob =
            std::fs::read(path).with_context(|| format!("reading policy {}", path.display()))?;
        let n = lavl_runtime::Model::weights_len(&blob)
            .map_err(|e| anyhow::anyhow!("policy {}: {e}", path.display()))?;
        Ok(PolicyFile {
            path: path.to_path_buf(),
            blob,
            storage: vec![0.0; n],
        })
    }

    fn model(&mut self) -> Result<lavl_runtime::Model<'_>> {
        lavl_runtime::Model::load_into(&self.blob, &mut self.storage)
            .map_err(|e| anyhow::anyhow!("policy {}: {e}", self.path.display()))
    }
}

fn run_eval(a: EvalArgs) -> Result<()> {
    if a.policy.is_none() && !a.expert {
        bail!("nothing to evaluate: pass --policy FILE or --expert (or a subcommand; see --help)");
    }
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    if let Some(r) = a.rate
        && !(r.is_finite() && r > 0.0)
    {
        bail!("--rate must be a positive number of Hz, found {r}");
    }
    let assets = a.assets.clone().unwrap_or_else(default_assets_dir);
    let mut file = a.policy.as_deref().map(PolicyFile::read).transpose()?;
    let mut model = file.as_mut().map(PolicyFile::model).transpose()?;
    if let Some(m) = &mut model {
        let k = a.kernels;
        if !m.use_kernels(k) {
            bail!("--kernels: this CPU cannot run the {} kernels", k.name());
        }
    }
    let env_id = match (&a.env, &model) {
        (Some(e), _) => e.clone(),
        (None, Some(m)) => m.meta().env_id().to_string(),
        (None, None) => bail!("--expert needs --env (e.g. --env antmaze-medium)"),
    };
    let spec = EnvSpec::parse(&env_id)?;
    if let Some(m) = &model {
        let meta = m.meta();
        check_model(
            meta.env_id(),
            meta.obs_dim,
            meta.goal_dim,
            meta.action_dim,
            &spec,
            spec.kind.is_some(),
            a.any_maze,
        )
        .with_context(|| {
            // The --any-maze hint only helps when the blob is for this agent.
            let same_agent = EnvSpec::parse(meta.env_id()).is_ok_and(|m| m.agent == spec.agent);
            if same_agent && !a.any_maze {
                "refusing to run this policy (--any-maze accepts a blob of the same agent trained on another maze)"
            } else {
                "refusing to run this policy"
            }
        })?;
    }
    let mut env = Env::new(spec, &assets)?;
    let period = a.realtime.then(|| {
        Duration::from_secs_f64(a.rate.map(|r| 1.0 / r).unwrap_or(spec.agent.control_dt()))
    });
    let cfg = EvalConfig {
        episodes: a.episodes,
        seed: a.seed,
        max_steps: a.max_steps,
        realtime_period: period,
        keep_paths: a.plot.is_some(),
        tasks: a.tasks.clone(),
        faults: a.fault.clone(),
    };
    let n_tasks = if a.tasks.is_empty() { 5 } else { a.tasks.len() };
    let pb = bar((n_tasks * a.episodes) as u64, a.quiet, &spec.id());
    let mut progress = |_t: usize, _s: bool| pb.inc(1);
    let (mut ctrl, name): (Box<dyn Controller>, String) = match &model {
        Some(m) => {
            let subgoals = match a.oracle_subgoals {
                Some(distance) => Subgoals::Oracle { distance },
                None => Subgoals::Policy,
            };
            let ctrl = RuntimeController::new(m)
                .with_subgoals(subgoals)
                .map_err(anyhow::Error::msg)?;
            let oracle = match a.oracle_subgoals {
                Some(d) => format!(", oracle subgoals {d} ahead"),
                None => String::new(),
            };
            (
                Box::new(ctrl),
                format!(
                    "policy:{} ({} kernels{oracle})",
                    a.policy.as_ref().unwrap().display(),
                    m.kernels().name()
                ),
            )
        }
        None => {
            let ex = Expert::for_agent(spec.agent).with_context(|| {
                format!(
                    "no scripted expert for {} (the humanoid cannot be scripted)",
                    spec.agent.prefix()
                )
            })?;
            let ex = match a.expert_sigma {
                Some(s) => ex.with_sigma(s),
                None => ex,
            }
            .with_gait(a.gait);
            let name = match ex.gait() {
                Some(g) => format!("expert ({} gait)", g.name()),
                None => "expert".to_string(),
            };
            (Box::new(ex), name)
        }
    };
    let report = eval::evaluate(&mut env, ctrl.as_mut(), &name, &cfg, &mut progress)?;
    pb.finish_and_clear();
    print_report(&report);
    if let Some(p) = &a.json {
        let s = serde_json::to_string_pretty(&report)?;
        lavl_datafiles::write_atomic(p, s.as_bytes())
            .with_context(|| format!("writing {}", p.display()))?;
        println!("report: {}", p.display());
    }
    if let Some(p) = &a.plot {
        plot::plot_report(p, env.maze(), &report, spec.agent.goal_tolerance())?;
        println!("plot: {}", p.display());
    }
    Ok(())
}

fn print_report(r: &Report) {
    println!(
        "env {}  controller {}  seed {}  cap {} steps",
        r.env, r.controller, r.seed, r.max_steps
    );
    println!(
        "{:<7} {:>9} {:>9} {:>12} {:>14} {:>12}",
        "task", "episodes", "success", "mean len", "mean succ len", "upside down"
    );
    for t in &r.tasks {
        let sl = t
            .mean_success_length
            .map(|x| format!("{x:.1}"))
            .unwrap_or_else(|| "-".into());
        println!(
            "{:<7} {:>9} {:>8.1}% {:>12.1} {:>14} {:>12}",
            t.task_name,
            t.episodes.len(),
            100.0 * t.success_rate,
            t.mean_length,
            sl,
            t.ended_upside_down
        );
    }
    println!("overall success {:.1}%", 100.0 * r.success_rate);
    for (name, l) in [
        ("policy step", &r.policy_step),
        ("physics step", &r.physics_step),
    ] {
        println!(
            "{name:<13} median {:>9.1} us  p99 {:>9.1} us  max {:>9.1} us  ({} steps)",
            l.median_us, l.p99_us, l.max_us, l.count
        );
    }
    if let Some(rt) = &r.realtime {
        println!(
            "realtime: period {:.1} ms, {} deadline misses in {} steps",
            rt.period_s * 1e3,
            rt.deadline_misses,
            rt.steps
        );
    }
    if let Some(f) = &r.faults {
        println!(
            "faults {}: {} dropped steps, {} non-finite observations, {} fallbacks (last command held)",
            f.injected.join(" "),
            f.dropped_steps,
            f.nonfinite_observations,
            f.fallbacks
        );
    }
    println!("wall time {:.1} s", r.wall_s);
}

fn run_generate(a: GenArgs) -> Result<()> {
    let spec = EnvSpec::parse(&a.env)?;
    let kind = match a.kind {
        Some(KindArg::Navigate) => DatasetKind::Navigate,
        Some(KindArg::Stitch) => DatasetKind::Stitch,
        None => spec.kind.unwrap_or(DatasetKind::Navigate),
    };
    let spec = EnvSpec {
        kind: Some(kind),
        ..spec
    };
    let (def_eps, def_steps) = spec.dataset_defaults(kind);
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let cfg = GenConfig {
        spec,
        kind,
        episodes: a.episodes.unwrap_or(def_eps),
        steps: a.max_steps.unwrap_or(def_steps),
        seed: a.seed,
        threads,
        assets: a.assets.unwrap_or_else(default_assets_dir),
        sigma: a.sigma,
        gait: a.gait,
        label: a.action_label,
    };
    let total = cfg.episodes + cfg.episodes / 10;
    let pb = bar(total as u64, a.quiet, &spec.id());
    let progress = || pb.inc(1);
    let s = generate::generate(&cfg, &a.out, &progress)?;
    pb.finish_and_clear();
    let val = match &s.val_path {
        Some(p) => format!("{} val episodes -> {}", s.val_episodes, p.display()),
        None => format!(
            "no validation file (episodes / 10 = 0 for {} train episodes)",
            s.train_episodes
        ),
    };
    println!(
        "{}: {} train episodes x {} rows -> {}; {val}; mean goals reached per train episode {:.2}; episodes with the torso upside down {}",
        spec.id(),
        s.train_episodes,
        s.steps,
        s.train_path.display(),
        s.mean_goals_per_episode,
        s.flipped_episodes
    );
    Ok(())
}

fn run_replay(a: ReplayArgs) -> Result<()> {
    let spec = EnvSpec::parse(&a.env)?;
    let mut env = Env::new(spec, &a.assets.unwrap_or_else(default_assets_dir))?;
    let s = replay::replay_files(&mut env, &a.qpos, &a.qvel, &a.actions, &a.out)?;
    print!("replayed {} steps -> {}", s.rows, a.out.display());
    match s.max_qpos_dev {
        Some(d) => println!("; max |qpos - recorded qpos| = {d:.3e}"),
        None => println!(),
    }
    Ok(())
}

fn run_value_states(a: ValueStatesArgs) -> Result<()> {
    let spec = EnvSpec::parse(&a.env)?;
    let mut env = Env::new(spec, &a.assets.unwrap_or_else(default_assets_dir))?;
    let vs = values::value_states(&mut env, a.task, a.resolution, a.seed)?;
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

fn run_plot_curves(a: PlotCurvesArgs) -> Result<()> {
    if !a.final_eval.is_empty() && a.final_eval.len() != a.run.len() {
        bail!(
            "--final: expected one per --run ({}), found {}",
            a.run.len(),
            a.final_eval.len()
        );
    }
    let runs: Vec<curves::RunCurves> = a
        .run
        .iter()
        .enumerate()
        .map(|(k, r)| {
            curves::RunCurves::read(&r.label, &r.dir, a.final_eval.get(k).map(|p| p.as_path()))
        })
        .collect::<Result<_, _>>()?;
    curves::plot_curves(&a.out, &a.title, &runs)?;
    let points: Vec<String> = runs
        .iter()
        .map(|r| format!("{} {} evaluated checkpoints", r.label, r.success.len()))
        .collect();
    println!("plot: {} ({})", a.out.display(), points.join(", "));
    Ok(())
}

fn run_plot_values(a: PlotValuesArgs) -> Result<()> {
    let states = values::StatesFile::read(&a.states)?;
    let stored = states
        .spec()
        .with_context(|| format!("{}: env_id", a.states.display()))?;
    let spec = match &a.env {
        Some(e) => {
            let s = EnvSpec::parse(e)?;
            if (s.agent, s.maze) != (stored.agent, stored.maze) {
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

fn run_value_map(a: ValueMapArgs) -> Result<()> {
    let mut file = PolicyFile::read(&a.policy)?;
    let model = file.model()?;
    let meta = model.meta();
    if !meta.has_value {
        bail!(
            "policy {} has no value networks: export the LAVL checkpoint with `lavl-export --with-value` (HIQL/GCIVL values come from `lavl-train value` and `plot-values`)",
            a.policy.display()
        );
    }
    let env_id = a.env.clone().unwrap_or_else(|| meta.env_id().to_string());
    let spec = EnvSpec::parse(&env_id)?;
    check_model(
        meta.env_id(),
        meta.obs_dim,
        meta.goal_dim,
        meta.action_dim,
        &spec,
        spec.kind.is_some(),
        a.any_maze,
    )
    .context("refusing to map this policy's value")?;
    let mut env = Env::new(spec, &a.assets.clone().unwrap_or_else(default_assets_dir))?;
    let vs = values::value_states(&mut env, a.task, a.resolution, a.seed)?;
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

fn run_trajectories(a: TrajArgs) -> Result<()> {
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

fn run_value(a: ValueArgs) -> Result<()> {
    let mut file = PolicyFile::read(&a.policy)?;
    let model = file.model()?;
    let meta = model.meta();
    if !meta.has_value {
        bail!(
            "policy {} has no value networks: export the LAVL checkpoint with `lavl-export --with-value`",
            a.policy.display()
        );
    }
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

fn run_kendall(a: KendallArgs) -> Result<()> {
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
