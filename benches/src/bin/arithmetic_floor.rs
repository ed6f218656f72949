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
//! - bf16: per row `vpunpcklwd` and `vpunpckhwd` of 16 weights from memory against a zero
//!   register, each then `vfmadd231ps`;
//! - i8: per pair of inputs the two codes broadcast (`vpbroadcastd`), then per 16-row slab
//!   one load of 16 words (two rows' bytes each, the rows across the lanes), `vpmaddwd` of
//!   them against the codes, `vpsraw` by 8, `vpmaddwd` again, each product `vpaddd`ed;
//! - and, for comparison, i8 as the loop widened it before: per row `vpmovsxbw` of 16 weights
//!   from memory, `vpmaddwd`, `vpaddd`;
//! - and, for comparison, f16 widened by integer shifts and masks instead of `vcvtph2ps`, half
//!   of the rows one way and half the other, and bf16 by the shift and mask the kernels used
//!   before (one load, `vpslld` for the even values, `vpand` with a mask in memory for the odd).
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

/// The masks the loops AND with, in memory: bf16's odd values (`0xffff0000`, for the shift and
/// mask row), then the f16 shifts' sign and 15 magnitude bits (`0x8fffe000`).
#[repr(C, align(32))]
struct Masks([[u32; 8]; 2]);

static MASKS: Masks = Masks([[0xffff_0000; 8], [0x8fff_e000; 8]]);

