//! `sim-harness replay`: observations of recorded actions from a recorded initial state.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use sim_harness::env::{Env, EnvSpec, default_assets_dir};
use sim_harness::replay;

#[derive(Args, Debug)]
pub(crate) struct ReplayArgs {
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

pub(crate) fn run_replay(a: ReplayArgs) -> Result<()> {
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
