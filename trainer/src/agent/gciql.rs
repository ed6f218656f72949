//! GCIQL as OGBench implements it (`impls/agents/gciql.py`, docs/ogbench.md 4.8): IQL's V by
//! expectile regression on the target critic, a two-head critic Q(s, g, a) by TD on V, and a
//! DDPG+BC flat actor on the critic.

use burn::tensor::Tensor;

use super::*;

const VALUE: NetId = NetId::TrainOnly("value");
const CRITIC: [NetId; 2] = [NetId::TrainOnly("critic.0"), NetId::TrainOnly("critic.1")];

/// This agent's entry in the agent table (`add_nets`, its loss, its value).
pub(super) const PARTS: Parts = (add_nets, Agent::gciql_loss, Some(Agent::gciql_value));

/// GCIQL's networks: the flat actor, V on `[s; g]`, the two critic heads on `[s; g; a]` and the
/// heads' targets.
pub(super) fn add_nets(b: &mut NetsBuilder<'_>) {
    b.flat_actor();
    let input = b.obs_dim + b.goal_dim;
    b.value_mlp(VALUE, input, 1);
    for id in CRITIC {
        let head = b.value_mlp(id, input + b.action_dim, 1);
        b.targets.push(head);
    }
}

impl Agent {
    /// GCIQL's V(s, g).
    pub(super) fn gciql_value(
        &self,
        params: &[Tensor<2>],
        obs: Tensor<2>,
        goals: Tensor<2>,
    ) -> Tensor<2> {
        self.net_by_id(VALUE).forward(params, cat1(obs, goals))
    }

    /// `min(Q1, Q2)(s, g, a)` of the critic heads of `set`.
    fn gciql_q(&self, set: Set, params: &[Tensor<2>], sg: Tensor<2>, a: Tensor<2>) -> Tensor<2> {
        let x = cat1(sg, a);
        let [q1, q2] = CRITIC.map(|id| self.net(set, self.index_of(id)).forward(params, x.clone()));
        q1.min_pair(q2)
    }

    pub(super) fn gciql_loss(&self, x: LossInputs<'_>) -> LossOut {
        let LossInputs {
            online,
            plain,
            target,
            batch,
            ..
        } = x;
        let c = &self.config;
        let (s, g) = (batch.obs.clone(), batch.value_goals.clone());
        let sg = cat1(s.clone(), g.clone());

        // V by expectile regression on min of the target critic heads.
        let q_t = self.gciql_q(Set::Target, target, sg.clone(), batch.actions.clone());
        let v = self.gciql_value(online, s, g.clone());
        let diff = q_t - v.clone();
        let value_loss = (expectile_weight(diff.clone(), c.expectile) * diff.square()).mean();

        // Both critic heads by TD on the (gradient-stopped) V of the next state.
        let next_v = self.gciql_value(plain, batch.next_obs.clone(), g);
        let q = batch.rewards.clone() + batch.masks.clone().mul_scalar(c.discount) * next_v;
        let xa = cat1(sg, batch.actions.clone());
        let [q1, q2] = CRITIC.map(|id| self.net_by_id(id).forward(online, xa.clone()));
        let critic_loss = ((q1 - q.clone()).square() + (q2 - q.clone()).square()).mean();

        // The actor through the current critic, whose parameters it does not move.
        let (actor_loss, actor) =
            self.ddpg_bc_actor(x, |s, g, a| self.gciql_q(Set::Online, plain, cat1(s, g), a));

        let total = value_loss.clone() + critic_loss.clone() + actor_loss.clone();
        let stats = value_stats(&v.inner());
        let v_mean = stats[0].1.clone();
        let [qm, _, qlo, qhi] = mean_std_min_max(&q);
        let mut metrics = vec![
            ("total_loss", total.clone().inner()),
            ("value/loss", value_loss.inner()),
            ("critic/loss", critic_loss.inner()),
            ("critic/q_mean", qm),
            ("critic/q_min", qlo),
            ("critic/q_max", qhi),
        ];
        metrics.extend(stats);
        metrics.extend(actor);
        LossOut {
            total,
            metrics,
            v_mean,
        }
    }
}
