//! LAVL (docs/lavl.md 2 to 6): a goal-only representation `phi`, the latent-aligned value
//! `V = -||phi_S(s) - phi_G(phi(g))||` (or an ablation's form, [`ValueArch`]), expectile TD with
//! the continuity regulariser, and hierarchical AWR actors on `phi` subgoals.

use burn::tensor::Tensor;

use super::*;

/// This agent's entry in the agent table (`add_nets`, its loss, its value).
pub(super) const PARTS: Parts = (add_nets, Agent::lavl_loss, Some(Agent::lavl_value));

/// LAVL's networks after the shared actors: `rep`, the value networks of its `value_arch`, and
/// their EMA targets.
pub(super) fn add_nets(b: &mut NetsBuilder<'_>) {
    let (c, obs_dim, latent) = (b.c, b.obs_dim, b.c.latent_dim);
    b.nets.rep = b.value_mlp(NetId::Runtime(Net::Rep), b.goal_dim, c.subgoal_dim);
    // Only LAN uses the runtime's names: the other variants live under `train.`, so
    // that `lavl-export` (without --with-value) still exports their policies.
    let (state_id, goal_id) = match c.value_arch {
        ValueArch::Lan => (
            NetId::Runtime(Net::ValueState),
            NetId::Runtime(Net::ValueGoal),
        ),
        _ => (
            NetId::TrainOnly("value.state"),
            NetId::TrainOnly("value.goal"),
        ),
    };
    match c.value_arch {
        ValueArch::Lan | ValueArch::Dot | ValueArch::Bilinear | ValueArch::Similarity => {
            b.nets.value_state = Some(b.value_mlp(state_id, obs_dim, latent));
            b.nets.value_goal = Some(b.value_mlp(goal_id, c.subgoal_dim, latent));
            if c.value_arch == ValueArch::Bilinear {
                b.nets.value_head = Some(b.layout.add_matrix(
                    NetId::TrainOnly("value.w"),
                    [latent, latent],
                    MatrixInit::GlorotUniform,
                ));
            }
            if c.value_arch == ValueArch::Similarity {
                let id = NetId::TrainOnly("value.similarity");
                b.nets.value_head = Some(b.value_mlp(id, 2 * latent, 1));
            }
        }
        ValueArch::Iqe | ValueArch::Mrn | ValueArch::Hilbert => {
            let psi = NetId::TrainOnly("value.psi");
            let psi = b.value_mlp(psi, c.subgoal_dim, latent);
            b.nets.value_state = Some(psi);
            b.nets.value_goal = Some(psi);
            if c.value_arch == ValueArch::Iqe {
                b.nets.value_head = Some(b.layout.add_matrix(
                    NetId::TrainOnly("value.alpha_logit"),
                    [1, 1],
                    MatrixInit::Zeros,
                ));
            }
        }
        ValueArch::Mlp => {
            let id = NetId::TrainOnly("value.mlp");
            b.nets.value_head = Some(b.value_mlp(id, obs_dim + c.subgoal_dim, 1));
        }
    }
    // EMA targets of rep and of every value network (for LAN: rep, value_state,
    // value_goal, in that order).
    b.targets.extend(b.nets.rep..b.layout.nets.len());
}

impl Agent {
    /// phi(g): the goal-only representation, length-normalised.
    pub fn lavl_rep(&self, params: &[Tensor<2>], goals: Tensor<2>) -> Tensor<2> {
        length_normalize(self.layout.nets[self.nets.rep].forward(params, goals))
    }

    /// LAVL's value V(s, g) (of its `value_arch`) with online parameters.
    pub fn lavl_value(&self, params: &[Tensor<2>], obs: Tensor<2>, goals: Tensor<2>) -> Tensor<2> {
        let set = Set::Online;
        let a = self.enc_state(set, params, obs);
        let b = self.enc_goal(set, params, self.rep_of(set, params, goals));
        self.combine(set, params, a, b)
    }

    /// phi(x), length-normalised, with the rep of `set`.
    pub(super) fn rep_of(&self, set: Set, p: &[Tensor<2>], x: Tensor<2>) -> Tensor<2> {
        length_normalize(self.net(set, self.nets.rep).forward(p, x))
    }

    /// The value-side encoding of raw states: `phi_S(s)` (LAN, dot, bilinear, similarity), `psi(phi(s))`
    /// (IQE, MRN, Hilbert) or `s` itself (MLP).
    pub(super) fn enc_state(&self, set: Set, p: &[Tensor<2>], s: Tensor<2>) -> Tensor<2> {
        let Some(enc) = self.nets.value_state else {
            return s;
        };
        match self.config.value_arch {
            ValueArch::Iqe | ValueArch::Mrn | ValueArch::Hilbert => {
                self.net(set, enc).forward(p, self.rep_of(set, p, s))
            }
            _ => self.net(set, enc).forward(p, s),
        }
    }

