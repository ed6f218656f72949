//! `cargo run --release -p lavl-benches --bin latency -- --random antmaze --steps 1000000 --pin 1`
//!
//! Times `Policy::step` one call at a time and prints median, p99, p99.9 and max.
//! `--evict-bytes N` streams N bytes of unrelated data (read and written) between steps, as a
//! controller doing other work would, so that the weights are no longer in L1/L2.
//! `--threads 2 --pin 0,1` times the two-core step (`lavl_runtime::two_core`): the caller on the
//! first CPU, the helper on the second. `--kernels all` times every kernel set this CPU runs.
//! `--nalgebra` also times, in the same run, a naive nalgebra forward pass of the same networks
//! (f32 matrix-vector products into preallocated vectors, bias, GELU; the subgoal normalised and
//! the action clipped as the step does), the baseline the runtime's f32 kernels are held to.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use lavl_benches::{Subject, Summary, inputs, pin_current};
use lavl_runtime::blob::{DType, MAX_WIDTH};
use lavl_runtime::two_core::with_two_cores;
use lavl_runtime::{Kernels, Policy, StepError};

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
    /// Every hidden layer of the `--random` model this wide instead of 512 (latency against
    /// the weights' size: where they stop fitting in L2).
    #[arg(long, conflicts_with = "policy",
          value_parser = clap::value_parser!(u16).range(1..=MAX_WIDTH as i64))]
    hidden: Option<u16>,
    /// Timed steps.
    #[arg(long, default_value_t = 1_000_000)]
    steps: usize,
    /// Untimed warm-up steps.
    #[arg(long, default_value_t = 10_000)]
    warmup: usize,
    /// Pin the timing thread to this CPU; with --threads 2, two CPUs: caller,helper.
    #[arg(long, value_delimiter = ',')]
    pin: Vec<usize>,
    /// 1: `Policy::step`; 2: the two-core step (a pinned helper computes half of every layer).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    threads: u8,
    /// Bytes of unrelated data streamed between steps (0 = hot cache).
    #[arg(long, default_value_t = 0)]
    evict_bytes: usize,
    /// Dense kernels: best (what the model picks on this CPU), generic, avx512, avxvnni, avx2,
    /// neondot, neon, or all: every set this CPU runs, one after the other (the others are listed).
    #[arg(long, default_value = "best", value_parser = parse_kernels)]
    kernels: KernelChoice,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Also time a naive nalgebra forward pass of the step's networks (f32; after the kernels).
    #[arg(long)]
    nalgebra: bool,
    /// Weight layouts: own (each kernel set timed on the layouts `Model::load_into` gives it,
    /// its grouped matrices) or row-major (every matrix as the blob stores it, as
    /// `Model::from_bytes` reads it).
    #[arg(long, default_value = "own", value_parser = ["own", "row-major"])]
    layout: String,
}

/// `--kernels`: one set, or every set this CPU runs.
#[derive(Clone, Copy, Debug)]
enum KernelChoice {
    One(Kernels),
    All,
}

