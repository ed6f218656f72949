//! GCBC as OGBench implements it (`impls/agents/gcbc.py`): one actor from `[s; g]` to the
//! action, trained by maximum likelihood of the dataset's action under a unit-variance Gaussian
//! (`const_std`), goals from the same trajectory's future (`actor_p_trajgoal = 1`). No value.

use burn::tensor::Tensor;

use super::*;

/// This agent's entry in the agent table (`add_nets`, its loss, its value).
pub(super) const PARTS: Parts = (add_nets, Agent::gcbc_loss, None);

/// GCBC's one network: its actor, without targets.
pub(super) fn add_nets(b: &mut NetsBuilder<'_>) {
    b.flat_actor();
}

impl Agent {
    /// `-mean log N(a; actor(s, g), I)` over the batch, and the actions' mean squared error.
    pub(super) fn gcbc_loss(&self, x: LossInputs<'_>) -> LossOut {
        let batch = x.batch;
        let actor = &self.layout.nets[self.nets.actor];
        let goals = req(&batch.actor_goals, "actor_goals");
        let mean = actor.forward(x.online, cat1(batch.obs.clone(), goals));
        let log_prob = unit_gaussian_log_prob(mean.clone(), batch.actions.clone()).mean();
        let actor_loss = log_prob.clone().neg();
        let mse = (mean - batch.actions.clone()).square().mean();
        let metrics = vec![
            ("total_loss", actor_loss.clone().inner()),
            ("actor/loss", actor_loss.clone().inner()),
            ("actor/bc_log_prob", log_prob.inner()),
            ("actor/mse", mse.inner()),
        ];
        LossOut {
            total: actor_loss,
            metrics,
            v_mean: Tensor::zeros([1], &batch.obs.device()),
        }
    }
}
