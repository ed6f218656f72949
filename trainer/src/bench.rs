//! `lavl-train bench`: training throughput on a synthetic antmaze-shaped dataset.

use std::time::Instant;

use serde::Serialize;

use crate::config::{AgentKind, Config};
use crate::error::Result;
use crate::nn::scalar;
use crate::synthetic::antmaze_shaped;
use crate::train::{Backend, Trainer};

/// Network/batch size of a benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum BenchSize {
    /// Batch 1024, 3 x 512 MLPs.
    Paper,
    /// Batch 256, 2 x 256 MLPs.
    Small,
}

/// Benchmark result.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    /// Agent.
    pub agent: AgentKind,
    /// Size.
    pub size: BenchSize,
    /// Median over windows.
    pub steps_per_s: f64,
    /// Steps per second of each window.
    pub windows: Vec<f64>,
    /// Median over windows of steps per CPU-second of this process (all threads; Linux
    /// `/proc/self/stat`, 10 ms resolution), which other load on the machine disturbs less than
    /// wall time. `None` where that file is unavailable.
    pub steps_per_cpu_s: Option<f64>,
    /// Steps per window.
    pub steps_per_window: usize,
    /// Worker threads (`RAYON_NUM_THREADS` or all cores).
    pub threads: usize,
    /// `flex` or `wgpu`.
    pub backend: &'static str,
}

/// The config a benchmark trains with (antmaze-medium-navigate preset, resized).
pub fn bench_config(agent: AgentKind, size: BenchSize) -> Config {
    let mut c = Config::preset(agent, "antmaze-medium-navigate", false).expect("known preset");
    match size {
        BenchSize::Paper => {
            c.batch_size = 1024;
            c.value_hidden = vec![512; 3];
            c.actor_hidden = vec![512; 3];
        }
        BenchSize::Small => {
            c.batch_size = 256;
            c.value_hidden = vec![256; 2];
            c.actor_hidden = vec![256; 2];
        }
    }
    c
}

/// Runs `windows` timed windows of `steps_per_window` steps after `warmup` steps.
pub fn run_bench(
    agent: AgentKind,
    size: BenchSize,
    warmup: usize,
    windows: usize,
    steps_per_window: usize,
    backend: Backend,
) -> Result<BenchResult> {
    let data = antmaze_shaped(200, 201, 0);
    let mut trainer = Trainer::new(bench_config(agent, size), data, None, backend.device()?)?;
    let sync = |m: crate::train::StepMetrics| {
        // Reading one scalar forces the step to have finished.
        scalar(m.into_iter().next().expect("metrics").1)
    };
    for _ in 0..warmup {
        let m = trainer.step();
        sync(m);
    }
    let mut rates = Vec::with_capacity(windows);
    let mut cpu_rates = Vec::with_capacity(windows);
    for _ in 0..windows {
        let cpu0 = process_cpu_seconds();
        let t = Instant::now();
        let mut last = None;
        for _ in 0..steps_per_window {
            last = Some(trainer.step());
        }
        sync(last.expect("at least one step"));
        rates.push(steps_per_window as f64 / t.elapsed().as_secs_f64());
        if let (Some(a), Some(b)) = (cpu0, process_cpu_seconds()) {
            cpu_rates.push(steps_per_window as f64 / (b - a).max(0.01));
        }
    }
    let median = median(&rates);
    let steps_per_cpu_s = (cpu_rates.len() == rates.len()).then(|| self::median(&cpu_rates));
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    Ok(BenchResult {
        agent,
        size,
        steps_per_s: median,
        windows: rates,
        steps_per_cpu_s,
        steps_per_window,
        threads,
        backend: backend.as_str(),
    })
}

fn median(xs: &[f64]) -> f64 {
    let mut sorted = xs.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted[sorted.len() / 2]
}

/// User + system CPU time of this process (all threads) from `/proc/self/stat`.
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // USER_HZ is 100 on every Linux ABI burn targets.
    Some((utime + stime) / 100.0)
}
