//! `cargo run --release -p lavl-benches --bin multiply_bound -- --pin 1`
//!
//! The floor under an int8 step that the memory floor (`read_bandwidth`) does not see: on an
//! AVX2 CPU without VNNI each 16 weights cost one `vpmaddwd` (16 i8 x i16 products, summed in
//! pairs into 8 i32 lanes, FORMAT.md's exact sum), and on the CPUs where that instruction issues
//! once per cycle (AMD Zen 2 and 3, for one) no int8 kernel can go faster than that many of
//! them back to back. This times a loop of independent `vpmaddwd`s (no dependency between
//! them, so only their issue rate counts), reports the time per instruction, and multiplies it
//! by the paper-sized antmaze policy's multiply-adds per step: its step parameters over 16 (the
//! biases and LayerNorm parameters counted in, some 0.5% more than its weights).

use std::hint::black_box;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Parser;
use lavl_benches::{Subject, Summary, pin_current};
use lavl_runtime::blob::DType;

#[derive(Parser, Debug)]
#[command(about = "Time per vpmaddwd issued back to back, and the int8 step bound it sets")]
struct Args {
    /// Pin to this CPU.
    #[arg(long)]
    pin: Option<usize>,
    /// Timed rounds (the median, p99 and max are over them).
    #[arg(long, default_value_t = 201)]
    rounds: usize,
    /// Loop iterations per round (8 `vpmaddwd` each).
    #[arg(long, default_value_t = 1_000_000)]
    iterations: u64,
    /// The paper-sized random model whose step the bound is for (antmaze or humanoid).
    #[arg(long, default_value = "antmaze")]
    random: String,
}

/// `iterations` x 8 independent `vpmaddwd`s.
#[cfg(target_arch = "x86_64")]
#[inline(never)]
fn madd_loop(iterations: u64) {
    #[allow(unsafe_code)]
    // SAFETY: register-only AVX2 instructions and a counted loop; `main` checked AVX2.
    unsafe {
        core::arch::asm!(
            "2:",
            "vpmaddwd ymm0, ymm8, ymm9",
            "vpmaddwd ymm1, ymm8, ymm9",
            "vpmaddwd ymm2, ymm8, ymm9",
            "vpmaddwd ymm3, ymm8, ymm9",
            "vpmaddwd ymm4, ymm8, ymm9",
            "vpmaddwd ymm5, ymm8, ymm9",
            "vpmaddwd ymm6, ymm8, ymm9",
            "vpmaddwd ymm7, ymm8, ymm9",
            "dec {n}",
            "jnz 2b",
            n = inout(reg) iterations.max(1) => _,
            out("ymm0") _, out("ymm1") _, out("ymm2") _, out("ymm3") _,
            out("ymm4") _, out("ymm5") _, out("ymm6") _, out("ymm7") _,
            out("ymm8") _, out("ymm9") _,
            options(nostack, nomem),
        );
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    #[cfg(not(target_arch = "x86_64"))]
    bail!("multiply_bound times an x86_64 instruction; this CPU is not x86_64");
    #[cfg(target_arch = "x86_64")]
    {
        if !std::arch::is_x86_feature_detected!("avx2") {
            bail!("multiply_bound needs AVX2, which this CPU does not have");
        }
        if args.rounds == 0 || args.iterations == 0 {
            bail!("--rounds and --iterations: expected at least 1, found 0");
        }
        if let Some(cpu) = args.pin {
            pin_current(cpu)?;
        }
        let mut subject = Subject::random(&args.random, DType::I8, None)?;
        let madds = subject.model()?.step_params().div_ceil(16);
        madd_loop(black_box(args.iterations));
        let mut ns: Vec<u64> = (0..args.rounds)
            .map(|_| {
                let t = Instant::now();
                madd_loop(black_box(args.iterations));
                t.elapsed().as_nanos() as u64
            })
            .collect();
        let s = Summary::of(&mut ns);
        let per = |us: f64| us * 1e3 / (8 * args.iterations) as f64;
        let (median, p99, max) = (per(s.median_us), per(s.p99_us), per(s.max_us));
        println!(
            "| vpmaddwd, median | p99 | max | {} i8 step: multiply-adds | bound at the median |",
            args.random
        );
        println!("| --- | --- | --- | --- | --- |");
        println!(
            "| {median:.4} ns | {p99:.4} ns | {max:.4} ns | {madds} | {:.1} us |",
            madds as f64 * median / 1e3
        );
    }
    Ok(())
}
