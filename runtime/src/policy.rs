//! The per-step computation: subgoal, action, goal encoding and the LAN value.

use crate::blob::{MAX_DIM, MAX_WIDTH};
use crate::error::{Input, StepError};
use crate::kernels;
use crate::model::{Model, Network, PolicyKind};
use crate::names::Net;

/// Epsilon inside the LAN distance, as in the official code: `sqrt(sum(diff^2) + 1e-6)`.
pub const LAN_EPS: f32 = 1e-6;

/// Activation buffers for one forward pass. Fixed-size, so a step never allocates; on cache
/// lines, so the kernels' 64-byte loads of a layer input never straddle two.
#[derive(Clone)]
#[repr(C, align(64))]
struct Scratch {
    input: [f32; MAX_WIDTH],
    ping: [[f32; MAX_WIDTH]; 2],
}

/// Runs a model step by step. Holds all scratch memory (about 13 KiB, see
/// [`Policy::SIZE_BYTES`]), so it can live in a `static`, on the stack of a control task, or in
/// a C caller's buffer; `step` itself keeps only scalars and slice references on the stack.
#[derive(Clone)]
pub struct Policy<'m, 'a> {
    model: &'m Model<'a>,
    scratch: Scratch,
    subgoal: [f32; MAX_DIM],
    latent: [f32; MAX_DIM],
    replan_every: u32,
    until_replan: u32,
}

fn check_len(input: Input, x: &[f32], expected: usize) -> Result<(), StepError> {
    if x.len() != expected {
        return Err(StepError::WrongLength {
            input,
            expected,
            found: x.len(),
        });
    }
    Ok(())
}

fn check_input(input: Input, x: &[f32], expected: usize) -> Result<(), StepError> {
    check_len(input, x, expected)?;
    match kernels::first_non_finite(x) {
        Some(index) => Err(StepError::NonFinite { input, index }),
        None => Ok(()),
    }
}

/// The checks of a control step's arguments (shared by [`Policy::step`] and the two-core step).
pub(crate) fn check_step(
    model: &Model<'_>,
    obs: &[f32],
    goal: &[f32],
    action: &[f32],
) -> Result<(), StepError> {
    let h = model.header();
    check_input(Input::Observation, obs, h.obs_dim as usize)?;
    check_input(Input::Goal, goal, h.goal_dim as usize)?;
    check_len(Input::Output, action, h.action_dim as usize)
}

/// Writes an actor's mean into `out`, clipped to the blob's action bounds.
pub(crate) fn clip_action(model: &Model<'_>, mean: &[f32], out: &mut [f32]) {
    let h = model.header();
    for (((o, m), lo), hi) in out
        .iter_mut()
        .zip(mean)
        .zip(h.action_low.iter())
        .zip(h.action_high.iter())
    {
        // max/min rather than clamp: no panic path, and bounds were validated at load.
        *o = m.max(*lo).min(*hi);
    }
}

/// Runs `net` on `scratch.input[..net.input_dim]`; returns the output slice.
fn forward<'s>(net: &Network<'_>, scratch: &'s mut Scratch) -> &'s [f32] {
    let n_layers = net.layers.len();
    let (first, second) = scratch.ping.split_at_mut(1);
    let (a, b) = (&mut first[0], &mut second[0]);
    for (i, layer) in net.layers.iter().enumerate() {
        let (src, dst): (&[f32], &mut [f32]) = match i {
            0 => (&scratch.input[..layer.in_dim], &mut a[..layer.out_dim]),
            _ if i % 2 == 1 => (&a[..layer.in_dim], &mut b[..layer.out_dim]),
            _ => (&b[..layer.in_dim], &mut a[..layer.out_dim]),
        };
        layer.weight.dense(net.simd, layer.bias, src, dst);
        if i + 1 < n_layers {
            kernels::gelu_with(net.simd, dst);
            if let Some((g, beta)) = layer.layer_norm {
                kernels::layer_norm_in_place(dst, g, beta);
            }
        }
    }
    let out = net.output_dim();
    if n_layers % 2 == 1 {
        &a[..out]
    } else {
        &b[..out]
    }
}

