//! Every loss term against an independent f64 re-computation on a tiny fixed batch.

mod common;

use burn::tensor::Tensor;
use common::{RefLayer, assert_close, log_prob, normalize, ref_mlp, union_length};
use lavl_runtime::names::Net;
use lavl_trainer::agent::{Agent, DeviceBatch, LossOut};
use lavl_trainer::checkpoint::TrainState;
use lavl_trainer::config::{AgentKind, Config, Continuity, SubgoalSpace};
use lavl_trainer::nn::{Layout, NetId, grads_of, scalar, tensor2, to_vec, with_grad};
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
    check_hiql(AgentKind::Hiql, SubgoalSpace::Representation);
}

#[test]
fn hiql_losses_with_xy_direction_subgoals() {
    check_hiql(AgentKind::Hiql, SubgoalSpace::XyDirection);
}

#[test]
fn lavl_hv_losses() {
    check_hiql(AgentKind::LavlHv, SubgoalSpace::Representation);
}

/// HIQL's losses; for LAVL-HV, HIQL's with the high actor's advantages from the separate LAN
/// high value `-||phi_S(s) - phi_G(g)||`, itself trained by LAVL's expectile TD and continuity.
fn check_hiql(kind: AgentKind, sub: SubgoalSpace) {
    let mut c = with_subgoals(tiny_config(kind), sub);
    let hv = kind == AgentKind::LavlHv;
    c.discount = 0.95;
    let xy = sub == SubgoalSpace::XyDirection;
    let (agent, mut params, target) = baseline_state(&c, 4);
    let ema_v = -7.0;
    if hv {
        // A scaled phi_S head, so that the continuity term is active.
        let id = NetId::TrainOnly("high_value.state");
        edit_last_layer(&agent, &mut params, id, 100.0, None);
    }
    let r = rows();
    let out = loss_of(&agent, &params, &target, ema_v, &r);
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
    let adv_h: Vec<f64> = if hv {
        let high_value = check_high_value(&agent, &params, &target, ema_v, &r, &out);
        (0..B)
            .map(|i| high_value(&r.tgt[i], &r.high[i]) - high_value(&r.obs[i], &r.high[i]))
            .collect()
    } else {
        (0..B)
            .map(|i| vm(&r.tgt[i], &r.high[i]) - vm(&r.obs[i], &r.high[i]))
            .collect()
    };
    assert_close(
        "high_actor/adv_mean",
        metric(&out, "high_actor/adv_mean"),
        mean(&adv_h),
        2e-4,
    );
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
    let high_value_loss = if hv {
        metric(&out, "high_value/loss")
    } else {
        0.0
    };
    assert_close(
        "total_loss",
        metric(&out, "total_loss"),
        value_loss + low + high + high_value_loss,
        2e-4,
    );
}

/// Checks LAVL-HV's high-value losses against f64 and returns its online high value.
fn check_high_value<'a>(
    agent: &Agent,
    params: &'a [Tensor<2>],
    target: &'a [Tensor<2>],
    ema_v: f64,
    r: &Rows,
    out: &LossOut,
) -> impl Fn(&[f64], &[f64]) -> f64 + use<'a> {
    let c = &agent.config;
    let (l, tl) = (&agent.layout, &agent.target_layout);
    let (st, gl) = (
        NetId::TrainOnly("high_value.state"),
        NetId::TrainOnly("high_value.goal"),
    );
    let lan = |vs: Vec<RefLayer>, vg: Vec<RefLayer>| {
        move |s: &[f64], g: &[f64]| {
            let (a, b) = (ref_mlp(&vs, s), ref_mlp(&vg, g));
            -(a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() + 1e-6).sqrt()
        }
    };
    let v = lan(ref_net(l, params, st), ref_net(l, params, gl));
    let vt = lan(ref_net(tl, target, st), ref_net(tl, target, gl));
    let mut ivl = Vec::new();
    let mut pen = Vec::new();
    let delta = 1.0 - (1.0 - c.discount) * ema_v;
    for i in 0..B {
        let q = r.rew[i] + c.discount * r.mask[i] * vt(&r.next[i], &r.goal[i]);
        let adv = q - vt(&r.obs[i], &r.goal[i]);
        ivl.push(expectile_w(adv, c.expectile) * (q - v(&r.obs[i], &r.goal[i])).powi(2));
        let d = v(&r.next[i], &r.rand[i]) - v(&r.obs[i], &r.rand[i]);
        pen.push(0.1 * (1.0 + (10.0 * (d * d - delta * delta)).exp()).ln());
    }
    let (ivl, pen) = (mean(&ivl), mean(&pen));
    assert!(
        pen > 1e-3,
        "continuity term inactive in the test batch ({pen})"
    );
    let tol = 2e-4;
    assert_close(
        "high_value/ivl_loss",
        metric(out, "high_value/ivl_loss"),
        ivl,
        tol,
    );
    assert_close(
        "high_value/continuity_loss",
        metric(out, "high_value/continuity_loss"),
        pen,
        tol,
    );
    assert_close(
        "high_value/loss",
        metric(out, "high_value/loss"),
        ivl + c.smoothness_weight * pen,
        tol,
    );
    v
}

