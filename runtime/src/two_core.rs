//! The two-core control step (feature `two-core`, std only): every layer's output rows are split
//! between the calling thread and one helper thread, each pinned to its own core, so each core
//! streams only its half of the weights and, once warm, keeps that half in its own L2.
//!
//! Per layer both threads compute their rows of `W x + b`, publish them, meet at a spin barrier
//! and read the other half back; each thread applies the activation to its own rows before
//! publishing them, and LayerNorm runs on both threads over the full vector (cheap next to the
//! matrix product, and it saves a second barrier per layer). Both
//! threads do exactly the single-core arithmetic for each row, so the output is bit-identical to
//! [`Policy::step`](crate::Policy::step).
//!
//! The helper spins between steps (no sleeping: waking a parked thread costs more than a step),
//! so it occupies its core for as long as [`with_two_cores`] runs: this mode is for controllers
//! that can spare a core. Activations cross threads through atomics (relaxed stores, ordered by
//! the barrier's release/acquire), so the mode needs no `unsafe`. The per-step path allocates
//! nothing, takes no lock and does no I/O.

use core::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::boxed::Box;
use std::fmt;

use crate::blob::{MAX_DIM, MAX_WIDTH};
use crate::error::StepError;
use crate::kernels;
use crate::model::{Model, Network, PolicyKind};
use crate::names::Net;
use crate::policy::{check_step, clip_action};

/// One cache line pair (adjacent-line prefetch) per contended value, so the two cores never
/// write the same line.
#[repr(align(128))]
struct Padded<T>(T);

/// A vector of f32 shared by the two threads (f32 bits in atomics).
struct SharedVec([AtomicU32; MAX_WIDTH]);

impl SharedVec {
    fn new() -> Self {
        SharedVec([const { AtomicU32::new(0) }; MAX_WIDTH])
    }
    fn store(&self, at: usize, x: &[f32]) {
        for (d, v) in self.0[at..at + x.len()].iter().zip(x) {
            d.store(v.to_bits(), Ordering::Relaxed);
        }
    }
    fn load(&self, at: usize, out: &mut [f32]) {
        let n = out.len();
        for (o, s) in out.iter_mut().zip(&self.0[at..at + n]) {
            *o = f32::from_bits(s.load(Ordering::Relaxed));
        }
    }
}

/// What a step asks of the helper.
const JOB_FLAT: u32 = 0;
const JOB_ACT: u32 = 1;
const JOB_PLAN_AND_ACT: u32 = 2;

struct Shared {
    /// Step inputs: obs, goal, current subgoal (at the offsets of [`Offsets`]).
    input: Padded<SharedVec>,
    /// Layer outputs, alternating per layer (double buffering: see `Worker::net`).
    rows: [Padded<SharedVec>; 2],
    /// Step counter, written by the caller once the inputs are in place.
    go: Padded<AtomicU64>,
    job: Padded<AtomicU32>,
    /// Per thread: the last barrier phase it reached.
    phase: [Padded<AtomicU64>; 2],
    stop: Padded<AtomicBool>,
    /// The helper's start: `READY_PENDING`, `READY_OK`, or `READY_FAILED` (pinning failed).
    ready: Padded<AtomicU32>,
}

const READY_PENDING: u32 = 0;
const READY_OK: u32 = 1;
const READY_FAILED: u32 = 2;

impl Shared {
    fn new() -> Self {
        Shared {
            input: Padded(SharedVec::new()),
            rows: [Padded(SharedVec::new()), Padded(SharedVec::new())],
            go: Padded(AtomicU64::new(0)),
            job: Padded(AtomicU32::new(JOB_FLAT)),
            phase: [Padded(AtomicU64::new(0)), Padded(AtomicU64::new(0))],
            stop: Padded(AtomicBool::new(false)),
            ready: Padded(AtomicU32::new(READY_PENDING)),
        }
    }
}

/// Activation buffers of one thread, on cache lines (as `Policy`'s).
#[repr(C, align(64))]
struct Local {
    ping: [[f32; MAX_WIDTH]; 2],
    mine: [f32; MAX_WIDTH],
    input: [f32; MAX_WIDTH],
}

