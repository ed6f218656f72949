//! `cargo run --release -p lavl-benches --bin stalls -- --pin 1`
//!
//! How often, and for how long, this machine stops a pinned busy thread (timer ticks, other
//! tenants of a VM's host, interrupts), and what that does to the tail of a step that does the
//! same work every call. The latency bench's p99.9 can be no better than the fixed-work step's
//! here: whatever the tail above it is, it is the machine's, not the step's.
//!
//! 1. For `--seconds`, read the clock in a loop and record every gap over `--gap-ns` between
//!    two reads (a read takes some 20 ns): each gap is time the thread did not run.
//!    `--seconds 0` skips this part.
//! 2. For each `--step-us` length, time `--steps` calls of a fixed chain of dependent
//!    multiply-adds (no memory traffic, so no cache or bandwidth effects) calibrated to that
//!    length, and print the same median / p99 / p99.9 / max as the latency bench.

use std::hint::black_box;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::Parser;
use lavl_benches::{Summary, pin_current};

#[derive(Parser, Debug)]
#[command(
    about = "How often this machine stops a pinned busy thread, and a fixed-work step's tail"
)]
struct Args {
    /// Pin to this CPU.
    #[arg(long)]
    pin: Option<usize>,
    /// Seconds of clock reads for the gap count (0 skips it; at most 600).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Gaps between clock reads longer than this count as stalls (at least 200 ns: a clock read
    /// takes some 20 ns).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(200..))]
    gap_ns: u64,
    /// Fixed-work step lengths to time, microseconds.
    #[arg(long, value_delimiter = ',', default_values_t = [20.0, 50.0, 150.0])]
    step_us: Vec<f64>,
    /// Timed fixed-work steps per length.
    #[arg(long, default_value_t = 200_000)]
    steps: usize,
}

/// `n` dependent multiply-adds: a fixed amount of work the compiler cannot shorten (floating
/// point chains are not reassociated) and that touches no memory.
#[inline(never)]
fn fixed_work(n: u64) -> f64 {
    let (a, b) = (black_box(0.999_999_f64), black_box(1e-6_f64));
    let mut x = 1.0f64;
    for _ in 0..black_box(n) {
        x = x.mul_add(a, b);
    }
    x
}

/// Iterations of [`fixed_work`] that take about `us` microseconds (median of 201 runs of a
/// probe size, scaled).
fn calibrate(us: f64) -> u64 {
    let probe = 100_000u64;
    let mut t: Vec<Duration> = (0..201)
        .map(|_| {
            let t0 = Instant::now();
            black_box(fixed_work(probe));
            t0.elapsed()
        })
        .collect();
    t.sort_unstable();
    let per_iter = t[100].as_secs_f64() / probe as f64;
    ((us * 1e-6 / per_iter) as u64).max(1)
}

fn main() -> Result<()> {
    let args = Args::parse();
    if let Some(cpu) = args.pin {
        pin_current(cpu)?;
    }
    if !(0.0..=600.0).contains(&args.seconds) {
        bail!("--seconds: expected 0 to 600, found {}", args.seconds);
    }
    if let Some(bad) = args.step_us.iter().find(|&&us| !(us > 0.0 && us < 1e6)) {
        bail!("--step-us: expected lengths in (0, 1e6) us, found {bad}");
    }
    if args.steps == 0 {
        bail!("--steps: expected at least 1, found 0");
    }

    if args.seconds > 0.0 {
        count_stalls(&args);
    }
    fixed_steps(&args);
    Ok(())
}

/// Part 1: gaps between consecutive clock reads.
fn count_stalls(args: &Args) {
    let run = Duration::from_secs_f64(args.seconds);
    let t0 = Instant::now();
    let mut last = t0;
    // Room for a stall every 10 us, made before the loop: a push that reallocated inside it
    // would be a stall of its own. Past that, stalls are counted but not kept.
    let mut gaps: Vec<u64> = Vec::with_capacity((args.seconds * 100_000.0) as usize + 1);
    let mut unkept = 0u64;
    loop {
        let now = Instant::now();
        let d = now.duration_since(last).as_nanos() as u64;
        if d > args.gap_ns {
            if gaps.len() < gaps.capacity() {
                gaps.push(d);
            } else {
                unkept += 1;
            }
        }
        last = now;
        if now.duration_since(t0) >= run {
            break;
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    if unkept > 0 {
        println!("{unkept} more stalls than the {} kept below", gaps.len());
    }
    let lost: u64 = gaps.iter().sum();
    println!(
        "pin {:?}, {secs:.1} s of clock reads: {} stalls over {} ns ({:.0} per second), {:.2}% of the time",
        args.pin,
        gaps.len(),
        args.gap_ns,
        gaps.len() as f64 / secs,
        lost as f64 / (secs * 1e9) * 100.0
    );
    for us in [5u64, 20, 50, 100] {
        let n = gaps.iter().filter(|&&g| g > us * 1000).count();
        println!(
            "  over {us:>3} us: {:.0} per second (one every {:.2} ms)",
            n as f64 / secs,
            if n > 0 {
                secs * 1e3 / n as f64
            } else {
                f64::INFINITY
            }
        );
    }
    if !gaps.is_empty() {
        let s = Summary::of(&mut gaps);
        println!(
            "  stall length: median {:.1} us  p99 {:.1} us  max {:.1} us",
            s.median_us, s.p99_us, s.max_us
        );
    }
}

/// Part 2: fixed-work steps of each length.
fn fixed_steps(args: &Args) {
    for &us in &args.step_us {
        let n = calibrate(us);
        for _ in 0..1000 {
            black_box(fixed_work(n));
        }
        let mut ns: Vec<u64> = (0..args.steps)
            .map(|_| {
                let t = Instant::now();
                black_box(fixed_work(n));
                t.elapsed().as_nanos() as u64
            })
            .collect();
        let s = Summary::of(&mut ns);
        println!(
            "fixed work of {us} us, {} steps: median {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us  p99.9 / median {:.2}x",
            s.steps,
            s.median_us,
            s.p99_us,
            s.p999_us,
            s.max_us,
            s.p999_us / s.median_us
        );
    }
}
