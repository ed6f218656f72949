//! The three agents: network layouts and losses (docs/ogbench.md 4.3, 4.4; docs/lavl.md 2 to 6).
//!
//! A loss gets three parameter lists: `online` (possibly autodiff leaves; the gradient flows
//! only through these), `plain` (the same values without autodiff, for gradient-stopped calls
//! such as advantages) and `target` (EMA copies, laid out by [`Agent::target_layout`]).

use burn::tensor::Tensor;
use burn::tensor::activation::{relu, softplus};
use lavl_runtime::names::Net;

use crate::config::{AgentKind, Config, Continuity, SubgoalSpace, ValueArch, XY};
use crate::data::{Dataset, ObsNorm};
use crate::nn::{
    Layout, MatrixInit, NetId, NetLayout, length_normalize, tensor2, unit_gaussian_log_prob,
};
use crate::sampler::{BatchIndices, BatchSpec, gather_actions, gather_obs};
use crate::value_arch::{IQE_COMPONENT_DIM, bilinear_value, dot_value, iqe_value, mrn_value};
use burn::tensor::Device;

/// LAN distance epsilon: `d = sqrt(sum (phi_S - phi_G)^2 + 1e-6)` (docs/lavl.md 2), the runtime's
/// constant so that trainer and runtime values agree.
pub const LAN_EPS: f64 = lavl_runtime::LAN_EPS as f64;

/// A batch on the device. Goal-like fields are observation rows.
#[derive(Clone, Debug)]
pub struct DeviceBatch {
    /// Rows in the batch.
    pub size: usize,
    /// `s`.
    pub obs: Tensor<2>,
    /// `s'`.
    pub next_obs: Tensor<2>,
    /// Dataset actions.
    pub actions: Tensor<2>,
    /// Value goals.
    pub value_goals: Tensor<2>,
    /// `[B, 1]` rewards.
    pub rewards: Tensor<2>,
    /// `[B, 1]` masks.
    pub masks: Tensor<2>,
    /// Flat-actor goals (GCIVL).
    pub actor_goals: Option<Tensor<2>>,
    /// Low-actor goals.
    pub low_goals: Option<Tensor<2>>,
    /// High-actor goals.
    pub high_goals: Option<Tensor<2>>,
    /// High-actor targets, whole observations (agents read their first `goal_dim` coordinates
    /// where a target is a goal).
    pub high_targets: Option<Tensor<2>>,
    /// Continuity goals (LAVL).
    pub random_goals: Option<Tensor<2>>,
}

impl DeviceBatch {
    /// Gathers the rows of `idx` and uploads them, goals as their first `goal_dim` coordinates
    /// ([`Agent::goal_dim`]), all standardised by `norm` when given.
    pub fn upload(
        data: &Dataset,
        idx: &BatchIndices,
        goal_dim: usize,
        norm: Option<&ObsNorm>,
        device: &Device,
    ) -> DeviceBatch {
        let b = idx.obs.len();
        let mut buf = Vec::new();
        // Observations whole, goals as their first `goal_dim` coordinates.
        let mut rows = |r: &[usize], dim: usize| -> Option<Tensor<2>> {
            if r.is_empty() {
                return None;
            }
            gather_obs(data, r, dim, &mut buf);
            if let Some(n) = norm {
                n.apply(&mut buf, dim);
            }
            Some(tensor2(std::mem::take(&mut buf), [r.len(), dim], device))
        };
        let (od, gd) = (data.obs_dim, goal_dim);
        let obs = rows(&idx.obs, od).expect("non-empty batch");
        let next_obs = rows(&idx.next_obs, od).expect("non-empty batch");
        let value_goals = rows(&idx.value_goals, gd).expect("non-empty batch");
        let actor_goals = rows(&idx.actor_goals, gd);
        let low_goals = rows(&idx.low_goals, gd);
        let high_goals = rows(&idx.high_goals, gd);
        // High targets are states (the value's phi_S / HIQL's goal_rep state) and goals.
        let high_targets = rows(&idx.high_targets, od);
        let random_goals = rows(&idx.random_goals, gd);
        let mut abuf = Vec::new();
        gather_actions(data, &idx.obs, &mut abuf);
        DeviceBatch {
            size: b,
            obs,
            next_obs,
            actions: tensor2(abuf, [b, data.action_dim], device),
            value_goals,
            rewards: tensor2(idx.rewards.clone(), [b, 1], device),
            masks: tensor2(idx.masks.clone(), [b, 1], device),
            actor_goals,
            low_goals,
            high_goals,
            high_targets,
            random_goals,
        }
    }
}