/// Sets the bias of the last layer of network `id` (the actor's, to push a mean past the action
/// bounds so that DDPG's clip is exercised) or scales its last weights by `scale`.
fn edit_last_layer(
    agent: &Agent,
    params: &mut [Tensor<2>],
    id: NetId,
    scale: f64,
    bias: Option<&[f32]>,
) {
    let net = agent.layout.nets.iter().find(|n| n.id == id).unwrap();
    let layers = net.num_layers();
    let ln = if net.layer_norm { 2 } else { 0 };
    let last_w = net.offset + (2 + ln) * (layers - 1);
    params[last_w] = params[last_w].clone().mul_scalar(scale);
    if let Some(b) = bias {
        params[last_w + 1] = tensor2(b.to_vec(), [1, b.len()], &default_device());
    }
}

/// Sets a `[1, 1]` parameter (a logit, a log multiplier).
fn set_scalar(agent: &Agent, params: &mut [Tensor<2>], id: NetId, v: f32) {
    let net = agent.layout.nets.iter().find(|n| n.id == id).unwrap();
    params[net.offset] = tensor2(vec![v], [1, 1], &default_device());
}

/// OGBench's DDPG+BC actor loss in f64, given the actor's means and the critic `q(i, action)`:
/// `(loss, q_loss, bc_loss, mean Q)` (q_loss alone is +-1 when all Q share a sign, so the mean
/// of Q is what tells the clipped action apart). Asserts that the clip to [-1, 1] is exercised.
fn ddpg_bc(
    alpha: f64,
    means: &[Vec<f64>],
    r: &Rows,
    q: &dyn Fn(usize, &[f64]) -> f64,
) -> (f64, f64, f64, f64) {
    assert!(
        means.iter().flatten().any(|m| m.abs() > 1.0),
        "the clip is not exercised: {means:?}"
    );
    let qs: Vec<f64> = (0..B)
        .map(|i| {
            let a: Vec<f64> = means[i].iter().map(|m| m.clamp(-1.0, 1.0)).collect();
            q(i, &a)
        })
        .collect();
    let abs_mean = mean(&qs.iter().map(|v| v.abs()).collect::<Vec<_>>());
    let q_loss = -mean(&qs) / (abs_mean + 1e-6);
    let bc = -alpha
        * mean(
            &(0..B)
                .map(|i| log_prob(&means[i], &r.act[i]))
                .collect::<Vec<_>>(),
        );
    (q_loss + bc, q_loss, bc, mean(&qs))
}

/// The flat actor's means on `[s; g_actor]` after its head bias is set to push one coordinate
/// past 1.
fn pushed_actor(agent: &Agent, params: &mut [Tensor<2>], r: &Rows) -> Vec<Vec<f64>> {
    let id = NetId::Runtime(Net::Actor);
    edit_last_layer(agent, params, id, 1.0, Some(&[1.5, -0.2]));
    let actor = ref_net(&agent.layout, params, id);
    (0..B)
        .map(|i| ref_mlp(&actor, &cat(&r.obs[i], &r.high[i])))
        .collect()
}

fn check_actor(out: &LossOut, want: (f64, f64, f64, f64)) {
    assert_close("actor/q_mean", metric(out, "actor/q_mean"), want.3, 2e-4);
    assert_close("actor/loss", metric(out, "actor/loss"), want.0, 2e-4);
    assert_close("actor/q_loss", metric(out, "actor/q_loss"), want.1, 2e-4);
    assert_close("actor/bc_loss", metric(out, "actor/bc_loss"), want.2, 2e-4);
}

