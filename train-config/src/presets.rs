//! The agents' defaults and the published per-dataset presets: OGBench's `get_config` defaults
//! and the LAVL repository's `impls/hyperparameters.sh` (docs/lavl.md 7, docs/ogbench.md 4.6).

use crate::config::{AgentKind, Config, Continuity, GoalMix, SubgoalSpace, ValueArch};
use crate::error::{ConfigError, Result};

/// The published per-dataset settings, one row a dataset of the LAVL paper: LAVL's from the LAVL
/// repository's `impls/hyperparameters.sh` (docs/lavl.md 7), the baselines' (HIQL, GCIVL) from
/// OGBench's per-dataset flags (docs/ogbench.md 4.6). Columns: LAVL's discount, continuity
/// weight w_c, beta_h, beta_l, subgoal steps k, expectile kappa, learning rate, whether the actor
/// losses train phi, whether its value goals are the stitch mixture (0.2, 0.3, 0.5, uniform
/// future: the published flags are mis-prefixed, this is the intended mixture); then the
/// baselines' discount, k, and whether their actor goals are the stitch mixture (0, 0.5, 0.5);
/// then the BC coefficient alpha of the DDPG+BC agents GCIQL, QRL and CRL (OGBench's
/// `impls/hyperparameters.sh`: one value per environment family; their discount and actor goals
/// are the baselines' columns).
#[rustfmt::skip]
const PRESETS: [PresetRow; 22] = [
    //   dataset                        gamma   w_c   b_h  b_l    k   kappa  lr    phi   stitch | gamma  k  stitch | GCIQL  QRL     CRL
    ("pointmaze-medium-navigate",     0.999, 10.0, 2.0,  3.0,  25, 0.9, 1e-4, true,  false,  0.99,  25, false, 0.003, 0.0003, 0.03),
    ("pointmaze-large-navigate",      0.999, 10.0, 1.0,  3.0,  25, 0.9, 1e-4, true,  false,  0.99,  25, false, 0.003, 0.0003, 0.03),
    ("pointmaze-giant-navigate",      0.999, 10.0, 1.0,  3.0,  25, 0.9, 1e-4, true,  false,  0.995, 25, false, 0.003, 0.0003, 0.03),
    ("pointmaze-medium-stitch",       0.999, 10.0, 0.5,  3.0,  25, 0.9, 1e-4, true,  false,  0.99,  25, true,  0.003, 0.0003, 0.03),
    ("pointmaze-large-stitch",        0.999, 10.0, 0.5,  3.0,  25, 0.9, 1e-4, true,  false,  0.99,  25, true,  0.003, 0.0003, 0.03),
    ("pointmaze-giant-stitch",        0.999, 10.0, 0.5,  3.0,  25, 0.9, 1e-4, true,  false,  0.995, 25, true, 0.003, 0.0003, 0.03),
    ("antmaze-medium-navigate",       0.999, 10.0, 1.0,  3.0,  25, 0.9, 3e-4, true,  false,  0.99,  25, false, 0.3,   0.003,  0.1),
    ("antmaze-large-navigate",        0.999, 10.0, 1.0,  3.0,  25, 0.9, 3e-4, true,  false,  0.99,  25, false, 0.3,   0.003,  0.1),
    ("antmaze-giant-navigate",        0.999, 10.0, 1.0,  3.0,  25, 0.9, 3e-4, true,  false,  0.995, 25, false, 0.3,   0.003,  0.1),
    ("antmaze-medium-stitch",         0.999, 10.0, 1.0,  3.0,  25, 0.9, 3e-4, true,  true,   0.99,  25, true,  0.3,   0.003,  0.1),
    ("antmaze-large-stitch",          0.999, 10.0, 1.0,  3.0,  25, 0.9, 3e-4, true,  true,   0.99,  25, true,  0.3,   0.003,  0.1),
    ("antmaze-giant-stitch",          0.999, 10.0, 1.0,  3.0,  25, 0.9, 3e-4, true,  true,   0.995, 25, true, 0.3,   0.003,  0.1),
    ("humanoidmaze-medium-navigate",  0.999, 0.0,  2.0,  3.0, 100, 0.9, 3e-4, true,  false,  0.995, 100, false, 0.1,   0.001,  0.1),
    ("humanoidmaze-large-navigate",   0.999, 0.0,  1.0,  3.0, 100, 0.9, 3e-4, true,  false,  0.995, 100, false, 0.1,   0.001,  0.1),
    ("humanoidmaze-giant-navigate",   0.999, 0.0,  1.0,  3.0, 100, 0.9, 3e-4, true,  false,  0.995, 100, false, 0.1,   0.001,  0.1),
    ("humanoidmaze-medium-stitch",    0.999, 0.0,  2.0,  3.0, 100, 0.9, 3e-4, true,  true,   0.995, 100, true, 0.1,   0.001,  0.1),
    ("humanoidmaze-large-stitch",     0.999, 0.0,  1.0,  3.0, 100, 0.9, 3e-4, true,  true,   0.995, 100, true, 0.1,   0.001,  0.1),
    ("humanoidmaze-giant-stitch",     0.999, 0.0,  1.0,  3.0, 100, 0.9, 3e-4, true,  true,   0.995, 100, true, 0.1,   0.001,  0.1),
    ("cube-single-play",              0.99,  0.0,  0.5, 10.0,  10, 0.7, 3e-4, false, false,  0.99,  10, false, 1.0,   0.3,    3.0),
    ("cube-double-play",              0.99,  0.0,  1.0, 10.0,  10, 0.7, 3e-4, false, false,  0.99,  10, false, 1.0,   0.3,    3.0),
    ("cube-triple-play",              0.99,  0.0,  0.5, 10.0,  10, 0.7, 3e-4, false, false,  0.99,  10, false, 1.0,   0.3,    3.0),
    ("scene-play",                    0.998, 10.0, 1.0,  3.0,  10, 0.7, 3e-4, false, false,  0.99,  10, false, 1.0,   0.3,    3.0),
];

