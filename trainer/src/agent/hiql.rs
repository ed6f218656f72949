//! HIQL as OGBench implements it (docs/ogbench.md 4.4): a state-dependent goal representation
//! `phi([s; g])`, a two-head IVL value on `[s; phi]`, and hierarchical AWR actors.

use burn::tensor::Tensor;

use super::*;

/// This agent's entry in the agent table (`add_nets`, its loss, its value).
pub(super) const PARTS: Parts = (add_nets, Agent::hiql_loss, Some(Agent::hiql_value));

/// HIQL's networks after the shared actors: `goal_rep`, two value heads, and the heads' targets.
pub(super) fn add_nets(b: &mut NetsBuilder<'_>) {
    let c = b.c;
    let id = NetId::TrainOnly("goal_rep");
    b.nets.goal_rep = b.value_mlp(id, b.obs_dim + b.goal_dim, c.subgoal_dim);
    b.two_value_heads(b.obs_dim + c.subgoal_dim);
}

impl Agent {
    /// HIQL's V: the mean of its two heads on `[s; phi([s; g])]`.
    pub(super) fn hiql_value(
        &self,
        params: &[Tensor<2>],
        obs: Tensor<2>,
        goals: Tensor<2>,
    ) -> Tensor<2> {
        let goal_rep = &self.layout.nets[self.nets.goal_rep];
        let rep = length_normalize(goal_rep.forward(params, cat1(obs.clone(), goals)));
        self.mean_of_heads(params, cat1(obs, rep))
    }

    pub(super) fn hiql_loss(&self, x: LossInputs<'_>) -> LossOut {
        self.hiql_loss_with(x, None)
    }

    /// HIQL's loss, its high actor weighted by `high_adv` when given (LAVL-HV's advantages of
    /// its own high value) instead of by HIQL's value.
    pub(super) fn hiql_loss_with(&self, x: LossInputs<'_>, high_adv: Option<Tensor<2>>) -> LossOut {
        let LossInputs {
            online,
            plain,
            target,
            batch,
            ..
        } = x;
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

        let va = split0(self.mean_of_heads(plain, adv_in), b, 4);
        let adv_low = va[0].clone() - va[1].clone();
        let adv_high = high_adv.unwrap_or_else(|| va[2].clone() - va[3].clone());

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
}
