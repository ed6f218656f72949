//! `cargo run --release -p lavl-benches --bin arithmetic_floor -- --pin 1`
//!
//! The floor under a step that the memory floor (`read_bandwidth`) does not see: the time the
//! AVX2 kernels' inner instructions take per weight when the weights are already in L1, so that
//! only their issue rate counts. Each dtype's loop is one block of its AVX2 stream loop
//! (runtime/src/kernels/avx2.rs) with that loop's registers: for the floats a 6-row group's
//! 12 accumulators (fewer would leave the FMA's latency, not its issue rate, setting the pace),
//! for int8 an 8-row group's 8:
//!
//! - f32: per row two `vfmadd231ps` of 8 weights each, from memory;
//! - f16: per row `vcvtph2ps` of 8 weights from memory, then `vfmadd231ps`, twice;
//! - bf16: per row one 32-byte load of 16 weights, `vpslld` (even) and `vpand` with the mask
//!   in memory (odd), two `vfmadd231ps`;
//! - i8: per row `vpmovsxbw` of 16 weights from memory, `vpmaddwd` against the 16-bit codes,
//!   `vpaddd`;
//! - and, for comparison, f16 widened by integer shifts and masks instead of `vcvtph2ps`, half
//!   of the rows one way and half the other, and bf16 by interleaving with zeros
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

/// 512 bytes of weights, on a cache line boundary, read by every iteration.
#[repr(C, align(64))]
struct Weights([u8; 512]);

static WEIGHTS: Weights = Weights([0x3c; 512]);

/// The masks the loops AND with, as the kernels keep them in memory: bf16's odd values
/// (`0xffff0000`), then the f16 shifts' sign and 15 magnitude bits (`0x8fffe000`).
#[repr(C, align(32))]
struct Masks([[u32; 8]; 2]);

static MASKS: Masks = Masks([[0xffff_0000; 8], [0x8fff_e000; 8]]);