fn finite_output(net: Net, y: &[f32]) -> Result<(), StepError> {
    match kernels::first_non_finite(y) {
        Some(_) => Err(StepError::NonFiniteOutput { net }),
        None => Ok(()),
    }
}

/// Runs `net` on `concat(x, y)`.
fn run_concat<'s>(
    network: &Network<'_>,
    net: Net,
    scratch: &'s mut Scratch,
    x: &[f32],
    y: &[f32],
) -> Result<&'s [f32], StepError> {
    scratch.input[..x.len()].copy_from_slice(x);
    scratch.input[x.len()..x.len() + y.len()].copy_from_slice(y);
    let out = forward(network, scratch);
    finite_output(net, out)?;
    Ok(out)
}

/// Runs an actor on `concat(obs, cond)` and writes its clipped mean to `out`.
fn act(
    model: &Model<'_>,
    network: &Network<'_>,
    net: Net,
    scratch: &mut Scratch,
    obs: &[f32],
    cond: &[f32],
    out: &mut [f32],
) -> Result<(), StepError> {
    let mean = run_concat(network, net, scratch, obs, cond)?;
    clip_action(model, mean, out);
    Ok(())
}

impl<'m, 'a> Policy<'m, 'a> {
    /// `size_of::<Policy>()`: all the memory a step touches besides the model's weights.
    pub const SIZE_BYTES: usize = core::mem::size_of::<Policy<'static, 'static>>();

    /// A policy that re-plans the subgoal every step (the reference behaviour).
    pub fn new(model: &'m Model<'a>) -> Self {
        Policy {
            model,
            scratch: Scratch {
                input: [0.0; MAX_WIDTH],
                ping: [[0.0; MAX_WIDTH]; 2],
            },
            subgoal: [0.0; MAX_DIM],
            latent: [0.0; MAX_DIM],
            replan_every: 1,
            until_replan: 0,
        }
    }

    /// Re-plan the subgoal only every `k` steps (`k = 0` is treated as 1). Steps between plans
    /// skip the high-level network, so they are cheaper than planning steps.
    pub fn with_replan_every(mut self, k: u32) -> Self {
        self.replan_every = k.max(1);
        self
    }

    /// The model this policy runs.
    pub fn model(&self) -> &'m Model<'a> {
        self.model
    }

    /// Forgets the current subgoal: the next `step` plans afresh. Call at episode start.
    pub fn reset(&mut self) {
        self.until_replan = 0;
    }

    fn net(&self, net: Net) -> Result<&'m Network<'a>, StepError> {
        self.model.net(net).ok_or(StepError::MissingNetwork { net })
    }

    /// Writes the high-level policy mean for `(obs, goal)`, length-normalised to
    /// `sqrt(subgoal_dim)`, into `out` (`subgoal_dim` long).
    pub fn subgoal(&mut self, obs: &[f32], goal: &[f32], out: &mut [f32]) -> Result<(), StepError> {
        let h = self.model.header();
        check_input(Input::Observation, obs, h.obs_dim as usize)?;
        check_input(Input::Goal, goal, h.goal_dim as usize)?;
        check_len(Input::Output, out, h.subgoal_dim as usize)?;
        self.plan(obs, goal)?;
        out.copy_from_slice(&self.subgoal[..out.len()]);
        Ok(())
    }

    fn plan(&mut self, obs: &[f32], goal: &[f32]) -> Result<(), StepError> {
        let network = self.net(Net::HighActor)?;
        let out = run_concat(network, Net::HighActor, &mut self.scratch, obs, goal)?;
        let n = out.len();
        self.subgoal[..n].copy_from_slice(out);
        kernels::length_normalise(&mut self.subgoal[..n]);
        Ok(())
    }