#[test]
fn gciql_losses() {
    // OGBench's GCIQL: V by expectile on min of the target critic heads; both heads by TD on
    // V(s'); a DDPG+BC actor on min of the online heads.
    let c = tiny_config(AgentKind::Gciql);
    let (agent, mut params, target) = baseline_state(&c, 6);
    let r = rows();
    let means = pushed_actor(&agent, &mut params, &r);
    let out = loss_of(&agent, &params, &target, 0.0, &r);
    let (l, tl) = (&agent.layout, &agent.target_layout);
    let value = ref_net(l, &params, NetId::TrainOnly("value"));
    let heads = ["critic.0", "critic.1"].map(|n| ref_net(l, &params, NetId::TrainOnly(n)));
    let t_heads = ["critic.0", "critic.1"].map(|n| ref_net(tl, &target, NetId::TrainOnly(n)));
    let v = |s: &[f64], g: &[f64]| ref_mlp(&value, &cat(s, g))[0];
    let q = |h: &[Vec<RefLayer>; 2], k: usize, s: &[f64], g: &[f64], a: &[f64]| {
        ref_mlp(&h[k], &cat(&cat(s, g), a))[0]
    };
    let mut value_terms = Vec::new();
    let mut critic_terms = Vec::new();
    for i in 0..B {
        let (s, g, a) = (&r.obs[i], &r.goal[i], &r.act[i]);
        let qt = q(&t_heads, 0, s, g, a).min(q(&t_heads, 1, s, g, a));
        let d = qt - v(s, g);
        value_terms.push(expectile_w(d, c.expectile) * d * d);
        let y = r.rew[i] + c.discount * r.mask[i] * v(&r.next[i], g);
        critic_terms
            .push((q(&heads, 0, s, g, a) - y).powi(2) + (q(&heads, 1, s, g, a) - y).powi(2));
    }
    let (value_loss, critic_loss) = (mean(&value_terms), mean(&critic_terms));
    let actor = ddpg_bc(c.alpha, &means, &r, &|i, a| {
        q(&heads, 0, &r.obs[i], &r.high[i], a).min(q(&heads, 1, &r.obs[i], &r.high[i], a))
    });
    assert_close("value/loss", metric(&out, "value/loss"), value_loss, 2e-4);
    assert_close(
        "critic/loss",
        metric(&out, "critic/loss"),
        critic_loss,
        2e-4,
    );
    check_actor(&out, actor);
    assert_close(
        "total_loss",
        metric(&out, "total_loss"),
        value_loss + critic_loss + actor.0,
        2e-4,
    );
    assert_eq!(
        agent.target_layout.nets.len(),
        2,
        "targets of the two critic heads only"
    );
}

#[test]
fn crl_losses() {
    // OGBench's CRL: binary cross-entropy of the B x B logits phi([s_i; a_i]) . psi(g_j) /
    // sqrt(d), positives on the diagonal, averaged over both members; DDPG+BC on min Q.
    let c = tiny_config(AgentKind::Crl);
    let (agent, mut params, target) = baseline_state(&c, 6);
    assert!(target.is_empty(), "CRL has no EMA targets");
    let r = rows();
    let means = pushed_actor(&agent, &mut params, &r);
    // Larger logits, so that the loss is not near its value at zero logits.
    for e in ["critic.0.phi", "critic.1.phi"] {
        edit_last_layer(&agent, &mut params, NetId::TrainOnly(e), 4.0, None);
    }
    let out = loss_of(&agent, &params, &target, 0.0, &r);
    let l = &agent.layout;
    let phi = ["critic.0.phi", "critic.1.phi"].map(|n| ref_net(l, &params, NetId::TrainOnly(n)));
    let psi = ["critic.0.psi", "critic.1.psi"].map(|n| ref_net(l, &params, NetId::TrainOnly(n)));
    let scale = 1.0 / (c.latent_dim as f64).sqrt();
    let logit = |e: usize, s: &[f64], a: &[f64], g: &[f64]| {
        let (p, q) = (ref_mlp(&phi[e], &cat(s, a)), ref_mlp(&psi[e], g));
        p.iter().zip(&q).map(|(x, y)| x * y).sum::<f64>() * scale
    };
    let softplus = |x: f64| (1.0 + x.exp()).ln();
    let mut bce = Vec::new();
    let mut pos = Vec::new();
    for e in 0..2 {
        for i in 0..B {
            for j in 0..B {
                let z = logit(e, &r.obs[i], &r.act[i], &r.goal[j]);
                let label = if i == j { 1.0 } else { 0.0 };
                bce.push(softplus(z) - label * z);
                if i == j {
                    pos.push(z);
                }
            }
        }
    }
    let critic_loss = mean(&bce);
    assert!(
        (critic_loss - 2f64.ln()).abs() > 1e-2,
        "logits too small to tell the loss apart: {critic_loss}"
    );
    let actor = ddpg_bc(c.alpha, &means, &r, &|i, a| {
        logit(0, &r.obs[i], a, &r.high[i]).min(logit(1, &r.obs[i], a, &r.high[i]))
    });
    assert_close(
        "critic/loss",
        metric(&out, "critic/loss"),
        critic_loss,
        2e-4,
    );
    assert_close(
        "critic/logits_pos",
        metric(&out, "critic/logits_pos"),
        mean(&pos),
        2e-4,
    );
    check_actor(&out, actor);
    assert_close(
        "total_loss",
        metric(&out, "total_loss"),
        critic_loss + actor.0,
        2e-4,
    );
}