/// One row of [`PRESETS`]: the dataset, then its columns in the order the table names them.
type PresetRow = (
    &'static str,
    f64,
    f64,
    f64,
    f64,
    usize,
    f64,
    f64,
    bool,
    bool,
    f64,
    usize,
    bool,
    f64,
    f64,
    f64,
);

/// The 22 datasets of the LAVL paper (without the `-v0` suffix), in the preset table's order.
pub const DATASETS: [&str; 22] = {
    let mut names = [""; 22];
    let mut i = 0;
    while i < 22 {
        names[i] = PRESETS[i].0;
        i += 1;
    }
    names
};

const fn mix(p_cur: f64, p_traj: f64, p_rand: f64, geom: bool) -> GoalMix {
    GoalMix {
        p_cur,
        p_traj,
        p_rand,
        geom,
    }
}

impl Config {
    /// OGBench/LAVL defaults of an agent (`get_config`), before any dataset preset.
    pub fn defaults(agent: AgentKind) -> Config {
        let base = Config {
            agent,
            env_id: "antmaze-medium-navigate-v0".into(),
            seed: 0,
            steps: 1_000_000,
            batch_size: 1024,
            lr: 3e-4,
            discount: 0.99,
            tau: 0.005,
            expectile: 0.9,
            value_hidden: vec![512, 512, 512],
            actor_hidden: vec![512, 512, 512],
            layer_norm: true,
            latent_dim: 64,
            subgoal_dim: 10,
            subgoal_steps: 25,
            high_alpha: 3.0,
            low_alpha: 3.0,
            alpha: 10.0,
            smoothness_weight: 0.0,
            continuity: Continuity::Official,
            normalize_adv: false,
            high_actor_rep_grad: false,
            low_actor_rep_grad: false,
            value_arch: ValueArch::Lan,
            value_goals: mix(0.2, 0.5, 0.3, true),
            actor_goals: mix(0.0, 1.0, 0.0, false),
            gc_negative: true,
            grad_clip: None,
            log_interval: 1000,
            checkpoint_interval: 50_000,
            val_batch_size: 1024,
            goal_dims: 0,
            subgoals: SubgoalSpace::Representation,
            normalize_obs: false,
            dual_margin: 0.05,
        };
        (agent.row().defaults)(base)
    }

    /// The published settings for one of [`DATASETS`] (`-v0` optional). `minimal_tuning` applies
    /// the paper's "minimal tuning" LAVL variant (beta_h 1, beta_l 3, kappa 0.7).
    pub fn preset(agent: AgentKind, dataset: &str, minimal_tuning: bool) -> Result<Config> {
        let name = dataset.strip_suffix("-v0").unwrap_or(dataset);
        let Some(&(
            _,
            discount,
            w_c,
            beta_h,
            beta_l,
            k,
            kappa,
            lr,
            phi,
            stitch_v,
            base_discount,
            base_k,
            stitch_a,
            alpha_gciql,
            alpha_qrl,
            alpha_crl,
        )) = PRESETS.iter().find(|r| r.0 == name)
        else {
            return Err(ConfigError::field(
                "preset",
                format!("one of {}", DATASETS.join(", ")),
                dataset,
            ));
        };
        let columns = Columns {
            lavl: LavlColumns {
                discount,
                w_c,
                beta_h,
                beta_l,
                k,
                kappa,
                lr,
                phi,
                stitch_v,
            },
            baseline: BaselineColumns {
                discount: base_discount,
                k: base_k,
                stitch_a,
            },
            alpha_gciql,
            alpha_qrl,
            alpha_crl,
        };
        let mut c = Config::defaults(agent);
        c.env_id = format!("{name}-v0");
        (agent.row().preset)(&mut c, &columns, minimal_tuning);
        Ok(c)
    }
}

