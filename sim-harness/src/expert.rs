//! Scripted experts: the pointmaze oracle (`generate_locomaze.py`) and the scripted ant trot of
//! `shared/spec/ant-expert.md`, both steered by the BFS oracle subgoal.

use std::f64::consts::PI;

use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::env::{Agent, Env};
use crate::maze::Maze;

/// Unit direction from `xy` to the oracle subgoal, `(sub - xy) / (||sub - xy|| + 1e-6)`.
pub fn oracle_direction(maze: &Maze, xy: [f64; 2], goal_xy: [f64; 2]) -> [f64; 2] {
    let sub = maze.oracle_subgoal(xy, goal_xy);
    unit([sub[0] - xy[0], sub[1] - xy[1]])
}

fn unit(d: [f64; 2]) -> [f64; 2] {
    let n = (d[0] * d[0] + d[1] * d[1]).sqrt() + 1e-6;
    [d[0] / n, d[1] / n]
}

/// Parameters of the scripted trot (ant-expert.md, "Tuned parameters").
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TrotParams {
    /// Gait frequency (Hz).
    pub f: f64,
    /// Hip amplitude (rad).
    pub a: f64,
    /// Ankle mean (rad).
    pub m: f64,
    /// Ankle amplitude (rad).
    pub b: f64,
    /// Ankle phase lead (rad).
    pub psi: f64,
    /// PD proportional gain (per rad).
    pub kp: f64,
    /// PD derivative gain (s/rad).
    pub kd: f64,
    /// Yaw-rate damping.
    pub k_yaw: f64,
}

impl TrotParams {
    /// CMA-ES tuned values (1.2 to 1.4 m/s).
    pub const TUNED: TrotParams = TrotParams {
        f: 1.326,
        a: 1.428,
        m: 0.581,
        b: 0.206,
        psi: -1.431,
        kp: 4.366,
        kd: 0.343,
        k_yaw: 0.311,
    };
}

/// Which expert drives the agent.
#[derive(Clone, Debug)]
pub enum Expert {
    /// Pointmaze: the unit oracle direction plus noise.
    Point {
        /// Gaussian action noise std.
        sigma: f64,
    },
    /// Antmaze: scripted trot towards the oracle subgoal.
    Ant {
        /// Gait parameters.
        params: TrotParams,
        /// Gaussian action noise std.
        sigma: f64,
        /// Clock phase at the current step (leg 1), radians in [0, 2 pi).
        phase: f64,
    },
}

/// Control period of the ant (env step), used to advance the gait clock.
const ANT_DT: f64 = 0.1;

impl Expert {
    /// The OGBench-style expert for `agent` (noise 0.5 for point, 0.2 for ant), or `None` for the
    /// humanoid, which cannot be scripted (ant-expert.md, caveats).
    pub fn for_agent(agent: Agent) -> Option<Self> {
        match agent {
            Agent::Point => Some(Expert::Point { sigma: 0.5 }),
            Agent::Ant => Some(Expert::Ant {
                params: TrotParams::TUNED,
                sigma: 0.2,
                phase: 0.0,
            }),
            Agent::Humanoid => None,
        }
    }

    /// Overrides the action noise.
    pub fn with_sigma(mut self, s: f64) -> Self {
        match &mut self {
            Expert::Point { sigma } | Expert::Ant { sigma, .. } => *sigma = s,
        }
        self
    }

    /// Episode start: a random gait phase for the ant.
    pub fn reset<R: Rng>(&mut self, rng: &mut R) {
        if let Expert::Ant { phase, .. } = self {
            *phase = rng.random_range(0.0..2.0 * PI);
        }
    }

    /// Gait phase at the current step (0 for the point expert).
    pub fn phase(&self) -> f64 {
        match self {
            Expert::Point { .. } => 0.0,
            Expert::Ant { phase, .. } => *phase,
        }
    }

