//! The fields of a run's configuration, and the checks of their ranges.

use serde::{Deserialize, Serialize};

use crate::error::{ConfigError, Result};
use crate::presets;

/// Declares [`AgentKind`] from the agent table ([`for_each_agent!`]).
macro_rules! agent_kind {
    ($($(#[doc = $doc:literal])*
       $variant:ident = $name:literal, $hierarchical:literal, $defaults:path, $preset:path,
       $module:ident;)*) => {
        /// Which agent to train (one row of the agent table each).
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
        pub enum AgentKind {
            $($(#[doc = $doc])* #[serde(rename = $name)] #[value(name = $name)] $variant,)*
        }

        impl AgentKind {
            /// Every agent, in the table's order.
            pub const ALL: &'static [AgentKind] = &[$(AgentKind::$variant),*];

            /// The agent's row of the table.
            pub(crate) fn row(self) -> AgentRow {
                match self {
                    $(AgentKind::$variant => AgentRow {
                        name: $name,
                        hierarchical: $hierarchical,
                        defaults: $defaults,
                        preset: $preset,
                    },)*
                }
            }
        }
    };
}

/// One row of the agent table.
pub(crate) struct AgentRow {
    name: &'static str,
    hierarchical: bool,
    pub(crate) defaults: presets::Defaults,
    pub(crate) preset: presets::Preset,
}

/// The agent table, handed to the macro `$callback`: a row per agent gives its variant, its
/// name (in configs, on the command line, in checkpoints), whether it is hierarchical, its
/// defaults over the base config (`presets`), how it reads its dataset's preset columns, and
/// the module of its file in the trainer's `src/agent/`. This crate declares [`AgentKind`] from
/// it, the trainer its agent modules and their parts: one registry for both crates (this one
/// has no burn, for the fuzzer and the CLI's parsing), so a new agent is its trainer file and a
/// row here (trainer/README.md "Adding an agent").
#[macro_export]
macro_rules! for_each_agent {
    ($callback:ident) => {
        $callback! {
        /// LAVL (LAN value, goal-only representation, hierarchical AWR).
        Lavl = "lavl", true, presets::lavl_defaults, presets::lavl_preset, lavl;
        /// HIQL as OGBench implements it.
        Hiql = "hiql", true, presets::hiql_defaults, presets::baseline_preset, hiql;
        /// GCIVL as OGBench implements it.
        Gcivl = "gcivl", false, presets::base_defaults, presets::baseline_preset, gcivl;
        /// GCBC as OGBench implements it: goal-conditioned behaviour cloning, no value.
        Gcbc = "gcbc", false, presets::base_defaults, presets::no_preset, gcbc;
        /// GCIQL as OGBench implements it: IQL's Q and V by expectile, a DDPG+BC actor.
        Gciql = "gciql", false, presets::gciql_defaults, presets::gciql_preset, gciql;
        /// QRL as OGBench implements it: an IQE quasimetric value with a dual constraint, latent
        /// dynamics and a DDPG+BC actor.
        Qrl = "qrl", false, presets::qrl_defaults, presets::qrl_preset, qrl;
        /// CRL as OGBench implements it: a contrastive critic, a DDPG+BC actor.
        Crl = "crl", false, presets::crl_defaults, presets::crl_preset, crl;
        /// LAVL-HV, the paper's ablation: HIQL with its high-level advantages from a separate LAN
        /// value trained by LAVL's value loss.
        LavlHv = "lavl-hv", true, presets::lavl_hv_defaults, presets::lavl_hv_preset, lavl_hv;
        }
    };
}

for_each_agent!(agent_kind);

impl AgentKind {
    /// Whether the agent acts through a high actor (a subgoal) and a low actor (the action);
    /// a flat agent has one actor from observation and goal to action.
    pub fn hierarchical(self) -> bool {
        self.row().hierarchical
    }

    /// The agent's name: in configs, on the command line and in checkpoint metadata.
    pub fn as_str(self) -> &'static str {
        self.row().name
    }

    /// The names a config may give, for error messages: `one of lavl, hiql, ...`.
    pub fn names() -> String {
        let names: Vec<&str> = AgentKind::ALL.iter().map(|a| a.as_str()).collect();
        format!("one of {}", names.join(", "))
    }
}

/// Form of LAVL's continuity regulariser.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Continuity {
    /// Official code: `0.1 softplus(10 (D^2 - delta^2))`, delta from an EMA of mean V.
    Official,
    /// Paper: `relu(D^2 - delta^2)`, delta from the batch mean of V.
    Paper,
}

/// What a hierarchical agent's subgoal is: what the high actor predicts and the low actor follows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum SubgoalSpace {
    /// The agent's learned goal representation of the state `subgoal_steps` ahead (LAVL's
    /// `phi`, HIQL's state-dependent `goal_rep`), `subgoal_dim` wide: the papers' design.
    #[default]
    Representation,
    /// The direction from the current xy to that state's xy, length-normalised (2 wide): an
    /// oracle subgoal representation for the mazes, whose observations and goals start with xy
    /// (docs/ant-expert.md, "Subgoals of xy direction"). The value and its `phi` are unchanged.
    XyDirection,
}