/// Losses of one step: the total (to differentiate) and named metrics (plain tensors of shape
/// `[1]`, read back only at log time).
pub struct LossOut {
    /// Sum of all losses.
    pub total: Tensor<1>,
    /// Named scalar metrics.
    pub metrics: Vec<(&'static str, Tensor<1>)>,
    /// Batch mean of the online V(s, g_value), for LAVL's EMA of V.
    pub v_mean: Tensor<1>,
}

/// Indices of an agent's networks in its [`Layout`].
#[derive(Clone, Copy, Debug, Default)]
struct Nets {
    high_actor: usize,
    low_actor: usize,
    actor: usize,
    rep: usize,
    /// LAVL's value-side state encoder (`phi_S`, or the shared `psi` of the metric variants).
    value_state: Option<usize>,
    /// LAVL's value-side goal encoder (`phi_G`, or the shared `psi`).
    value_goal: Option<usize>,
    /// LAVL's value head with parameters of its own (the `mlp` and `similarity` nets, bilinear
    /// `W`, IQE alpha).
    value_head: Option<usize>,
    goal_rep: usize,
    value: [usize; 2],
}

/// An agent: config, layouts and which networks have EMA targets.
#[derive(Clone, Debug)]
pub struct Agent {
    /// Effective config.
    pub config: Config,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Goal dimension: `obs_dim`, or the config's `goal_dims` (goals are that prefix of a goal
    /// observation).
    pub goal_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Online parameters.
    pub layout: Layout,
    /// Target parameters (copies of some online networks, offsets into the target list).
    pub target_layout: Layout,
    /// For each target network, the index of its online network.
    pub target_sources: Vec<usize>,
    nets: Nets,
}

fn dims(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    let mut d = vec![input];
    d.extend_from_slice(hidden);
    d.push(output);
    d
}

fn mean_std_min_max(x: &Tensor<2>) -> [Tensor<1>; 4] {
    let mean = x.clone().mean();
    let var = (x.clone() - mean.clone().reshape([1, 1])).square().mean();
    [mean, var.sqrt(), x.clone().min(), x.clone().max()]
}

/// The batch statistics of V: `value/v_mean`, `value/v_std`, `value/v_min`, `value/v_max`.
fn value_stats(v: &Tensor<2>) -> [(&'static str, Tensor<1>); 4] {
    let [m, s, lo, hi] = mean_std_min_max(v);
    [
        ("value/v_mean", m),
        ("value/v_std", s),
        ("value/v_min", lo),
        ("value/v_max", hi),
    ]
}

/// An actor's metrics: its loss and the mean and std of its advantages, named `names`.
fn actor_metrics(
    names: [&'static str; 3],
    loss: Tensor<1>,
    adv: &Tensor<2>,
) -> [(&'static str, Tensor<1>); 3] {
    let [m, s, _, _] = mean_std_min_max(adv);
    [(names[0], loss), (names[1], m), (names[2], s)]
}

const HIGH_ACTOR: [&str; 3] = [
    "high_actor/loss",
    "high_actor/adv_mean",
    "high_actor/adv_std",
];
const LOW_ACTOR: [&str; 3] = ["low_actor/loss", "low_actor/adv_mean", "low_actor/adv_std"];
const FLAT_ACTOR: [&str; 3] = ["actor/loss", "actor/adv_mean", "actor/adv_std"];

/// Which parameter set a value computation reads: the online layout (with online or plain
/// parameters) or the EMA targets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Set {
    Online,
    Target,
}

/// `-sqrt(sum (a - b)^2 + eps)` per row.
pub fn lan_value(phi_s: Tensor<2>, phi_g: Tensor<2>) -> Tensor<2> {
    (phi_s - phi_g)
        .square()
        .sum_dim(1)
        .add_scalar(LAN_EPS)
        .sqrt()
        .neg()
}

/// Expectile weights: `kappa` where `adv >= 0`, else `1 - kappa`.
fn expectile_weight(adv: Tensor<2>, kappa: f64) -> Tensor<2> {
    adv.greater_equal_elem(0.0)
        .float()
        .mul_scalar(2.0 * kappa - 1.0)
        .add_scalar(1.0 - kappa)
}

/// `min(exp(alpha A), 100)`, optionally divided by `mean + 1e-3`.
fn awr_weight(adv: Tensor<2>, alpha: f64, normalize: bool) -> Tensor<2> {
    let e = adv.mul_scalar(alpha).exp().clamp_max(100.0);
    if normalize {
        let m = e.clone().mean().add_scalar(1e-3).reshape([1, 1]);
        e / m
    } else {
        e
    }
}

fn cat0(xs: Vec<Tensor<2>>) -> Tensor<2> {
    if xs.len() == 1 {
        xs.into_iter().next().expect("one")
    } else {
        Tensor::cat(xs, 0)
    }
}

fn split0(x: Tensor<2>, b: usize, n: usize) -> Vec<Tensor<2>> {
    (0..n).map(|i| x.clone().narrow(0, i * b, b)).collect()
}

fn cat1(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    Tensor::cat(vec![a, b], 1)
}

/// The direction from each observation's xy to its goal's xy (both start with xy), length
/// `sqrt(2)` as [`length_normalize`] gives; the epsilon keeps a zero offset finite.
fn xy_direction(goals: &Tensor<2>, obs: &Tensor<2>) -> Tensor<2> {
    let d = goals.clone().narrow(1, 0, XY) - obs.clone().narrow(1, 0, XY);
    let norm = d.clone().square().sum_dim(1).add_scalar(1e-12).sqrt();
    d / norm * (XY as f64).sqrt()
}

fn req(t: &Option<Tensor<2>>, what: &str) -> Tensor<2> {
    t.clone()
        .unwrap_or_else(|| panic!("batch lacks {what} (sampled for another agent)"))
}

impl Agent {
    /// The first `goal_dim` coordinates of observation rows: the goal they stand for.
    fn as_goal(&self, states: &Tensor<2>) -> Tensor<2> {
        states.clone().narrow(1, 0, self.goal_dim)
    }

    /// Builds the layouts for a config and dataset dimensions.
    ///
    /// # Panics
    /// If the config's `goal_dims` exceeds `obs_dim` (callers check with [`Config::goal_dim`]).
    pub fn new(config: Config, obs_dim: usize, action_dim: usize) -> Agent {
        let c = &config;
        let goal_dim = c
            .goal_dim(obs_dim)
            .expect("goal_dims checked against the observation by the caller");
        let mut layout = Layout::default();
        let mut nets = Nets::default();
        let head = 0.01;
        let mut targets = Vec::new();
        // The hierarchical agents share their actors (first in the layout, so the parameter
        // order of checkpoints is that of the actors, then the agent's value networks).
        if c.agent.hierarchical() {
            nets.high_actor = layout.add(
                NetId::Runtime(Net::HighActor),
                dims(obs_dim + goal_dim, &c.actor_hidden, c.policy_subgoal_dim()),
                false,
                head,
            );
            nets.low_actor = layout.add(
                NetId::Runtime(Net::LowActor),
                dims(
                    obs_dim + c.policy_subgoal_dim(),
                    &c.actor_hidden,
                    action_dim,
                ),
                false,
                head,
            );
        }
        match c.agent {
            AgentKind::Lavl => {
                nets.rep = layout.add(
                    NetId::Runtime(Net::Rep),
                    dims(goal_dim, &c.value_hidden, c.subgoal_dim),
                    c.layer_norm,
                    1.0,
                );
                let mlp = |layout: &mut Layout, id, input, output| {
                    layout.add(id, dims(input, &c.value_hidden, output), c.layer_norm, 1.0)
                };
                // Only LAN uses the runtime's names: the other variants live under `train.`, so
                // that `lavl-export` (without --with-value) still exports their policies.
                let (state_id, goal_id) = match c.value_arch {
                    ValueArch::Lan => (
                        NetId::Runtime(Net::ValueState),
                        NetId::Runtime(Net::ValueGoal),
                    ),
                    _ => (
                        NetId::TrainOnly("value.state"),
                        NetId::TrainOnly("value.goal"),
                    ),
                };
                let latent = c.latent_dim;
                match c.value_arch {
                    ValueArch::Lan
                    | ValueArch::Dot
                    | ValueArch::Bilinear
                    | ValueArch::Similarity => {
                        nets.value_state = Some(mlp(&mut layout, state_id, obs_dim, latent));
                        nets.value_goal = Some(mlp(&mut layout, goal_id, c.subgoal_dim, latent));
                        if c.value_arch == ValueArch::Bilinear {
                            nets.value_head = Some(layout.add_matrix(
                                NetId::TrainOnly("value.w"),
                                [latent, latent],
                                MatrixInit::GlorotUniform,
                            ));
                        }
                        if c.value_arch == ValueArch::Similarity {
                            let id = NetId::TrainOnly("value.similarity");
                            nets.value_head = Some(mlp(&mut layout, id, 2 * latent, 1));
                        }
                    }
                    ValueArch::Iqe | ValueArch::Mrn | ValueArch::Hilbert => {
                        let psi = NetId::TrainOnly("value.psi");
                        let psi = mlp(&mut layout, psi, c.subgoal_dim, latent);
                        nets.value_state = Some(psi);
                        nets.value_goal = Some(psi);
                        if c.value_arch == ValueArch::Iqe {
                            nets.value_head = Some(layout.add_matrix(
                                NetId::TrainOnly("value.alpha_logit"),
                                [1, 1],
                                MatrixInit::Zeros,
                            ));
                        }
                    }
                    ValueArch::Mlp => {
                        let id = NetId::TrainOnly("value.mlp");
                        nets.value_head = Some(mlp(&mut layout, id, obs_dim + c.subgoal_dim, 1));
                    }
                }
                // EMA targets of rep and of every value network (for LAN: rep, value_state,
                // value_goal, in that order).
                targets.extend(nets.rep..layout.nets.len());
            }
            AgentKind::Hiql => {
                nets.goal_rep = layout.add(
                    NetId::TrainOnly("goal_rep"),
                    dims(obs_dim + goal_dim, &c.value_hidden, c.subgoal_dim),
                    c.layer_norm,
                    1.0,
                );
                for (h, name) in ["value.0", "value.1"].into_iter().enumerate() {
                    nets.value[h] = layout.add(
                        NetId::TrainOnly(name),
                        dims(obs_dim + c.subgoal_dim, &c.value_hidden, 1),
                        c.layer_norm,
                        1.0,
                    );
                }
                targets.extend(nets.value);
            }
            AgentKind::Gcivl => {
                nets.actor = layout.add(
                    NetId::Runtime(Net::Actor),
                    dims(obs_dim + goal_dim, &c.actor_hidden, action_dim),
                    false,
                    head,
                );
                for (h, name) in ["value.0", "value.1"].into_iter().enumerate() {
                    nets.value[h] = layout.add(
                        NetId::TrainOnly(name),
                        dims(obs_dim + goal_dim, &c.value_hidden, 1),
                        c.layer_norm,
                        1.0,
                    );
                }
                targets.extend(nets.value);
            }
        }
        let mut target_layout = Layout::default();
        for &src in &targets {
            let n = &layout.nets[src];
            target_layout.add_copy(n);
        }
        Agent {
            config,
            obs_dim,
            goal_dim,
            action_dim,
            layout,
            target_layout,
            target_sources: targets,
            nets,
        }
    }

    /// What the sampler must produce for this agent.
    pub fn batch_spec(&self, batch_size: usize) -> BatchSpec {
        let c = &self.config;
        BatchSpec {
            batch_size,
            value_mix: c.value_goals,
            actor_mix: c.actor_goals,
            discount: c.discount,
            subgoal_steps: c.subgoal_steps,
            gc_negative: c.gc_negative,
            hierarchical: c.agent.hierarchical(),
            random_goals: c.agent == AgentKind::Lavl,
        }
    }

    /// Copies the online tensors of the target networks (initial targets).
    pub fn initial_targets(&self, online: &[Tensor<2>]) -> Vec<Tensor<2>> {
        let mut out = Vec::with_capacity(self.target_layout.num_tensors());
        for &src in &self.target_sources {
            let n = &self.layout.nets[src];
            out.extend_from_slice(&online[n.offset..n.offset + n.num_tensors()]);
        }
        out
    }

    /// Polyak update of the targets from the (pre-update) online parameters.
    pub fn update_targets(&self, target: &mut [Tensor<2>], online: &[Tensor<2>]) {
        for (j, &src) in self.target_sources.iter().enumerate() {
            let n = &self.layout.nets[src];
            let t = &self.target_layout.nets[j];
            crate::nn::polyak(
                &mut target[t.offset..t.offset + t.num_tensors()],
                &online[n.offset..n.offset + n.num_tensors()],
                self.config.tau,
            );
        }
    }

    /// The loss of one batch. `ema_v` is LAVL's EMA of the batch mean of V (shape `[1]`).
    pub fn loss(
        &self,
        online: &[Tensor<2>],
        plain: &[Tensor<2>],
        target: &[Tensor<2>],
        ema_v: &Tensor<1>,
        batch: &DeviceBatch,
    ) -> LossOut {
        match self.config.agent {
            AgentKind::Lavl => self.lavl_loss(online, plain, target, ema_v, batch),
            AgentKind::Hiql => self.hiql_loss(online, plain, target, batch),
            AgentKind::Gcivl => self.gcivl_loss(online, plain, target, batch),
        }
    }

    /// phi(g): the goal-only representation, length-normalised.
    pub fn lavl_rep(&self, params: &[Tensor<2>], goals: Tensor<2>) -> Tensor<2> {
        length_normalize(self.layout.nets[self.nets.rep].forward(params, goals))
    }

    /// LAVL's value V(s, g) (of its `value_arch`) with online parameters.
    pub fn lavl_value(&self, params: &[Tensor<2>], obs: Tensor<2>, goals: Tensor<2>) -> Tensor<2> {
        let set = Set::Online;
        let a = self.enc_state(set, params, obs);
        let b = self.enc_goal(set, params, self.rep_of(set, params, goals));
        self.combine(set, params, a, b)
    }

    /// V(s, g) `[B, 1]` of any agent with online parameters `params`: LAVL's value of its
    /// `value_arch`; for HIQL and GCIVL the mean of the two value heads, the value their actor
    /// losses take advantages of (docs/ogbench.md 4.3, 4.4; HIQL with `phi([s; g])`).
    pub fn value(&self, params: &[Tensor<2>], obs: Tensor<2>, goals: Tensor<2>) -> Tensor<2> {
        match self.config.agent {
            AgentKind::Lavl => self.lavl_value(params, obs, goals),
            AgentKind::Hiql => {
                let goal_rep = &self.layout.nets[self.nets.goal_rep];
                let rep = length_normalize(goal_rep.forward(params, cat1(obs.clone(), goals)));
                let [v1, v2] = self.heads(&self.layout, self.nets.value, params, cat1(obs, rep));
                (v1 + v2).mul_scalar(0.5)
            }
            AgentKind::Gcivl => {
                let [v1, v2] = self.heads(&self.layout, self.nets.value, params, cat1(obs, goals));
                (v1 + v2).mul_scalar(0.5)
            }
        }
    }

    /// Network `online` (an index into [`Agent::layout`]) of the set `set`.
    fn net(&self, set: Set, online: usize) -> &NetLayout {
        match set {
            Set::Online => &self.layout.nets[online],
            Set::Target => {
                let j = self
                    .target_sources
                    .iter()
                    .position(|&s| s == online)
                    .expect("LAVL's value networks all have targets");
                &self.target_layout.nets[j]
            }
        }
    }

    /// phi(x), length-normalised, with the rep of `set`.
    fn rep_of(&self, set: Set, p: &[Tensor<2>], x: Tensor<2>) -> Tensor<2> {
        length_normalize(self.net(set, self.nets.rep).forward(p, x))
    }

    /// The value-side encoding of raw states: `phi_S(s)` (LAN, dot, bilinear, similarity), `psi(phi(s))`
    /// (IQE, MRN, Hilbert) or `s` itself (MLP).
    fn enc_state(&self, set: Set, p: &[Tensor<2>], s: Tensor<2>) -> Tensor<2> {
        let Some(enc) = self.nets.value_state else {
            return s;
        };
        match self.config.value_arch {
            ValueArch::Iqe | ValueArch::Mrn | ValueArch::Hilbert => {
                self.net(set, enc).forward(p, self.rep_of(set, p, s))
            }
            _ => self.net(set, enc).forward(p, s),
        }
    }

    /// The value-side encoding of goal representations `phi(g)`: `phi_G(phi(g))`,
    /// `psi(phi(g))` or `phi(g)` itself (MLP).
    fn enc_goal(&self, set: Set, p: &[Tensor<2>], rep_g: Tensor<2>) -> Tensor<2> {
        match self.nets.value_goal {
            Some(enc) => self.net(set, enc).forward(p, rep_g),
            None => rep_g,
        }
    }

    /// V from row-aligned encodings of [`Agent::enc_state`] and [`Agent::enc_goal`].
    fn combine(&self, set: Set, p: &[Tensor<2>], a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
        let head = || self.net(set, self.nets.value_head.expect("value head"));
        match self.config.value_arch {
            ValueArch::Lan | ValueArch::Hilbert => lan_value(a, b),
            ValueArch::Dot => dot_value(a, b),
            ValueArch::Bilinear => bilinear_value(a, head().matrix(p), b),
            ValueArch::Mrn => mrn_value(a, b),
            ValueArch::Iqe => iqe_value(a, b, head().matrix(p), IQE_COMPONENT_DIM),
            ValueArch::Mlp | ValueArch::Similarity => head().forward(p, cat1(a, b)),
        }
    }

    fn lavl_loss(
        &self,
        online: &[Tensor<2>],
        plain: &[Tensor<2>],
        target: &[Tensor<2>],
        ema_v: &Tensor<1>,
        batch: &DeviceBatch,
    ) -> LossOut {
        let c = &self.config;
        let b = batch.size;
        let n = &self.layout.nets;
        let rep = &n[self.nets.rep];
        let (on, tg) = (Set::Online, Set::Target);
        let (high, low) = (&n[self.nets.high_actor], &n[self.nets.low_actor]);
        let random_goals = req(&batch.random_goals, "random_goals");
        let low_goals = req(&batch.low_goals, "low_goals");
        let high_goals = req(&batch.high_goals, "high_goals");
        let high_targets = req(&batch.high_targets, "high_targets");

        // Online calls with gradient, batched per network.
        let s_both = cat0(vec![batch.obs.clone(), batch.next_obs.clone()]);
        let phi_s = self.enc_state(on, online, s_both.clone());
        let [phi_s_s, phi_s_n]: [Tensor<2>; 2] = split0(phi_s.clone(), b, 2).try_into().expect("2");
        // With xy-direction subgoals no actor reads phi, so it gets no actor gradient.
        let xy_dir = (c.subgoals == SubgoalSpace::XyDirection).then(|| {
            [
                xy_direction(&high_targets, &batch.obs),
                xy_direction(&low_goals, &batch.obs),
            ]
        });
        let low_rep_grad = c.low_actor_rep_grad && xy_dir.is_none();
        let high_rep_grad = c.high_actor_rep_grad && xy_dir.is_none();
        let mut rep_in = vec![batch.value_goals.clone(), random_goals];
        if low_rep_grad {
            rep_in.push(low_goals.clone());
        }
        if high_rep_grad {
            rep_in.push(self.as_goal(&high_targets));
        }
        let k = rep_in.len();
        let reps = split0(length_normalize(rep.forward(online, cat0(rep_in))), b, k);
        let rep_low_grad = low_rep_grad.then(|| reps[2].clone());
        let rep_tgt_grad = high_rep_grad.then(|| reps[k - 1].clone());
        let phi_g = self.enc_goal(on, online, cat0(vec![reps[0].clone(), reps[1].clone()]));
        let [phi_g_v, phi_g_r]: [Tensor<2>; 2] = split0(phi_g, b, 2).try_into().expect("2");
        let v = self.combine(on, online, phi_s_s.clone(), phi_g_v);
        let v_rand_s = self.combine(on, online, phi_s_s, phi_g_r.clone());
        let v_rand_n = self.combine(on, online, phi_s_n, phi_g_r);

        // Targets (no gradient).
        let t_phi_s = self.enc_state(tg, target, s_both);
        let [t_s, t_n]: [Tensor<2>; 2] = split0(t_phi_s, b, 2).try_into().expect("2");
        let t_phi_g = self.enc_goal(
            tg,
            target,
            self.rep_of(tg, target, batch.value_goals.clone()),
        );
        let vt_s = self.combine(tg, target, t_s, t_phi_g.clone());
        let vt_n = self.combine(tg, target, t_n, t_phi_g);
        let q = batch.rewards.clone() + batch.masks.clone() * vt_n.mul_scalar(c.discount);
        let adv = q.clone() - vt_s;
        let weight = expectile_weight(adv, c.expectile);
        let ivl = (weight * (q - v.clone()).square()).mean();

        let v_plain = v.clone().inner();
        let v_mean = v_plain.clone().mean();
        let delta = match c.continuity {
            Continuity::Official => ema_v
                .clone()
                .mul_scalar(-(1.0 - c.discount))
                .add_scalar(1.0),
            Continuity::Paper => v_mean
                .clone()
                .abs()
                .mul_scalar(1.0 - c.discount)
                .add_scalar(1.0),
        };
        let excess = (v_rand_n - v_rand_s).square() - delta.clone().square().reshape([1, 1]);
        let continuity = match c.continuity {
            Continuity::Official => softplus(excess, 10.0).mean(),
            Continuity::Paper => relu(excess).mean(),
        };
        let value_loss = ivl.clone() + continuity.clone().mul_scalar(c.smoothness_weight);

        // Advantages from the current online value, gradient-stopped.
        let phi_s_plain = phi_s.inner();
        let [ps_s, ps_n]: [Tensor<2>; 2] = split0(phi_s_plain, b, 2).try_into().expect("2");
        let ps_tgt = self.enc_state(on, plain, high_targets.clone());
        let mut rep_plain_in = vec![high_goals.clone()];
        if !low_rep_grad {
            rep_plain_in.push(low_goals.clone());
        }
        if !high_rep_grad {
            rep_plain_in.push(self.as_goal(&high_targets));
        }
        let kp = rep_plain_in.len();
        let reps_plain = split0(
            length_normalize(rep.forward(plain, cat0(rep_plain_in))),
            b,
            kp,
        );
        let rep_low_plain = match &rep_low_grad {
            Some(r) => r.clone().inner(),
            None => reps_plain[1].clone(),
        };
        let pg = self.enc_goal(
            on,
            plain,
            cat0(vec![reps_plain[0].clone(), rep_low_plain.clone()]),
        );
        let [pg_h, pg_l]: [Tensor<2>; 2] = split0(pg, b, 2).try_into().expect("2");
        let vp = |a: Tensor<2>, g: Tensor<2>| self.combine(on, plain, a, g);
        let adv_high = vp(ps_tgt, pg_h.clone()) - vp(ps_s.clone(), pg_h);
        let adv_low = vp(ps_n, pg_l.clone()) - vp(ps_s, pg_l);

        let (tgt_rep, w_rep) = match xy_dir {
            Some([high_dir, low_dir]) => (high_dir, low_dir),
            None => (
                rep_tgt_grad.unwrap_or_else(|| reps_plain[kp - 1].clone()),
                rep_low_grad.unwrap_or(rep_low_plain),
            ),
        };
        let mean_h = high.forward(online, cat1(batch.obs.clone(), high_goals));
        let e_h = awr_weight(adv_high.clone(), c.high_alpha, c.normalize_adv);
        let high_loss = (e_h * unit_gaussian_log_prob(mean_h, tgt_rep)).mean().neg();
        let mean_l = low.forward(online, cat1(batch.obs.clone(), w_rep));
        let e_l = awr_weight(adv_low.clone(), c.low_alpha, c.normalize_adv);
        let low_loss = (e_l * unit_gaussian_log_prob(mean_l, batch.actions.clone()))
            .mean()
            .neg();

        let total = value_loss.clone() + high_loss.clone() + low_loss.clone();
        let mut metrics = vec![
            ("total_loss", total.clone().inner()),
            ("value/loss", value_loss.inner()),
            ("value/ivl_loss", ivl.inner()),
            ("value/continuity_loss", continuity.inner()),
            ("value/delta", delta),
            ("value/ema_v", ema_v.clone()),
        ];
        metrics.extend(value_stats(&v_plain));
        metrics.extend(actor_metrics(HIGH_ACTOR, high_loss.inner(), &adv_high));
        metrics.extend(actor_metrics(LOW_ACTOR, low_loss.inner(), &adv_low));
        LossOut {
            total,
            metrics,
            v_mean,
        }
    }

    /// Two-head value of an MLP critic on `input` with the heads' parameters `params`.
    fn heads(
        &self,
        layout: &Layout,
        heads: [usize; 2],
        params: &[Tensor<2>],
        x: Tensor<2>,
    ) -> [Tensor<2>; 2] {
        [
            layout.nets[heads[0]].forward(params, x.clone()),
            layout.nets[heads[1]].forward(params, x),
        ]
    }

    /// The GCIVL value loss given online heads on (s, g) and target heads on (s, g), (s', g).
    fn ivl_two_heads(
        &self,
        v: [Tensor<2>; 2],
        vt_s: [Tensor<2>; 2],
        vt_n: [Tensor<2>; 2],
        batch: &DeviceBatch,
    ) -> (Tensor<1>, Tensor<2>) {
        let c = &self.config;
        let gm = batch.masks.clone().mul_scalar(c.discount);
        let [vt_n1, vt_n2] = vt_n;
        let [vt_s1, vt_s2] = vt_s;
        let q = batch.rewards.clone() + gm.clone() * vt_n1.clone().min_pair(vt_n2.clone());
        let adv = q - (vt_s1 + vt_s2).mul_scalar(0.5);
        let weight = expectile_weight(adv, c.expectile);
        let [v1, v2] = v;
        let q1 = batch.rewards.clone() + gm.clone() * vt_n1;
        let q2 = batch.rewards.clone() + gm * vt_n2;
        let loss = (weight.clone() * (q1 - v1.clone()).square()).mean()
            + (weight * (q2 - v2.clone()).square()).mean();
        (loss, (v1 + v2).mul_scalar(0.5))
    }

    fn hiql_loss(
        &self,
        online: &[Tensor<2>],
        plain: &[Tensor<2>],
        target: &[Tensor<2>],
        batch: &DeviceBatch,
    ) -> LossOut {
        let c = &self.config;
        let b = batch.size;
        let n = &self.layout.nets;
        let goal_rep = &n[self.nets.goal_rep];
        let (high, low) = (&n[self.nets.high_actor], &n[self.nets.low_actor]);
        let low_goals = req(&batch.low_goals, "low_goals");
        let high_goals = req(&batch.high_goals, "high_goals");
        let high_targets = req(&batch.high_targets, "high_targets");
        let (s, s_n) = (batch.obs.clone(), batch.next_obs.clone());
        let phi = |params: &[Tensor<2>], x: Tensor<2>, g: Tensor<2>| {
            length_normalize(goal_rep.forward(params, cat1(x, g)))
        };

        // Online value with gradient into the heads and goal_rep.
        let rep_v = phi(online, s.clone(), batch.value_goals.clone());
        let v = self.heads(
            &self.layout,
            self.nets.value,
            online,
            cat1(s.clone(), rep_v),
        );

        // Gradient-stopped goal_rep on every other (state, goal) pair, in one call.
        let states = cat0(vec![
            s_n.clone(),
            s.clone(),
            s_n.clone(),
            s.clone(),
            high_targets.clone(),
            s.clone(),
            s.clone(),
        ]);
        let goals = cat0(vec![
            batch.value_goals.clone(),
            batch.value_goals.clone(),
            low_goals.clone(),
            low_goals.clone(),
            high_goals.clone(),
            high_goals.clone(),
            self.as_goal(&high_targets),
        ]);
        let high_targets_xy = high_targets;
        let reps = phi(plain, states.clone(), goals);
        let inputs = cat1(states, reps.clone());
        let target_in = inputs.clone().narrow(0, 0, 2 * b);
        let adv_in = inputs.narrow(0, 2 * b, 4 * b);
        let vt = self.heads(&self.target_layout, [0, 1], target, target_in);
        let [vt1, vt2] = vt;
        let vt_n = [vt1.clone().narrow(0, 0, b), vt2.clone().narrow(0, 0, b)];
        let vt_s = [vt1.narrow(0, b, b), vt2.narrow(0, b, b)];
        let (value_loss, v_avg) = self.ivl_two_heads(v, vt_s, vt_n, batch);

        let [va1, va2] = self.heads(&self.layout, self.nets.value, plain, adv_in);
        let va = split0((va1 + va2).mul_scalar(0.5), b, 4);
        let adv_low = va[0].clone() - va[1].clone();
        let adv_high = va[2].clone() - va[3].clone();

        let xy_dir = (c.subgoals == SubgoalSpace::XyDirection).then(|| {
            [
                xy_direction(&high_targets_xy, &s),
                xy_direction(&low_goals, &s),
            ]
        });
        let low_rep = match &xy_dir {
            Some([_, low_dir]) => low_dir.clone(),
            None if c.low_actor_rep_grad => phi(online, s.clone(), low_goals),
            None => reps.clone().narrow(0, 3 * b, b),
        };
        let mean_l = low.forward(online, cat1(s.clone(), low_rep));
        let e_l = awr_weight(adv_low.clone(), c.low_alpha, false);
        let low_loss = (e_l * unit_gaussian_log_prob(mean_l, batch.actions.clone()))
            .mean()
            .neg();
        let tgt_rep = match xy_dir {
            Some([high_dir, _]) => high_dir,
            None => reps.narrow(0, 6 * b, b),
        };
        let mean_h = high.forward(online, cat1(s, high_goals));
        let e_h = awr_weight(adv_high.clone(), c.high_alpha, false);
        let high_loss = (e_h * unit_gaussian_log_prob(mean_h, tgt_rep)).mean().neg();

        let total = value_loss.clone() + low_loss.clone() + high_loss.clone();
        let stats = value_stats(&v_avg.inner());
        let v_mean = stats[0].1.clone();
        let mut metrics = vec![
            ("total_loss", total.clone().inner()),
            ("value/loss", value_loss.inner()),
        ];
        metrics.extend(stats);
        metrics.extend(actor_metrics(HIGH_ACTOR, high_loss.inner(), &adv_high));
        metrics.extend(actor_metrics(LOW_ACTOR, low_loss.inner(), &adv_low));
        LossOut {
            metrics,
            total,
            v_mean,
        }
    }

    fn gcivl_loss(
        &self,
        online: &[Tensor<2>],
        plain: &[Tensor<2>],
        target: &[Tensor<2>],
        batch: &DeviceBatch,
    ) -> LossOut {
        let c = &self.config;
        let b = batch.size;
        let actor = &self.layout.nets[self.nets.actor];
        let actor_goals = req(&batch.actor_goals, "actor_goals");
        let (s, s_n) = (batch.obs.clone(), batch.next_obs.clone());
        let v = self.heads(
            &self.layout,
            self.nets.value,
            online,
            cat1(s.clone(), batch.value_goals.clone()),
        );
        let t_in = cat1(
            cat0(vec![s_n.clone(), s.clone()]),
            cat0(vec![batch.value_goals.clone(), batch.value_goals.clone()]),
        );
        let [vt1, vt2] = self.heads(&self.target_layout, [0, 1], target, t_in);
        let vt_n = [vt1.clone().narrow(0, 0, b), vt2.clone().narrow(0, 0, b)];
        let vt_s = [vt1.narrow(0, b, b), vt2.narrow(0, b, b)];
        let (value_loss, v_avg) = self.ivl_two_heads(v, vt_s, vt_n, batch);

        let a_in = cat1(
            cat0(vec![s_n, s.clone()]),
            cat0(vec![actor_goals.clone(), actor_goals.clone()]),
        );
        let [va1, va2] = self.heads(&self.layout, self.nets.value, plain, a_in);
        let va = split0((va1 + va2).mul_scalar(0.5), b, 2);
        let adv = va[0].clone() - va[1].clone();
        let mean = actor.forward(online, cat1(s, actor_goals));
        let e = awr_weight(adv.clone(), c.alpha, false);
        let actor_loss = (e * unit_gaussian_log_prob(mean, batch.actions.clone()))
            .mean()
            .neg();
        let total = value_loss.clone() + actor_loss.clone();
        let stats = value_stats(&v_avg.inner());
        let v_mean = stats[0].1.clone();
        let mut metrics = vec![
            ("total_loss", total.clone().inner()),
            ("value/loss", value_loss.inner()),
        ];
        metrics.extend(stats);
        metrics.extend(actor_metrics(FLAT_ACTOR, actor_loss.inner(), &adv));
        LossOut {
            metrics,
            total,
            v_mean,
        }
    }

    /// The networks the forward API needs: (high_actor, low_actor, rep, value_state, value_goal)
    /// indices for hierarchical agents.
    pub(crate) fn net_index(&self, net: Net) -> Option<usize> {
        self.layout
            .nets
            .iter()
            .position(|n| n.id == NetId::Runtime(net))
    }
}