fn parse_kernels(s: &str) -> Result<KernelChoice, String> {
    match s {
        "all" => Ok(KernelChoice::All),
        _ => s
            .parse()
            .map(KernelChoice::One)
            .map_err(|e: &str| format!("{e}, or all")),
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    let hidden = args.hidden.map(usize::from);
    let mut subject = match (&args.policy, &args.random) {
        (Some(_), None) if args.dtype != DType::F32 => {
            bail!("--dtype applies to --random; export the policy with lavl-export --dtype instead")
        }
        (Some(p), None) => Subject::from_file(p)?,
        (None, Some(r)) => Subject::random(r, args.dtype, hidden)?,
        (None, None) => Subject::random("antmaze", args.dtype, hidden)?,
        (Some(_), Some(_)) => bail!("give --policy or --random, not both"),
    };
    if args.steps == 0 {
        bail!("--steps: expected at least 1, found 0");
    }
    let pins: Option<[usize; 2]> = match (args.threads, args.pin.as_slice()) {
        (_, []) => None,
        (1, [cpu]) => {
            pin_current(*cpu)?;
            None
        }
        (2, [a, b]) => Some([*a, *b]),
        (t, p) => bail!(
            "--pin: expected {t} CPU id(s) for --threads {t}, found {}",
            p.len()
        ),
    };
    let (obs_dim, action_dim) = (subject.obs_dim, subject.action_dim);
    let sets: Vec<Kernels> = match args.kernels {
        KernelChoice::One(k) => {
            if !k.available() {
                bail!("--kernels: this CPU cannot run {}", k.name());
            }
            vec![k]
        }
        KernelChoice::All => {
            let (run, skip): (Vec<Kernels>, Vec<Kernels>) =
                Kernels::ALL.into_iter().partition(|k| k.available());
            if !skip.is_empty() && !args.json {
                let names: Vec<&str> = skip.iter().map(|k| k.name()).collect();
                println!("this CPU cannot run: {}", names.join(", "));
            }
            run
        }
    };
    let row_major = args.layout == "row-major";
    for kernels in sets {
        let layouts = if row_major { Kernels::Generic } else { kernels };
        let mut model = subject.model_with_layouts(layouts)?;
        if !model.use_kernels(kernels) {
            bail!("--kernels: this CPU cannot run {}", kernels.name());
        }
        time_kernels(&args, &model, obs_dim, action_dim, pins)?;
    }
    if args.nalgebra {
        time_nalgebra(&args, &subject.model()?)?;
    }
    Ok(())
}

/// One dense layer of the baseline: `y = W x + b`, `W` out x in.
struct NaLayer {
    weight: nalgebra::DMatrix<f32>,
    bias: nalgebra::DVector<f32>,
    out: nalgebra::DVector<f32>,
}

/// An MLP of `widths` (input first) with GELU between layers, random weights of Glorot's scale.
fn na_mlp(widths: &[usize], seed: &mut u64) -> Vec<NaLayer> {
    let mut next = move || {
        // SplitMix64's output function, as lavl_runtime::random does.
        *seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = *seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32 - 0.5
    };
    widths
        .windows(2)
        .map(|w| {
            let scale = (6.0 / (w[0] + w[1]) as f32).sqrt() * 2.0;
            NaLayer {
                weight: nalgebra::DMatrix::from_fn(w[1], w[0], |_, _| scale * next()),
                bias: nalgebra::DVector::from_fn(w[1], |_, _| 0.01 * next()),
                out: nalgebra::DVector::zeros(w[1]),
            }
        })
        .collect()
}

fn gelu(x: f32) -> f32 {
    let c = (2.0 / std::f32::consts::PI).sqrt();
    0.5 * x * (1.0 + (c * (x + 0.044715 * x * x * x)).tanh())
}

/// Runs `layers` on `x` (GELU after every layer but the last); returns the last layer's output.
fn na_forward<'l>(
    layers: &'l mut [NaLayer],
    x: &nalgebra::DVector<f32>,
) -> &'l nalgebra::DVector<f32> {
    let n = layers.len();
    for i in 0..n {
        let (done, rest) = layers.split_at_mut(i);
        let input = if i == 0 { x } else { &done[i - 1].out };
        let l = &mut rest[0];
        l.out.copy_from(&l.bias);
        l.out.gemv(1.0, &l.weight, input, 1.0);
        if i + 1 < n {
            l.out.apply(|v| *v = gelu(*v));
        }
    }
    &layers[n - 1].out
}

