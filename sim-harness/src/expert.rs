//! Scripted experts, all steered by the BFS oracle subgoal: the pointmaze oracle
//! (`generate_locomaze.py`) and two ant gaits (docs/ant-expert.md): the reflex gait, whose
//! phase is read from the hips' current state so that its action is a function of the
//! observation and the target direction alone (the default), and the clocked trot, whose phase
//! is a clock the observation does not show.

use std::f64::consts::PI;

use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::env::{Body, Env};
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

/// Gait parameters, tuned for the trot (docs/ant-expert.md, "Parameters").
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

/// How the ant expert's gait phase is found each step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AntGait {
    /// Phase read from the hips' current angles and velocities, plus a fixed lead: the action is
    /// a function of the observation and the target direction (Markov), so a policy that sees
    /// the observation can clone it.
    #[default]
    Reflex,
    /// Phase from a clock advancing `2 pi f` per second from a random start: hidden state.
    Trot,
}

impl AntGait {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            AntGait::Reflex => "reflex",
            AntGait::Trot => "trot",
        }
    }
}

/// Phase lead of the reflex gait: the commanded phase runs this far ahead of the one read from
/// the hips (radians). Leads of 1.5 to 2.0 rad give the clocked trot's speed in an open arena;
/// 0.5 rad does not start a gait (docs/ant-expert.md, control law step 4).
pub const REFLEX_LEAD: f64 = 2.0;

/// Which expert drives the agent.
#[derive(Clone, Debug)]
pub enum Expert {
    /// Pointmaze: the unit oracle direction plus noise.
    Point {
        /// Gaussian action noise std.
        sigma: f64,
    },
    /// Antmaze: scripted gait towards the oracle subgoal.
    Ant {
        /// Gait parameters.
        params: TrotParams,
        /// How the phase is found.
        gait: AntGait,
        /// Gaussian action noise std.
        sigma: f64,
        /// Gait phase (leg 1) of the last action, radians in [0, 2 pi).
        phase: f64,
        /// The trot's clock: the phase of its next action.
        clock: f64,
    },
}

/// Control period of the ant (env step), used to advance the gait clock.
const ANT_DT: f64 = 0.1;

impl Expert {
    /// The OGBench-style expert for `agent` (noise 0.5 for point, 0.2 for ant), or `None` for the
    /// humanoid, which cannot be scripted (docs/ant-expert.md, "Limits").
    pub fn for_body(agent: Body) -> Option<Self> {
        match agent {
            Body::Point => Some(Expert::Point { sigma: 0.5 }),
            Body::Ant => Some(Expert::Ant {
                params: TrotParams::TUNED,
                gait: AntGait::default(),
                sigma: 0.2,
                phase: 0.0,
                clock: 0.0,
            }),
            Body::Humanoid => None,
        }
    }

    /// Overrides the action noise.
    pub fn with_sigma(mut self, s: f64) -> Self {
        match &mut self {
            Expert::Point { sigma } | Expert::Ant { sigma, .. } => *sigma = s,
        }
        self
    }

    /// Selects the ant's gait (no effect on the point expert).
    pub fn with_gait(mut self, g: AntGait) -> Self {
        if let Expert::Ant { gait, .. } = &mut self {
            *gait = g;
        }
        self
    }

    /// The ant's gait, `None` for the point expert.
    pub fn gait(&self) -> Option<AntGait> {
        match self {
            Expert::Point { .. } => None,
            Expert::Ant { gait, .. } => Some(*gait),
        }
    }

    /// Episode start: a random clock phase for the trot.
    pub fn reset<R: Rng>(&mut self, rng: &mut R) {
        if let Expert::Ant { clock, .. } = self {
            *clock = rng.random_range(0.0..2.0 * PI);
        }
    }

    /// Gait phase of the last action (0 for the point expert).
    pub fn phase(&self) -> f64 {
        match self {
            Expert::Point { .. } => 0.0,
            Expert::Ant { phase, .. } => *phase,
        }
    }

    /// Computes the (noisy, clipped) action for the env's current state and goal, writing it in
    /// actuator order into `out`, and advances the trot's clock: [`Expert::clean_act`], then
    /// [`Expert::add_noise`].
    pub fn act<R: Rng>(&mut self, env: &Env, rng: &mut R, out: &mut [f64]) {
        self.clean_act(env, out);
        self.add_noise(out, rng);
    }

    /// The noise-free action (in [-1, 1]) for the env's current state and goal, in actuator
    /// order, and advances the trot's clock; returns the unit world direction it steered along
    /// (the oracle direction for the point; towards the oracle subgoal, or inside the goal cell
    /// the goal itself, for the ant). Draws nothing from any RNG.
    pub fn clean_act(&mut self, env: &Env, out: &mut [f64]) -> [f64; 2] {
        match self {
            Expert::Point { .. } => {
                let d = oracle_direction(env.maze(), env.xy(), env.goal_xy());
                out[..2].copy_from_slice(&d);
                d
            }
            Expert::Ant {
                params,
                gait,
                phase,
                clock,
                ..
            } => {
                let (d, in_goal_cell, dist) = ant_target(env);
                let (qpos, qvel) = (env.qpos(), env.qvel());
                let mut gains = leg_gains(params, qpos, qvel, d);
                *phase = match gait {
                    AntGait::Reflex => {
                        let approach = if in_goal_cell {
                            (dist / 1.5).clamp(0.4, 1.0)
                        } else {
                            1.0
                        };
                        let level = upright_factor(qpos) * approach;
                        gains.iter_mut().for_each(|c| *c *= level);
                        reflex_phase(params, qpos, qvel, &gains)
                    }
                    AntGait::Trot => {
                        let now = *clock;
                        *clock = (now + 2.0 * PI * params.f * ANT_DT).rem_euclid(2.0 * PI);
                        now
                    }
                };
                gait_torques(params, *phase, qpos, qvel, &gains, out);
                d
            }
        }
    }

