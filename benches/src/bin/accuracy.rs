//! `cargo run --release -p lavl-benches --bin accuracy -- --random antmaze --states 10000`
//!
//! Max and mean abs action error of each reduced-precision weight dtype against f32, on the
//! same random weights and random (obs, goal) states.

use anyhow::Result;
use clap::Parser;
use lavl_benches::{Subject, inputs};
use lavl_runtime::Policy;
use lavl_runtime::blob::DType;

#[derive(Parser, Debug)]
#[command(about = "Action error of f16 / bf16 / i8 weights against f32")]
struct Args {
    /// antmaze or humanoid (paper-sized random weights).
    #[arg(long, default_value = "antmaze")]
    random: String,
    /// Random states.
    #[arg(long, default_value_t = 10_000)]
    states: usize,
    /// Print one JSON object per dtype.
    #[arg(long)]
    json: bool,
}

fn actions(name: &str, dtype: DType, states: usize) -> Result<Vec<Vec<f32>>> {
    let mut subject = Subject::random(name, dtype, None)?;
    let (obs_dim, action_dim) = (subject.obs_dim, subject.action_dim);
    let model = subject.model()?;
    let mut policy = Box::new(Policy::new(&model));
    let mut out = Vec::with_capacity(states);
    for (o, g) in inputs(obs_dim, states) {
        let mut a = vec![0.0f32; action_dim];
        policy.step(&o, &g, &mut a)?;
        out.push(a);
    }
    Ok(out)
}

fn main() -> Result<()> {
    let args = Args::parse();
    let reference = actions(&args.random, DType::F32, args.states)?;
    for dtype in [DType::F16, DType::BF16, DType::I8] {
        let got = actions(&args.random, dtype, args.states)?;
        let errs: Vec<f32> = got
            .iter()
            .zip(&reference)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .collect();
        let max = errs.iter().fold(0.0f32, |m, &e| m.max(e));
        let mean = errs.iter().sum::<f32>() / errs.len() as f32;
        if args.json {
            println!(
                "{}",
                serde_json::json!({"random": args.random, "dtype": dtype.name(), "states": args.states,
                    "max_abs_action_error": max, "mean_abs_action_error": mean})
            );
        } else {
            println!(
                "{} {dtype:>4}: {} states, action error vs f32: max {max:.2e}, mean {mean:.2e}",
                args.random, args.states
            );
        }
    }
    Ok(())
}
