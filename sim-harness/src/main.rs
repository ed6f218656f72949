//! `sim-harness`: evaluate LAVL policies (or the scripted experts) on OGBench locomaze tasks,
//! generate datasets in OGBench's layout, replay recorded actions, and write the inputs and plots
//! of value analysis (value landscapes, expert trajectories).

use clap::{Parser, Subcommand};

mod commands;

use commands::curves::{PlotCurvesArgs, run_plot_curves};
use commands::envs::run_envs;
use commands::eval::{EvalArgs, run_eval};
use commands::generate::{GenArgs, run_generate};
use commands::replay::{ReplayArgs, run_replay};
use commands::values::{
    KendallArgs, PlotValuesArgs, TrajArgs, ValueArgs, ValueMapArgs, ValueStatesArgs, run_kendall,
    run_plot_values, run_trajectories, run_value, run_value_map, run_value_states,
};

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
    /// List every env id the harness knows, by family.
    Envs,
}

fn main() -> anyhow::Result<()> {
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
        Some(Command::Envs) => run_envs(),
        None => run_eval(cli.eval),
    }
}
