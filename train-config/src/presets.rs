//! The agents' defaults and the published per-dataset presets: OGBench's `get_config` defaults
//! and the LAVL repository's `impls/hyperparameters.sh` (docs/lavl.md 7, docs/ogbench.md 4.6).

use crate::config::{AgentKind, Config, Continuity, GoalMix, SubgoalSpace, ValueArch};
use crate::error::{ConfigError, Result};

/// The 22 datasets of the LAVL paper (without the `-v0` suffix).
pub const DATASETS: [&str; 22] = [
    "pointmaze-medium-navigate",
    "pointmaze-large-navigate",
    "pointmaze-giant-navigate",
    "pointmaze-medium-stitch",
    "pointmaze-large-stitch",
    "pointmaze-giant-stitch",
    "antmaze-medium-navigate",
    "antmaze-large-navigate",
    "antmaze-giant-navigate",
    "antmaze-medium-stitch",
    "antmaze-large-stitch",
    "antmaze-giant-stitch",
    "humanoidmaze-medium-navigate",
    "humanoidmaze-large-navigate",
    "humanoidmaze-giant-navigate",
    "humanoidmaze-medium-stitch",
    "humanoidmaze-large-stitch",
    "humanoidmaze-giant-stitch",
    "cube-single-play",
    "cube-double-play",
    "cube-triple-play",
    "scene-play",
];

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
        };
        match agent {
            AgentKind::Lavl => Config {
                discount: 0.999,
                normalize_adv: true,
                actor_goals: mix(0.0, 0.5, 0.5, false),
                grad_clip: Some(1000.0),
                ..base
            },
            AgentKind::Hiql => Config {
                expectile: 0.7,
                ..base
            },
            AgentKind::Gcivl => base,
        }
    }

    /// The published settings for one of [`DATASETS`] (`-v0` optional). `minimal_tuning` applies
    /// the paper's "minimal tuning" LAVL variant (beta_h 1, beta_l 3, kappa 0.7).
    pub fn preset(agent: AgentKind, dataset: &str, minimal_tuning: bool) -> Result<Config> {
        let name = dataset.strip_suffix("-v0").unwrap_or(dataset);
        if !DATASETS.contains(&name) {
            return Err(ConfigError::field(
                "preset",
                format!("one of {}", DATASETS.join(", ")),
                dataset,
            ));
        }
        let mut c = Config::defaults(agent);
        c.env_id = format!("{name}-v0");
        let stitch = name.contains("stitch");
        let giant = name.contains("giant");
        let family = name.split('-').next().unwrap_or_default();
        match agent {
            AgentKind::Lavl => {
                c.discount = 0.999;
                c.expectile = 0.9;
                c.low_alpha = 3.0;
                c.subgoal_steps = 25;
                match family {
                    "pointmaze" => {
                        c.lr = 1e-4;
                        c.smoothness_weight = 10.0;
                        c.high_alpha = if stitch {
                            0.5
                        } else if name.contains("medium") {
                            2.0
                        } else {
                            1.0
                        };
                        c.high_actor_rep_grad = true;
                        c.low_actor_rep_grad = true;
                    }
                    "antmaze" => {
                        c.smoothness_weight = 10.0;
                        c.high_alpha = 1.0;
                        c.high_actor_rep_grad = true;
                        c.low_actor_rep_grad = true;
                        if stitch {
                            // The published flags are mis-prefixed; this is the intended mixture.
                            c.value_goals = mix(0.2, 0.3, 0.5, false);
                        }
                    }
                    "humanoidmaze" => {
                        c.smoothness_weight = 0.0;
                        c.high_alpha = if name.contains("medium") { 2.0 } else { 1.0 };
                        c.subgoal_steps = 100;
                        c.high_actor_rep_grad = true;
                        c.low_actor_rep_grad = true;
                        if stitch {
                            c.value_goals = mix(0.2, 0.3, 0.5, false);
                        }
                    }
                    "cube" => {
                        c.discount = 0.99;
                        c.expectile = 0.7;
                        c.high_alpha = if name.contains("double") { 1.0 } else { 0.5 };
                        c.low_alpha = 10.0;
                        c.subgoal_steps = 10;
                    }
                    _ => {
                        // scene
                        c.discount = 0.998;
                        c.expectile = 0.7;
                        c.smoothness_weight = 10.0;
                        c.high_alpha = 1.0;
                        c.subgoal_steps = 10;
                    }
                }
                if minimal_tuning {
                    c.high_alpha = 1.0;
                    c.low_alpha = 3.0;
                    c.expectile = 0.7;
                }
            }
            AgentKind::Hiql | AgentKind::Gcivl => {
                c.discount = if giant || family == "humanoidmaze" {
                    0.995
                } else {
                    0.99
                };
                c.subgoal_steps = match family {
                    "humanoidmaze" => 100,
                    "cube" | "scene" => 10,
                    _ => 25,
                };
                if stitch {
                    c.actor_goals = mix(0.0, 0.5, 0.5, false);
                }
            }
        }
        Ok(c)
    }
}
