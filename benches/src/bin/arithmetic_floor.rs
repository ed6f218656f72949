//! `cargo run --release -p lavl-benches --bin arithmetic_floor -- --pin 1`
//!
//! The floor under a step that the memory floor (`read_bandwidth`) does not see: the time the
//! AVX2 kernels' inner instructions take per weight when the weights are already in L1, so that
//! only their issue rate counts. Each dtype's loop is the instruction mix of its AVX2 stream
//! loop (runtime/src/kernels/avx2.rs) on 8 independent accumulators:
//!
//! - f32: one `vfmadd231ps` per 8 weights, from memory;
//! - f16: `vcvtph2ps` of 8 weights from memory, then `vfmadd231ps`;
//! - bf16: one 32-byte load of 16 weights, `vpslld` (even) and `vpand` (odd), two `vfmadd231ps`;
//! - i8: `vpmovsxbw` of 16 weights from memory, `vpmaddwd` against the 16-bit codes, `vpaddd`;
//! - and, for comparison, f16 widened by integer shifts and masks instead of `vcvtph2ps`, half
//!   of it one way and half the other, and bf16 by interleaving with zeros
//!   (`vpunpcklwd`/`vpunpckhwd`) instead of the shift and mask.
//!
//! It prints the time per weight and, times the paper-sized policy's step parameters (its
//! weights plus some 0.5% of biases and LayerNorm parameters), the step's arithmetic floor.
//! A kernel set cannot beat the larger of this and the memory floor.

use std::hint::black_box;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Parser;
use lavl_benches::{Subject, Summary, pin_current};
use lavl_runtime::blob::DType;

#[derive(Parser, Debug)]
#[command(
    about = "Per-weight time of the AVX2 kernels' inner instructions from L1, and the step floor it sets"
)]
struct Args {
    /// Pin to this CPU.
    #[arg(long)]
    pin: Option<usize>,
    /// Timed rounds per dtype (the median, p99 and max are over them).
    #[arg(long, default_value_t = 101)]
    rounds: usize,
    /// Loop iterations per round.
    #[arg(long, default_value_t = 1_000_000)]
    iterations: u64,
    /// The paper-sized random model whose step the floor is for (antmaze or humanoid).
    #[arg(long, default_value = "antmaze")]
    random: String,
}

/// 256 bytes of weights, on a cache line boundary, read by every iteration.
#[repr(C, align(64))]
struct Weights([u8; 256]);

static WEIGHTS: Weights = Weights([0x3c; 256]);

