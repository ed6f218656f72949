//! Adapter from a `lavl_runtime` policy to the evaluation [`Controller`].

use lavl_runtime::names::XY_GOAL_DIM;
use rand_chacha::ChaCha8Rng;

use crate::env::{Env, EnvSpec};
use crate::eval::Controller;

/// Why a model cannot drive an env.
#[derive(Debug, thiserror::Error)]
pub enum MismatchError {
    /// The model's env id cannot be parsed.
    #[error("model env id '{found}' is not a locomaze env id (the env is {env})")]
    BadModelId {
        /// Model's id.
        found: String,
        /// Env id.
        env: String,
    },
    /// Different env.
    #[error("model was trained for '{model}' but the env is '{env}'")]
    Env {
        /// Model's id.
        model: String,
        /// Env id.
        env: String,
    },
    /// A dimension differs.
    #[error("model {field} is {found}, but {env} needs {expected}")]
    Dim {
        /// Field.
        field: &'static str,
        /// Env needs.
        expected: usize,
        /// Model has.
        found: usize,
        /// Env id.
        env: String,
    },
}

/// [`check_model`] for a loaded model's metadata, the env's dataset kind counting when its id
/// names one.
pub fn check_model_meta(
    meta: &lavl_runtime::Meta<'_>,
    env: &EnvSpec,
    any_maze: bool,
) -> Result<(), MismatchError> {
    check_model(
        meta.env_id(),
        meta.obs_dim,
        meta.goal_dim,
        meta.action_dim,
        env,
        env.kind.is_some(),
        any_maze,
    )
}

/// Checks that a model with `meta` can drive `env`: same agent and maze (and dataset kind when
/// both name one), and obs/action dimensions equal to the env's, goal dimension the observation's
/// or [`XY_GOAL_DIM`]. With `any_maze`, only the
/// agent and the dimensions have to match (a policy evaluated on a maze it was not trained on).
pub fn check_model(
    env_id: &str,
    obs_dim: usize,
    goal_dim: usize,
    action_dim: usize,
    env: &EnvSpec,
    explicit_kind: bool,
    any_maze: bool,
) -> Result<(), MismatchError> {
    let m = EnvSpec::parse(env_id).map_err(|_| MismatchError::BadModelId {
        found: env_id.to_string(),
        env: env.id(),
    })?;
    let kind_clash = explicit_kind && m.kind.is_some() && m.kind != env.kind;
    let maze_clash = m.maze != env.maze || kind_clash;
    if m.body != env.body || (maze_clash && !any_maze) {
        return Err(MismatchError::Env {
            model: env_id.to_string(),
            env: env.id(),
        });
    }
    // A goal is a goal observation, or its xy alone (OGBench's oracle goal representation:
    // `lavl-train` with `goal_dims = 2`); the maze observations start with xy.
    let goal_expected = if goal_dim == XY_GOAL_DIM {
        XY_GOAL_DIM
    } else {
        env.body.obs_dim()
    };
    for (field, expected, found) in [
        ("obs_dim", env.body.obs_dim(), obs_dim),
        ("goal_dim", goal_expected, goal_dim),
        ("action_dim", env.body.action_dim(), action_dim),
    ] {
        if expected != found {
            return Err(MismatchError::Dim {
                field,
                expected,
                found,
                env: env.id(),
            });
        }
    }
    Ok(())
}

/// Where a hierarchical policy's subgoals come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Subgoals {
    /// Its own high-level actor (the policy as shipped).
    Policy,
    /// The BFS oracle (a diagnostic of the low level alone): the goal vector of the point
    /// `distance` along the oracle's path ([`crate::maze::Maze::oracle_path_point`]), i.e. the
    /// current observation with its xy replaced by that point, encoded by the blob's `rep` (or
    /// given to a flat policy as its goal).
    Oracle {
        /// Path distance of the subgoal ahead of the agent (world units).
        distance: f64,
    },
}

/// A loaded LAVL policy acting through the runtime (f32 in, f32 out).
pub struct RuntimeController<'m, 'a> {
    policy: lavl_runtime::Policy<'m, 'a>,
    subgoals: Subgoals,
    obs: Vec<f32>,
    goal: Vec<f32>,
    subgoal: Vec<f32>,
    action: Vec<f32>,
}

impl<'m, 'a> RuntimeController<'m, 'a> {
    /// Wraps a model.
    pub fn new(model: &'m lavl_runtime::Model<'a>) -> Self {
        let m = model.meta();
        RuntimeController {
            policy: lavl_runtime::Policy::new(model),
            subgoals: Subgoals::Policy,
            obs: vec![0.0; m.obs_dim],
            goal: vec![0.0; m.goal_dim],
            subgoal: vec![0.0; m.subgoal_dim],
            action: vec![0.0; m.action_dim],
        }
    }

