//! GCIVL as OGBench implements it (docs/ogbench.md 4.3): a flat actor by AWR on a two-head
//! IVL value of `[s; g]`.

use burn::tensor::Tensor;

use super::*;

/// This agent's entry in the agent table (`add_nets`, its loss, its value).
pub(super) const PARTS: Parts = (add_nets, Agent::gcivl_loss, Some(Agent::gcivl_value));

/// GCIVL's networks: its flat actor, two value heads, and the heads' targets.
pub(super) fn add_nets(b: &mut NetsBuilder<'_>) {
    b.flat_actor();
    b.two_value_heads(b.obs_dim + b.goal_dim);
}

impl Agent {
    /// GCIVL's V: the mean of its two heads on `[s; g]`.
    pub(super) fn gcivl_value(
        &self,
        params: &[Tensor<2>],
        obs: Tensor<2>,
        goals: Tensor<2>,
    ) -> Tensor<2> {
        self.mean_of_heads(params, cat1(obs, goals))
    }

    pub(super) fn gcivl_loss(&self, x: LossInputs<'_>) -> LossOut {
        let LossInputs {
            online,
            plain,
            target,
            batch,
            ..
        } = x;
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
        let va = split0(self.mean_of_heads(plain, a_in), b, 2);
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
}