    /// Adds the expert's Gaussian action noise and clips to [-1, 1] (OGBench's collection noise).
    pub fn add_noise<R: Rng>(&self, out: &mut [f64], rng: &mut R) {
        let sigma = match self {
            Expert::Point { sigma } | Expert::Ant { sigma, .. } => *sigma,
        };
        add_noise_clip(out, sigma, rng);
    }
}

/// The ant's steering target (docs/ant-expert.md, control law step 1): the unit direction to the
/// oracle subgoal, or inside the goal cell to the goal point itself, whether it is in the goal
/// cell, and the distance to the target.
fn ant_target(env: &Env) -> ([f64; 2], bool, f64) {
    let (xy, goal) = (env.xy(), env.goal_xy());
    let in_goal_cell = Maze::xy_to_ij(xy) == Maze::xy_to_ij(goal);
    let target = if in_goal_cell {
        goal
    } else {
        env.maze().oracle_subgoal(xy, goal)
    };
    let dist = (target[0] - xy[0]).hypot(target[1] - xy[1]);
    (
        unit([target[0] - xy[0], target[1] - xy[1]]),
        in_goal_cell,
        dist,
    )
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

/// Leg k's unit hip direction in the body frame: a positive hip angle moves its foot along
/// `(-sin theta_k, cos theta_k)`, legs at body angles 45, 135, 225, 315 degrees.
fn hip_tangent(k: usize) -> [f64; 2] {
    let theta = (45.0 + 90.0 * k as f64).to_radians();
    [-theta.sin(), theta.cos()]
}

/// Per-leg steering gains (docs/ant-expert.md, control law step 3): how strongly each hip swings,
/// and with which sign, to move the body along world direction `d`; a yaw-rate damping term is
/// shared by all legs.
pub fn leg_gains(p: &TrotParams, qpos: &[f64], qvel: &[f64], d: [f64; 2]) -> [f64; 4] {
    let (w, x, y, z) = (qpos[3], qpos[4], qpos[5], qpos[6]);
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let (s, c) = yaw.sin_cos();
    // World -> body frame: rotate by -yaw.
    let db = [c * d[0] + s * d[1], -s * d[0] + c * d[1]];
    let yaw_term = -p.k_yaw * qvel[5];
    core::array::from_fn(|k| {
        let t = hip_tangent(k);
        (-(t[0] * db[0] + t[1] * db[1]) - yaw_term).clamp(-1.5, 1.5)
    })
}

/// The reflex gait's righting reflex: steering scaled down when the torso tilts (world z of its
/// up axis from 0.95 down to 0.8) or rises (height from 0.65 up to 0.8, where the crouched gait
/// runs near 0.5), so that an ant tipped or thrown up by a bounce stops swinging its hips and
/// stands on its ankles until it settles.
pub fn upright_factor(qpos: &[f64]) -> f64 {
    let (w, x, y, z) = (qpos[3], qpos[4], qpos[5], qpos[6]);
    let up_z = 1.0 - 2.0 * (x * x + y * y) / (w * w + x * x + y * y + z * z);
    let tilt = ((up_z - 0.8) / 0.15).clamp(0.0, 1.0);
    let height = ((0.8 - qpos[2]) / 0.15).clamp(0.0, 1.0);
    tilt.min(height)
}

/// Legs 2 and 4 run half a cycle behind legs 1 and 3 (diagonal pairs).
const LEG_OFFSETS: [f64; 4] = [0.0, PI, 0.0, PI];

/// The reflex gait's phase: the trot drives hip k towards `A c_k sin(phi + offset_k)`, so
/// `X = sum_k sign_k c_k hip_k` moves as `sin(phi)` and its rate as `2 pi f cos(phi)` (sign_k =
/// cos(offset_k)); the phase read back from them, `atan2(X, X' / (2 pi f))`, lags the commanded
/// one, and commanding it plus [`REFLEX_LEAD`] keeps the legs cycling. A function of the state
/// and the gains only.
pub fn reflex_phase(p: &TrotParams, qpos: &[f64], qvel: &[f64], gains: &[f64; 4]) -> f64 {
    let (mut x, mut v) = (0.0, 0.0);
    for (k, &ck) in gains.iter().enumerate() {
        let w = LEG_OFFSETS[k].cos() * ck;
        x += w * qpos[7 + 2 * k];
        v += w * qvel[6 + 2 * k];
    }
    let omega = 2.0 * PI * p.f;
    (x.atan2(v / omega) + REFLEX_LEAD).rem_euclid(2.0 * PI)
}

/// The gait's PD law (docs/ant-expert.md, control law steps 5 and 6): torques towards the joint
/// targets of gait phase `phase` with steering `gains`. Writes the noise-free action in actuator
/// order (hip4, ankle4, hip1, ankle1, hip2, ankle2, hip3, ankle3).
pub fn gait_torques(
    p: &TrotParams,
    phase: f64,
    qpos: &[f64],
    qvel: &[f64],
    gains: &[f64; 4],
    out: &mut [f64],
) {
    let ankle_sign = [1.0, -1.0, -1.0, 1.0];
    let mut torque = [0.0f64; 8]; // qpos order: hip1, ankle1, ..., hip4, ankle4
    for (k, &ck) in gains.iter().enumerate() {
        let phi = phase + LEG_OFFSETS[k];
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