    /// Takes subgoals from `subgoals`. The oracle needs a goal laid out like the observation with
    /// xy first (the mazes) and either a flat blob (it then acts on the oracle's point as its
    /// goal) or a hierarchical one with the `rep` network (LAVL) to encode it.
    pub fn with_subgoals(mut self, subgoals: Subgoals) -> Result<Self, String> {
        if let Subgoals::Oracle { distance } = subgoals {
            let model = self.policy.model();
            if model.kind() == lavl_runtime::PolicyKind::Hierarchical
                && !model.has(lavl_runtime::names::Net::Rep)
            {
                return Err(format!(
                    "oracle subgoals: a hierarchical blob needs the `rep` network (a LAVL blob exported with --with-value), found a blob of agent `{}` without it",
                    model.header().provenance.agent
                ));
            }
            if !(distance.is_finite() && distance > 0.0) {
                return Err(format!(
                    "oracle subgoal distance: expected a positive number, found {distance}"
                ));
            }
        }
        self.subgoals = subgoals;
        Ok(self)
    }
}

impl Controller for RuntimeController<'_, '_> {
    fn reset(&mut self, _rng: &mut ChaCha8Rng) {
        self.policy.reset();
    }

    fn act(
        &mut self,
        env: &Env,
        obs: &[f64],
        goal: &[f64],
        _rng: &mut ChaCha8Rng,
        out: &mut [f64],
    ) -> Result<(), String> {
        for (d, s) in self.obs.iter_mut().zip(obs) {
            *d = *s as f32;
        }
        // A model of xy goals reads the goal observation's first coordinates.
        for (d, s) in self.goal.iter_mut().zip(goal) {
            *d = *s as f32;
        }
        match self.subgoals {
            Subgoals::Policy => self.policy.step(&self.obs, &self.goal, &mut self.action),
            Subgoals::Oracle { distance } => {
                let p = env
                    .maze()
                    .oracle_path_point(env.xy(), env.goal_xy(), distance);
                let gd = self.goal.len();
                self.goal.copy_from_slice(&self.obs[..gd]);
                self.goal[0] = p[0] as f32;
                self.goal[1] = p[1] as f32;
                if self.policy.model().kind() == lavl_runtime::PolicyKind::Flat {
                    self.policy.step(&self.obs, &self.goal, &mut self.action)
                } else {
                    self.policy
                        .encode_goal(&self.goal, &mut self.subgoal)
                        .and_then(|()| {
                            self.policy
                                .action(&self.obs, &self.subgoal, &mut self.action)
                        })
                }
            }
        }
        .map_err(|e| e.to_string())?;
        for (d, s) in out.iter_mut().zip(&self.action) {
            *d = *s as f64;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_env_matching() {
        let env = EnvSpec::parse("antmaze-large").unwrap();
        assert!(check_model("antmaze-large-navigate-v0", 29, 29, 8, &env, false, false).is_ok());
        // A stitch-trained model runs on the shorthand id (same env, same tasks) ...
        assert!(check_model("antmaze-large-stitch-v0", 29, 29, 8, &env, false, false).is_ok());
        // ... but not when the user named the other kind explicitly.
        let nav = EnvSpec::parse("antmaze-large-navigate-v0").unwrap();
        assert!(check_model("antmaze-large-stitch-v0", 29, 29, 8, &nav, true, false).is_err());
        let e =
            check_model("antmaze-medium-navigate-v0", 29, 29, 8, &env, false, false).unwrap_err();
        assert!(e.to_string().contains("antmaze-medium-navigate-v0"), "{e}");
        let e =
            check_model("antmaze-large-navigate-v0", 29, 29, 21, &env, false, false).unwrap_err();
        assert_eq!(
            e.to_string(),
            "model action_dim is 21, but antmaze-large-navigate-v0 needs 8"
        );
        // Goals of xy alone are accepted; any other goal width is not.
        assert!(check_model("antmaze-large-navigate-v0", 29, 2, 8, &env, false, false).is_ok());
        let e = check_model("antmaze-large-navigate-v0", 29, 3, 8, &env, false, false).unwrap_err();
        assert_eq!(
            e.to_string(),
            "model goal_dim is 3, but antmaze-large-navigate-v0 needs 29"
        );
        assert!(check_model("cube-single-play-v0", 28, 28, 5, &env, false, false).is_err());
        // --any-maze: another maze of the same agent is accepted, another agent still is not.
        assert!(check_model("antmaze-medium-stitch-v0", 29, 29, 8, &nav, true, true).is_ok());
        assert!(check_model("pointmaze-large-navigate-v0", 2, 2, 2, &env, false, true).is_err());
        assert!(check_model("antmaze-medium-navigate-v0", 29, 29, 21, &env, false, true).is_err());
    }
}