/// A dtype's name, its weights, its loop and the weights each iteration of the loop covers.
#[cfg(target_arch = "x86_64")]
type Mix = (&'static str, DType, fn(u64), u64);

/// `iterations` passes of one dtype's instruction mix over [`WEIGHTS`] (`{p}`), with
/// [`MASKS`] in `rsi`.
macro_rules! mix {
    ($name:ident, $($row:ident($($arg:tt)*)),* $(,)?) => {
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
                    $($row!($($arg)*),)*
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
// latency), the input block in `ymm2`/`ymm3`, `ymm0`/`ymm1` for the widened weights (bf16's
// unpacking: `ymm1` the zero it unpacks against). 96 weights per iteration. Each
// `*_row!(e, o, r)` of a row the kernels use is row `r`'s instructions as the kernel's macro of
// the same name in runtime/src/kernels/avx2.rs gives them, into accumulators `e`, `o`.

/// f32: two FMAs from memory.
macro_rules! f32_row {
    ($e:ident, $o:ident, $r:literal) => {
        concat!(
            "vfmadd231ps ",
            stringify!($e),
            ", ymm2, ymmword ptr [{p} + 64*",
            $r,
            "]\n",
            "vfmadd231ps ",
            stringify!($o),
            ", ymm3, ymmword ptr [{p} + 64*",
            $r,
            " + 32]"
        )
    };
}

/// f16: each 8 weights widened by `vcvtph2ps` from memory, then an FMA.
macro_rules! f16_row {
    ($e:ident, $o:ident, $r:literal) => {
        concat!(
            "vcvtph2ps ymm0, xmmword ptr [{p} + 32*",
            $r,
            "]\n",
            "vfmadd231ps ",
            stringify!($e),
            ", ymm2, ymm0\n",
            "vcvtph2ps ymm1, xmmword ptr [{p} + 32*",
            $r,
            " + 16]\n",
            "vfmadd231ps ",
            stringify!($o),
            ", ymm3, ymm1"
        )
    };
}

/// f16 widened by integer shifts and masks instead of `vcvtph2ps` (an alternative the kernels
/// do not use: each half's sign and 15 magnitude bits moved into place, the 2^112 exponent
/// offset left to be applied to the activations).
macro_rules! f16_shift_row {
    ($e:ident, $o:ident, $r:literal) => {
        concat!(
            "vmovdqu ymm0, ymmword ptr [{p} + 32*",
            $r,
            "]\n",
            "vpslld ymm1, ymm0, 16\n",
            "vpsrad ymm1, ymm1, 3\n",
            "vpand ymm1, ymm1, ymmword ptr [rsi + 32]\n",
            "vfmadd231ps ",
            stringify!($e),
            ", ymm2, ymm1\n",
            "vpsrad ymm0, ymm0, 3\n",
            "vpand ymm0, ymm0, ymmword ptr [rsi + 32]\n",
            "vfmadd231ps ",
            stringify!($o),
            ", ymm3, ymm0"
        )
    };
}

/// bf16 the way the kernels did before unpacking: one load; the even values shifted into place,
/// the odd ones masked.
macro_rules! bf16_shift_row {
    ($e:ident, $o:ident, $r:literal) => {
        concat!(
            "vmovdqu ymm0, ymmword ptr [{p} + 32*",
            $r,
            "]\n",
            "vpslld ymm1, ymm0, 16\n",
            "vfmadd231ps ",
            stringify!($e),
            ", ymm2, ymm1\n",
            "vpand ymm0, ymm0, ymmword ptr [rsi]\n",
            "vfmadd231ps ",
            stringify!($o),
            ", ymm3, ymm0"
        )
    };
}

/// bf16 as the kernels' `bf16_row`: each 16-bit value interleaved with a zero word
/// (`vpunpcklwd` / `vpunpckhwd` against `ymm1`, zero, the weights from memory).
macro_rules! bf16_row {
    ($e:ident, $o:ident, $r:literal) => {
        concat!(
            "vpunpcklwd ymm0, ymm1, ymmword ptr [{p} + 32*",
            $r,
            "]\n",
            "vfmadd231ps ",
            stringify!($e),
            ", ymm2, ymm0\n",
            "vpunpckhwd ymm0, ymm1, ymmword ptr [{p} + 32*",
            $r,
            "]\n",
            "vfmadd231ps ",
            stringify!($o),
            ", ymm3, ymm0"
        )
    };
}

/// int8 as the loop widened it before the row pairs: `vpmovsxbw` of 16 weights, `vpmaddwd`
/// against the codes (`ymm14`), `vpaddd` into the row's accumulator.
macro_rules! i8_row {
    ($a:ident, $r:literal) => {
        concat!(
            "vpmovsxbw ymm0, xmmword ptr [{p} + 16*",
            $r,
            "]\n",
            "vpmaddwd ymm0, ymm0, ymm14\n",
            "vpaddd ",
            stringify!($a),
            ", ",
            stringify!($a),
            ", ymm0"
        )
    };
}

/// int8 slab: its 16 words loaded, `vpmaddwd` against the codes (`ymm14`) into the even
/// rows' lanes, shifted right by 8, `vpmaddwd` into the odd rows'.
macro_rules! i8_pair {
    ($lo:ident, $hi:ident, $r:literal) => {
        concat!(
            "vmovdqu ymm0, ymmword ptr [{p} + 32*",
            $r,
            "]\n",
            "vpmaddwd ymm1, ymm0, ymm14\n",
            "vpaddd ",
            stringify!($lo),
            ", ",
            stringify!($lo),
            ", ymm1\n",
            "vpsraw ymm0, ymm0, 8\n",
            "vpmaddwd ymm0, ymm0, ymm14\n",
            "vpaddd ",
            stringify!($hi),
            ", ",
            stringify!($hi),
            ", ymm0"
        )
    };
}

/// int8: the input pair's two codes broadcast to every lane (`ymm14`).
macro_rules! i8_broadcast {
    () => {
        "vpbroadcastd ymm14, dword ptr [{p} + 256]"
    };
}

/// One block of a 6-row float group, row `r` by the `r`-th row macro.
macro_rules! float_mix {
    ($name:ident, $r0:ident, $r1:ident, $r2:ident, $r3:ident, $r4:ident, $r5:ident) => {
        mix!(
            $name,
            $r0(ymm4, ymm5, 0),
            $r1(ymm6, ymm7, 1),
            $r2(ymm8, ymm9, 2),
            $r3(ymm10, ymm11, 3),
            $r4(ymm12, ymm13, 4),
            $r5(ymm14, ymm15, 5),
        );
    };
}

float_mix!(
    f32_mix, f32_row, f32_row, f32_row, f32_row, f32_row, f32_row
);
float_mix!(
    f16_mix, f16_row, f16_row, f16_row, f16_row, f16_row, f16_row
);
float_mix!(
    f16_shift_mix,
    f16_shift_row,
    f16_shift_row,
    f16_shift_row,
    f16_shift_row,
    f16_shift_row,
    f16_shift_row
);
// Rows 0-2 widened by `vcvtph2ps`, rows 3-5 by the shifts and masks, to compare: where
// `vcvtph2ps` competes with the FMAs for their ports and the shifts do not (as the rows suggest
// on Zen 2), a loop that splits its rows between the two ways issues faster than either alone.
float_mix!(
    f16_half_shift_mix,
    f16_row,
    f16_row,
    f16_row,
    f16_shift_row,
    f16_shift_row,
    f16_shift_row
);
float_mix!(
    bf16_mix, bf16_row, bf16_row, bf16_row, bf16_row, bf16_row, bf16_row
);
float_mix!(
    bf16_shift_mix,
    bf16_shift_row,
    bf16_shift_row,
    bf16_shift_row,
    bf16_shift_row,
    bf16_shift_row,
    bf16_shift_row
);
// One input pair of a 64-row group as `stream_i8` runs it. 128 weights per iteration.
mix!(
    i8_mix,
    i8_broadcast(),
    i8_pair(ymm4, ymm5, 0),
    i8_pair(ymm6, ymm7, 1),
    i8_pair(ymm8, ymm9, 2),
    i8_pair(ymm10, ymm11, 3),
);
// A block of an 8-row group as the loop ran it before the row pairs.
mix!(
    i8_widening_mix,
    i8_row(ymm4, 0),
    i8_row(ymm5, 1),
    i8_row(ymm6, 2),
    i8_row(ymm7, 3),
    i8_row(ymm8, 4),
    i8_row(ymm9, 5),
    i8_row(ymm10, 6),
    i8_row(ymm11, 7),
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
    let mixes: [Mix; 8] = [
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
            "bf16, by shift and mask (not used)",
            DType::BF16,
            bf16_shift_mix,
            96,
        ),
        ("i8", DType::I8, i8_mix, 128),
        (
            "i8, each row by vpmovsxbw (before)",
            DType::I8,
            i8_widening_mix,
            128,
        ),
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