/// The columns of one dataset's row of [`PRESETS`].
pub(crate) struct Columns {
    lavl: LavlColumns,
    baseline: BaselineColumns,
    alpha_gciql: f64,
    alpha_qrl: f64,
    alpha_crl: f64,
}

struct LavlColumns {
    discount: f64,
    w_c: f64,
    beta_h: f64,
    beta_l: f64,
    k: usize,
    kappa: f64,
    lr: f64,
    phi: bool,
    stitch_v: bool,
}

struct BaselineColumns {
    discount: f64,
    k: usize,
    stitch_a: bool,
}

/// An agent's defaults: OGBench's (or the LAVL repository's) `get_config` over the base.
pub(crate) type Defaults = fn(Config) -> Config;

/// How an agent reads its dataset's columns (`minimal_tuning` is LAVL's variant).
pub(crate) type Preset = fn(&mut Config, &Columns, bool);

pub(crate) fn base_defaults(c: Config) -> Config {
    c
}

pub(crate) fn lavl_defaults(c: Config) -> Config {
    Config {
        discount: 0.999,
        normalize_adv: true,
        actor_goals: mix(0.0, 0.5, 0.5, false),
        grad_clip: Some(1000.0),
        ..c
    }
}

pub(crate) fn hiql_defaults(c: Config) -> Config {
    Config {
        expectile: 0.7,
        ..c
    }
}

pub(crate) fn gciql_defaults(c: Config) -> Config {
    Config { alpha: 0.3, ..c }
}

pub(crate) fn qrl_defaults(c: Config) -> Config {
    Config {
        alpha: 0.003,
        latent_dim: 512,
        value_goals: mix(0.0, 0.0, 1.0, true),
        gc_negative: false,
        ..c
    }
}

pub(crate) fn crl_defaults(c: Config) -> Config {
    Config {
        alpha: 0.1,
        latent_dim: 512,
        value_goals: mix(0.0, 1.0, 0.0, true),
        gc_negative: false,
        ..c
    }
}

/// HIQL's settings (the paper: LAVL-HV "can directly utilize the implementation of HIQL,
/// including hyperparameters"), LAVL's latent and continuity for its high value.
pub(crate) fn lavl_hv_defaults(c: Config) -> Config {
    Config {
        smoothness_weight: 10.0,
        ..hiql_defaults(c)
    }
}

/// LAVL's columns.
pub(crate) fn lavl_preset(c: &mut Config, cols: &Columns, minimal_tuning: bool) {
    let l = &cols.lavl;
    c.discount = l.discount;
    c.smoothness_weight = l.w_c;
    c.high_alpha = l.beta_h;
    c.low_alpha = l.beta_l;
    c.subgoal_steps = l.k;
    c.expectile = l.kappa;
    c.lr = l.lr;
    c.high_actor_rep_grad = l.phi;
    c.low_actor_rep_grad = l.phi;
    if l.stitch_v {
        c.value_goals = mix(0.2, 0.3, 0.5, false);
    }
    if minimal_tuning {
        c.high_alpha = 1.0;
        c.low_alpha = 3.0;
        c.expectile = 0.7;
    }
}

/// OGBench's GCBC takes no per-dataset flag on state-based datasets (its hyperparameters.sh
/// sets only image-encoder flags).
pub(crate) fn no_preset(_: &mut Config, _: &Columns, _: bool) {}

/// The baselines' discount, subgoal steps and stitch actor goals (HIQL, GCIVL).
pub(crate) fn baseline_preset(c: &mut Config, cols: &Columns, _: bool) {
    let b = &cols.baseline;
    c.discount = b.discount;
    c.subgoal_steps = b.k;
    if b.stitch_a {
        c.actor_goals = mix(0.0, 0.5, 0.5, false);
    }
}

pub(crate) fn gciql_preset(c: &mut Config, cols: &Columns, m: bool) {
    baseline_preset(c, cols, m);
    c.alpha = cols.alpha_gciql;
}

pub(crate) fn qrl_preset(c: &mut Config, cols: &Columns, m: bool) {
    baseline_preset(c, cols, m);
    c.alpha = cols.alpha_qrl;
}

pub(crate) fn crl_preset(c: &mut Config, cols: &Columns, m: bool) {
    baseline_preset(c, cols, m);
    c.alpha = cols.alpha_crl;
}

/// HIQL's columns and the dataset's LAVL continuity weight for the high value.
pub(crate) fn lavl_hv_preset(c: &mut Config, cols: &Columns, m: bool) {
    baseline_preset(c, cols, m);
    c.smoothness_weight = cols.lavl.w_c;
}
