//! Presets against the published tables (docs/lavl.md 7, docs/ogbench.md 4.6).

use lavl_train_config::{AgentKind, Config, DATASETS, GoalMix};

fn lavl(name: &str) -> Config {
    Config::preset(AgentKind::Lavl, name, false).unwrap()
}

/// The paper's per-task LAVL settings (its hyperparameter table, as docs/lavl.md 7 copies it), one
/// dataset a row: discount, w_c, beta_h, beta_l, k, kappa, learning rate, representation grads.
const LAVL_TABLE: &str = "
    pointmaze-medium-navigate    0.999 10.0 2.0  3.0 25  0.9 1e-4 true
    pointmaze-giant-navigate     0.999 10.0 1.0  3.0 25  0.9 1e-4 true
    pointmaze-large-stitch       0.999 10.0 0.5  3.0 25  0.9 1e-4 true
    antmaze-large-navigate       0.999 10.0 1.0  3.0 25  0.9 3e-4 true
    antmaze-giant-stitch         0.999 10.0 1.0  3.0 25  0.9 3e-4 true
    humanoidmaze-medium-stitch   0.999 0.0  2.0  3.0 100 0.9 3e-4 true
    humanoidmaze-giant-navigate  0.999 0.0  1.0  3.0 100 0.9 3e-4 true
    cube-single-play             0.99  0.0  0.5 10.0 10  0.7 3e-4 false
    cube-double-play             0.99  0.0  1.0 10.0 10  0.7 3e-4 false
    cube-triple-play             0.99  0.0  0.5 10.0 10  0.7 3e-4 false
    scene-play                   0.998 10.0 1.0  3.0 10  0.7 3e-4 false
    pointmaze-large-navigate-v0  0.999 10.0 1.0  3.0 25  0.9 1e-4 true
";

#[test]
fn lavl_presets_follow_the_task_table() {
    let rows: Vec<Vec<&str>> = LAVL_TABLE
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|r| !r.is_empty())
        .collect();
    assert_eq!(rows.len(), 12);
    for row in rows {
        let [name, gamma, wc, bh, bl, k, kappa, lr, grads] = row[..] else {
            panic!("a row of 9 columns: {row:?}")
        };
        let f = |x: &str| x.parse::<f64>().unwrap();
        let (gamma, wc, bh, bl, kappa, lr) = (f(gamma), f(wc), f(bh), f(bl), f(kappa), f(lr));
        let k: usize = k.parse().unwrap();
        let grads: bool = grads.parse().unwrap();
        let c = lavl(name);
        assert_eq!(
            (
                c.discount,
                c.smoothness_weight,
                c.high_alpha,
                c.low_alpha,
                c.subgoal_steps,
                c.expectile,
                c.lr
            ),
            (gamma, wc, bh, bl, k, kappa, lr),
            "{name}"
        );
        assert_eq!(
            (c.high_actor_rep_grad, c.low_actor_rep_grad),
            (grads, grads),
            "{name}"
        );
        assert_eq!(c.grad_clip, Some(1000.0), "{name}");
        assert!(c.normalize_adv, "{name}");
        assert_eq!(
            c.actor_goals,
            GoalMix {
                p_cur: 0.0,
                p_traj: 0.5,
                p_rand: 0.5,
                geom: false
            }
        );
        c.validate().unwrap();
    }
}

#[test]
fn lavl_stitch_value_goals_are_the_intended_mixture() {
    let stitch = GoalMix {
        p_cur: 0.2,
        p_traj: 0.3,
        p_rand: 0.5,
        geom: false,
    };
    let default = GoalMix {
        p_cur: 0.2,
        p_traj: 0.5,
        p_rand: 0.3,
        geom: true,
    };
    assert_eq!(lavl("antmaze-medium-stitch").value_goals, stitch);
    assert_eq!(lavl("humanoidmaze-giant-stitch").value_goals, stitch);
    assert_eq!(lavl("pointmaze-giant-stitch").value_goals, default);
    assert_eq!(lavl("antmaze-large-navigate").value_goals, default);
}

#[test]
fn minimal_tuning_overrides_betas_and_kappa() {
    for name in DATASETS {
        let c = Config::preset(AgentKind::Lavl, name, true).unwrap();
        assert_eq!(
            (c.high_alpha, c.low_alpha, c.expectile),
            (1.0, 3.0, 0.7),
            "{name}"
        );
    }
}

#[test]
fn baseline_presets_follow_ogbench_flags() {
    for (name, gamma, k) in [
        ("pointmaze-medium-navigate", 0.99, 25),
        ("pointmaze-giant-stitch", 0.995, 25),
        ("antmaze-giant-navigate", 0.995, 25),
        ("humanoidmaze-medium-navigate", 0.995, 100),
        ("cube-triple-play", 0.99, 10),
        ("scene-play", 0.99, 10),
    ] {
        let h = Config::preset(AgentKind::Hiql, name, false).unwrap();
        assert_eq!(
            (
                h.discount,
                h.subgoal_steps,
                h.high_alpha,
                h.low_alpha,
                h.expectile
            ),
            (gamma, k, 3.0, 3.0, 0.7),
            "{name}"
        );
        let g = Config::preset(AgentKind::Gcivl, name, false).unwrap();
        assert_eq!(
            (g.discount, g.alpha, g.expectile),
            (gamma, 10.0, 0.9),
            "{name}"
        );
        assert_eq!(g.grad_clip, None);
        let actor = if name.contains("stitch") {
            (0.5, 0.5)
        } else {
            (1.0, 0.0)
        };
        assert_eq!(
            (h.actor_goals.p_traj, h.actor_goals.p_rand),
            actor,
            "{name}"
        );
    }
}