/// Times the nalgebra baseline of `model`'s step networks and prints its summary.
fn time_nalgebra(args: &Args, model: &lavl_runtime::Model<'_>) -> Result<()> {
    use lavl_runtime::PolicyKind;
    use lavl_runtime::names::Net;
    let h = model.header();
    let (od, gd, sd, ad) = (
        h.obs_dim as usize,
        h.goal_dim as usize,
        h.subgoal_dim as usize,
        h.action_dim as usize,
    );
    let widths = |net: Net, input: usize| -> Result<Vec<usize>> {
        let mut w = vec![input];
        w.extend(
            model
                .layer_widths(net)
                .context("the step's network")?
                .iter(),
        );
        Ok(w)
    };
    let mut seed = 7u64;
    let (mut first, mut second) = match model.kind() {
        PolicyKind::Hierarchical => (
            na_mlp(&widths(Net::HighActor, od + gd)?, &mut seed),
            Some(na_mlp(&widths(Net::LowActor, od + sd)?, &mut seed)),
        ),
        PolicyKind::Flat => (na_mlp(&widths(Net::Actor, od + gd)?, &mut seed), None),
    };
    let pairs = inputs(od, 64);
    let mut x1 = nalgebra::DVector::<f32>::zeros(od + gd);
    let mut x2 = nalgebra::DVector::<f32>::zeros(od + sd);
    let mut ns = vec![0u64; args.steps];
    time_steps(args, &pairs, ad, &mut ns, |o, g, a| {
        x1.rows_mut(0, od).copy_from_slice(o);
        x1.rows_mut(od, gd).copy_from_slice(&g[..gd]);
        let y = na_forward(&mut first, &x1);
        let out = match &mut second {
            Some(low) => {
                // The subgoal is length-normalised to sqrt(subgoal_dim), as the runtime's are.
                let norm = y.norm().max(1e-6) / (sd as f32).sqrt();
                x2.rows_mut(0, od).copy_from_slice(o);
                for (d, s) in x2.rows_mut(od, sd).iter_mut().zip(y.iter()) {
                    *d = s / norm;
                }
                na_forward(low, &x2)
            }
            None => y,
        };
        for (d, s) in a.iter_mut().zip(out.iter()) {
            *d = s.clamp(-1.0, 1.0);
        }
        Ok(())
    })?;
    let s = Summary::of(&mut ns);
    if args.json {
        let mut js = serde_json::to_value(s)?;
        js["kernels"] = "nalgebra".into();
        println!("{js}");
    } else {
        println!(
            "nalgebra baseline (f32, the same widths), {} steps",
            s.steps
        );
        println!(
            "median {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us  mean {:.1} us",
            s.median_us, s.p99_us, s.p999_us, s.max_us, s.mean_us
        );
    }
    Ok(())
}

/// Times `args.steps` steps of `model` on its current kernels and prints the summary.
fn time_kernels(
    args: &Args,
    model: &lavl_runtime::Model<'_>,
    obs_dim: usize,
    action_dim: usize,
    pins: Option<[usize; 2]>,
) -> Result<()> {
    let kernels = model.kernels();
    let pairs = inputs(obs_dim, 64);
    let mut ns = vec![0u64; args.steps];
    if args.threads == 1 {
        let mut policy = Box::new(Policy::new(model));
        time_steps(args, &pairs, action_dim, &mut ns, |o, g, a| {
            policy.step(o, g, a)
        })?;
    } else {
        with_two_cores(model, pins, |p| {
            time_steps(args, &pairs, action_dim, &mut ns, |o, g, a| p.step(o, g, a))
        })??;
    }
    let s = Summary::of(&mut ns);
    if args.json {
        let mut js = serde_json::to_value(s)?;
        js["kernels"] = kernels.name().into();
        js["step_params"] = model.step_params().into();
        js["step_bytes"] = model.step_bytes().into();
        println!("{js}");
    } else {
        let which = args
            .policy
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| {
                let name = args.random.as_deref().unwrap_or("antmaze");
                match args.hidden {
                    Some(w) => format!("random {name} {} hidden {w}", args.dtype),
                    None => format!("random {name} {}", args.dtype),
                }
            });
        println!(
            "{which}: {} kernels, {} steps, {} thread(s), pin {:?}, evict {} bytes, {} step params ({} bytes)",
            kernels.name(),
            s.steps,
            args.threads,
            args.pin,
            args.evict_bytes,
            model.step_params(),
            model.step_bytes()
        );
        println!(
            "median {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us  mean {:.1} us",
            s.median_us, s.p99_us, s.p999_us, s.max_us, s.mean_us
        );
    }
    Ok(())
}

/// Warm-up, then `ns.len()` timed calls of `step`, with `--evict-bytes` streamed between them.
fn time_steps(
    args: &Args,
    pairs: &[(Vec<f32>, Vec<f32>)],
    action_dim: usize,
    ns: &mut [u64],
    mut step: impl FnMut(&[f32], &[f32], &mut [f32]) -> Result<(), StepError>,
) -> Result<()> {
    let mut action = vec![0.0f32; action_dim];
    let mut evict = vec![1u64; args.evict_bytes / 8];
    for i in 0..args.warmup {
        let (o, g) = &pairs[i % pairs.len()];
        step(o, g, &mut action)?;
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
        step(black_box(o), black_box(g), &mut action)?;
        black_box(&mut action);
        *slot = t0.elapsed().as_nanos() as u64;
    }
    Ok(())
}