/// One thread's side of the computation (`tid` 0: the caller, 1: the helper).
struct Worker<'s> {
    tid: usize,
    shared: &'s Shared,
    phase: u64,
    local: Box<Local>,
}

/// One wait iteration. After many spins it also yields: on a core of its own that returns at
/// once (so latency is unchanged), and on an oversubscribed machine it lets the other thread,
/// which the waiter is waiting for, run.
#[inline(always)]
fn spin(spins: &mut u32) {
    *spins += 1;
    if *spins >= 1 << 14 {
        *spins = 0;
        std::thread::yield_now();
    } else if *spins > 64 {
        // Plain polling first: `pause` costs a good part of a barrier (benches/README.md,
        // "Kernel design measurements").
        core::hint::spin_loop();
    }
}

/// Layers of at most this many rows run whole on both threads, without a barrier: an actor's
/// output layer is this narrow, and so few rows cost each thread about what half of them plus
/// the barrier they save would (a barrier is at most about 0.4 us here, see the runtime
/// README).
const REPLICATED_ROWS: usize = 32;

/// Rows of an `out`-row layer that thread `tid` computes: the first half (rounded up, to a
/// multiple of `granule`) for 0, all of them for a layer of at most [`REPLICATED_ROWS`].
fn rows_of(out: usize, tid: usize, granule: usize) -> (usize, usize) {
    if out <= REPLICATED_ROWS {
        return (0, out);
    }
    let half = out.div_ceil(2).next_multiple_of(granule).min(out);
    if tid == 0 { (0, half) } else { (half, out) }
}

/// Whether a network has a layer split between the threads (so its run has a barrier).
fn has_split_layer(net: &Network<'_>) -> bool {
    net.layers.iter().any(|l| l.out_dim > REPLICATED_ROWS)
}

impl Worker<'_> {
    fn barrier(&mut self) {
        self.phase += 1;
        self.shared.phase[self.tid]
            .0
            .store(self.phase, Ordering::Release);
        let other = &self.shared.phase[1 - self.tid].0;
        let mut spins = 0u32;
        while other.load(Ordering::Acquire) < self.phase {
            spin(&mut spins);
        }
    }

    /// Runs `net` on `self.local.input[..net.input_dim]`; returns the full output (identical on
    /// both threads).
    fn net(&mut self, net: &Network<'_>) -> &[f32] {
        let n_layers = net.layers.len();
        let mut cur = 0; // ping buffer holding the latest full activation; input first
        for (i, layer) in net.layers.iter().enumerate() {
            let (r0, r1) = rows_of(layer.out_dim, self.tid, layer.weight.granule());
            let local = &mut *self.local;
            let src: &[f32] = if i == 0 {
                &local.input[..layer.in_dim]
            } else {
                &local.ping[cur][..layer.in_dim]
            };
            let mine = &mut local.mine[..r1 - r0];
            layer
                .weight
                .rows(r0, r1, layer.in_dim)
                .dense(net.simd, &layer.bias[r0..r1], src, mine);
            let hidden = i + 1 < n_layers;
            if hidden {
                // Element-wise, so each thread activates its own rows before publishing them.
                kernels::gelu_with(net.simd, mine);
            }
            let dst_idx = if i == 0 { 0 } else { 1 - cur };
            if layer.out_dim <= REPLICATED_ROWS {
                self.local.ping[dst_idx][..layer.out_dim]
                    .copy_from_slice(&self.local.mine[..layer.out_dim]);
            } else {
                // The k-th split layer since start (k = barriers passed so far, across
                // networks and steps) writes buffer k % 2: the other thread may still be
                // reading the previous split layer's buffer, but not the one before, since it
                // reached barrier k only after reading that one.
                let buf = &self.shared.rows[(self.phase % 2) as usize].0;
                buf.store(r0, &self.local.mine[..r1 - r0]);
                self.barrier();
                // Only the other thread's rows through the atomics (one scalar load each); this
                // thread's own rows by a plain (vector) copy of its local result.
                let local = &mut *self.local;
                let dst = &mut local.ping[dst_idx][..layer.out_dim];
                dst[r0..r1].copy_from_slice(&local.mine[..r1 - r0]);
                buf.load(0, &mut dst[..r0]);
                buf.load(r1, &mut dst[r1..]);
            }
            let dst = &mut self.local.ping[dst_idx][..layer.out_dim];
            if hidden && let Some((g, beta)) = layer.layer_norm {
                kernels::layer_norm_in_place(dst, g, beta);
            }
            cur = dst_idx;
        }
        &self.local.ping[cur][..net.output_dim()]
    }
}