/// Value architecture inside LAVL (the paper's ablations; formulas in lavl-trainer's
/// `value_arch`).
///
/// `phi` is LAVL's goal-only representation (length-normalised), `phi_S`/`phi_G` separate
/// state and goal MLPs to `latent_dim`, `psi` one MLP `subgoal_dim -> latent_dim` shared by both
/// sides. Only `lan` can be exported with the value (`lavl-export --with-value`): the runtime
/// evaluates the LAN value only, and every other variant keeps its value networks under `train.`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ValueArch {
    /// LAN: `V = -sqrt(||phi_S(s) - phi_G(phi(g))||^2 + 1e-6)`.
    Lan,
    /// MLP: `V = f([s; phi(g)])`, one head of `value_hidden` widths.
    Mlp,
    /// IQE, maxmean reduction with learnable alpha, on `psi(phi(s))`, `psi(phi(g))`.
    Iqe,
    /// MRN on `psi(phi(s))`, `psi(phi(g))` (first half of the latent symmetric, rest asymmetric).
    Mrn,
    /// Hilbert / metric: `V = -sqrt(||psi(phi(s)) - psi(phi(g))||^2 + 1e-6)`.
    Hilbert,
    /// Dot product: `V = phi_S(s) . phi_G(phi(g))`.
    Dot,
    /// Bilinear: `V = phi_S(s)^T W phi_G(phi(g))`, `W` `[latent_dim, latent_dim]`.
    Bilinear,
    /// Learned similarity: `V = f([phi_S(s); phi_G(phi(g))])`, `f` an MLP of `value_hidden`
    /// widths to 1.
    Similarity,
}

impl ValueArch {
    /// The config name.
    pub fn as_str(self) -> &'static str {
        match self {
            ValueArch::Lan => "lan",
            ValueArch::Mlp => "mlp",
            ValueArch::Iqe => "iqe",
            ValueArch::Mrn => "mrn",
            ValueArch::Hilbert => "hilbert",
            ValueArch::Dot => "dot",
            ValueArch::Bilinear => "bilinear",
            ValueArch::Similarity => "similarity",
        }
    }
}

/// A goal mixture: current state, future state of the same trajectory, or a random state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalMix {
    /// Probability of the current state.
    pub p_cur: f64,
    /// Probability of a future state of the same trajectory.
    pub p_traj: f64,
    /// Probability of a uniformly random valid row.
    pub p_rand: f64,
    /// Future states are geometric (parameter `1 - discount`) rather than uniform.
    pub geom: bool,
}

