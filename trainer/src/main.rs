//! `lavl-train`: train LAVL or a baseline of the paper's table (HIQL, GCIVL, GCIQL, QRL, CRL, GCBC,
//! LAVL-HV) on an OGBench dataset, or benchmark throughput.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand};
use lavl_trainer::ForwardModel;
use lavl_trainer::bench::{BenchSize, run_bench};
use lavl_trainer::config::{AgentKind, Continuity, Overrides, Resolved, ValueArch, resolve_file};
use lavl_trainer::data::Dataset;
use lavl_trainer::train::{Backend, Trainer, checkpoint_path};

#[derive(Parser)]
#[command(
    name = "lavl-train",
    version,
    about = "Offline GCRL trainer (LAVL, LAVL-HV, HIQL, GCIVL, GCIQL, QRL, CRL, GCBC)"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    train: TrainArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Training throughput on a synthetic antmaze-shaped dataset.
    Bench(BenchArgs),
    /// V(s, g) of a checkpoint (lavl, hiql or gcivl) for every row of a states file.
    Value(ValueArgs),
}

#[derive(Args)]
struct ValueArgs {
    /// Checkpoint (`checkpoint.safetensors` of a run folder).
    #[arg(long)]
    checkpoint: PathBuf,
    /// `sim-harness value-states` file (`observations` n x D, one `goal` of D) or `sim-harness
    /// trajectories` file (`observations` and row-aligned `goals`, both n x D), float32.
    #[arg(long)]
    states: PathBuf,
    /// Output `.npy`, float32 of shape (n,): row k = V(observation k, goal of row k).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct BenchArgs {
    /// Agent to benchmark.
    #[arg(long, value_enum, default_value = "lavl")]
    agent: AgentKind,
    /// paper: batch 1024, 3x512; small: batch 256, 2x256.
    #[arg(long, value_enum, default_value = "paper")]
    size: BenchSize,
    /// Timed windows (the median is reported).
    #[arg(long, default_value_t = 5)]
    windows: usize,
    /// Steps per window (default: 3 at paper size, 20 at small size).
    #[arg(long)]
    steps_per_window: Option<usize>,
    /// Untimed steps first.
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Tensor backend: flex (CPU) or wgpu (a GPU; builds with `--features wgpu`).
    #[arg(long, default_value = "flex")]
    backend: Backend,
}

#[derive(Args, Default)]
struct TrainArgs {
    /// OGBench .npz file (`X-val.npz` beside it is used for validation when present).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Agent.
    #[arg(long, value_enum)]
    agent: Option<AgentKind>,
    /// Dataset preset, e.g. antmaze-medium-navigate (the published hyperparameters).
    #[arg(long)]
    preset: Option<String>,
    /// The paper's minimal-tuning LAVL variant (beta_h 1, beta_l 3, kappa 0.7) on top of the preset.
    #[arg(long)]
    minimal_tuning: bool,
    /// Gradient steps.
    #[arg(long)]
    steps: Option<u64>,
    /// Run folder (metrics.jsonl, config.json, checkpoint.safetensors).
    #[arg(long)]
    out: Option<PathBuf>,
    /// TOML or JSON config: any Config field, plus `preset`, `minimal_tuning`, `dataset`, `out`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue from the run folder's checkpoint.
    #[arg(long)]
    resume: bool,
    /// Seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Batch size.
    #[arg(long)]
    batch_size: Option<usize>,
    /// Learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Continuity regulariser form (LAVL).
    #[arg(long, value_enum)]
    continuity: Option<Continuity>,
    /// Value architecture (LAVL ablations; only `lan` exports with --with-value).
    #[arg(long, value_enum)]
    value_arch: Option<ValueArch>,
    /// Steps between metric lines.
    #[arg(long)]
    log_interval: Option<u64>,
    /// Steps between checkpoints.
    #[arg(long)]
    checkpoint_interval: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    no_progress: bool,
    /// Tensor backend: flex (CPU) or wgpu (a GPU; builds with `--features wgpu`). Not part of
    /// the config: a run may resume on another backend.
    #[arg(long, default_value = "flex")]
    backend: Backend,
}

impl TrainArgs {
    /// What the flags set over the config file.
    fn overrides(&self) -> Overrides {
        Overrides {
            agent: self.agent,
            preset: self.preset.clone(),
            minimal_tuning: self.minimal_tuning,
            dataset: self.dataset.clone(),
            out: self.out.clone(),
            steps: self.steps,
            seed: self.seed,
            batch_size: self.batch_size,
            lr: self.lr,
            continuity: self.continuity,
            value_arch: self.value_arch,
            log_interval: self.log_interval,
            checkpoint_interval: self.checkpoint_interval,
        }
    }
}

