//! CRL as OGBench implements it (`impls/agents/crl.py` with its default DDPG+BC actor,
//! docs/ogbench.md 4.8): a two-member bilinear critic `Q(s, a, g) = phi([s; a]) . psi(g) /
//! sqrt(d)` trained contrastively (each row's own future goal is its positive, the batch's other
//! goals its negatives, binary cross-entropy on every pair), and a DDPG+BC flat actor on
//! `min(Q1, Q2)`. It learns no V.

use burn::tensor::Tensor;

use super::*;

const PHI: [NetId; 2] = [
    NetId::TrainOnly("critic.0.phi"),
    NetId::TrainOnly("critic.1.phi"),
];
const PSI: [NetId; 2] = [
    NetId::TrainOnly("critic.0.psi"),
    NetId::TrainOnly("critic.1.psi"),
];

/// This agent's entry in the agent table (`add_nets`, its loss, its value).
pub(super) const PARTS: Parts = (add_nets, Agent::crl_loss, None);

/// CRL's networks: the flat actor and, per critic member, `phi` on `[s; a]` and `psi` on `g`
/// (no targets).
pub(super) fn add_nets(b: &mut NetsBuilder<'_>) {
    b.flat_actor();
    let latent = b.c.latent_dim;
    for (phi, psi) in PHI.into_iter().zip(PSI) {
        b.value_mlp(phi, b.obs_dim + b.action_dim, latent);
        b.value_mlp(psi, b.goal_dim, latent);
    }
}

impl Agent {
    /// Member `e`'s encodings `phi([s; a])` and `psi(g)`.
    fn crl_encode(
        &self,
        e: usize,
        p: &[Tensor<2>],
        s: Tensor<2>,
        g: Tensor<2>,
        a: Tensor<2>,
    ) -> (Tensor<2>, Tensor<2>) {
        (
            self.net_by_id(PHI[e]).forward(p, cat1(s, a)),
            self.net_by_id(PSI[e]).forward(p, g),
        )
    }

    pub(super) fn crl_loss(&self, x: LossInputs<'_>) -> LossOut {
        let LossInputs {
            online,
            plain,
            batch,
            ..
        } = x;
        let b = batch.size;
        let scale = (self.config.latent_dim as f64).sqrt().recip();
        let device = batch.obs.device();
        let eye = Tensor::<2>::eye(b, &device);

        // The contrastive loss, averaged over both members and all B x B pairs.
        let [(bce0, logits0), (bce1, logits1)] = [0, 1].map(|e| {
            let (phi, psi) = self.crl_encode(
                e,
                online,
                batch.obs.clone(),
                batch.value_goals.clone(),
                batch.actions.clone(),
            );
            let logits = phi.matmul(psi.transpose()).mul_scalar(scale);
            let bce = (stable_softplus(logits.clone()) - logits.clone() * eye.clone()).mean();
            (bce, logits.inner())
        });
        let critic_loss = (bce0 + bce1).mul_scalar(0.5);
        let logits = (logits0 + logits1).mul_scalar(0.5);

        // The actor through the current critic, whose parameters it does not move.
        let (actor_loss, actor) = self.ddpg_bc_actor(x, |s, g, a| {
            let [q1, q2] = [0, 1].map(|e| {
                let (phi, psi) = self.crl_encode(e, plain, s.clone(), g.clone(), a.clone());
                (phi * psi).sum_dim(1).mul_scalar(scale)
            });
            q1.min_pair(q2)
        });

        let total = critic_loss.clone() + actor_loss.clone();
        let pos = (logits.clone() * eye.clone()).sum().div_scalar(b as f64);
        let off = eye.clone().neg().add_scalar(1.0);
        let neg = (logits.clone() * off)
            .sum()
            .div_scalar((b * b - b).max(1) as f64);
        let binary = logits
            .clone()
            .greater_elem(0.0)
            .float()
            .equal(eye.clone())
            .float()
            .mean();
        // A row is classified right when its positive pair has the row's largest logit.
        let diag = (logits.clone() * eye).sum_dim(1);
        let categorical = diag.greater_equal(logits.max_dim(1)).float().mean();
        let mut metrics = vec![
            ("total_loss", total.clone().inner()),
            ("critic/loss", critic_loss.inner()),
            ("critic/logits_pos", pos.clone()),
            ("critic/logits_neg", neg),
            ("critic/binary_accuracy", binary),
            ("critic/categorical_accuracy", categorical),
        ];
        metrics.extend(actor);
        LossOut {
            total,
            metrics,
            v_mean: Tensor::zeros([1], &device),
        }
    }
}
