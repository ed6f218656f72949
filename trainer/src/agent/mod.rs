//! The agents: what they share (batches, loss outputs, layouts, targets, the two-head critic of
//! HIQL and GCIVL, the flat actor and DDPG+BC loss of GCIQL, QRL and CRL) here, and each agent's
//! networks, losses and value in its own file: `lavl.rs`, `lavl_hv.rs`, `hiql.rs`, `gcivl.rs`,
//! `gciql.rs`, `qrl.rs`, `crl.rs`, `gcbc.rs` (docs/ogbench.md 4.3, 4.4, 4.8; docs/lavl.md 2 to 6,
//! 12). lavl-train-config's agent table lists them (`parts`).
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

/// The scale of an actor's last-layer initialisation (OGBench's `final_fc_init_scale`, 1e-2:
/// actors start near the zero action).
const ACTOR_HEAD_SCALE: f64 = 0.01;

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

/// An agent's value: V(s, g) of rows of observations and goals with the given parameters.
type ValueFn = fn(&Agent, &[Tensor<2>], Tensor<2>, Tensor<2>) -> Tensor<2>;

/// An agent's parts: its networks (appended after the actors the hierarchical agents share,
/// saying which have EMA targets), its loss of one batch, and its value (`None` without one).
type Parts = (
    fn(&mut NetsBuilder<'_>),
    fn(&Agent, LossInputs<'_>) -> LossOut,
    Option<ValueFn>,
);

/// Declares a module per row of lavl-train-config's agent table (its last field) and `parts`,
/// which maps each agent to that module's `PARTS`: the table is the one registry, so an agent
/// is its file and its row (trainer/README.md "Adding an agent").
macro_rules! agent_modules {
    ($($(#[doc = $doc:literal])*
       $variant:ident = $name:literal, $hierarchical:literal, $defaults:path, $preset:path,
       $module:ident;)*) => {
        $(mod $module;)*

        /// Every agent's parts, from its file.
        fn parts(kind: AgentKind) -> Parts {
            match kind {
                $(AgentKind::$variant => $module::PARTS,)*
            }
        }
    };
}

lavl_train_config::for_each_agent!(agent_modules);

/// What an agent's `add_nets` appends its networks to: the online layout, the indices the
/// agent's losses look its networks up by, and which networks get EMA targets.
struct NetsBuilder<'a> {
    c: &'a Config,
    obs_dim: usize,
    goal_dim: usize,
    action_dim: usize,
    layout: Layout,
    nets: Nets,
    targets: Vec<usize>,
}

impl NetsBuilder<'_> {
    /// An MLP of the config's `value_hidden` widths (LayerNorm per `layer_norm`, unit head
    /// scale), as every value and representation network is.
    fn value_mlp(&mut self, id: NetId, input: usize, output: usize) -> usize {
        let c = self.c;
        self.layout
            .add(id, dims(input, &c.value_hidden, output), c.layer_norm, 1.0)
    }

    /// The flat actor from `[s; g]` to the action (GCBC, GCIVL and the DDPG+BC agents).
    fn flat_actor(&mut self) {
        let input = self.obs_dim + self.goal_dim;
        self.nets.actor = self.layout.add(
            NetId::Runtime(Net::Actor),
            dims(input, &self.c.actor_hidden, self.action_dim),
            false,
            ACTOR_HEAD_SCALE,
        );
    }

    /// The two value heads of HIQL and GCIVL on inputs of `input` coordinates, with targets.
    fn two_value_heads(&mut self, input: usize) {
        for (h, name) in ["value.0", "value.1"].into_iter().enumerate() {
            self.nets.value[h] = self.value_mlp(NetId::TrainOnly(name), input, 1);
        }
        self.targets.extend(self.nets.value);
    }
}

/// What a loss reads: the parameters (see the module docs), LAVL's EMA of V and the batch.
#[derive(Clone, Copy)]
struct LossInputs<'a> {
    online: &'a [Tensor<2>],
    plain: &'a [Tensor<2>],
    target: &'a [Tensor<2>],
    ema_v: &'a Tensor<1>,
    batch: &'a DeviceBatch,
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

/// `log(1 + exp(x))` without overflow: `relu(x) + log(1 + exp(-|x|))`.
fn stable_softplus(x: Tensor<2>) -> Tensor<2> {
    relu(x.clone()) + x.abs().neg().exp().log1p()
}

/// Expectile weights: `kappa` where `adv >= 0`, else `1 - kappa`.
fn expectile_weight(adv: Tensor<2>, kappa: f64) -> Tensor<2> {
    adv.greater_equal_elem(0.0)
        .float()
        .mul_scalar(2.0 * kappa - 1.0)
        .add_scalar(1.0 - kappa)
}

/// The expectile TD loss of a single-head value (LAVL's and LAVL-HV's, docs/lavl.md 3):
/// `mean w (r + gamma mask Vt(s', g) - V(s, g))^2`, `w` the expectile weight of the target's
/// advantage `r + gamma mask Vt(s', g) - Vt(s, g)`.
fn expectile_td(
    v: Tensor<2>,
    vt_s: Tensor<2>,
    vt_n: Tensor<2>,
    batch: &DeviceBatch,
    c: &Config,
) -> Tensor<1> {
    let q = batch.rewards.clone() + batch.masks.clone() * vt_n.mul_scalar(c.discount);
    let weight = expectile_weight(q.clone() - vt_s, c.expectile);
    (weight * (q - v).square()).mean()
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
        let mut b = NetsBuilder {
            c,
            obs_dim,
            goal_dim,
            action_dim,
            layout: Layout::default(),
            nets: Nets::default(),
            targets: Vec::new(),
        };
        // The hierarchical agents share their actors (first in the layout, so the parameter
        // order of checkpoints is that of the actors, then the agent's value networks).
        if c.agent.hierarchical() {
            let sub = c.policy_subgoal_dim();
            b.nets.high_actor = b.layout.add(
                NetId::Runtime(Net::HighActor),
                dims(obs_dim + goal_dim, &c.actor_hidden, sub),
                false,
                ACTOR_HEAD_SCALE,
            );
            b.nets.low_actor = b.layout.add(
                NetId::Runtime(Net::LowActor),
                dims(obs_dim + sub, &c.actor_hidden, action_dim),
                false,
                ACTOR_HEAD_SCALE,
            );
        }
        (parts(c.agent).0)(&mut b);
        let NetsBuilder {
            layout,
            nets,
            targets,
            ..
        } = b;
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
            random_goals: matches!(c.agent, AgentKind::Lavl | AgentKind::LavlHv),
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
        let x = LossInputs {
            online,
            plain,
            target,
            ema_v,
            batch,
        };
        (parts(self.config.agent).1)(self, x)
    }

    /// V(s, g) for rows of observations and goals: LAVL's value of its `value_arch`; for HIQL
    /// and GCIVL the mean of the two value heads, the value their actor losses take advantages of
    /// (docs/ogbench.md 4.3, 4.4; HIQL with `phi([s; g])`); GCIQL's V, QRL's `-d`, LAVL-HV's high
    /// value; `None` for GCBC and CRL, which have none.
    pub fn value(
        &self,
        params: &[Tensor<2>],
        obs: Tensor<2>,
        goals: Tensor<2>,
    ) -> Option<Tensor<2>> {
        parts(self.config.agent)
            .2
            .map(|v| v(self, params, obs, goals))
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
                    .expect("a loss reads the targets only of networks that have them");
                &self.target_layout.nets[j]
            }
        }
    }

    /// The index in [`Agent::layout`] of the network `id`.
    ///
    /// # Panics
    /// If the agent has no such network (an agent looks up only its own).
    fn index_of(&self, id: NetId) -> usize {
        self.layout
            .nets
            .iter()
            .position(|n| n.id == id)
            .unwrap_or_else(|| panic!("the agent has no network {}", id.prefix()))
    }

    /// The online network `id` (see [`Agent::index_of`]).
    fn net_by_id(&self, id: NetId) -> &NetLayout {
        &self.layout.nets[self.index_of(id)]
    }

    /// The DDPG+BC loss of the flat actor (OGBench's GCIQL, QRL and CRL with `const_std`):
    /// `-mean Q(s, g, clip(pi(s, g))) / sg(mean |Q|) - alpha mean log N(a; pi(s, g), I)` on the
    /// actor goals, with `q(s, g, a)` the agent's critic (whose parameters the caller passes
    /// gradient-stopped, so that only the actor moves). Returns the loss and its metrics.
    fn ddpg_bc_actor(
        &self,
        x: LossInputs<'_>,
        q: impl Fn(Tensor<2>, Tensor<2>, Tensor<2>) -> Tensor<2>,
    ) -> (Tensor<1>, Vec<(&'static str, Tensor<1>)>) {
        let batch = x.batch;
        let goals = req(&batch.actor_goals, "actor_goals");
        let actor = &self.layout.nets[self.nets.actor];
        let mean = actor.forward(x.online, cat1(batch.obs.clone(), goals.clone()));
        let q = q(batch.obs.clone(), goals, mean.clone().clamp(-1.0, 1.0));
        let q_abs = q.clone().abs().mean().inner();
        let q_loss = q.clone().mean().neg() / q_abs.clone().add_scalar(1e-6);
        let log_prob = unit_gaussian_log_prob(mean.clone(), batch.actions.clone()).mean();
        let bc_loss = log_prob.clone().mul_scalar(-self.config.alpha);
        let loss = q_loss.clone() + bc_loss.clone();
        let mse = (mean - batch.actions.clone()).square().mean();
        let metrics = vec![
            ("actor/loss", loss.clone().inner()),
            ("actor/q_loss", q_loss.inner()),
            ("actor/bc_loss", bc_loss.inner()),
            ("actor/q_mean", q.mean().inner()),
            ("actor/q_abs_mean", q_abs),
            ("actor/bc_log_prob", log_prob.inner()),
            ("actor/mse", mse.inner()),
        ];
        (loss, metrics)
    }

    /// The mean of the two online value heads on `x` (HIQL's and GCIVL's V).
    fn mean_of_heads(&self, params: &[Tensor<2>], x: Tensor<2>) -> Tensor<2> {
        let [v1, v2] = self.heads(&self.layout, self.nets.value, params, x);
        (v1 + v2).mul_scalar(0.5)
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

    /// The networks the forward API needs: (high_actor, low_actor, rep, value_state, value_goal)
    /// indices for hierarchical agents.
    pub(crate) fn net_index(&self, net: Net) -> Option<usize> {
        self.layout
            .nets
            .iter()
            .position(|n| n.id == NetId::Runtime(net))
    }
}