#[test]
fn qrl_losses() {
    // OGBench's QRL with IQE: d = alpha mean + (1 - alpha) max of the components' union lengths
    // on phi; 100 softplus(5 - d_neg / 100) + lambda relu(d_pos - 1)^2, lambda's own loss
    // lambda (eps - E relu(d_pos - 1)^2); latent dynamics by the symmetric distance; DDPG+BC on
    // Q = -d(phi(s) + f([phi(s); a]), phi(g)).
    let mut c = tiny_config(AgentKind::Qrl);
    c.latent_dim = 16;
    let (agent, mut params, target) = baseline_state(&c, 6);
    assert!(target.is_empty(), "QRL has no EMA targets");
    let r = rows();
    let means = pushed_actor(&agent, &mut params, &r);
    edit_last_layer(
        &agent,
        &mut params,
        NetId::TrainOnly("value.phi"),
        3.0,
        None,
    );
    let alpha = 0.75f64;
    set_scalar(
        &agent,
        &mut params,
        NetId::TrainOnly("value.alpha_logit"),
        3f32.ln(),
    );
    let lam = 2.0f64;
    set_scalar(
        &agent,
        &mut params,
        NetId::TrainOnly("lambda.log"),
        2f32.ln(),
    );
    let out = loss_of(&agent, &params, &target, 0.0, &r);
    let l = &agent.layout;
    let phi_net = ref_net(l, &params, NetId::TrainOnly("value.phi"));
    let dyn_net = ref_net(l, &params, NetId::TrainOnly("dynamics"));
    let phi = |x: &[f64]| ref_mlp(&phi_net, x);
    let dist = |x: &[f64], y: &[f64]| {
        let comps: Vec<f64> = x
            .chunks(8)
            .zip(y.chunks(8))
            .map(|(a, b)| union_length(a, b))
            .collect();
        alpha * mean(&comps) + (1.0 - alpha) * comps.iter().copied().fold(f64::MIN, f64::max)
    };
    let next = |p: &[f64], a: &[f64]| -> Vec<f64> {
        let f = ref_mlp(&dyn_net, &cat(p, a));
        p.iter().zip(&f).map(|(x, y)| x + y).collect()
    };
    let softplus = |x: f64| (1.0 + x.exp()).ln();
    let d_neg: Vec<f64> = (0..B)
        .map(|i| dist(&phi(&r.obs[i]), &phi(&r.goal[i])))
        .collect();
    let d_pos: Vec<f64> = (0..B)
        .map(|i| dist(&phi(&r.obs[i]), &phi(&r.next[i])))
        .collect();
    let d_neg_loss = mean(
        &d_neg
            .iter()
            .map(|d| 100.0 * softplus(5.0 - d / 100.0))
            .collect::<Vec<_>>(),
    );
    let d_pos_loss = mean(
        &d_pos
            .iter()
            .map(|d| (d - 1.0).max(0.0).powi(2))
            .collect::<Vec<_>>(),
    );
    assert!(
        d_pos_loss > 1e-3,
        "the constraint term is inactive: {d_pos:?}"
    );
    let value_loss = d_neg_loss + lam * d_pos_loss;
    let lam_loss = lam * (c.dual_margin - d_pos_loss);
    let dynamics: Vec<f64> = (0..B)
        .map(|i| {
            let (ps, pn) = (phi(&r.obs[i]), phi(&r.next[i]));
            let pred = next(&ps, &r.act[i]);
            (dist(&pn, &pred) + dist(&pred, &pn)) / 2.0
        })
        .collect();
    let dynamics_loss = mean(&dynamics);
    let actor = ddpg_bc(c.alpha, &means, &r, &|i, a| {
        -dist(&next(&phi(&r.obs[i]), a), &phi(&r.high[i]))
    });
    let tol = 2e-4;
    assert_close(
        "value/d_neg_loss",
        metric(&out, "value/d_neg_loss"),
        d_neg_loss,
        tol,
    );
    assert_close(
        "value/d_pos_loss",
        metric(&out, "value/d_pos_loss"),
        d_pos_loss,
        tol,
    );
    assert_close("value/loss", metric(&out, "value/loss"), value_loss, tol);
    assert_close(
        "value/lam_loss",
        metric(&out, "value/lam_loss"),
        lam_loss,
        tol,
    );
    assert_close("value/lam", metric(&out, "value/lam"), lam, tol);
    assert_close(
        "value/v_mean",
        metric(&out, "value/v_mean"),
        -mean(&d_neg),
        tol,
    );
    assert_close(
        "dynamics/loss",
        metric(&out, "dynamics/loss"),
        dynamics_loss,
        tol,
    );
    check_actor(&out, actor);
    assert_close(
        "total_loss",
        metric(&out, "total_loss"),
        value_loss + lam_loss + dynamics_loss + actor.0,
        tol,
    );
    // The value of the agent is -d.
    let v = agent
        .value(&params, t2(&r.obs), t2(&r.goal))
        .expect("QRL has a value");
    for (i, got) in to_vec(v).into_iter().enumerate() {
        assert_close("V = -d", got as f64, -d_neg[i], tol);
    }
}

