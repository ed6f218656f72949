//! Every loss term against an independent f64 re-computation on a tiny fixed batch.

mod common;

use burn::tensor::Tensor;
use common::{RefLayer, assert_close, log_prob, normalize, ref_mlp};
use lavl_runtime::names::Net;
use lavl_trainer::agent::{Agent, DeviceBatch, LossOut};
use lavl_trainer::checkpoint::TrainState;
use lavl_trainer::config::{AgentKind, Config, Continuity, SubgoalSpace};
use lavl_trainer::nn::{Layout, NetId, scalar, tensor2, to_vec};
use lavl_trainer::train::default_device;

const B: usize = 3;
const OD: usize = 2;
const AD: usize = 2;

fn tiny_config(agent: AgentKind) -> Config {
    let mut c = Config::defaults(agent);
    c.value_hidden = vec![4, 3];
    c.actor_hidden = vec![3];
    c.subgoal_dim = 2;
    c.latent_dim = 3;
    c.seed = 7;
    c
}

/// Reference layers of network `id` in a flat parameter list.
fn ref_net(layout: &Layout, params: &[Tensor<2>], id: NetId) -> Vec<RefLayer> {
    let net = layout
        .nets
        .iter()
        .find(|n| n.id == id)
        .expect("net present");
    let mut k = net.offset;
    let mut out = Vec::new();
    for l in 0..net.num_layers() {
        let (i, o) = (net.dims[l], net.dims[l + 1]);
        let w = to_vec(params[k].clone());
        let b = to_vec(params[k + 1].clone());
        k += 2;
        let ln = if net.layer_norm && l + 1 < net.num_layers() {
            let g = to_vec(params[k].clone());
            let be = to_vec(params[k + 1].clone());
            k += 2;
            Some((
                g.iter().map(|&v| v as f64).collect(),
                be.iter().map(|&v| v as f64).collect(),
            ))
        } else {
            None
        };
        out.push(RefLayer {
            w: (0..i)
                .map(|r| (0..o).map(|c| w[r * o + c] as f64).collect())
                .collect(),
            b: b.iter().map(|&v| v as f64).collect(),
            ln,
        });
    }
    out
}

struct Rows {
    obs: Vec<[f64; OD]>,
    next: Vec<[f64; OD]>,
    goal: Vec<[f64; OD]>,
    rand: Vec<[f64; OD]>,
    low: Vec<[f64; OD]>,
    high: Vec<[f64; OD]>,
    tgt: Vec<[f64; OD]>,
    act: Vec<[f64; AD]>,
    rew: Vec<f64>,
    mask: Vec<f64>,
}

fn rows() -> Rows {
    Rows {
        obs: vec![[0.0, 1.0], [2.0, -1.0], [0.5, 0.5]],
        next: vec![[1.3, -1.2], [0.5, 2.5], [0.5, 0.5]],
        goal: vec![[3.0, 3.0], [2.0, -1.0], [-1.0, 2.0]],
        rand: vec![[1.0, -2.0], [-3.0, 0.0], [0.2, 0.1]],
        low: vec![[1.0, 1.5], [2.2, 0.0], [0.5, 0.6]],
        high: vec![[4.0, 0.0], [0.0, 4.0], [1.0, 1.0]],
        tgt: vec![[1.5, 0.5], [1.0, 2.0], [0.7, 0.8]],
        act: vec![[0.5, -0.5], [1.0, 0.0], [-0.3, 0.9]],
        rew: vec![-1.0, 0.0, -1.0],
        mask: vec![1.0, 0.0, 1.0],
    }
}

fn t2<const W: usize>(rows: &[[f64; W]]) -> Tensor<2> {
    let v = rows
        .iter()
        .flat_map(|r| r.iter().map(|&x| x as f32))
        .collect();
    tensor2(v, [rows.len(), W], &default_device())
}