    /// Computes the (noisy, clipped) action for the env's current state and goal, writing it in
    /// actuator order into `out`, and advances the gait clock.
    pub fn act<R: Rng>(&mut self, env: &Env, rng: &mut R, out: &mut [f64]) {
        let xy = env.xy();
        let goal = env.goal_xy();
        match self {
            Expert::Point { sigma } => {
                let d = oracle_direction(env.maze(), xy, goal);
                out[..2].copy_from_slice(&d);
                add_noise_clip(out, *sigma, rng);
            }
            Expert::Ant {
                params,
                sigma,
                phase,
            } => {
                // Inside the goal cell aim at the goal point itself, not the cell centre
                // (ant-expert.md step 1: without it success drops to about 95%).
                let target = if Maze::xy_to_ij(xy) == Maze::xy_to_ij(goal) {
                    goal
                } else {
                    env.maze().oracle_subgoal(xy, goal)
                };
                let d = unit([target[0] - xy[0], target[1] - xy[1]]);
                trot(params, *phase, env.qpos(), env.qvel(), d, out);
                add_noise_clip(out, *sigma, rng);
                *phase = (*phase + 2.0 * PI * params.f * ANT_DT).rem_euclid(2.0 * PI);
            }
        }
    }
}

fn add_noise_clip<R: Rng>(out: &mut [f64], sigma: f64, rng: &mut R) {
    if sigma > 0.0 {
        // sigma is finite and positive here, so Normal::new cannot fail.
        let n = Normal::new(0.0, sigma).expect("finite positive sigma");
        for a in out.iter_mut() {
            *a += n.sample(rng);
        }
    }
    for a in out.iter_mut() {
        *a = a.clamp(-1.0, 1.0);
    }
}

/// The trot control law (ant-expert.md, "Control law"): PD torques towards the gait's joint
/// targets, legs steered so that the body moves along world direction `d`. Writes the
/// noise-free action in actuator order (hip4, ankle4, hip1, ankle1, hip2, ankle2, hip3, ankle3).
pub fn trot(p: &TrotParams, phase: f64, qpos: &[f64], qvel: &[f64], d: [f64; 2], out: &mut [f64]) {
    let (w, x, y, z) = (qpos[3], qpos[4], qpos[5], qpos[6]);
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let (s, c) = yaw.sin_cos();
    // World -> body frame: rotate by -yaw.
    let db = [c * d[0] + s * d[1], -s * d[0] + c * d[1]];
    let yaw_term = -p.k_yaw * qvel[5];
    let ankle_sign = [1.0, -1.0, -1.0, 1.0];
    let offsets = [0.0, PI, 0.0, PI];
    let mut torque = [0.0f64; 8]; // qpos order: hip1, ankle1, ..., hip4, ankle4
    for k in 0..4 {
        let theta = (45.0 + 90.0 * k as f64).to_radians();
        let t = [-theta.sin(), theta.cos()];
        let ck = (-(t[0] * db[0] + t[1] * db[1]) - yaw_term).clamp(-1.5, 1.5);
        let phi = phase + offsets[k];
        let hip_target = p.a * ck * phi.sin();
        let ankle_target =
            ankle_sign[k] * (p.m + p.b * ck.abs().clamp(0.3, 1.0) * (phi + p.psi).cos());
        let (qh, qa) = (qpos[7 + 2 * k], qpos[8 + 2 * k]);
        let (vh, va) = (qvel[6 + 2 * k], qvel[7 + 2 * k]);
        torque[2 * k] = (p.kp * (hip_target - qh) - p.kd * vh).clamp(-1.0, 1.0);
        torque[2 * k + 1] = (p.kp * (ankle_target - qa) - p.kd * va).clamp(-1.0, 1.0);
    }
    // Actuators run leg 4 first, then legs 1, 2, 3.
    out[0] = torque[6];
    out[1] = torque[7];
    out[2..8].copy_from_slice(&torque[0..6]);
}
