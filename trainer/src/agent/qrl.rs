//! QRL as OGBench implements it (`impls/agents/qrl.py` with IQE and its default DDPG+BC actor,
//! docs/ogbench.md 4.8): a quasimetric `d(s, g)` of IQE on one encoder `phi` of states and goals,
//! trained to spread random pairs apart (`100 softplus(5 - d / 100)`) under the dual constraint
//! `E[relu(d(s, s') - 1)^2] <= eps` with a Lagrange multiplier; a latent dynamics model
//! `phi(s') ~ phi(s) + f([phi(s); a])`; and a DDPG+BC flat actor on `Q = -d(phi(s) + f, phi(g))`.
//! Its value is `V = -d`.

use burn::tensor::Tensor;

use super::*;

const PHI: NetId = NetId::TrainOnly("value.phi");
const ALPHA_LOGIT: NetId = NetId::TrainOnly("value.alpha_logit");
const LOG_LAMBDA: NetId = NetId::TrainOnly("lambda.log");
const DYNAMICS: NetId = NetId::TrainOnly("dynamics");

/// This agent's entry in the agent table (`add_nets`, its loss, its value).
pub(super) const PARTS: Parts = (add_nets, Agent::qrl_loss, Some(Agent::qrl_value));

/// QRL's networks: the flat actor, `phi`, IQE's mixing logit, log lambda and the dynamics
/// model (no targets).
pub(super) fn add_nets(b: &mut NetsBuilder<'_>) {
    b.flat_actor();
    let latent = b.c.latent_dim;
    b.value_mlp(PHI, b.obs_dim, latent);
    b.layout.add_matrix(ALPHA_LOGIT, [1, 1], MatrixInit::Zeros);
    // lambda = exp(log lambda) starts at 1 (OGBench's `LogParam`).
    b.layout.add_matrix(LOG_LAMBDA, [1, 1], MatrixInit::Zeros);
    b.value_mlp(DYNAMICS, latent + b.action_dim, latent);
}

impl Agent {
    /// IQE's distance of encodings (OGBench's `GCIQEValue`, [`iqe_value`] negated).
    fn qrl_distance(&self, p: &[Tensor<2>], x: Tensor<2>, y: Tensor<2>) -> Tensor<2> {
        let logit = self.net_by_id(ALPHA_LOGIT).matrix(p);
        iqe_value(x, y, logit, IQE_COMPONENT_DIM).neg()
    }

    fn qrl_phi(&self, p: &[Tensor<2>], x: Tensor<2>) -> Tensor<2> {
        self.net_by_id(PHI).forward(p, x)
    }

    /// `phi(s) + f([phi(s); a])`: the predicted encoding of the next state.
    fn qrl_next(&self, p: &[Tensor<2>], phi_s: Tensor<2>, a: Tensor<2>) -> Tensor<2> {
        phi_s.clone() + self.net_by_id(DYNAMICS).forward(p, cat1(phi_s, a))
    }

    /// QRL's value `-d(phi(s), phi(g))`.
    pub(super) fn qrl_value(
        &self,
        params: &[Tensor<2>],
        obs: Tensor<2>,
        goals: Tensor<2>,
    ) -> Tensor<2> {
        let (a, b) = (self.qrl_phi(params, obs), self.qrl_phi(params, goals));
        self.qrl_distance(params, a, b).neg()
    }

    pub(super) fn qrl_loss(&self, x: LossInputs<'_>) -> LossOut {
        let LossInputs {
            online,
            plain,
            batch,
            ..
        } = x;
        let c = &self.config;
        let b = batch.size;

        // Encodings of s, s' and the value goals in one call.
        let all = cat0(vec![
            batch.obs.clone(),
            batch.next_obs.clone(),
            batch.value_goals.clone(),
        ]);
        let enc = split0(self.qrl_phi(online, all), b, 3);
        let (phi_s, phi_n, phi_g) = (enc[0].clone(), enc[1].clone(), enc[2].clone());
        let d = self.qrl_distance(
            online,
            cat0(vec![phi_s.clone(), phi_s.clone()]),
            cat0(vec![phi_g, phi_n.clone()]),
        );
        let (d_neg, d_pos) = (d.clone().narrow(0, 0, b), d.narrow(0, b, b));
        let d_neg_loss = stable_softplus(d_neg.clone().div_scalar(-100.0).add_scalar(5.0))
            .mul_scalar(100.0)
            .mean();
        let d_pos_loss = relu(d_pos.clone().sub_scalar(1.0)).square().mean();
        let lam = self.net_by_id(LOG_LAMBDA).matrix(online).exp().reshape([1]);
        let value_loss = d_neg_loss.clone() + d_pos_loss.clone() * lam.clone().inner();
        let lam_loss = lam.clone() * d_pos_loss.clone().inner().neg().add_scalar(c.dual_margin);

        // The dynamics model, symmetric in its distance, trains phi too.
        let pred = self.qrl_next(online, phi_s, batch.actions.clone());
        let dd = self.qrl_distance(
            online,
            cat0(vec![phi_n.clone(), pred.clone()]),
            cat0(vec![pred, phi_n]),
        );
        // mean over the 2B rows = (mean dist1 + mean dist2) / 2, as OGBench averages them.
        let dynamics_loss = dd.mean();

        // The actor through the current value and dynamics, whose parameters it does not move.
        let (actor_loss, actor) = self.ddpg_bc_actor(x, |s, g, a| {
            let next = self.qrl_next(plain, self.qrl_phi(plain, s), a);
            self.qrl_distance(plain, next, self.qrl_phi(plain, g)).neg()
        });

        let total = value_loss.clone() + lam_loss.clone() + dynamics_loss.clone() + actor_loss;
        let stats = value_stats(&d_neg.clone().neg().inner());
        let [pm, _, _, pmax] = mean_std_min_max(&d_pos.inner());
        let mut metrics = vec![
            ("total_loss", total.clone().inner()),
            ("value/loss", value_loss.inner()),
            ("value/lam_loss", lam_loss.inner()),
            ("value/d_neg_loss", d_neg_loss.inner()),
            ("value/d_pos_loss", d_pos_loss.inner()),
            ("value/d_pos_mean", pm),
            ("value/d_pos_max", pmax),
            ("value/lam", lam.inner()),
            ("dynamics/loss", dynamics_loss.inner()),
        ];
        metrics.extend(stats);
        metrics.extend(actor);
        LossOut {
            total,
            metrics,
            v_mean: Tensor::zeros([1], &batch.obs.device()),
        }
    }
}
