//! `sim-harness generate`: datasets in OGBench's layout from the scripted experts.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, ValueEnum};

use sim_harness::env::{DatasetKind, EnvSpec, default_assets_dir};
use sim_harness::expert::AntGait;
use sim_harness::generate::{self, ActionLabel, GenConfig};

use super::common::bar;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub(crate) enum KindArg {
    Navigate,
    Stitch,
}

#[derive(Args, Debug)]
pub(crate) struct GenArgs {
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

pub(crate) fn run_generate(a: GenArgs) -> Result<()> {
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