/// Offsets of the step inputs in `Shared::input`.
#[derive(Clone, Copy)]
struct Offsets {
    obs: usize,
    goal: usize,
    subgoal: usize,
}

impl Offsets {
    fn of(model: &Model<'_>) -> Self {
        let h = model.header();
        let (o, g) = (h.obs_dim as usize, h.goal_dim as usize);
        Offsets {
            obs: 0,
            goal: o,
            subgoal: o + g,
        }
    }
}

/// The arithmetic of one step, run identically by both threads. Returns the normalised subgoal
/// of a plan (when planned) and the actor's raw output, or the network whose output was not
/// finite (both threads see the same values, so both stop at the same point).
fn step_body<'w>(
    w: &'w mut Worker<'_>,
    model: &Model<'_>,
    job: u32,
    subgoal: &mut [f32; MAX_DIM],
) -> Result<&'w [f32], Net> {
    let h = model.header();
    let (o, g, s) = (
        h.obs_dim as usize,
        h.goal_dim as usize,
        h.subgoal_dim as usize,
    );
    let at = Offsets::of(model);
    let shared = w.shared;
    // Input of the first network: concat(obs, goal) or concat(obs, subgoal). Every read of
    // the shared inputs happens here, before the first barrier.
    shared.input.0.load(at.obs, &mut w.local.input[..o]);
    let (net, cond_at, cond_len) = match job {
        JOB_FLAT => (Net::Actor, at.goal, g),
        JOB_PLAN_AND_ACT => (Net::LowActor, at.goal, g),
        _ => (Net::LowActor, at.subgoal, s),
    };
    shared
        .input
        .0
        .load(cond_at, &mut w.local.input[o..o + cond_len]);
    let high = match job {
        JOB_PLAN_AND_ACT => Some(model.net(Net::HighActor).ok_or(Net::HighActor)?),
        _ => None,
    };
    let actor = model.net(net).ok_or(net)?;
    if !high.is_some_and(has_split_layer) && !has_split_layer(actor) {
        // A step without a barrier would let the caller return and write the next step's
        // inputs while the helper still reads these: meet once, now that both have read them.
        w.barrier();
    }
    if let Some(high) = high {
        let out = w.net(high);
        if kernels::first_non_finite(out).is_some() {
            return Err(Net::HighActor);
        }
        subgoal[..s].copy_from_slice(out);
        kernels::length_normalise(&mut subgoal[..s]);
        w.local.input[o..o + s].copy_from_slice(&subgoal[..s]);
    }
    let out = w.net(actor);
    if kernels::first_non_finite(out).is_some() {
        return Err(net);
    }
    Ok(out)
}

/// Why the two-core mode could not start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TwoCoreError {
    /// The requested CPU is not among those this process may run on.
    CpuUnavailable {
        /// The CPU id asked for.
        cpu: usize,
    },
    /// The OS refused to pin a thread to the CPU.
    PinFailed {
        /// The CPU id asked for.
        cpu: usize,
    },
    /// Both threads were asked to run on the same CPU.
    SameCpu {
        /// The CPU id given twice.
        cpu: usize,
    },
    /// The model's policy networks are missing (a value-only blob).
    MissingNetwork {
        /// The network.
        net: Net,
    },
}

impl fmt::Display for TwoCoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TwoCoreError::CpuUnavailable { cpu } => write!(
                f,
                "two-core: CPU {cpu} is not available to this process (see its affinity mask)"
            ),
            TwoCoreError::PinFailed { cpu } => {
                write!(f, "two-core: could not pin a thread to CPU {cpu}")
            }
            TwoCoreError::SameCpu { cpu } => write!(
                f,
                "two-core: expected two different CPUs, found CPU {cpu} twice"
            ),
            TwoCoreError::MissingNetwork { net } => {
                write!(f, "two-core: the model has no {net} network")
            }
        }
    }
}