fn train(args: TrainArgs) -> anyhow::Result<()> {
    let Resolved {
        config,
        dataset,
        out,
    } = resolve_file(args.config.as_deref(), &args.overrides())?;
    let dataset = dataset.context("--dataset is required (or `dataset` in --config)")?;
    let out = out.context("--out is required (or `out` in --config)")?;
    let data = Dataset::load_npz(&dataset)?;
    let val_path = Dataset::val_path(&dataset);
    let val = if val_path.exists() {
        Some(Dataset::load_npz(&val_path)?)
    } else {
        eprintln!(
            "no validation file {} beside the dataset: training without validation losses",
            val_path.display()
        );
        None
    };
    let device = args.backend.device()?;
    let mut trainer = if args.resume {
        let ck = checkpoint_path(&out);
        if !ck.exists() {
            bail!("--resume: no checkpoint at {}", ck.display());
        }
        // Stored config, with the flags that may change on resume applied.
        let stored = lavl_trainer::checkpoint::Checkpoint::read(&ck)?.config(&ck)?;
        if args.agent.is_some_and(|a| a != stored.agent) {
            bail!(
                "--resume: checkpoint agent is {}, --agent says {}",
                stored.agent.as_str(),
                args.agent.map_or("", |a| a.as_str())
            );
        }
        if args.value_arch.is_some_and(|v| v != stored.value_arch) {
            bail!(
                "--resume: checkpoint value_arch is {}, --value-arch says {}",
                stored.value_arch.as_str(),
                args.value_arch.map_or("", |v| v.as_str())
            );
        }
        let mut c = stored;
        if let Some(s) = args.steps {
            c.steps = s;
        }
        if let Some(v) = args.log_interval {
            c.log_interval = v;
        }
        if let Some(v) = args.checkpoint_interval {
            c.checkpoint_interval = v;
        }
        let t = Trainer::from_checkpoint(&ck, Some(c), data, val, device)?;
        eprintln!("resumed from {} at step {}", ck.display(), t.state.step);
        t
    } else {
        Trainer::new(config, data, val, device)?
    };
    trainer.run(&out, !args.no_progress, None)?;
    Ok(())
}

fn value(a: ValueArgs) -> anyhow::Result<()> {
    let model = ForwardModel::load(&a.checkpoint)?;
    let rows = lavl_trainer::values::read_rows(&a.states, model.obs_dim())?;
    // The files hold goal observations; a model of `goal_dims` reads their first coordinates.
    let gd = model.goal_dim();
    let goals: Vec<f32> = (0..rows.len())
        .flat_map(|k| &rows.goal(k)[..gd])
        .copied()
        .collect();
    let v = model.values(rows.observations(), &goals)?;
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        bail!(
            "{}: V is {} at row {i} of {}",
            a.checkpoint.display(),
            v[i],
            a.states.display()
        );
    }
    lavl_trainer::values::write_npy_f32(&a.out, &v)?;
    let c = &model.agent().config;
    eprintln!(
        "wrote {} values ({} {}, {}) to {}",
        v.len(),
        c.agent.as_str(),
        if c.agent == AgentKind::Lavl {
            c.value_arch.as_str()
        } else {
            "the value its actor follows"
        },
        if rows.per_row_goals() {
            "a goal per row"
        } else {
            "one goal for all rows"
        },
        a.out.display()
    );
    Ok(())
}

/// Keeps freed tensor buffers in glibc's heap for reuse. flex allocates a fresh buffer for every
/// op's output; glibc serves blocks above its mmap threshold (dynamic, at most 32 MiB) with fresh
/// mappings, which the kernel then faults in and zeroes on every step. A fixed 256 MiB threshold
/// (and a trim threshold above it) made the paper-size LAVL step about 10% faster on two threads
/// here (trainer README, "Speed").
fn keep_tensor_buffers_in_the_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; it is called before any other thread
    // exists. A refused setting (return value 0) leaves glibc's defaults, which are correct too.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
}

fn main() -> anyhow::Result<()> {
    keep_tensor_buffers_in_the_heap();
    let cli = Cli::parse();
    // The whole command runs on a worker of rayon's pool (RAYON_NUM_THREADS workers, as the
    // global pool would have): flex's matrix products and the fused ops then split their work
    // from that worker, which takes a share itself, instead of waking the pool from outside
    // and sleeping until it is done. lavl paper size, two threads: about 10% more steps/s
    // (trainer README, "Speed"). The main thread's stack size, for the same call depth.
    let pool = rayon::ThreadPoolBuilder::new()
        .stack_size(8 << 20)
        .build()?;
    pool.install(|| run(cli))
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Some(Command::Bench(b)) => {
            let spw = b.steps_per_window.unwrap_or(match b.size {
                BenchSize::Paper => 3,
                BenchSize::Small => 20,
            });
            let r = run_bench(b.agent, b.size, b.warmup, b.windows, spw, b.backend)?;
            if b.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "{} {:?}: {:.3} steps/s, {} steps per CPU-second (medians of {} windows of {} steps; {} threads; backend {}; windows {:?})",
                    r.agent.as_str(),
                    r.size,
                    r.steps_per_s,
                    r.steps_per_cpu_s
                        .map_or("n/a".to_string(), |c| format!("{c:.3}")),
                    r.windows.len(),
                    r.steps_per_window,
                    r.threads,
                    r.backend,
                    r.windows
                        .iter()
                        .map(|w| format!("{w:.3}"))
                        .collect::<Vec<_>>()
                );
            }
            Ok(())
        }
        Some(Command::Value(a)) => value(a),
        None => train(cli.train),
    }
}