fn batch(r: &Rows) -> DeviceBatch {
    let d = default_device();
    DeviceBatch {
        size: B,
        obs: t2(&r.obs),
        next_obs: t2(&r.next),
        actions: t2(&r.act),
        value_goals: t2(&r.goal),
        rewards: tensor2(r.rew.iter().map(|&x| x as f32).collect(), [B, 1], &d),
        masks: tensor2(r.mask.iter().map(|&x| x as f32).collect(), [B, 1], &d),
        actor_goals: Some(t2(&r.high)),
        low_goals: Some(t2(&r.low)),
        high_goals: Some(t2(&r.high)),
        high_targets: Some(t2(&r.tgt)),
        random_goals: Some(t2(&r.rand)),
    }
}

fn metric(out: &LossOut, name: &str) -> f64 {
    scalar(
        out.metrics
            .iter()
            .find(|(n, _)| *n == name)
            .unwrap_or_else(|| panic!("metric {name}"))
            .1
            .clone(),
    ) as f64
}

fn cat(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().chain(b).copied().collect()
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn expectile_w(adv: f64, k: f64) -> f64 {
    if adv >= 0.0 { k } else { 1.0 - k }
}

fn awr(adv: &[f64], alpha: f64, normalize_adv: bool) -> Vec<f64> {
    let e: Vec<f64> = adv.iter().map(|a| (alpha * a).exp().min(100.0)).collect();
    if normalize_adv {
        let m = mean(&e) + 1e-3;
        e.iter().map(|v| v / m).collect()
    } else {
        e
    }
}

/// Online params with a scaled phi_S head (so continuity terms are active) and targets from
/// another seed (so a mix-up of online and target parameters shows).
fn lavl_state(agent: &Agent) -> (Vec<Tensor<2>>, Vec<Tensor<2>>) {
    let d = default_device();
    let mut params = TrainState::new(agent, &d).params;
    let vs = agent
        .layout
        .nets
        .iter()
        .find(|n| n.id == NetId::Runtime(Net::ValueState))
        .unwrap();
    let last_w = vs.offset + 2 * (vs.num_layers() - 1) + 2 * (vs.num_layers() - 1);
    params[last_w] = params[last_w].clone().mul_scalar(100.0);
    let mut other_cfg = agent.config.clone();
    other_cfg.seed = 99;
    let other = Agent::new(other_cfg, OD, AD);
    let target = other.initial_targets(&TrainState::new(&other, &d).params);
    (params, target)
}

/// `normalize(g - s)`: the xy-direction subgoal of a state and a goal (both 2-d here: all xy).
fn direction(s: &[f64], g: &[f64]) -> Vec<f64> {
    normalize(&g.iter().zip(s).map(|(g, s)| g - s).collect::<Vec<_>>())
}

/// Configures `subgoals`; with xy-direction subgoals, phi is made 3 wide (the policy's subgoal
/// stays 2) and the actor-gradient flags are set, which must then have no effect.
fn with_subgoals(mut c: Config, subgoals: SubgoalSpace) -> Config {
    c.subgoals = subgoals;
    if subgoals == SubgoalSpace::XyDirection {
        c.subgoal_dim = 3;
        c.high_actor_rep_grad = true;
        c.low_actor_rep_grad = true;
    }
    c
}

fn check_lavl(continuity: Continuity, high_alpha: f64, normalize_adv: bool, sub: SubgoalSpace) {
    let mut c = with_subgoals(tiny_config(AgentKind::Lavl), sub);
    let xy = sub == SubgoalSpace::XyDirection;
    c.continuity = continuity;
    c.high_alpha = high_alpha;
    c.normalize_adv = normalize_adv;
    c.smoothness_weight = 10.0;
    c.discount = 0.95;
    let agent = Agent::new(c.clone(), OD, AD);
    let (params, target) = lavl_state(&agent);
    let ema_v = -7.0;
    let r = rows();
    let out = loss_of(&agent, &params, &target, ema_v, &r);

    let l = &agent.layout;
    let tl = &agent.target_layout;
    let rep = ref_net(l, &params, NetId::Runtime(Net::Rep));
    let vs = ref_net(l, &params, NetId::Runtime(Net::ValueState));
    let vg = ref_net(l, &params, NetId::Runtime(Net::ValueGoal));
    let t_rep = ref_net(tl, &target, NetId::Runtime(Net::Rep));
    let t_vs = ref_net(tl, &target, NetId::Runtime(Net::ValueState));
    let t_vg = ref_net(tl, &target, NetId::Runtime(Net::ValueGoal));
    let hi = ref_net(l, &params, NetId::Runtime(Net::HighActor));
    let lo = ref_net(l, &params, NetId::Runtime(Net::LowActor));
    let value = |vs: &[RefLayer], vg: &[RefLayer], rep: &[RefLayer], s: &[f64], g: &[f64]| {
        let a = ref_mlp(vs, s);
        let b = ref_mlp(vg, &normalize(&ref_mlp(rep, g)));
        -(a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() + 1e-6).sqrt()
    };
    let v = |s: &[f64], g: &[f64]| value(&vs, &vg, &rep, s, g);
    let vt = |s: &[f64], g: &[f64]| value(&t_vs, &t_vg, &t_rep, s, g);

    let mut ivl = Vec::new();
    let mut vs_batch = Vec::new();
    for i in 0..B {
        let q = r.rew[i] + c.discount * r.mask[i] * vt(&r.next[i], &r.goal[i]);
        let adv = q - vt(&r.obs[i], &r.goal[i]);
        let vi = v(&r.obs[i], &r.goal[i]);
        vs_batch.push(vi);
        ivl.push(expectile_w(adv, c.expectile) * (q - vi).powi(2));
    }
    let ivl = mean(&ivl);
    let delta = match continuity {
        Continuity::Official => 1.0 - (1.0 - c.discount) * ema_v,
        Continuity::Paper => 1.0 + (1.0 - c.discount) * mean(&vs_batch).abs(),
    };
    let pen: Vec<f64> = (0..B)
        .map(|i| {
            let d = v(&r.next[i], &r.rand[i]) - v(&r.obs[i], &r.rand[i]);
            let x = d * d - delta * delta;
            match continuity {
                Continuity::Official => 0.1 * (1.0 + (10.0 * x).exp()).ln(),
                Continuity::Paper => x.max(0.0),
            }
        })
        .collect();
    let pen = mean(&pen);
    assert!(
        pen > 1e-3,
        "continuity term inactive in the test batch ({pen})"
    );
    let adv_h: Vec<f64> = (0..B)
        .map(|i| v(&r.tgt[i], &r.high[i]) - v(&r.obs[i], &r.high[i]))
        .collect();
    let adv_l: Vec<f64> = (0..B)
        .map(|i| v(&r.next[i], &r.low[i]) - v(&r.obs[i], &r.low[i]))
        .collect();
    if high_alpha > 100.0 {
        assert!(
            adv_h.iter().any(|a| a * high_alpha > 100f64.ln()),
            "clip not exercised: {adv_h:?}"
        );
    }
    let e_h = awr(&adv_h, c.high_alpha, normalize_adv);
    let e_l = awr(&adv_l, c.low_alpha, normalize_adv);
    let high: f64 = -mean(
        &(0..B)
            .map(|i| {
                let m = ref_mlp(&hi, &cat(&r.obs[i], &r.high[i]));
                let target = if xy {
                    direction(&r.obs[i], &r.tgt[i])
                } else {
                    normalize(&ref_mlp(&rep, &r.tgt[i]))
                };
                e_h[i] * log_prob(&m, &target)
            })
            .collect::<Vec<_>>(),
    );
    let low: f64 = -mean(
        &(0..B)
            .map(|i| {
                let w = if xy {
                    direction(&r.obs[i], &r.low[i])
                } else {
                    normalize(&ref_mlp(&rep, &r.low[i]))
                };
                let m = ref_mlp(&lo, &cat(&r.obs[i], &w));
                e_l[i] * log_prob(&m, &r.act[i])
            })
            .collect::<Vec<_>>(),
    );
    let tol = 2e-4;
    assert_close("value/ivl_loss", metric(&out, "value/ivl_loss"), ivl, tol);
    assert_close("value/delta", metric(&out, "value/delta"), delta, tol);
    assert_close(
        "value/continuity_loss",
        metric(&out, "value/continuity_loss"),
        pen,
        tol,
    );
    assert_close(
        "value/loss",
        metric(&out, "value/loss"),
        ivl + 10.0 * pen,
        tol,
    );
    assert_close(
        "value/v_mean",
        metric(&out, "value/v_mean"),
        mean(&vs_batch),
        tol,
    );
    assert_close(
        "high_actor/adv_mean",
        metric(&out, "high_actor/adv_mean"),
        mean(&adv_h),
        tol,
    );
    assert_close(
        "low_actor/adv_mean",
        metric(&out, "low_actor/adv_mean"),
        mean(&adv_l),
        tol,
    );
    assert_close(
        "high_actor/loss",
        metric(&out, "high_actor/loss"),
        high,
        tol,
    );
    assert_close("low_actor/loss", metric(&out, "low_actor/loss"), low, tol);
    assert_close(
        "total_loss",
        metric(&out, "total_loss"),
        ivl + 10.0 * pen + high + low,
        tol,
    );
}

#[test]
fn lavl_losses_official_form() {
    check_lavl(
        Continuity::Official,
        3.0,
        true,
        SubgoalSpace::Representation,
    );
}

#[test]
fn lavl_losses_paper_form_with_clipped_advantages() {
    // alpha 400 pushes exp(alpha A) past the clip at 100 for positive advantages.
    check_lavl(
        Continuity::Paper,
        400.0,
        false,
        SubgoalSpace::Representation,
    );
}

#[test]
fn lavl_losses_with_xy_direction_subgoals() {
    check_lavl(Continuity::Official, 3.0, true, SubgoalSpace::XyDirection);
}

/// A reference value head `(head, s, g) -> V`.
type HeadValue<'a> = dyn Fn(usize, &[f64], &[f64]) -> f64 + 'a;

/// Reference two-head value: `heads(input(s, g))`.
fn two_head_loss(c: &Config, r: &Rows, v: &HeadValue<'_>, vt: &HeadValue<'_>) -> f64 {
    let mut total = 0.0;
    for head in 0..2 {
        let mut terms = Vec::new();
        for i in 0..B {
            let n1 = vt(0, &r.next[i], &r.goal[i]);
            let n2 = vt(1, &r.next[i], &r.goal[i]);
            let q = r.rew[i] + c.discount * r.mask[i] * n1.min(n2);
            let vt_s = (vt(0, &r.obs[i], &r.goal[i]) + vt(1, &r.obs[i], &r.goal[i])) / 2.0;
            let adv = q - vt_s;
            let qh = r.rew[i] + c.discount * r.mask[i] * if head == 0 { n1 } else { n2 };
            terms.push(
                expectile_w(adv, c.expectile) * (qh - v(head, &r.obs[i], &r.goal[i])).powi(2),
            );
        }
        total += mean(&terms);
    }
    total
}

/// A baseline agent's parameters, and targets that differ from them (initialised from
/// `target_seed`), so that the losses tell online and target networks apart.
fn baseline_state(c: &Config, target_seed: u64) -> (Agent, Vec<Tensor<2>>, Vec<Tensor<2>>) {
    let agent = Agent::new(c.clone(), OD, AD);
    let d = default_device();
    let params = TrainState::new(&agent, &d).params;
    let mut oc = c.clone();
    oc.seed = target_seed;
    let other = Agent::new(oc, OD, AD);
    let target = other.initial_targets(&TrainState::new(&other, &d).params);
    (agent, params, target)
}

/// The agent's losses on the fixed batch `r` (online parameters for both online arguments).
fn loss_of(
    agent: &Agent,
    params: &[Tensor<2>],
    target: &[Tensor<2>],
    ema_v: f64,
    r: &Rows,
) -> LossOut {
    let ema = Tensor::from_floats([ema_v as f32], &default_device());
    agent.loss(params, params, target, &ema, &batch(r))
}

#[test]
fn gcbc_losses() {
    // OGBench's GCBC: -mean log N(a; actor(s, g_actor), I), no value, no target.
    let c = tiny_config(AgentKind::Gcbc);
    let (agent, params, target) = baseline_state(&c, 5);
    assert!(target.is_empty(), "GCBC has no EMA targets");
    let r = rows();
    let out = loss_of(&agent, &params, &target, 0.0, &r);
    let actor = ref_net(&agent.layout, &params, NetId::Runtime(Net::Actor));
    let means: Vec<Vec<f64>> = (0..B)
        .map(|i| ref_mlp(&actor, &cat(&r.obs[i], &r.high[i])))
        .collect();
    let log_p = mean(
        &(0..B)
            .map(|i| log_prob(&means[i], &r.act[i]))
            .collect::<Vec<_>>(),
    );
    let mse = mean(
        &(0..B)
            .flat_map(|i| means[i].iter().zip(&r.act[i]).map(|(m, a)| (m - a).powi(2)))
            .collect::<Vec<_>>(),
    );
    assert_close("actor/loss", metric(&out, "actor/loss"), -log_p, 2e-4);
    assert_close(
        "actor/bc_log_prob",
        metric(&out, "actor/bc_log_prob"),
        log_p,
        2e-4,
    );
    assert_close("actor/mse", metric(&out, "actor/mse"), mse, 2e-4);
    assert_close("total_loss", metric(&out, "total_loss"), -log_p, 2e-4);
    assert_eq!(agent.layout.nets.len(), 1, "one actor and nothing else");
}

#[test]
fn gcivl_losses() {
    let c = tiny_config(AgentKind::Gcivl);
    let (agent, params, target) = baseline_state(&c, 3);
    let r = rows();
    let out = loss_of(&agent, &params, &target, 0.0, &r);
    let heads = [
        ref_net(&agent.layout, &params, NetId::TrainOnly("value.0")),
        ref_net(&agent.layout, &params, NetId::TrainOnly("value.1")),
    ];
    let t_heads = [
        ref_net(&agent.target_layout, &target, NetId::TrainOnly("value.0")),
        ref_net(&agent.target_layout, &target, NetId::TrainOnly("value.1")),
    ];
    let v = |h: usize, s: &[f64], g: &[f64]| ref_mlp(&heads[h], &cat(s, g))[0];
    let vt = |h: usize, s: &[f64], g: &[f64]| ref_mlp(&t_heads[h], &cat(s, g))[0];
    let value_loss = two_head_loss(&c, &r, &v, &vt);
    let actor = ref_net(&agent.layout, &params, NetId::Runtime(Net::Actor));
    let vm = |s: &[f64], g: &[f64]| (v(0, s, g) + v(1, s, g)) / 2.0;
    let adv: Vec<f64> = (0..B)
        .map(|i| vm(&r.next[i], &r.high[i]) - vm(&r.obs[i], &r.high[i]))
        .collect();
    let e = awr(&adv, c.alpha, false);
    let actor_loss = -mean(
        &(0..B)
            .map(|i| e[i] * log_prob(&ref_mlp(&actor, &cat(&r.obs[i], &r.high[i])), &r.act[i]))
            .collect::<Vec<_>>(),
    );
    assert_close("value/loss", metric(&out, "value/loss"), value_loss, 2e-4);
    assert_close(
        "actor/adv_mean",
        metric(&out, "actor/adv_mean"),
        mean(&adv),
        2e-4,
    );
    assert_close("actor/loss", metric(&out, "actor/loss"), actor_loss, 2e-4);
    assert_close(
        "total_loss",
        metric(&out, "total_loss"),
        value_loss + actor_loss,
        2e-4,
    );
}

#[test]
fn hiql_losses() {
    check_hiql(SubgoalSpace::Representation);
}

#[test]
fn hiql_losses_with_xy_direction_subgoals() {
    check_hiql(SubgoalSpace::XyDirection);
}

fn check_hiql(sub: SubgoalSpace) {
    let c = with_subgoals(tiny_config(AgentKind::Hiql), sub);
    let xy = sub == SubgoalSpace::XyDirection;
    let (agent, params, target) = baseline_state(&c, 4);
    let r = rows();
    let out = loss_of(&agent, &params, &target, 0.0, &r);
    let l = &agent.layout;
    let goal_rep = ref_net(l, &params, NetId::TrainOnly("goal_rep"));
    let heads = [
        ref_net(l, &params, NetId::TrainOnly("value.0")),
        ref_net(l, &params, NetId::TrainOnly("value.1")),
    ];
    let t_heads = [
        ref_net(&agent.target_layout, &target, NetId::TrainOnly("value.0")),
        ref_net(&agent.target_layout, &target, NetId::TrainOnly("value.1")),
    ];
    let phi = |s: &[f64], g: &[f64]| normalize(&ref_mlp(&goal_rep, &cat(s, g)));
    let sub_of = |s: &[f64], g: &[f64]| if xy { direction(s, g) } else { phi(s, g) };
    // The target heads use the current (online) goal representation, as OGBench's HIQL does.
    let v = |h: usize, s: &[f64], g: &[f64]| ref_mlp(&heads[h], &cat(s, &phi(s, g)))[0];
    let vt = |h: usize, s: &[f64], g: &[f64]| ref_mlp(&t_heads[h], &cat(s, &phi(s, g)))[0];
    let value_loss = two_head_loss(&c, &r, &v, &vt);
    let vm = |s: &[f64], g: &[f64]| (v(0, s, g) + v(1, s, g)) / 2.0;
    let adv_l: Vec<f64> = (0..B)
        .map(|i| vm(&r.next[i], &r.low[i]) - vm(&r.obs[i], &r.low[i]))
        .collect();
    let adv_h: Vec<f64> = (0..B)
        .map(|i| vm(&r.tgt[i], &r.high[i]) - vm(&r.obs[i], &r.high[i]))
        .collect();
    let e_l = awr(&adv_l, c.low_alpha, false);
    let e_h = awr(&adv_h, c.high_alpha, false);
    let lo = ref_net(l, &params, NetId::Runtime(Net::LowActor));
    let hi = ref_net(l, &params, NetId::Runtime(Net::HighActor));
    let low = -mean(
        &(0..B)
            .map(|i| {
                e_l[i]
                    * log_prob(
                        &ref_mlp(&lo, &cat(&r.obs[i], &sub_of(&r.obs[i], &r.low[i]))),
                        &r.act[i],
                    )
            })
            .collect::<Vec<_>>(),
    );
    let high = -mean(
        &(0..B)
            .map(|i| {
                e_h[i]
                    * log_prob(
                        &ref_mlp(&hi, &cat(&r.obs[i], &r.high[i])),
                        &sub_of(&r.obs[i], &r.tgt[i]),
                    )
            })
            .collect::<Vec<_>>(),
    );
    assert_close("value/loss", metric(&out, "value/loss"), value_loss, 2e-4);
    assert_close("low_actor/loss", metric(&out, "low_actor/loss"), low, 2e-4);
    assert_close(
        "high_actor/loss",
        metric(&out, "high_actor/loss"),
        high,
        2e-4,
    );
    assert_close(
        "total_loss",
        metric(&out, "total_loss"),
        value_loss + low + high,
        2e-4,
    );
}