impl std::error::Error for TwoCoreError {}

fn pin(cpu: usize) -> Result<(), TwoCoreError> {
    let ids = core_affinity::get_core_ids().unwrap_or_default();
    let id = ids
        .into_iter()
        .find(|c| c.id == cpu)
        .ok_or(TwoCoreError::CpuUnavailable { cpu })?;
    if core_affinity::set_for_current(id) {
        Ok(())
    } else {
        Err(TwoCoreError::PinFailed { cpu })
    }
}

/// The caller's handle inside [`with_two_cores`]: the control step of [`crate::Policy`], run on
/// two cores.
pub struct TwoCorePolicy<'m, 'a, 's> {
    model: &'m Model<'a>,
    worker: Worker<'s>,
    subgoal: [f32; MAX_DIM],
    replan_every: u32,
    until_replan: u32,
}

impl TwoCorePolicy<'_, '_, '_> {
    /// Re-plan the subgoal only every `k` steps (`k = 0` is treated as 1), as
    /// [`crate::Policy::with_replan_every`].
    pub fn set_replan_every(&mut self, k: u32) {
        self.replan_every = k.max(1);
    }

    /// Forgets the current subgoal: the next `step` plans afresh.
    pub fn reset(&mut self) {
        self.until_replan = 0;
    }

    /// The current subgoal (the last one planned).
    pub fn current_subgoal(&self) -> &[f32] {
        &self.subgoal[..self.model.header().subgoal_dim as usize]
    }

    /// One control step, as [`crate::Policy::step`]: the same checks, errors and output (bit for
    /// bit), computed on both cores. On error `action` is untouched and the planning schedule
    /// does not advance.
    pub fn step(&mut self, obs: &[f32], goal: &[f32], action: &mut [f32]) -> Result<(), StepError> {
        let model = self.model;
        let h = model.header();
        check_step(model, obs, goal, action)?;
        let job = match model.kind() {
            PolicyKind::Flat => JOB_FLAT,
            PolicyKind::Hierarchical if self.until_replan == 0 => JOB_PLAN_AND_ACT,
            PolicyKind::Hierarchical => JOB_ACT,
        };
        let at = Offsets::of(model);
        let shared = self.worker.shared;
        shared.input.0.store(at.obs, obs);
        shared.input.0.store(at.goal, goal);
        let s = h.subgoal_dim as usize;
        shared.input.0.store(at.subgoal, &self.subgoal[..s]);
        shared.job.0.store(job, Ordering::Relaxed);
        // Release: the helper that sees the new count sees the inputs and the job.
        shared.go.0.fetch_add(1, Ordering::Release);
        let mut planned = self.subgoal;
        let out = step_body(&mut self.worker, model, job, &mut planned)
            .map_err(|net| StepError::NonFiniteOutput { net })?;
        clip_action(model, out, action);
        if job == JOB_PLAN_AND_ACT {
            self.subgoal = planned;
            self.until_replan = self.replan_every;
        }
        if job != JOB_FLAT {
            self.until_replan -= 1;
        }
        Ok(())
    }
}

/// Stops the helper when the caller's closure returns or unwinds (the scope joins it).
struct StopOnDrop<'s>(&'s Shared);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.stop.0.store(true, Ordering::Release);
    }
}

