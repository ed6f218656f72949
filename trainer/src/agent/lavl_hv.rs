//! LAVL-HV, the LAVL paper's hierarchical-value ablation (its appendix "LAVL-HV", docs/lavl.md
//! 12): HIQL (goal representation `phi([s; g])`, a two-head IVL low value, hierarchical AWR
//! actors) whose high actor takes its advantages from a separate high value of LAVL's form,
//! `V^h(s, g) = -||phi_S(s) - phi_G(g)||`, trained by LAVL's value loss (expectile TD and the
//! continuity regulariser).

use burn::tensor::Tensor;

use super::*;

const HIGH_STATE: NetId = NetId::TrainOnly("high_value.state");
const HIGH_GOAL: NetId = NetId::TrainOnly("high_value.goal");

/// This agent's entry in the agent table (`add_nets`, its loss, its value).
pub(super) const PARTS: Parts = (add_nets, Agent::lavl_hv_loss, Some(Agent::lavl_hv_value));

/// HIQL's networks, then the high value's encoders `phi_S`, `phi_G`, and their targets.
pub(super) fn add_nets(b: &mut NetsBuilder<'_>) {
    hiql::add_nets(b);
    let latent = b.c.latent_dim;
    let state = b.value_mlp(HIGH_STATE, b.obs_dim, latent);
    let goal = b.value_mlp(HIGH_GOAL, b.goal_dim, latent);
    b.targets.extend([state, goal]);
}

impl Agent {
    /// V^h(s, g) of the parameter set `set`.
    fn high_value(&self, set: Set, p: &[Tensor<2>], obs: Tensor<2>, goals: Tensor<2>) -> Tensor<2> {
        let enc = |id| self.net(set, self.index_of(id));
        lan_value(
            enc(HIGH_STATE).forward(p, obs),
            enc(HIGH_GOAL).forward(p, goals),
        )
    }

    /// LAVL-HV's value: its high value V^h (the LAN one, which the high actor follows).
    pub(super) fn lavl_hv_value(
        &self,
        params: &[Tensor<2>],
        obs: Tensor<2>,
        goals: Tensor<2>,
    ) -> Tensor<2> {
        self.high_value(Set::Online, params, obs, goals)
    }

    pub(super) fn lavl_hv_loss(&self, x: LossInputs<'_>) -> LossOut {
        let LossInputs {
            online,
            plain,
            target,
            ema_v,
            batch,
        } = x;
        let c = &self.config;
        let (on, tg) = (Set::Online, Set::Target);
        let (s, s_n) = (batch.obs.clone(), batch.next_obs.clone());
        let g = batch.value_goals.clone();
        let random_goals = req(&batch.random_goals, "random_goals");
        let high_goals = req(&batch.high_goals, "high_goals");
        let high_targets = req(&batch.high_targets, "high_targets");

        // The high value by LAVL's expectile TD on its targets, plus continuity.
        let v = self.high_value(on, online, s.clone(), g.clone());
        let vt_s = self.high_value(tg, target, s.clone(), g.clone());
        let vt_n = self.high_value(tg, target, s_n.clone(), g);
        let ivl = expectile_td(v.clone(), vt_s, vt_n, batch, c);
        let v_rand_s = self.high_value(on, online, s.clone(), random_goals.clone());
        let v_rand_n = self.high_value(on, online, s_n, random_goals);
        let v_plain = v.inner();
        let v_mean = v_plain.clone().mean();
        let (continuity, delta) = self.continuity(ema_v, &v_mean, v_rand_n, v_rand_s);
        let high_value_loss = ivl.clone() + continuity.clone().mul_scalar(c.smoothness_weight);

        // The high actor's advantages from the (gradient-stopped) high value.
        let adv_high = self.high_value(on, plain, high_targets, high_goals.clone())
            - self.high_value(on, plain, s, high_goals);
        let hiql = self.hiql_loss_with(x, Some(adv_high));

        let total = hiql.total + high_value_loss.clone();
        let mut metrics = vec![
            ("total_loss", total.clone().inner()),
            ("high_value/loss", high_value_loss.inner()),
            ("high_value/ivl_loss", ivl.inner()),
            ("high_value/continuity_loss", continuity.inner()),
            ("high_value/delta", delta),
            ("high_value/ema_v", ema_v.clone()),
        ];
        let [m, sd, lo, hi] = mean_std_min_max(&v_plain);
        metrics.extend([
            ("high_value/v_mean", m),
            ("high_value/v_std", sd),
            ("high_value/v_min", lo),
            ("high_value/v_max", hi),
        ]);
        metrics.extend(hiql.metrics.into_iter().filter(|(k, _)| *k != "total_loss"));
        LossOut {
            total,
            metrics,
            v_mean,
        }
    }
}
