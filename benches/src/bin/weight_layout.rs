//! `cargo run --release -p lavl-benches --bin weight_layout -- --pin 1`
//!
//! Would another weight layout help the bf16 step where its weights spill from L2 into L3?
//! Times the AVX-512 bf16 kernel's inner loop (8 rows per group, 32 weights per block: a shift,
//! an AND and two FMAs) over a matrix of each size, in two layouts:
//!
//! - `row-major`: the blob's layout, as the runtime reads it: 8 rows at a time, block `k` of
//!   each, so 8 interleaved streams 1 KiB apart;
//! - `packed`: the same blocks stored in the order the loop reads them (group, block, row), so
//!   one sequential stream, which the L2 streamer prefetches within a page.
//!
//! Median over the repeats for each, interleaved. A study for a possible blob or load-time
//! layout, not the runtime's code; needs AVX-512 F.

use std::hint::black_box;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Parser;
use lavl_benches::{Summary, pin_current};

#[derive(Parser, Debug)]
#[command(about = "bf16 kernel loop: row-major 8-row groups against a packed layout")]
struct Args {
    /// Pin to this CPU.
    #[arg(long)]
    pin: Option<usize>,
    /// Matrix sizes, KiB (inputs fixed at 512, so 1 KiB per row).
    #[arg(long, value_delimiter = ',', default_values_t = [1024usize, 2048, 2176, 2240])]
    sizes_kib: Vec<usize>,
    /// Timed passes per layout and size.
    #[arg(long, default_value_t = 2000)]
    repeats: usize,
}

/// Inputs per row (one 1 KiB row of bf16).
const N: usize = 512;
/// Rows per group, as in the runtime's AVX-512 kernel.
const ROWS: usize = 8;
/// bf16 values per 64-byte block.
const PAIR: usize = 32;
const BLOCKS: usize = N / PAIR;

/// One 64-byte block of 32 bf16 weights, line-aligned.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Block([u16; PAIR]);

#[cfg(target_arch = "x86_64")]
mod kernel {
    use super::{BLOCKS, Block, N, PAIR, ROWS};
    use core::arch::x86_64::{
        __m512, __m512i, _mm512_add_ps, _mm512_and_si512, _mm512_castsi512_ps, _mm512_fmadd_ps,
        _mm512_reduce_add_ps, _mm512_set1_epi32, _mm512_setzero_ps, _mm512_slli_epi32,
    };

    /// One block of one row against `x`'s even and odd elements, as the runtime's kernel.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn fma2(acc: &mut __m512, w: &Block, xe: __m512, xo: __m512) {
        let high = _mm512_set1_epi32(0xffff_0000u32 as i32);
        let v: __m512i = bytemuck::cast(w.0);
        let even = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(v));
        let odd = _mm512_castsi512_ps(_mm512_and_si512(v, high));
        *acc = _mm512_fmadd_ps(odd, xo, _mm512_fmadd_ps(even, xe, *acc));
    }

    /// Sum of all rows' dot products with `x` (even / odd elements split per block, as the
    /// runtime does), the matrix row-major: group `g`'s row `r` is row `8 g + r`.
    #[target_feature(enable = "avx512f")]
    pub fn row_major(w: &[Block], x: &[[[f32; 16]; 2]; BLOCKS]) -> f32 {
        let mut total = _mm512_setzero_ps();
        for group in w.chunks_exact(ROWS * BLOCKS) {
            // Each row's blocks, exactly BLOCKS long, as the runtime cuts them.
            let rows: [&[Block]; ROWS] =
                core::array::from_fn(|r| &group[r * BLOCKS..(r + 1) * BLOCKS]);
            let mut acc = [_mm512_setzero_ps(); ROWS];
            for (k, [xe, xo]) in x.iter().enumerate() {
                let (xe, xo): (__m512, __m512) = (bytemuck::cast(*xe), bytemuck::cast(*xo));
                for r in 0..ROWS {
                    fma2(&mut acc[r], &rows[r][k], xe, xo);
                }
            }
            for a in acc {
                total = _mm512_add_ps(total, a);
            }
        }
        _mm512_reduce_add_ps(total)
    }

    /// The same sums with the blocks stored in reading order: group, block, row.
    #[target_feature(enable = "avx512f")]
    pub fn packed(w: &[Block], x: &[[[f32; 16]; 2]; BLOCKS]) -> f32 {
        let mut total = _mm512_setzero_ps();
        for group in w.chunks_exact(ROWS * BLOCKS) {
            let blocks = &group.as_chunks::<ROWS>().0[..BLOCKS];
            let mut acc = [_mm512_setzero_ps(); ROWS];
            for (k, [xe, xo]) in x.iter().enumerate() {
                let (xe, xo): (__m512, __m512) = (bytemuck::cast(*xe), bytemuck::cast(*xo));
                for r in 0..ROWS {
                    fma2(&mut acc[r], &blocks[k][r], xe, xo);
                }
            }
            for a in acc {
                total = _mm512_add_ps(total, a);
            }
        }
        _mm512_reduce_add_ps(total)
    }

    /// `N` is the row length both layouts assume.
    const _: () = assert!(N == BLOCKS * PAIR);
}

