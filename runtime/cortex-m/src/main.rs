//! lavl-runtime on a Cortex-M4F: loads each blob in place from flash (`Model::from_bytes`),
//! runs the control step and the value for the inputs build.rs chose, and compares every
//! output's bits with what the host's portable kernels computed. Then the failures the runtime
//! must answer without panicking: a truncated blob, a NaN observation.
//!
//! `cargo run --release` in this folder (needs `qemu-system-arm`); exits QEMU with status 0
//! when everything matched.

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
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

include!(concat!(env!("OUT_DIR"), "/cases.rs"));

/// Outputs of one kind compared, a line printed for the first differing element.
fn same(case: &str, what: &str, got: &[f32], want: &[u32]) -> bool {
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
    got.len() == want.len()
}

/// Inputs from their bits (up to 64: every case's dimension is smaller).
fn floats(bits: &[u32], out: &mut [f32; 64]) {
    for (o, b) in out.iter_mut().zip(bits) {
        *o = f32::from_bits(*b);
    }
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
    let (obs_dim, action_dim, subgoal_dim) = (meta.obs_dim, meta.action_dim, meta.subgoal_dim);
    let pairs = case.action.len() / action_dim.max(1);
    let mut policy = Policy::new(&model);
    let mut bad = 0;
    let (mut o, mut g) = ([0.0f32; 64], [0.0f32; 64]);
    let mut action = [0.0f32; 64];
    for p in 0..pairs {
        floats(&case.obs[p * obs_dim..(p + 1) * obs_dim], &mut o);
        floats(&case.goal[p * obs_dim..(p + 1) * obs_dim], &mut g);
        let a = &mut action[..action_dim];
        if let Err(e) = policy.step(&o[..obs_dim], &g[..obs_dim], a) {
            hprintln!("{}: step {} failed: {}", case.name, p, e);
            bad += 1;
            continue;
        }
        let rows = |v: &'static [u32], n: usize| &v[p * n..(p + 1) * n];
        bad += u32::from(!same(case.name, "action", a, rows(case.action, action_dim)));
        bad += u32::from(!same(
            case.name,
            "subgoal",
            policy.current_subgoal(),
            rows(case.subgoal, subgoal_dim),
        ));
        match policy.value(&o[..obs_dim], &g[..obs_dim]) {
            Ok(v) => bad += u32::from(!same(case.name, "value", &[v], rows(case.value, 1))),
            Err(e) => {
                hprintln!("{}: value {} failed: {}", case.name, p, e);
                bad += 1;
            }
        }
    }

    // What must fail, and how.
    match Model::from_bytes(&case.blob[..case.blob.len() - 1]) {
        Err(LoadError::Truncated { .. }) | Err(LoadError::CrcMismatch { .. }) => {}
        Err(e) => {
            hprintln!(
                "{}: a truncated blob gave an unexpected error: {}",
                case.name,
                e
            );
            bad += 1;
        }
        Ok(_) => {
            hprintln!("{}: a truncated blob loaded", case.name);
            bad += 1;
        }
    }
    o[obs_dim / 2] = f32::NAN;
    let before = action;
    match policy.step(&o[..obs_dim], &g[..obs_dim], &mut action[..action_dim]) {
        Err(StepError::NonFinite {
            input: Input::Observation,
            index,
        }) if index == obs_dim / 2 && action == before => {}
        other => {
            hprintln!("{}: a NaN observation gave {:?}", case.name, other.err());
            bad += 1;
        }
    }
    hprintln!(
        "{:>4}: blob {} bytes, {} steps and values: {}",
        case.name,
        case.blob.len(),
        pairs,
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
    let bad: u32 = CASES.iter().map(check).sum();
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
