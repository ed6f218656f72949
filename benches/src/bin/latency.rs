//! `cargo run --release -p lavl-benches --bin latency -- --random antmaze --steps 1000000 --pin 1`
//!
//! Times `Policy::step` one call at a time and prints median, p99, p99.9 and max.
//! `--evict-bytes N` streams N bytes of unrelated data (read and written) between steps, as a
//! controller doing other work would, so that the weights are no longer in L1/L2.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use lavl_benches::{Subject, Summary, inputs};
use lavl_runtime::Policy;
use lavl_runtime::blob::DType;

#[derive(Parser, Debug)]
#[command(about = "Per-step latency of lavl-runtime")]
struct Args {
    /// A model blob to time.
    #[arg(long, conflicts_with = "random")]
    policy: Option<PathBuf>,
    /// A paper-sized random model instead: antmaze (obs 29, action 8) or humanoid (obs 69, action 21).
    #[arg(long)]
    random: Option<String>,
    /// Weight dtype of the `--random` model (a `--policy` blob has its own).
    #[arg(long, default_value = "f32")]
    dtype: DType,
    /// Timed steps.
    #[arg(long, default_value_t = 1_000_000)]
    steps: usize,
    /// Untimed warm-up steps.
    #[arg(long, default_value_t = 10_000)]
    warmup: usize,
    /// Pin the thread to this CPU.
    #[arg(long)]
    pin: Option<usize>,
    /// Bytes of unrelated data streamed between steps (0 = hot cache).
    #[arg(long, default_value_t = 0)]
    evict_bytes: usize,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut subject = match (&args.policy, &args.random) {
        (Some(_), None) if args.dtype != DType::F32 => {
            bail!("--dtype applies to --random; export the policy with lavl-export --dtype instead")
        }
        (Some(p), None) => Subject::from_file(p)?,
        (None, Some(r)) => Subject::random(r, args.dtype)?,
        (None, None) => Subject::random("antmaze", args.dtype)?,
        (Some(_), Some(_)) => bail!("give --policy or --random, not both"),
    };
    if args.steps == 0 {
        bail!("--steps: expected at least 1, found 0");
    }
    if let Some(cpu) = args.pin {
        let ids = core_affinity::get_core_ids().context("listing CPUs")?;
        let id = ids
            .into_iter()
            .find(|c| c.id == cpu)
            .with_context(|| format!("--pin: CPU {cpu} is not available"))?;
        if !core_affinity::set_for_current(id) {
            bail!("--pin: could not pin to CPU {cpu}");
        }
    }
    let (obs_dim, action_dim) = (subject.obs_dim, subject.action_dim);
    let model = subject.model()?;
    let mut policy = Box::new(Policy::new(&model));
    let pairs = inputs(obs_dim, 64);
    let mut action = vec![0.0f32; action_dim];
    let mut evict = vec![1u64; args.evict_bytes / 8];
    let mut ns = vec![0u64; args.steps];

    for i in 0..args.warmup {
        let (o, g) = &pairs[i % pairs.len()];
        policy.step(o, g, &mut action)?;
    }
    for (i, slot) in ns.iter_mut().enumerate() {
        if !evict.is_empty() {
            // Read-modify-write every cache line of the buffer.
            for w in evict.iter_mut().step_by(8) {
                *w = w.wrapping_add(1);
            }
            black_box(&mut evict);
        }
        let (o, g) = &pairs[i % pairs.len()];
        let t0 = Instant::now();
        policy.step(black_box(o), black_box(g), &mut action)?;
        black_box(&mut action);
        *slot = t0.elapsed().as_nanos() as u64;
    }
    let s = Summary::of(&mut ns);
    if args.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        let which = args
            .policy
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| {
                let name = args.random.as_deref().unwrap_or("antmaze");
                format!("random {name} {}", args.dtype)
            });
        println!(
            "{which}: {} steps, pin {:?}, evict {} bytes, {} step params",
            s.steps,
            args.pin,
            args.evict_bytes,
            model.step_params()
        );
        println!(
            "median {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us  mean {:.1} us",
            s.median_us, s.p99_us, s.p999_us, s.max_us, s.mean_us
        );
    }
    Ok(())
}