/// Runs `f` with a [`TwoCorePolicy`] for `model`: starts one helper thread, pins the caller to
/// `cpus[0]` and the helper to `cpus[1]` when given, and stops and joins the helper when `f`
/// returns. The caller's thread stays pinned afterwards.
///
/// ```
/// # use lavl_runtime::{Model, random::RandomArch};
/// let blob = RandomArch::pointmaze_small().blob(1).unwrap();
/// let words: Vec<u32> = blob.chunks(4).map(|c| { let mut w = [0u8; 4]; w[..c.len()].copy_from_slice(c); u32::from_ne_bytes(w) }).collect();
/// let bytes = &bytemuck::cast_slice::<u32, u8>(&words)[..blob.len()];
/// let model = Model::from_bytes(bytes).unwrap();
/// let action = lavl_runtime::two_core::with_two_cores(&model, None, |p| {
///     let mut a = [0.0f32; 2];
///     p.step(&[0.1, 0.2], &[1.0, 2.0], &mut a).map(|_| a)
/// })
/// .unwrap()
/// .unwrap();
/// assert!(action.iter().all(|v| v.is_finite()));
/// ```
pub fn with_two_cores<R>(
    model: &Model<'_>,
    cpus: Option<[usize; 2]>,
    f: impl FnOnce(&mut TwoCorePolicy<'_, '_, '_>) -> R,
) -> Result<R, TwoCoreError> {
    let needed: &[Net] = match model.kind() {
        PolicyKind::Flat => &[Net::Actor],
        PolicyKind::Hierarchical => &[Net::HighActor, Net::LowActor],
    };
    if let Some(net) = needed.iter().copied().find(|n| !model.has(*n)) {
        return Err(TwoCoreError::MissingNetwork { net });
    }
    if let Some([a, b]) = cpus {
        if a == b {
            return Err(TwoCoreError::SameCpu { cpu: a });
        }
        let ids = core_affinity::get_core_ids().unwrap_or_default();
        for cpu in [a, b] {
            if !ids.iter().any(|c| c.id == cpu) {
                return Err(TwoCoreError::CpuUnavailable { cpu });
            }
        }
    }
    let shared = Box::new(Shared::new());
    let shared = &*shared;
    let local = || {
        Box::new(Local {
            ping: [[0.0; MAX_WIDTH]; 2],
            mine: [0.0; MAX_WIDTH],
            input: [0.0; MAX_WIDTH],
        })
    };
    std::thread::scope(|scope| {
        let (helper_local, caller_local) = (local(), local());
        let helper = scope.spawn(move || -> Result<(), TwoCoreError> {
            if let Some([_, cpu]) = cpus
                && let Err(e) = pin(cpu)
            {
                shared.ready.0.store(READY_FAILED, Ordering::Release);
                return Err(e);
            }
            shared.ready.0.store(READY_OK, Ordering::Release);
            let mut w = Worker {
                tid: 1,
                shared,
                phase: 0,
                local: helper_local,
            };
            let mut seen = 0u64;
            let mut spins = 0u32;
            let mut subgoal = [0.0f32; MAX_DIM];
            loop {
                let go = loop {
                    let go = shared.go.0.load(Ordering::Acquire);
                    if go != seen {
                        break go;
                    }
                    if shared.stop.0.load(Ordering::Acquire) {
                        return Ok(());
                    }
                    spin(&mut spins);
                };
                seen = go;
                let job = shared.job.0.load(Ordering::Relaxed);
                // The caller reports errors; the helper only has to stop where the caller does.
                let _ = step_body(&mut w, model, job, &mut subgoal);
            }
        });
        let stop = StopOnDrop(shared);
        let started = loop {
            match shared.ready.0.load(Ordering::Acquire) {
                READY_PENDING => std::thread::yield_now(),
                r => break r == READY_OK,
            }
        };
        if !started {
            drop(stop);
            let cpu = cpus.map_or(0, |c| c[1]);
            return match helper.join() {
                Ok(r) => Err(r.err().unwrap_or(TwoCoreError::PinFailed { cpu })),
                Err(panic) => std::panic::resume_unwind(panic),
            };
        }
        if let Some([cpu, _]) = cpus {
            pin(cpu)?;
        }
        let mut policy = TwoCorePolicy {
            model,
            worker: Worker {
                tid: 0,
                shared,
                phase: 0,
                local: caller_local,
            },
            subgoal: [0.0; MAX_DIM],
            replan_every: 1,
            until_replan: 0,
        };
        let r = f(&mut policy);
        drop(stop);
        match helper.join() {
            Ok(res) => res.map(|()| r),
            Err(panic) => std::panic::resume_unwind(panic),
        }
    })
}