/// A dtype's name, its weights, its loop and the weights each iteration of the loop covers.
#[cfg(target_arch = "x86_64")]
type Mix = (&'static str, DType, fn(u64), u64);

/// `iterations` passes of one dtype's instruction mix over [`WEIGHTS`] (`{p}`), with
/// [`MASKS`] in `rsi`.
macro_rules! mix {
    ($name:ident, $($line:literal,)*) => {
        #[cfg(target_arch = "x86_64")]
        #[inline(never)]
        fn $name(iterations: u64) {
            #[allow(unsafe_code)]
            // SAFETY: reads 384 bytes of `WEIGHTS` at most (the largest offset is 320 + 64)
            // and the 64 bytes of `MASKS`, writes registers only; `main` checked AVX2, FMA
            // and F16C.
            unsafe {
                core::arch::asm!(
                    // Defined inputs (the weights' own value: no denormals), zero sums.
                    "vbroadcastss ymm2, dword ptr [{p}]",
                    "vmovaps ymm3, ymm2",
                    "vxorps xmm1, xmm1, xmm1",
                    "vxorps xmm4, xmm4, xmm4", "vxorps xmm5, xmm5, xmm5",
                    "vxorps xmm6, xmm6, xmm6", "vxorps xmm7, xmm7, xmm7",
                    "vxorps xmm8, xmm8, xmm8", "vxorps xmm9, xmm9, xmm9",
                    "vxorps xmm10, xmm10, xmm10", "vxorps xmm11, xmm11, xmm11",
                    "vxorps xmm12, xmm12, xmm12", "vxorps xmm13, xmm13, xmm13",
                    "vmovaps ymm14, ymm2", "vxorps xmm15, xmm15, xmm15",
                    "2:",
                    $($line,)*
                    "dec {n}",
                    "jnz 2b",
                    p = in(reg) WEIGHTS.0.as_ptr(),
                    in("rsi") MASKS.0.as_ptr().cast::<u32>(),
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

// The float loops are one block of a 6-row group as the stream loops run it: per row two
// accumulators (12 in all, `ymm4`-`ymm15`, enough independent sums to hide the FMA's
// latency), the input block in `ymm2`/`ymm3`, `ymm0`/`ymm1` for the widened weights. 96
// weights per iteration.
#[rustfmt::skip]
mix!(f32_mix,
    "vfmadd231ps ymm4, ymm2, ymmword ptr [{p} + 0]",
    "vfmadd231ps ymm5, ymm3, ymmword ptr [{p} + 32]",
    "vfmadd231ps ymm6, ymm2, ymmword ptr [{p} + 64]",
    "vfmadd231ps ymm7, ymm3, ymmword ptr [{p} + 96]",
    "vfmadd231ps ymm8, ymm2, ymmword ptr [{p} + 128]",
    "vfmadd231ps ymm9, ymm3, ymmword ptr [{p} + 160]",
    "vfmadd231ps ymm10, ymm2, ymmword ptr [{p} + 192]",
    "vfmadd231ps ymm11, ymm3, ymmword ptr [{p} + 224]",
    "vfmadd231ps ymm12, ymm2, ymmword ptr [{p} + 256]",
    "vfmadd231ps ymm13, ymm3, ymmword ptr [{p} + 288]",
    "vfmadd231ps ymm14, ymm2, ymmword ptr [{p} + 320]",
    "vfmadd231ps ymm15, ymm3, ymmword ptr [{p} + 352]",
);
#[rustfmt::skip]
mix!(f16_mix,
    "vcvtph2ps ymm0, xmmword ptr [{p} + 0]",
    "vfmadd231ps ymm4, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 16]",
    "vfmadd231ps ymm5, ymm3, ymm1",
    "vcvtph2ps ymm0, xmmword ptr [{p} + 32]",
    "vfmadd231ps ymm6, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 48]",
    "vfmadd231ps ymm7, ymm3, ymm1",
    "vcvtph2ps ymm0, xmmword ptr [{p} + 64]",
    "vfmadd231ps ymm8, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 80]",
    "vfmadd231ps ymm9, ymm3, ymm1",
    "vcvtph2ps ymm0, xmmword ptr [{p} + 96]",
    "vfmadd231ps ymm10, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 112]",
    "vfmadd231ps ymm11, ymm3, ymm1",
    "vcvtph2ps ymm0, xmmword ptr [{p} + 128]",
    "vfmadd231ps ymm12, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 144]",
    "vfmadd231ps ymm13, ymm3, ymm1",
    "vcvtph2ps ymm0, xmmword ptr [{p} + 160]",
    "vfmadd231ps ymm14, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 176]",
    "vfmadd231ps ymm15, ymm3, ymm1",
);
// f16 widened by integer shifts and masks instead of `vcvtph2ps` (an alternative the kernels do
// not use: each half's sign and 15 magnitude bits moved into place, the 2^112 exponent offset
// left to be applied to the activations), to compare.
#[rustfmt::skip]
mix!(f16_shift_mix,
    "vmovdqu ymm0, ymmword ptr [{p} + 0]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm4, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm5, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 32]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm6, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm7, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 64]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm8, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm9, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 96]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm10, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm11, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 128]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm12, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm13, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 160]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm14, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm15, ymm3, ymm0",
);
// Rows 0-2 widened by `vcvtph2ps`, rows 3-5 by the shifts and masks, to compare: where
// `vcvtph2ps` competes with the FMAs for their ports and the shifts do not (as the rows suggest
// on Zen 2), a loop that splits its rows between the two ways issues faster than either alone.
#[rustfmt::skip]
mix!(f16_half_shift_mix,
    "vcvtph2ps ymm0, xmmword ptr [{p} + 0]",
    "vfmadd231ps ymm4, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 16]",
    "vfmadd231ps ymm5, ymm3, ymm1",
    "vcvtph2ps ymm0, xmmword ptr [{p} + 32]",
    "vfmadd231ps ymm6, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 48]",
    "vfmadd231ps ymm7, ymm3, ymm1",
    "vcvtph2ps ymm0, xmmword ptr [{p} + 64]",
    "vfmadd231ps ymm8, ymm2, ymm0",
    "vcvtph2ps ymm1, xmmword ptr [{p} + 80]",
    "vfmadd231ps ymm9, ymm3, ymm1",
    "vmovdqu ymm0, ymmword ptr [{p} + 96]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm10, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm11, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 128]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm12, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm13, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 160]",
    "vpslld ymm1, ymm0, 16",
    "vpsrad ymm1, ymm1, 3",
    "vpand ymm1, ymm1, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm14, ymm2, ymm1",
    "vpsrad ymm0, ymm0, 3",
    "vpand ymm0, ymm0, ymmword ptr [rsi + 32]",
    "vfmadd231ps ymm15, ymm3, ymm0",
);
// bf16: one load per row; the even values shifted into place, the odd ones masked.
#[rustfmt::skip]
mix!(bf16_mix,
    "vmovdqu ymm0, ymmword ptr [{p} + 0]",
    "vpslld ymm1, ymm0, 16",
    "vfmadd231ps ymm4, ymm2, ymm1",
    "vpand ymm0, ymm0, ymmword ptr [rsi]",
    "vfmadd231ps ymm5, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 32]",
    "vpslld ymm1, ymm0, 16",
    "vfmadd231ps ymm6, ymm2, ymm1",
    "vpand ymm0, ymm0, ymmword ptr [rsi]",
    "vfmadd231ps ymm7, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 64]",
    "vpslld ymm1, ymm0, 16",
    "vfmadd231ps ymm8, ymm2, ymm1",
    "vpand ymm0, ymm0, ymmword ptr [rsi]",
    "vfmadd231ps ymm9, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 96]",
    "vpslld ymm1, ymm0, 16",
    "vfmadd231ps ymm10, ymm2, ymm1",
    "vpand ymm0, ymm0, ymmword ptr [rsi]",
    "vfmadd231ps ymm11, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 128]",
    "vpslld ymm1, ymm0, 16",
    "vfmadd231ps ymm12, ymm2, ymm1",
    "vpand ymm0, ymm0, ymmword ptr [rsi]",
    "vfmadd231ps ymm13, ymm3, ymm0",
    "vmovdqu ymm0, ymmword ptr [{p} + 160]",
    "vpslld ymm1, ymm0, 16",
    "vfmadd231ps ymm14, ymm2, ymm1",
    "vpand ymm0, ymm0, ymmword ptr [rsi]",
    "vfmadd231ps ymm15, ymm3, ymm0",
);
// bf16 widened by interleaving each 16-bit value with a zero word (`vpunpcklwd` /
// `vpunpckhwd` against a zero register, the weights from memory; this leaves ymm15, row 5's
// second accumulator, holding its sums, which costs the same), an alternative the kernels do
// not use (it would need the input in another order), to compare with the shift and the mask.
#[rustfmt::skip]
mix!(bf16_unpack_mix,
    "vpunpcklwd ymm0, ymm1, ymmword ptr [{p} + 0]",
    "vfmadd231ps ymm4, ymm2, ymm0",
    "vpunpckhwd ymm0, ymm1, ymmword ptr [{p} + 0]",
    "vfmadd231ps ymm5, ymm3, ymm0",
    "vpunpcklwd ymm0, ymm1, ymmword ptr [{p} + 32]",
    "vfmadd231ps ymm6, ymm2, ymm0",
    "vpunpckhwd ymm0, ymm1, ymmword ptr [{p} + 32]",
    "vfmadd231ps ymm7, ymm3, ymm0",
    "vpunpcklwd ymm0, ymm1, ymmword ptr [{p} + 64]",
    "vfmadd231ps ymm8, ymm2, ymm0",
    "vpunpckhwd ymm0, ymm1, ymmword ptr [{p} + 64]",
    "vfmadd231ps ymm9, ymm3, ymm0",
    "vpunpcklwd ymm0, ymm1, ymmword ptr [{p} + 96]",
    "vfmadd231ps ymm10, ymm2, ymm0",
    "vpunpckhwd ymm0, ymm1, ymmword ptr [{p} + 96]",
    "vfmadd231ps ymm11, ymm3, ymm0",
    "vpunpcklwd ymm0, ymm1, ymmword ptr [{p} + 128]",
    "vfmadd231ps ymm12, ymm2, ymm0",
    "vpunpckhwd ymm0, ymm1, ymmword ptr [{p} + 128]",
    "vfmadd231ps ymm13, ymm3, ymm0",
    "vpunpcklwd ymm0, ymm1, ymmword ptr [{p} + 160]",
    "vfmadd231ps ymm14, ymm2, ymm0",
    "vpunpckhwd ymm0, ymm1, ymmword ptr [{p} + 160]",
    "vfmadd231ps ymm15, ymm3, ymm0",
);
// int8: one block of an 8-row group as `stream_i8` runs it: per row `vpmovsxbw` of 16 weights,
// `vpmaddwd` against the codes (`ymm14`), `vpaddd` into the row's accumulator. 128 weights per
// iteration.
#[rustfmt::skip]
mix!(i8_mix,
    "vpmovsxbw ymm0, xmmword ptr [{p} + 0]",
    "vpmaddwd ymm0, ymm0, ymm14",
    "vpaddd ymm4, ymm4, ymm0",
    "vpmovsxbw ymm0, xmmword ptr [{p} + 16]",
    "vpmaddwd ymm0, ymm0, ymm14",
    "vpaddd ymm5, ymm5, ymm0",
    "vpmovsxbw ymm0, xmmword ptr [{p} + 32]",
    "vpmaddwd ymm0, ymm0, ymm14",
    "vpaddd ymm6, ymm6, ymm0",
    "vpmovsxbw ymm0, xmmword ptr [{p} + 48]",
    "vpmaddwd ymm0, ymm0, ymm14",
    "vpaddd ymm7, ymm7, ymm0",
    "vpmovsxbw ymm0, xmmword ptr [{p} + 64]",
    "vpmaddwd ymm0, ymm0, ymm14",
    "vpaddd ymm8, ymm8, ymm0",
    "vpmovsxbw ymm0, xmmword ptr [{p} + 80]",
    "vpmaddwd ymm0, ymm0, ymm14",
    "vpaddd ymm9, ymm9, ymm0",
    "vpmovsxbw ymm0, xmmword ptr [{p} + 96]",
    "vpmaddwd ymm0, ymm0, ymm14",
    "vpaddd ymm10, ymm10, ymm0",
    "vpmovsxbw ymm0, xmmword ptr [{p} + 112]",
    "vpmaddwd ymm0, ymm0, ymm14",
    "vpaddd ymm11, ymm11, ymm0",
);

/// `iterations` passes of 64 dependent integer adds (one cycle each on every x86_64 core),
/// to read the core's clock off the time they take.
#[cfg(target_arch = "x86_64")]
#[inline(never)]
fn add_chain(iterations: u64) {
    #[allow(unsafe_code)]
    // SAFETY: registers only.
    unsafe {
        core::arch::asm!(
            "2:",
            ".rept 64",
            "add {x}, 1",
            ".endr",
            "dec {n}",
            "jnz 2b",
            x = out(reg) _,
            n = inout(reg) iterations.max(1) => _,
            options(nostack, nomem),
        );
    }
}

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
    let time = |f: fn(u64), per_iteration: u64| {
        f(black_box(args.iterations));
        let mut ns: Vec<u64> = (0..args.rounds)
            .map(|_| {
                let t = Instant::now();
                f(black_box(args.iterations));
                t.elapsed().as_nanos() as u64
            })
            .collect();
        let s = Summary::of(&mut ns);
        // Nanoseconds per unit (per weight, or per add) at the median, p99 and max.
        let per = |us: f64| us * 1e3 / (per_iteration * args.iterations) as f64;
        (per(s.median_us), per(s.p99_us), per(s.max_us))
    };
    let ghz = 1.0 / time(add_chain, 64).0;
    println!("core clock: {ghz:.2} GHz (median time of a chain of dependent integer adds)");
    println!();
    println!(
        "| dtype | per weight, median | p99 | max | cycles per 16 weights | {} step parameters | step floor at the median |",
        args.random
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    let mixes: [Mix; 7] = [
        ("f32", DType::F32, f32_mix, 96),
        ("f16", DType::F16, f16_mix, 96),
        ("f16, by shifts (not used)", DType::F16, f16_shift_mix, 96),
        (
            "f16, half by shifts (not used)",
            DType::F16,
            f16_half_shift_mix,
            96,
        ),
        ("bf16", DType::BF16, bf16_mix, 96),
        (
            "bf16, by unpacking (not used)",
            DType::BF16,
            bf16_unpack_mix,
            96,
        ),
        ("i8", DType::I8, i8_mix, 128),
    ];
    for (name, dtype, mix, per_iteration) in mixes {
        let mut subject = Subject::random(&args.random, dtype, None)?;
        let params = subject.model()?.step_params();
        let (median, p99, max) = time(mix, per_iteration);
        println!(
            "| {name} | {:.1} ps | {:.1} ps | {:.1} ps | {:.2} | {params} | {:.1} us |",
            median * 1e3,
            p99 * 1e3,
            max * 1e3,
            median * 16.0 * ghz,
            params as f64 * median / 1e3
        );
    }
    Ok(())
}