fn main() -> Result<()> {
    let args = Args::parse();
    #[cfg(not(target_arch = "x86_64"))]
    bail!("needs an x86_64 CPU with AVX-512 F");
    #[cfg(target_arch = "x86_64")]
    {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            bail!("needs AVX-512 F, which this CPU lacks");
        }
        if let Some(cpu) = args.pin {
            pin_current(cpu)?;
        }
        if let Some(bad) = args
            .sizes_kib
            .iter()
            .find(|&&k| !(8..=1 << 20).contains(&k))
        {
            bail!("--sizes-kib: expected 8 to 1048576 KiB, found {bad}");
        }
        if args.repeats == 0 {
            bail!("--repeats: expected at least 1, found 0");
        }
        let mut x = [[[0.0f32; 16]; 2]; BLOCKS];
        for (i, v) in x
            .as_flattened_mut()
            .as_flattened_mut()
            .iter_mut()
            .enumerate()
        {
            *v = ((i * 37 % 101) as f32 - 50.0) / 50.0;
        }
        println!("| matrix | row-major | packed | packed / row-major |");
        println!("| --- | --- | --- | --- |");
        for &kib in &args.sizes_kib {
            let rows = kib * 1024 / (2 * N) / ROWS * ROWS;
            // bf16 of values about 0.03 in size (never subnormal: subnormal products would
            // time the FPU's slow path instead of the memory).
            let w: Vec<Block> = (0..rows * BLOCKS)
                .map(|b| {
                    let mut blk = [0u16; PAIR];
                    for (j, v) in blk.iter_mut().enumerate() {
                        let m = ((b * PAIR + j) * 7919 % 128) as u16;
                        *v = 0x3c80 | m | (((b + j) % 2) as u16) << 15;
                    }
                    Block(blk)
                })
                .collect();
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for _ in 0..args.repeats {
                for (packed, times) in [(false, &mut a), (true, &mut b)] {
                    let w = black_box(&w[..]);
                    let t = Instant::now();
                    // SAFETY: AVX-512 F was detected above.
                    let sum = unsafe {
                        if packed {
                            kernel::packed(w, &x)
                        } else {
                            kernel::row_major(w, &x)
                        }
                    };
                    black_box(sum);
                    times.push(t.elapsed().as_nanos() as u64);
                }
            }
            let (ra, rb) = (Summary::of(&mut a).median_us, Summary::of(&mut b).median_us);
            println!("| {kib} KiB | {ra:.1} us | {rb:.1} us | {:.2} |", rb / ra);
        }
        Ok(())
    }
}
