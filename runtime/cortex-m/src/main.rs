//! lavl-runtime on a Cortex-M4F: loads each blob in place from flash (`Model::from_bytes`),
//! runs the control step and the value for the inputs build.rs chose, and compares every
//! output's bits with what the host's portable kernels computed. Then the failures the runtime
//! must answer without panicking: a truncated blob, a NaN observation.
//!
//! `cargo run --release` in this folder (needs `qemu-system-arm`); exits QEMU with status 0
//! only when every case ran and matched.

#![no_std]
#![no_main]

use cortex_m_rt::{ExceptionFrame, entry, exception};
use cortex_m_semihosting::{debug, hprintln};
use lavl_runtime::blob::{MAX_ACTION_DIM, MAX_DIM};
use lavl_runtime::{Input, LoadError, Model, Policy, StepError};
use panic_semihosting as _;

/// One dtype's blob, inputs and the host's outputs (f32 bit patterns, one row per input).
struct Case {
    name: &'static str,
    blob: &'static [u8],
    obs: &'static [u32],
    goal: &'static [u32],
    action: &'static [u32],
    subgoal: &'static [u32],
    value: &'static [u32],
}

// `CASES`, `PAIRS` (inputs per case) and the blobs.
include!(concat!(env!("OUT_DIR"), "/cases.rs"));

/// The dtypes build.rs writes a case for.
const DTYPES: usize = 4;

/// Whether `got` has `want`'s bits; a line for the first difference.
fn same(case: &str, what: &str, got: &[f32], want: &[u32]) -> bool {
    if got.len() != want.len() {
        hprintln!(
            "{}: {} has {} values on the target, {} on the host",
            case,
            what,
            got.len(),
            want.len()
        );
        return false;
    }
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        if g.to_bits() != *w {
            hprintln!(
                "{}: {}[{}] = {:#010x} on the target, {:#010x} on the host",
                case,
                what,
                i,
                g.to_bits(),
                w
            );
            return false;
        }
    }
    true
}

/// Inputs from their bits into the front of `out`.
fn floats(bits: &[u32], out: &mut [f32; MAX_DIM]) {
    for (o, b) in out.iter_mut().zip(bits) {
        *o = f32::from_bits(*b);
    }
}

/// Row `p` of a table with `n` values per row, if the table has it.
fn row(table: &'static [u32], p: usize, n: usize) -> Option<&'static [u32]> {
    table.get(p * n..(p + 1) * n)
}

/// Checks one case; returns the number of mismatches and failures.
fn check(case: &Case) -> u32 {
    let model = match Model::from_bytes(case.blob) {
        Ok(m) => m,
        Err(e) => {
            hprintln!("{}: the blob did not load: {}", case.name, e);
            return 1;
        }
    };
    let meta = model.meta();
    let (obs_dim, goal_dim, action_dim, subgoal_dim) = (
        meta.obs_dim,
        meta.goal_dim,
        meta.action_dim,
        meta.subgoal_dim,
    );
    let tables = [
        ("obs", case.obs, obs_dim),
        ("goal", case.goal, goal_dim),
        ("action", case.action, action_dim),
        ("subgoal", case.subgoal, subgoal_dim),
        ("value", case.value, 1),
    ];
    let mut bad = 0;
    for (what, table, n) in tables {
        if table.len() != PAIRS * n {
            hprintln!(
                "{}: {}: expected {} x {} values from build.rs, found {}",
                case.name,
                what,
                PAIRS,
                n,
                table.len()
            );
            bad += 1;
        }
    }
    if bad > 0 {
        return bad;
    }
    let mut policy = Policy::new(&model);
    let (mut o, mut g) = ([0.0f32; MAX_DIM], [0.0f32; MAX_DIM]);
    let mut action = [0.0f32; MAX_ACTION_DIM];
    for p in 0..PAIRS {
        // The lengths were checked above.
        let (Some(ob), Some(gb), Some(ab), Some(sb), Some(vb)) = (
            row(case.obs, p, obs_dim),
            row(case.goal, p, goal_dim),
            row(case.action, p, action_dim),
            row(case.subgoal, p, subgoal_dim),
            row(case.value, p, 1),
        ) else {
            return bad + 1;
        };
        floats(ob, &mut o);
        floats(gb, &mut g);
        let a = &mut action[..action_dim];
        if let Err(e) = policy.step(&o[..obs_dim], &g[..goal_dim], a) {
            hprintln!("{}: step {} failed: {}", case.name, p, e);
            bad += 1;
            continue;
        }
        bad += u32::from(!same(case.name, "action", a, ab));
        bad += u32::from(!same(case.name, "subgoal", policy.current_subgoal(), sb));
        match policy.value(&o[..obs_dim], &g[..goal_dim]) {
            Ok(v) => bad += u32::from(!same(case.name, "value", &[v], vb)),
            Err(e) => {
                hprintln!("{}: value {} failed: {}", case.name, p, e);
                bad += 1;
            }
        }
    }

    // What must fail, and how. One byte short: the weight section is cut off (the length
    // check comes before the CRC).
    let len = case.blob.len();
    match Model::from_bytes(&case.blob[..len - 1]) {
        Err(LoadError::Truncated {
            section: "weight section",
            expected,
            found,
        }) if expected == len && found == len - 1 => {}
        Err(e) => {
            hprintln!(
                "{}: a blob 1 byte short: expected Truncated (weight section, {} bytes, found {}), found: {}",
                case.name,
                len,
                len - 1,
                e
            );
            bad += 1;
        }
        Ok(_) => {
            hprintln!("{}: a blob 1 byte short loaded", case.name);
            bad += 1;
        }
    }
    let nan_at = obs_dim / 2;
    o[nan_at] = f32::NAN;
    let before = action;
    let result = policy.step(&o[..obs_dim], &g[..goal_dim], &mut action[..action_dim]);
    let untouched = action == before;
    match result {
        Err(StepError::NonFinite {
            input: Input::Observation,
            index,
        }) if index == nan_at && untouched => {}
        other => {
            hprintln!(
                "{}: a NaN at observation[{}]: expected NonFinite(Observation, {}) with the action untouched, found {:?} with the action {}",
                case.name,
                nan_at,
                nan_at,
                other,
                if untouched { "untouched" } else { "written" }
            );
            bad += 1;
        }
    }
    hprintln!(
        "{:>4}: blob {} bytes, {} steps and values: {}",
        case.name,
        len,
        PAIRS,
        if bad == 0 {
            "same bits as the host"
        } else {
            "MISMATCH"
        }
    );
    bad
}

#[entry]
fn main() -> ! {
    hprintln!(
        "lavl-runtime on a Cortex-M4F (QEMU mps2-an386): Policy {} bytes",
        Policy::SIZE_BYTES
    );
    let mut bad: u32 = CASES.iter().map(check).sum();
    if CASES.len() != DTYPES {
        hprintln!(
            "expected {} cases from build.rs, found {}",
            DTYPES,
            CASES.len()
        );
        bad += 1;
    }
    if bad == 0 {
        hprintln!("all {} dtypes: the same bits as the host", CASES.len());
        debug::exit(debug::EXIT_SUCCESS);
    } else {
        hprintln!("{} mismatches or failures", bad);
        debug::exit(debug::EXIT_FAILURE);
    }
    loop {
        cortex_m::asm::wfi();
    }
}

/// A fault ends the run as a failure (the default handler spins, and QEMU with it).
#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    hprintln!("HardFault at pc {:#010x}", frame.pc());
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