/// Every hyperparameter of a run. Serialised as the effective config (run folder and checkpoint).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Agent.
    pub agent: AgentKind,
    /// Environment id, e.g. `antmaze-medium-navigate-v0`.
    pub env_id: String,
    /// Seed of init and sampling.
    pub seed: u64,
    /// Gradient steps to train to.
    pub steps: u64,
    /// Batch size.
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Discount gamma.
    pub discount: f64,
    /// Polyak rate of the targets (and of LAVL's EMA of V).
    pub tau: f64,
    /// Expectile kappa.
    pub expectile: f64,
    /// Hidden widths of value and representation MLPs.
    pub value_hidden: Vec<usize>,
    /// Hidden widths of actor trunks.
    pub actor_hidden: Vec<usize>,
    /// LayerNorm in value/representation MLPs.
    pub layer_norm: bool,
    /// LAN latent dimension.
    pub latent_dim: usize,
    /// Subgoal (phi) dimension.
    pub subgoal_dim: usize,
    /// Subgoal steps k.
    pub subgoal_steps: usize,
    /// High-actor AWR temperature (LAVL/HIQL).
    pub high_alpha: f64,
    /// Low-actor AWR temperature (LAVL/HIQL).
    pub low_alpha: f64,
    /// Flat-actor AWR temperature (GCIVL), or the BC coefficient of a DDPG+BC actor (GCIQL,
    /// QRL, CRL).
    pub alpha: f64,
    /// Continuity weight w_c (LAVL).
    pub smoothness_weight: f64,
    /// Continuity form (LAVL).
    pub continuity: Continuity,
    /// Normalise exp-advantages by their batch mean (LAVL).
    pub normalize_adv: bool,
    /// High-actor loss trains phi (LAVL).
    pub high_actor_rep_grad: bool,
    /// Low-actor loss trains phi (LAVL, HIQL).
    pub low_actor_rep_grad: bool,
    /// Value architecture (LAVL).
    pub value_arch: ValueArch,
    /// Value goal mixture.
    pub value_goals: GoalMix,
    /// Actor goal mixture.
    pub actor_goals: GoalMix,
    /// Rewards `success - 1`.
    pub gc_negative: bool,
    /// Global gradient-norm clip (LAVL: 1000; OGBench baselines: none).
    pub grad_clip: Option<f64>,
    /// Steps between metric lines.
    pub log_interval: u64,
    /// Steps between checkpoints.
    pub checkpoint_interval: u64,
    /// Rows of the validation batch (0 disables validation).
    pub val_batch_size: usize,
    /// Goals are the first `goal_dims` coordinates of a goal observation (0: the whole
    /// observation). 2 on the mazes is OGBench's oracle goal representation (`oraclerep`
    /// datasets: the goal is the agent's xy), see docs/ant-expert.md, "Goals of xy only".
    #[serde(default)]
    pub goal_dims: usize,
    /// What the hierarchical agents' subgoals are (`high_actor_rep_grad` and
    /// `low_actor_rep_grad` have no effect with `xy_direction`: no actor reads a representation).
    #[serde(default)]
    pub subgoals: SubgoalSpace,
    /// Standardise every observation and goal coordinate by the training set's mean and standard
    /// deviation (the trainer's `ObsNorm`); OGBench's agents do not.
    #[serde(default)]
    pub normalize_obs: bool,
    /// QRL's margin `eps` of the dual constraint `E[relu(d(s, s') - 1)^2] <= eps`.
    #[serde(default = "default_dual_margin")]
    pub dual_margin: f64,
}

/// OGBench's QRL `eps`.
fn default_dual_margin() -> f64 {
    0.05
}

/// Coordinates of a maze position: observations and goals start with xy.
pub const XY: usize = lavl_runtime::names::XY_GOAL_DIM;

/// Components of IQE have this many coordinates (OGBench's `GCIQEValue`: 512-d latents in 64
/// components of 8), so `latent_dim` must be a multiple of it.
pub const IQE_COMPONENT_DIM: usize = 8;