    /// The value-side encoding of goal representations `phi(g)`: `phi_G(phi(g))`,
    /// `psi(phi(g))` or `phi(g)` itself (MLP).
    pub(super) fn enc_goal(&self, set: Set, p: &[Tensor<2>], rep_g: Tensor<2>) -> Tensor<2> {
        match self.nets.value_goal {
            Some(enc) => self.net(set, enc).forward(p, rep_g),
            None => rep_g,
        }
    }

    /// V from row-aligned encodings of [`Agent::enc_state`] and [`Agent::enc_goal`].
    pub(super) fn combine(
        &self,
        set: Set,
        p: &[Tensor<2>],
        a: Tensor<2>,
        b: Tensor<2>,
    ) -> Tensor<2> {
        let head = || self.net(set, self.nets.value_head.expect("value head"));
        match self.config.value_arch {
            ValueArch::Lan | ValueArch::Hilbert => lan_value(a, b),
            ValueArch::Dot => dot_value(a, b),
            ValueArch::Bilinear => bilinear_value(a, head().matrix(p), b),
            ValueArch::Mrn => mrn_value(a, b),
            ValueArch::Iqe => iqe_value(a, b, head().matrix(p), IQE_COMPONENT_DIM),
            ValueArch::Mlp | ValueArch::Similarity => head().forward(p, cat1(a, b)),
        }
    }

    /// The continuity regulariser (docs/lavl.md 3) of V at random goals from `s` and `s'`, and
    /// its threshold delta: from the EMA of mean V (official) or the batch mean `v_mean` (paper).
    pub(super) fn continuity(
        &self,
        ema_v: &Tensor<1>,
        v_mean: &Tensor<1>,
        v_rand_n: Tensor<2>,
        v_rand_s: Tensor<2>,
    ) -> (Tensor<1>, Tensor<1>) {
        let c = &self.config;
        let delta = match c.continuity {
            Continuity::Official => ema_v
                .clone()
                .mul_scalar(-(1.0 - c.discount))
                .add_scalar(1.0),
            Continuity::Paper => v_mean
                .clone()
                .abs()
                .mul_scalar(1.0 - c.discount)
                .add_scalar(1.0),
        };
        let excess = (v_rand_n - v_rand_s).square() - delta.clone().square().reshape([1, 1]);
        let continuity = match c.continuity {
            Continuity::Official => softplus(excess, 10.0).mean(),
            Continuity::Paper => relu(excess).mean(),
        };
        (continuity, delta)
    }

