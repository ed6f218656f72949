//! `sim-harness [--policy B | --expert] ...`: closed-loop evaluation on the five tasks.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;

use sim_harness::env::{Env, EnvSpec, default_assets_dir};
use sim_harness::eval::{self, Controller, EvalConfig, Report};
use sim_harness::expert::{AntGait, Expert};
use sim_harness::plot;
use sim_harness::policy::{RuntimeController, Subgoals, check_model_meta};

use super::common::{PolicyFile, bar};

#[derive(Args, Debug)]
pub(crate) struct EvalArgs {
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

pub(crate) fn run_eval(a: EvalArgs) -> Result<()> {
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
        check_model_meta(&meta, &spec, a.any_maze)
        .with_context(|| {
            // The --any-maze hint only helps when the blob is for this agent.
            let same_agent = EnvSpec::parse(meta.env_id()).is_ok_and(|m| m.body == spec.body);
            if same_agent && !a.any_maze {
                "refusing to run this policy (--any-maze accepts a blob of the same agent trained on another maze)"
            } else {
                "refusing to run this policy"
            }
        })?;
    }
    let mut env = Env::new(spec, &assets)?;
    let period = a.realtime.then(|| {
        Duration::from_secs_f64(a.rate.map(|r| 1.0 / r).unwrap_or(spec.body.control_dt()))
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
            let ex = Expert::for_body(spec.body).with_context(|| {
                format!(
                    "no scripted expert for {} (the humanoid cannot be scripted)",
                    spec.body.prefix()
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
        plot::plot_report(p, env.maze(), &report, spec.body.goal_tolerance())?;
        println!("plot: {}", p.display());
    }
    Ok(())
}

pub(crate) fn print_report(r: &Report) {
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