impl Config {
    /// The goal dimension for observations of `obs_dim` (see [`Config::goal_dims`]); errors when
    /// the config does not fit observations of that width.
    pub fn goal_dim(&self, obs_dim: usize) -> Result<usize> {
        let d = match self.goal_dims {
            0 => obs_dim,
            d if d <= obs_dim => d,
            d => {
                return Err(ConfigError::field(
                    "goal_dims",
                    format!(
                        "0 (whole observations) or at most the observation's {obs_dim} coordinates"
                    ),
                    d,
                ));
            }
        };
        // QRL's one encoder reads states and goals alike (OGBench's `GCIQEValue`).
        if self.agent == AgentKind::Qrl && d != obs_dim {
            return Err(ConfigError::field(
                "goal_dims",
                "0 for qrl (its one encoder reads goals as whole observations)",
                d,
            ));
        }
        if self.subgoals == SubgoalSpace::XyDirection && d < XY {
            return Err(ConfigError::field(
                "subgoals",
                format!("goals of at least {XY} coordinates (xy first) for xy_direction"),
                format!("goals of {d}"),
            ));
        }
        Ok(d)
    }

    /// Width of the subgoal the high actor predicts and the low actor reads.
    pub fn policy_subgoal_dim(&self) -> usize {
        match self.subgoals {
            SubgoalSpace::Representation => self.subgoal_dim,
            SubgoalSpace::XyDirection => XY,
        }
    }

    /// Checks ranges; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let prob = |field: &str, p: f64| {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                Err(ConfigError::field(field, "a probability in [0, 1]", p))
            }
        };
        for (name, m) in [
            ("value_goals", &self.value_goals),
            ("actor_goals", &self.actor_goals),
        ] {
            prob(&format!("{name}.p_cur"), m.p_cur)?;
            prob(&format!("{name}.p_traj"), m.p_traj)?;
            prob(&format!("{name}.p_rand"), m.p_rand)?;
            let sum = m.p_cur + m.p_traj + m.p_rand;
            if (sum - 1.0).abs() > 1e-6 {
                return Err(ConfigError::field(
                    format!("{name}.p_cur + p_traj + p_rand"),
                    "1",
                    sum,
                ));
            }
        }
        if !(self.discount > 0.0 && self.discount < 1.0) {
            return Err(ConfigError::field(
                "discount",
                "a value in (0, 1)",
                self.discount,
            ));
        }
        if self.batch_size == 0 {
            return Err(ConfigError::field("batch_size", "> 0", self.batch_size));
        }
        if self.value_hidden.is_empty() || self.actor_hidden.is_empty() {
            return Err(ConfigError::field(
                "value_hidden/actor_hidden",
                "at least one hidden layer",
                "an empty list",
            ));
        }
        if !(0.0..=1.0).contains(&self.expectile) {
            return Err(ConfigError::field(
                "expectile",
                "a value in [0, 1]",
                self.expectile,
            ));
        }
        if self.value_arch != ValueArch::Lan && self.agent != AgentKind::Lavl {
            return Err(ConfigError::field(
                "value_arch",
                "`lan` for every agent but lavl (the variants exist inside lavl only)",
                self.value_arch.as_str(),
            ));
        }
        let iqe_dim = IQE_COMPONENT_DIM;
        let iqe = self.value_arch == ValueArch::Iqe || self.agent == AgentKind::Qrl;
        if iqe && (self.latent_dim == 0 || !self.latent_dim.is_multiple_of(iqe_dim)) {
            return Err(ConfigError::field(
                "latent_dim",
                format!("a positive multiple of {iqe_dim} for an IQE value (qrl, value_arch iqe)"),
                self.latent_dim,
            ));
        }
        if self.agent == AgentKind::Qrl
            && (!self.dual_margin.is_finite() || self.dual_margin <= 0.0)
        {
            return Err(ConfigError::field(
                "dual_margin",
                "a positive finite margin",
                self.dual_margin,
            ));
        }
        if self.agent == AgentKind::Crl && self.latent_dim == 0 {
            return Err(ConfigError::field("latent_dim", "> 0 for crl", 0));
        }
        if self.value_arch == ValueArch::Mrn && self.latent_dim < 2 {
            return Err(ConfigError::field(
                "latent_dim",
                "at least 2 for value_arch mrn",
                self.latent_dim,
            ));
        }
        if self.log_interval == 0 || self.checkpoint_interval == 0 {
            return Err(ConfigError::field(
                "log_interval/checkpoint_interval",
                "> 0",
                0,
            ));
        }
        Ok(())
    }
}