/// OGBench's `impls/hyperparameters.sh` for GCIQL, QRL and CRL, transcribed: (dataset,
/// `--agent.discount` or the default 0.99, stitch actor goals, alpha of GCIQL, QRL, CRL).
const DDPG_FLAGS: [(&str, f64, bool, [f64; 3]); 7] = [
    (
        "pointmaze-medium-navigate",
        0.99,
        false,
        [0.003, 0.0003, 0.03],
    ),
    ("pointmaze-giant-stitch", 0.995, true, [0.003, 0.0003, 0.03]),
    ("antmaze-large-navigate", 0.99, false, [0.3, 0.003, 0.1]),
    ("antmaze-giant-stitch", 0.995, true, [0.3, 0.003, 0.1]),
    ("humanoidmaze-medium-stitch", 0.995, true, [0.1, 0.001, 0.1]),
    ("cube-double-play", 0.99, false, [1.0, 0.3, 3.0]),
    ("scene-play", 0.99, false, [1.0, 0.3, 3.0]),
];

#[test]
fn ddpg_agent_presets_follow_ogbench_flags_and_defaults() {
    for (name, gamma, stitch, alphas) in DDPG_FLAGS {
        for (agent, alpha) in [AgentKind::Gciql, AgentKind::Qrl, AgentKind::Crl]
            .into_iter()
            .zip(alphas)
        {
            let c = Config::preset(agent, name, false).unwrap();
            assert_eq!((c.discount, c.alpha), (gamma, alpha), "{agent:?} {name}");
            let actor = if stitch { (0.5, 0.5) } else { (1.0, 0.0) };
            assert_eq!(
                (c.actor_goals.p_traj, c.actor_goals.p_rand),
                actor,
                "{agent:?} {name}"
            );
            assert_eq!((c.grad_clip, c.lr, c.batch_size), (None, 3e-4, 1024));
        }
    }
    // get_config defaults: GCIQL's expectile 0.9 and the usual value goals; QRL's random value
    // goals, latent 512, eps 0.05; CRL's geometric trajectory goals, latent 512.
    let g = Config::defaults(AgentKind::Gciql);
    assert_eq!((g.expectile, g.alpha, g.gc_negative), (0.9, 0.3, true));
    assert_eq!(
        (
            g.value_goals.p_cur,
            g.value_goals.p_traj,
            g.value_goals.p_rand
        ),
        (0.2, 0.5, 0.3)
    );
    let q = Config::defaults(AgentKind::Qrl);
    assert_eq!((q.alpha, q.latent_dim, q.dual_margin), (0.003, 512, 0.05));
    assert_eq!((q.value_goals.p_rand, q.gc_negative), (1.0, false));
    let r = Config::defaults(AgentKind::Crl);
    assert_eq!((r.alpha, r.latent_dim), (0.1, 512));
    assert_eq!((r.value_goals.p_traj, r.value_goals.geom), (1.0, true));
}

#[test]
fn lavl_hv_takes_hiqls_settings_and_lavls_continuity_weight() {
    for name in [
        "pointmaze-giant-stitch",
        "antmaze-medium-navigate",
        "humanoidmaze-large-navigate",
    ] {
        let hv = Config::preset(AgentKind::LavlHv, name, false).unwrap();
        let hiql = Config::preset(AgentKind::Hiql, name, false).unwrap();
        let lavl = lavl(name);
        assert_eq!(
            (
                hv.discount,
                hv.expectile,
                hv.high_alpha,
                hv.low_alpha,
                hv.subgoal_steps
            ),
            (
                hiql.discount,
                hiql.expectile,
                hiql.high_alpha,
                hiql.low_alpha,
                hiql.subgoal_steps
            ),
            "{name}"
        );
        assert_eq!(
            (hv.smoothness_weight, hv.latent_dim),
            (lavl.smoothness_weight, 64),
            "{name}"
        );
    }
}

#[test]
fn agent_names_round_trip() {
    for &agent in AgentKind::ALL {
        let json = serde_json::to_string(&agent).unwrap();
        assert_eq!(json, format!("\"{}\"", agent.as_str()));
        assert_eq!(serde_json::from_str::<AgentKind>(&json).unwrap(), agent);
    }
    assert_eq!(AgentKind::LavlHv.as_str(), "lavl-hv");
}

#[test]
fn unknown_preset_is_a_config_error_naming_the_field() {
    let err = Config::preset(AgentKind::Lavl, "antmaze-huge-navigate", false).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("`preset`") && msg.contains("antmaze-huge-navigate"),
        "{msg}"
    );
}

#[test]
fn config_round_trips_through_json_and_rejects_unknown_fields() {
    let c = lavl("antmaze-medium-navigate");
    let json = serde_json::to_string(&c).unwrap();
    assert_eq!(serde_json::from_str::<Config>(&json).unwrap(), c);
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["expectiles"] = 0.5.into();
    assert!(serde_json::from_value::<Config>(v).is_err());
}
