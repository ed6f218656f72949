//! `sim-harness plot-curves`: training curves of evaluated checkpoints.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use sim_harness::curves;

#[derive(Args, Debug)]
pub(crate) struct PlotCurvesArgs {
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

pub(crate) fn run_plot_curves(a: PlotCurvesArgs) -> Result<()> {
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