/// A dtype's name, its weights, its loop and the weights each iteration of the loop covers.
#[cfg(target_arch = "x86_64")]
type Mix = (&'static str, DType, fn(u64), u64);

/// `iterations` passes of one dtype's instruction mix over [`WEIGHTS`].
macro_rules! mix {
    ($name:ident, $($line:literal,)*) => {
        #[cfg(target_arch = "x86_64")]
        #[inline(never)]
        fn $name(iterations: u64) {
            #[allow(unsafe_code)]
            // SAFETY: reads 256 bytes of `WEIGHTS` at most (the largest offset is 224 + 32),
            // writes registers only; `main` checked AVX2, FMA and F16C.
            unsafe {
                core::arch::asm!(
                    "2:",
                    $($line,)*
                    "dec {n}",
                    "jnz 2b",
                    p = in(reg) WEIGHTS.0.as_ptr(),
                    n = inout(reg) iterations.max(1) => _,
                    out("ymm0") _, out("ymm1") _, out("ymm2") _, out("ymm3") _,
                    out("ymm4") _, out("ymm5") _, out("ymm6") _, out("ymm7") _,
                    out("ymm8") _, out("ymm9") _, out("ymm10") _, out("ymm11") _,
                    out("ymm12") _, out("ymm13") _, out("ymm14") _, out("ymm15") _,
                    options(nostack, readonly),
                );
            }
        }
    };
}

// 64 weights per iteration.
#[rustfmt::skip]
mix!(f32_mix,
            "vfmadd231ps ymm6, ymm14, ymmword ptr [{p} + 0]",
            "vfmadd231ps ymm7, ymm14, ymmword ptr [{p} + 32]",
            "vfmadd231ps ymm8, ymm14, ymmword ptr [{p} + 64]",
            "vfmadd231ps ymm9, ymm14, ymmword ptr [{p} + 96]",
            "vfmadd231ps ymm10, ymm14, ymmword ptr [{p} + 128]",
            "vfmadd231ps ymm11, ymm14, ymmword ptr [{p} + 160]",
            "vfmadd231ps ymm12, ymm14, ymmword ptr [{p} + 192]",
            "vfmadd231ps ymm13, ymm14, ymmword ptr [{p} + 224]",
);
// 64 weights per iteration.
#[rustfmt::skip]
mix!(f16_mix,
            "vcvtph2ps ymm0, xmmword ptr [{p} + 0]",
            "vfmadd231ps ymm6, ymm0, ymm14",
            "vcvtph2ps ymm1, xmmword ptr [{p} + 16]",
            "vfmadd231ps ymm7, ymm1, ymm14",
            "vcvtph2ps ymm2, xmmword ptr [{p} + 32]",
            "vfmadd231ps ymm8, ymm2, ymm14",
            "vcvtph2ps ymm3, xmmword ptr [{p} + 48]",
            "vfmadd231ps ymm9, ymm3, ymm14",
            "vcvtph2ps ymm0, xmmword ptr [{p} + 64]",
            "vfmadd231ps ymm10, ymm0, ymm14",
            "vcvtph2ps ymm1, xmmword ptr [{p} + 80]",
            "vfmadd231ps ymm11, ymm1, ymm14",
            "vcvtph2ps ymm2, xmmword ptr [{p} + 96]",
            "vfmadd231ps ymm12, ymm2, ymm14",
            "vcvtph2ps ymm3, xmmword ptr [{p} + 112]",
            "vfmadd231ps ymm13, ymm3, ymm14",
);
// 64 weights per iteration (the odd mask's register, ymm15, is whatever it holds: the
// instruction costs the same).
#[rustfmt::skip]
mix!(bf16_mix,
            "vmovdqu ymm0, ymmword ptr [{p} + 0]",
            "vpslld ymm5, ymm0, 16",
            "vpand ymm0, ymm0, ymm15",
            "vfmadd231ps ymm6, ymm5, ymm14",
            "vfmadd231ps ymm7, ymm0, ymm13",
            "vmovdqu ymm1, ymmword ptr [{p} + 32]",
            "vpslld ymm5, ymm1, 16",
            "vpand ymm1, ymm1, ymm15",
            "vfmadd231ps ymm8, ymm5, ymm14",
            "vfmadd231ps ymm9, ymm1, ymm13",
            "vmovdqu ymm2, ymmword ptr [{p} + 64]",
            "vpslld ymm5, ymm2, 16",
            "vpand ymm2, ymm2, ymm15",
            "vfmadd231ps ymm10, ymm5, ymm14",
            "vfmadd231ps ymm11, ymm2, ymm13",
            "vmovdqu ymm3, ymmword ptr [{p} + 96]",
            "vpslld ymm5, ymm3, 16",
            "vpand ymm3, ymm3, ymm15",
            "vfmadd231ps ymm12, ymm5, ymm14",
            "vfmadd231ps ymm13, ymm3, ymm13",
);
// 64 weights per iteration: bf16 widened by interleaving each 16-bit value with a zero word
// (`vpunpcklwd` / `vpunpckhwd` against a zero register, the weights from memory), an
// alternative the kernels do not use (it would need the input in another order), to compare
// with the shift and the mask.
#[rustfmt::skip]
mix!(bf16_unpack_mix,
            "vpunpcklwd ymm0, ymm15, ymmword ptr [{p} + 0]",
            "vfmadd231ps ymm6, ymm0, ymm14",
            "vpunpckhwd ymm1, ymm15, ymmword ptr [{p} + 0]",
            "vfmadd231ps ymm7, ymm1, ymm13",
            "vpunpcklwd ymm2, ymm15, ymmword ptr [{p} + 32]",
            "vfmadd231ps ymm8, ymm2, ymm14",
            "vpunpckhwd ymm3, ymm15, ymmword ptr [{p} + 32]",
            "vfmadd231ps ymm9, ymm3, ymm13",
            "vpunpcklwd ymm0, ymm15, ymmword ptr [{p} + 64]",
            "vfmadd231ps ymm10, ymm0, ymm14",
            "vpunpckhwd ymm1, ymm15, ymmword ptr [{p} + 64]",
            "vfmadd231ps ymm11, ymm1, ymm13",
            "vpunpcklwd ymm2, ymm15, ymmword ptr [{p} + 96]",
            "vfmadd231ps ymm12, ymm2, ymm14",
            "vpunpckhwd ymm3, ymm15, ymmword ptr [{p} + 96]",
            "vfmadd231ps ymm13, ymm3, ymm13",
);
// 64 weights per iteration: f16 widened by integer shifts and masks instead of `vcvtph2ps`
// (an alternative the kernels do not use: each half's sign and 15 magnitude bits moved into
// place, the 2^112 exponent offset left to be applied to the activations), to compare.
#[rustfmt::skip]
mix!(f16_shift_mix,
            "vmovdqu ymm0, ymmword ptr [{p} + 0]",
            "vpslld ymm5, ymm0, 16",
            "vpsrad ymm5, ymm5, 3",
            "vpsrad ymm0, ymm0, 3",
            "vpand ymm5, ymm5, ymm15",
            "vpand ymm0, ymm0, ymm15",
            "vfmadd231ps ymm6, ymm5, ymm14",
            "vfmadd231ps ymm7, ymm0, ymm13",
            "vmovdqu ymm1, ymmword ptr [{p} + 32]",
            "vpslld ymm5, ymm1, 16",
            "vpsrad ymm5, ymm5, 3",
            "vpsrad ymm1, ymm1, 3",
            "vpand ymm5, ymm5, ymm15",
            "vpand ymm1, ymm1, ymm15",
            "vfmadd231ps ymm8, ymm5, ymm14",
            "vfmadd231ps ymm9, ymm1, ymm13",
            "vmovdqu ymm2, ymmword ptr [{p} + 64]",
            "vpslld ymm5, ymm2, 16",
            "vpsrad ymm5, ymm5, 3",
            "vpsrad ymm2, ymm2, 3",
            "vpand ymm5, ymm5, ymm15",
            "vpand ymm2, ymm2, ymm15",
            "vfmadd231ps ymm10, ymm5, ymm14",
            "vfmadd231ps ymm11, ymm2, ymm13",
            "vmovdqu ymm3, ymmword ptr [{p} + 96]",
            "vpslld ymm5, ymm3, 16",
            "vpsrad ymm5, ymm5, 3",
            "vpsrad ymm3, ymm3, 3",
            "vpand ymm5, ymm5, ymm15",
            "vpand ymm3, ymm3, ymm15",
            "vfmadd231ps ymm12, ymm5, ymm14",
            "vfmadd231ps ymm13, ymm3, ymm13",
);
// 64 weights per iteration: half of them widened by `vcvtph2ps`, half by the shifts and masks
// above, to compare: where `vcvtph2ps` competes with the FMAs for their ports and the shifts do
// not (as the rows suggest on Zen 2), a loop that splits its rows between the two ways issues
// faster than either alone (the kernels do not: the shifted half needs its own copy of the input
// scaled by 2^112, two more registers than the 16 the loop has).
#[rustfmt::skip]
mix!(f16_half_shift_mix,
            "vcvtph2ps ymm0, xmmword ptr [{p} + 0]",
            "vfmadd231ps ymm6, ymm0, ymm14",
            "vcvtph2ps ymm1, xmmword ptr [{p} + 16]",
            "vfmadd231ps ymm7, ymm1, ymm14",
            "vcvtph2ps ymm2, xmmword ptr [{p} + 32]",
            "vfmadd231ps ymm8, ymm2, ymm14",
            "vcvtph2ps ymm3, xmmword ptr [{p} + 48]",
            "vfmadd231ps ymm9, ymm3, ymm14",
            "vmovdqu ymm0, ymmword ptr [{p} + 64]",
            "vpslld ymm5, ymm0, 16",
            "vpsrad ymm5, ymm5, 3",
            "vpsrad ymm0, ymm0, 3",
            "vpand ymm5, ymm5, ymm15",
            "vpand ymm0, ymm0, ymm15",
            "vfmadd231ps ymm10, ymm5, ymm14",
            "vfmadd231ps ymm11, ymm0, ymm13",
            "vmovdqu ymm1, ymmword ptr [{p} + 96]",
            "vpslld ymm5, ymm1, 16",
            "vpsrad ymm5, ymm5, 3",
            "vpsrad ymm1, ymm1, 3",
            "vpand ymm5, ymm5, ymm15",
            "vpand ymm1, ymm1, ymm15",
            "vfmadd231ps ymm12, ymm5, ymm14",
            "vfmadd231ps ymm13, ymm1, ymm13",
);
// 128 weights per iteration.
#[rustfmt::skip]
mix!(i8_mix,
            "vpmovsxbw ymm0, xmmword ptr [{p} + 0]",
            "vpmaddwd ymm0, ymm0, ymm14",
            "vpaddd ymm6, ymm6, ymm0",
            "vpmovsxbw ymm1, xmmword ptr [{p} + 16]",
            "vpmaddwd ymm1, ymm1, ymm14",
            "vpaddd ymm7, ymm7, ymm1",
            "vpmovsxbw ymm2, xmmword ptr [{p} + 32]",
            "vpmaddwd ymm2, ymm2, ymm14",
            "vpaddd ymm8, ymm8, ymm2",
            "vpmovsxbw ymm3, xmmword ptr [{p} + 48]",
            "vpmaddwd ymm3, ymm3, ymm14",
            "vpaddd ymm9, ymm9, ymm3",
            "vpmovsxbw ymm0, xmmword ptr [{p} + 64]",
            "vpmaddwd ymm0, ymm0, ymm14",
            "vpaddd ymm10, ymm10, ymm0",
            "vpmovsxbw ymm1, xmmword ptr [{p} + 80]",
            "vpmaddwd ymm1, ymm1, ymm14",
            "vpaddd ymm11, ymm11, ymm1",
            "vpmovsxbw ymm2, xmmword ptr [{p} + 96]",
            "vpmaddwd ymm2, ymm2, ymm14",
            "vpaddd ymm12, ymm12, ymm2",
            "vpmovsxbw ymm3, xmmword ptr [{p} + 112]",
            "vpmaddwd ymm3, ymm3, ymm14",
            "vpaddd ymm13, ymm13, ymm3",
);

fn main() -> Result<()> {
    let args = Args::parse();
    run(&args)
}

#[cfg(not(target_arch = "x86_64"))]
fn run(_: &Args) -> Result<()> {
    bail!("arithmetic_floor times x86_64 AVX2 instructions; this CPU is not x86_64")
}

#[cfg(target_arch = "x86_64")]
fn run(args: &Args) -> Result<()> {
    let has = [
        ("AVX2", std::arch::is_x86_feature_detected!("avx2")),
        ("FMA", std::arch::is_x86_feature_detected!("fma")),
        ("F16C", std::arch::is_x86_feature_detected!("f16c")),
    ];
    if let Some((missing, _)) = has.iter().find(|(_, yes)| !yes) {
        bail!("arithmetic_floor needs AVX2, FMA and F16C; this CPU has no {missing}");
    }
    if args.rounds == 0 || args.iterations == 0 {
        bail!("--rounds and --iterations: expected at least 1, found 0");
    }
    if let Some(cpu) = args.pin {
        pin_current(cpu)?;
    }
    println!(
        "| dtype | per weight, median | p99 | max | {} step parameters | step floor at the median |",
        args.random
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    let mixes: [Mix; 7] = [
        ("f32", DType::F32, f32_mix, 64),
        ("f16", DType::F16, f16_mix, 64),
        ("f16, by shifts (not used)", DType::F16, f16_shift_mix, 64),
        (
            "f16, half by shifts (not used)",
            DType::F16,
            f16_half_shift_mix,
            64,
        ),
        ("bf16", DType::BF16, bf16_mix, 64),
        (
            "bf16, by unpacking (not used)",
            DType::BF16,
            bf16_unpack_mix,
            64,
        ),
        ("i8", DType::I8, i8_mix, 128),
    ];
    for (name, dtype, mix, per_iteration) in mixes {
        let mut subject = Subject::random(&args.random, dtype, None)?;
        let params = subject.model()?.step_params();
        mix(black_box(args.iterations));
        let mut ns: Vec<u64> = (0..args.rounds)
            .map(|_| {
                let t = Instant::now();
                mix(black_box(args.iterations));
                t.elapsed().as_nanos() as u64
            })
            .collect();
        let s = Summary::of(&mut ns);
        let per = |us: f64| us * 1e3 / (per_iteration * args.iterations) as f64;
        let (median, p99, max) = (per(s.median_us), per(s.p99_us), per(s.max_us));
        println!(
            "| {name} | {:.1} ps | {:.1} ps | {:.1} ps | {params} | {:.1} us |",
            median * 1e3,
            p99 * 1e3,
            max * 1e3,
            params as f64 * median / 1e3
        );
    }
    Ok(())
}