/// The gradient of the total loss, leaf by leaf, as the trainer takes it.
fn total_grads(
    agent: &Agent,
    params: &[Tensor<2>],
    target: &[Tensor<2>],
    r: &Rows,
) -> Vec<Vec<f32>> {
    let leaves = with_grad(params);
    let ema = Tensor::from_floats([0.0f32], &default_device());
    let out = agent.loss(&leaves, params, target, &ema, &batch(r));
    let grads = out.total.backward();
    grads_of(&leaves, &grads).into_iter().map(to_vec).collect()
}

#[test]
fn ddpg_actors_do_not_move_the_critic() {
    // OGBench calls the critic inside the DDPG+BC loss without `grad_params`: the actor's
    // gradient reaches its own parameters only. So moving the actor leaves the gradient of every
    // other network unchanged, and the actor's gradient is not zero.
    for kind in [AgentKind::Gciql, AgentKind::Crl, AgentKind::Qrl] {
        let mut c = tiny_config(kind);
        c.latent_dim = 16;
        let (agent, mut params, target) = baseline_state(&c, 6);
        let r = rows();
        let before = total_grads(&agent, &params, &target, &r);
        edit_last_layer(
            &agent,
            &mut params,
            NetId::Runtime(Net::Actor),
            30.0,
            Some(&[0.4, -0.3]),
        );
        let after = total_grads(&agent, &params, &target, &r);
        let actor = agent
            .layout
            .nets
            .iter()
            .find(|n| n.id == NetId::Runtime(Net::Actor))
            .unwrap();
        let actor_tensors = actor.offset..actor.offset + actor.num_tensors();
        for (k, (b, a)) in before.iter().zip(&after).enumerate() {
            if actor_tensors.contains(&k) {
                assert!(
                    a.iter().any(|v| *v != 0.0),
                    "{kind:?}: actor tensor {k} has no gradient"
                );
            } else {
                assert_eq!(
                    b, a,
                    "{kind:?}: tensor {k} outside the actor moved with the actor"
                );
            }
        }
    }
}
