//! What evaluation needs of an environment, whatever its robot and its world: numbered tasks to
//! reset to, a step, an observation, a goal and a success flag. The three mazes (`crate::env::Env`)
//! implement it; an OGBench manipulation environment (cube, scene) would implement it too, with
//! no planar position and no torso.

use rand_chacha::ChaCha8Rng;

use crate::env::{Env, EnvError, StepInfo};

/// A goal-reaching environment with numbered evaluation tasks.
pub trait GoalEnv {
    /// The env id, e.g. `antmaze-medium-navigate-v0`.
    fn id(&self) -> String;
    /// Observation (= goal) width.
    fn obs_dim(&self) -> usize;
    /// Action width (actions lie in `[-1, 1]`).
    fn action_dim(&self) -> usize;
    /// Steps per evaluation episode at the most.
    fn eval_cap(&self) -> usize;
    /// Number of evaluation tasks (1-based ids `1..=task_count()`).
    fn task_count(&self) -> usize;
    /// Resets to task `task` (1-based) with the env's start and goal noise drawn from `rng`;
    /// returns the observation and the goal observation.
    fn reset_for_task(
        &mut self,
        task: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<(Vec<f64>, Vec<f64>), EnvError>;
    /// Applies one action.
    fn step(&mut self, action: &[f64]) -> Result<StepInfo, EnvError>;
    /// Writes the current observation into `out`.
    fn observe(&self, out: &mut Vec<f64>);
    /// Where the task's episodes start and end on a grid (row, column), for reports; `None` for
    /// an env without one.
    fn task_cells(&self, task: usize) -> Option<([usize; 2], [usize; 2])>;
    /// The agent's position in the plane, for paths and plots; `None` for an env without one.
    fn xy(&self) -> Option<[f64; 2]>;
    /// The goal's position in the plane, likewise.
    fn goal_xy(&self) -> Option<[f64; 2]>;
    /// World z of the torso's up axis (below 0: upside down); `None` for a body without a torso.
    fn torso_up_z(&self) -> Option<f64>;
}

/// The mazes (point, ant, humanoid): OGBench's five tasks of each maze, start and goal cells,
/// xy and the torso.
impl GoalEnv for Env {
    fn id(&self) -> String {
        self.spec().id()
    }
    fn obs_dim(&self) -> usize {
        Env::obs_dim(self)
    }
    fn action_dim(&self) -> usize {
        Env::action_dim(self)
    }
    fn eval_cap(&self) -> usize {
        self.spec().eval_cap()
    }
    fn task_count(&self) -> usize {
        self.maze().tasks().len()
    }
    fn reset_for_task(
        &mut self,
        task: usize,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Result<(Vec<f64>, Vec<f64>), EnvError> {
        let tasks = self.maze().tasks();
        let (init, goal) = *tasks
            .get(task.wrapping_sub(1))
            .ok_or(EnvError::Task(task))?;
        self.reset_task(init, goal, rng)
    }
    fn step(&mut self, action: &[f64]) -> Result<StepInfo, EnvError> {
        Env::step(self, action)
    }
    fn observe(&self, out: &mut Vec<f64>) {
        Env::observe(self, out)
    }
    fn task_cells(&self, task: usize) -> Option<([usize; 2], [usize; 2])> {
        let ((i0, j0), (i1, j1)) = *self.maze().tasks().get(task.wrapping_sub(1))?;
        Some(([i0, j0], [i1, j1]))
    }
    fn xy(&self) -> Option<[f64; 2]> {
        Some(Env::xy(self))
    }
    fn goal_xy(&self) -> Option<[f64; 2]> {
        Some(Env::goal_xy(self))
    }
    fn torso_up_z(&self) -> Option<f64> {
        Env::torso_up_z(self)
    }
}
