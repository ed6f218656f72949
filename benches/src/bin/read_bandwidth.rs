//! `cargo run --release -p lavl-benches --bin read_bandwidth -- --pin 1`
//!
//! The floor under a step that reads its weights once: the time to read a buffer of each size
//! once (sums of every 8-byte word, which the compiler vectorises; no other work), repeated back
//! to back so that whatever fits stays in cache, as the weights do between control steps.
//! Median over the repeats, and the bandwidth it implies.

use std::hint::black_box;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Parser;
use lavl_benches::{Summary, pin_current};

#[derive(Parser, Debug)]
#[command(about = "Time to read a buffer once, against its size (where it stops fitting in L2)")]
struct Args {
    /// Pin to this CPU.
    #[arg(long)]
    pin: Option<usize>,
    /// Buffer sizes, KiB.
    #[arg(long, value_delimiter = ',',
          default_values_t = [512usize, 1024, 1536, 1792, 2048, 2176, 2304, 3072, 8192])]
    sizes_kib: Vec<usize>,
    /// Bytes read per size (the repeats are this over the size).
    #[arg(long, default_value_t = 4 << 30)]
    total_bytes: usize,
}

/// One cache line, on a line boundary (a `Vec` of `[u64; 8]` is only 8-byte aligned, and loads
/// that straddle two lines cost two).
#[repr(C, align(64))]
struct Line([u64; 8]);

/// One pass over `buf`: eight independent sums, so the adds are not one dependency chain.
#[inline(never)]
fn read_once(buf: &[Line]) -> u64 {
    let mut acc = [0u64; 8];
    for line in buf {
        for (a, v) in acc.iter_mut().zip(&line.0) {
            *a = a.wrapping_add(*v);
        }
    }
    acc.iter().fold(0, |s, v| s.wrapping_add(*v))
}

fn main() -> Result<()> {
    let args = Args::parse();
    if let Some(cpu) = args.pin {
        pin_current(cpu)?;
    }
    if let Some(bad) = args.sizes_kib.iter().find(|&&k| k == 0 || k > 1 << 22) {
        bail!("--sizes-kib: expected sizes from 1 to 4194304 KiB, found {bad}");
    }
    println!("| buffer | one read, median | bandwidth |");
    println!("| --- | --- | --- |");
    for &kib in &args.sizes_kib {
        let lines = kib * 1024 / 64;
        let buf: Vec<Line> = (0..lines as u64).map(|i| Line([i; 8])).collect();
        let repeats = (args.total_bytes / (kib * 1024)).clamp(11, 1_000_000);
        for _ in 0..3 {
            black_box(read_once(black_box(&buf)));
        }
        let mut ns: Vec<u64> = (0..repeats)
            .map(|_| {
                let t = Instant::now();
                black_box(read_once(black_box(&buf)));
                t.elapsed().as_nanos() as u64
            })
            .collect();
        let median_us = Summary::of(&mut ns).median_us;
        println!(
            "| {kib} KiB ({:.2} MB) | {median_us:.1} us | {:.1} GB/s |",
            (kib * 1024) as f64 / 1e6,
            (kib * 1024) as f64 / (median_us * 1e3)
        );
    }
    Ok(())
}