    pub(super) fn lavl_loss(&self, x: LossInputs<'_>) -> LossOut {
        let LossInputs {
            online,
            plain,
            target,
            ema_v,
            batch,
        } = x;
        let c = &self.config;
        let b = batch.size;
        let n = &self.layout.nets;
        let rep = &n[self.nets.rep];
        let (on, tg) = (Set::Online, Set::Target);
        let (high, low) = (&n[self.nets.high_actor], &n[self.nets.low_actor]);
        let random_goals = req(&batch.random_goals, "random_goals");
        let low_goals = req(&batch.low_goals, "low_goals");
        let high_goals = req(&batch.high_goals, "high_goals");
        let high_targets = req(&batch.high_targets, "high_targets");

        // Online calls with gradient, batched per network.
        let s_both = cat0(vec![batch.obs.clone(), batch.next_obs.clone()]);
        let phi_s = self.enc_state(on, online, s_both.clone());
        let [phi_s_s, phi_s_n]: [Tensor<2>; 2] = split0(phi_s.clone(), b, 2).try_into().expect("2");
        // With xy-direction subgoals no actor reads phi, so it gets no actor gradient.
        let xy_dir = (c.subgoals == SubgoalSpace::XyDirection).then(|| {
            [
                xy_direction(&high_targets, &batch.obs),
                xy_direction(&low_goals, &batch.obs),
            ]
        });
        let low_rep_grad = c.low_actor_rep_grad && xy_dir.is_none();
        let high_rep_grad = c.high_actor_rep_grad && xy_dir.is_none();
        let mut rep_in = vec![batch.value_goals.clone(), random_goals];
        if low_rep_grad {
            rep_in.push(low_goals.clone());
        }
        if high_rep_grad {
            rep_in.push(self.as_goal(&high_targets));
        }
        let k = rep_in.len();
        let reps = split0(length_normalize(rep.forward(online, cat0(rep_in))), b, k);
        let rep_low_grad = low_rep_grad.then(|| reps[2].clone());
        let rep_tgt_grad = high_rep_grad.then(|| reps[k - 1].clone());
        let phi_g = self.enc_goal(on, online, cat0(vec![reps[0].clone(), reps[1].clone()]));
        let [phi_g_v, phi_g_r]: [Tensor<2>; 2] = split0(phi_g, b, 2).try_into().expect("2");
        let v = self.combine(on, online, phi_s_s.clone(), phi_g_v);
        let v_rand_s = self.combine(on, online, phi_s_s, phi_g_r.clone());
        let v_rand_n = self.combine(on, online, phi_s_n, phi_g_r);

        // Targets (no gradient).
        let t_phi_s = self.enc_state(tg, target, s_both);
        let [t_s, t_n]: [Tensor<2>; 2] = split0(t_phi_s, b, 2).try_into().expect("2");
        let t_phi_g = self.enc_goal(
            tg,
            target,
            self.rep_of(tg, target, batch.value_goals.clone()),
        );
        let vt_s = self.combine(tg, target, t_s, t_phi_g.clone());
        let vt_n = self.combine(tg, target, t_n, t_phi_g);
        let ivl = expectile_td(v.clone(), vt_s, vt_n, batch, c);

        let v_plain = v.clone().inner();
        let v_mean = v_plain.clone().mean();
        let (continuity, delta) = self.continuity(ema_v, &v_mean, v_rand_n, v_rand_s);
        let value_loss = ivl.clone() + continuity.clone().mul_scalar(c.smoothness_weight);

        // Advantages from the current online value, gradient-stopped.
        let phi_s_plain = phi_s.inner();
        let [ps_s, ps_n]: [Tensor<2>; 2] = split0(phi_s_plain, b, 2).try_into().expect("2");
        let ps_tgt = self.enc_state(on, plain, high_targets.clone());
        let mut rep_plain_in = vec![high_goals.clone()];
        if !low_rep_grad {
            rep_plain_in.push(low_goals.clone());
        }
        if !high_rep_grad {
            rep_plain_in.push(self.as_goal(&high_targets));
        }
        let kp = rep_plain_in.len();
        let reps_plain = split0(
            length_normalize(rep.forward(plain, cat0(rep_plain_in))),
            b,
            kp,
        );
        let rep_low_plain = match &rep_low_grad {
            Some(r) => r.clone().inner(),
            None => reps_plain[1].clone(),
        };
        let pg = self.enc_goal(
            on,
            plain,
            cat0(vec![reps_plain[0].clone(), rep_low_plain.clone()]),
        );
        let [pg_h, pg_l]: [Tensor<2>; 2] = split0(pg, b, 2).try_into().expect("2");
        let vp = |a: Tensor<2>, g: Tensor<2>| self.combine(on, plain, a, g);
        let adv_high = vp(ps_tgt, pg_h.clone()) - vp(ps_s.clone(), pg_h);
        let adv_low = vp(ps_n, pg_l.clone()) - vp(ps_s, pg_l);

        let (tgt_rep, w_rep) = match xy_dir {
            Some([high_dir, low_dir]) => (high_dir, low_dir),
            None => (
                rep_tgt_grad.unwrap_or_else(|| reps_plain[kp - 1].clone()),
                rep_low_grad.unwrap_or(rep_low_plain),
            ),
        };
        let mean_h = high.forward(online, cat1(batch.obs.clone(), high_goals));
        let e_h = awr_weight(adv_high.clone(), c.high_alpha, c.normalize_adv);
        let high_loss = (e_h * unit_gaussian_log_prob(mean_h, tgt_rep)).mean().neg();
        let mean_l = low.forward(online, cat1(batch.obs.clone(), w_rep));
        let e_l = awr_weight(adv_low.clone(), c.low_alpha, c.normalize_adv);
        let low_loss = (e_l * unit_gaussian_log_prob(mean_l, batch.actions.clone()))
            .mean()
            .neg();

        let total = value_loss.clone() + high_loss.clone() + low_loss.clone();
        let mut metrics = vec![
            ("total_loss", total.clone().inner()),
            ("value/loss", value_loss.inner()),
            ("value/ivl_loss", ivl.inner()),
            ("value/continuity_loss", continuity.inner()),
            ("value/delta", delta),
            ("value/ema_v", ema_v.clone()),
        ];
        metrics.extend(value_stats(&v_plain));
        metrics.extend(actor_metrics(HIGH_ACTOR, high_loss.inner(), &adv_high));
        metrics.extend(actor_metrics(LOW_ACTOR, low_loss.inner(), &adv_low));
        LossOut {
            total,
            metrics,
            v_mean,
        }
    }
}