    /// Writes the low-level policy mean for `(obs, subgoal)`, clipped to the blob's action
    /// bounds, into `out` (`action_dim` long).
    pub fn action(
        &mut self,
        obs: &[f32],
        subgoal: &[f32],
        out: &mut [f32],
    ) -> Result<(), StepError> {
        let h = self.model.header();
        check_input(Input::Observation, obs, h.obs_dim as usize)?;
        check_input(Input::Subgoal, subgoal, h.subgoal_dim as usize)?;
        check_len(Input::Output, out, h.action_dim as usize)?;
        let network = self.net(Net::LowActor)?;
        act(
            self.model,
            network,
            Net::LowActor,
            &mut self.scratch,
            obs,
            subgoal,
            out,
        )
    }

    /// One control step: subgoal (re-planned per [`Policy::with_replan_every`]) then action,
    /// written to `action` (`action_dim` long). A flat policy acts on the goal directly.
    ///
    /// On error `action` is untouched and the planning schedule does not advance.
    pub fn step(&mut self, obs: &[f32], goal: &[f32], action: &mut [f32]) -> Result<(), StepError> {
        let model = self.model;
        let h = model.header();
        check_step(model, obs, goal, action)?;
        match model.kind() {
            PolicyKind::Flat => {
                let network = self.net(Net::Actor)?;
                act(
                    model,
                    network,
                    Net::Actor,
                    &mut self.scratch,
                    obs,
                    goal,
                    action,
                )
            }
            PolicyKind::Hierarchical => {
                if self.until_replan == 0 {
                    self.plan(obs, goal)?;
                    self.until_replan = self.replan_every;
                }
                let network = self.net(Net::LowActor)?;
                let sub = &self.subgoal[..h.subgoal_dim as usize];
                act(
                    model,
                    network,
                    Net::LowActor,
                    &mut self.scratch,
                    obs,
                    sub,
                    action,
                )?;
                self.until_replan -= 1;
                Ok(())
            }
        }
    }

    /// The current subgoal (the last one planned by `step` or `subgoal`).
    pub fn current_subgoal(&self) -> &[f32] {
        &self.subgoal[..self.model.header().subgoal_dim as usize]
    }

    /// Writes phi(goal), length-normalised to `sqrt(subgoal_dim)`, into `out`.
    pub fn encode_goal(&mut self, goal: &[f32], out: &mut [f32]) -> Result<(), StepError> {
        let h = self.model.header();
        check_input(Input::Goal, goal, h.goal_dim as usize)?;
        check_len(Input::Output, out, h.subgoal_dim as usize)?;
        let rep = self.net(Net::Rep)?;
        self.scratch.input[..goal.len()].copy_from_slice(goal);
        let y = forward(rep, &mut self.scratch);
        finite_output(Net::Rep, y)?;
        out.copy_from_slice(y);
        kernels::length_normalise(out);
        Ok(())
    }

    /// The LAN value `V(s, g) = -sqrt(||phi_S(s) - phi_G(phi(g))||^2 + 1e-6)`, an estimate of
    /// the (discounted) number of steps to the goal that a controller can log.
    /// [`StepError::MissingNetwork`] when the blob was exported without value networks.
    pub fn value(&mut self, obs: &[f32], goal: &[f32]) -> Result<f32, StepError> {
        let h = self.model.header();
        check_input(Input::Observation, obs, h.obs_dim as usize)?;
        check_input(Input::Goal, goal, h.goal_dim as usize)?;
        let (state_net, goal_net) = (self.net(Net::ValueState)?, self.net(Net::ValueGoal)?);
        let sub = h.subgoal_dim as usize;
        let mut w = [0.0f32; MAX_DIM];
        self.encode_goal(goal, &mut w[..sub])?;
        self.scratch.input[..sub].copy_from_slice(&w[..sub]);
        let zg = forward(goal_net, &mut self.scratch);
        finite_output(Net::ValueGoal, zg)?;
        let lat = zg.len();
        self.latent[..lat].copy_from_slice(zg);
        self.scratch.input[..obs.len()].copy_from_slice(obs);
        let zs = forward(state_net, &mut self.scratch);
        finite_output(Net::ValueState, zs)?;
        let d2: f32 = zs
            .iter()
            .zip(&self.latent[..lat])
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        let v = -libm::sqrtf(d2 + LAN_EPS);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(StepError::NonFiniteOutput {
                net: Net::ValueState,
            })
        }
    }
}
