//! Evaluation on the five OGBench tasks (`impls/utils/evaluation.py` protocol): per task,
//! episodes with noisy start and goal; success = the env's success flag at the last step
//! (episodes end at success or at the cap).

use std::time::{Duration, Instant};

use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::env::{Env, EnvError};
use crate::expert::Expert;
use crate::faults::{Fault, FaultReport, FaultState};
use crate::generate::episode_rng;
use crate::goal_env::GoalEnv;

/// First RNG stream of the faults' episode streams (above every evaluation and dataset stream).
const FAULT_STREAMS: u64 = 1 << 40;

/// Something that maps (observation, goal) to an action in an env of type `E` (the scripted
/// experts and the oracle's subgoals read the maze env itself; a learned policy reads only the
/// observation and the goal).
pub trait Controller<E: ?Sized = Env> {
    /// Episode start.
    fn reset(&mut self, rng: &mut ChaCha8Rng);
    /// Writes the action into `out` (`action_dim` long).
    fn act(
        &mut self,
        env: &E,
        obs: &[f64],
        goal: &[f64],
        rng: &mut ChaCha8Rng,
        out: &mut [f64],
    ) -> Result<(), String>;
}

impl Controller for Expert {
    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        Expert::reset(self, rng);
    }
    fn act(
        &mut self,
        env: &Env,
        _obs: &[f64],
        _goal: &[f64],
        rng: &mut ChaCha8Rng,
        out: &mut [f64],
    ) -> Result<(), String> {
        Expert::act(self, env, rng, out);
        Ok(())
    }
}

/// Evaluation settings.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// Episodes per task.
    pub episodes: usize,
    /// Seed; episode `e` of task `t` uses stream `t * 1_000_000 + e` (disjoint from datasets',
    /// which use small stream numbers).
    pub seed: u64,
    /// Episode cap override (default: the env's eval cap).
    pub max_steps: Option<usize>,
    /// Pace steps in real time with this period.
    pub realtime_period: Option<Duration>,
    /// Keep each episode's xy path (for the plot).
    pub keep_paths: bool,
    /// Tasks to run (1-based); empty = all five.
    pub tasks: Vec<usize>,
    /// Faults injected between the simulation and the controller.
    pub faults: Vec<Fault>,
}

/// Latency summary in microseconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Latency {
    /// Median.
    pub median_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Maximum.
    pub max_us: f64,
    /// Samples.
    pub count: usize,
}

impl Latency {
    /// Summarises samples (seconds).
    pub fn from_samples(mut s: Vec<f64>) -> Self {
        if s.is_empty() {
            return Latency::default();
        }
        s.sort_by(f64::total_cmp);
        let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize] * 1e6;
        Latency {
            median_us: q(0.5),
            p99_us: q(0.99),
            max_us: s[s.len() - 1] * 1e6,
            count: s.len(),
        }
    }
}

/// One episode's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeResult {
    /// Reached the goal.
    pub success: bool,
    /// Steps taken.
    pub length: usize,
    /// Start xy (envs with a planar position).
    pub start: Option<[f64; 2]>,
    /// Goal xy.
    pub goal: Option<[f64; 2]>,
    /// xy at the end of the episode.
    pub end: Option<[f64; 2]>,
    /// World z of the torso's up axis at the end (ant, humanoid; below 0 = ended upside down).
    pub end_up_z: Option<f64>,
    /// xy after every step, the start included (empty unless paths were kept).
    #[serde(skip)]
    pub path: Vec<[f64; 2]>,
}

/// Per-task results.
#[derive(Clone, Debug, Serialize)]
pub struct TaskResult {
    /// 1-based task id.
    pub task_id: usize,
    /// `taskN`.
    pub task_name: String,
    /// Start cell (envs with a grid, e.g. the mazes' `(row, column)`).
    pub init_ij: Option<[usize; 2]>,
    /// Goal cell.
    pub goal_ij: Option<[usize; 2]>,
    /// Fraction of successful episodes, 0..1.
    pub success_rate: f64,
    /// Mean episode length.
    pub mean_length: f64,
    /// Mean length of successful episodes (None when none succeeded).
    pub mean_success_length: Option<f64>,
    /// Episodes that ended with the torso upside down (always 0 for the point).
    pub ended_upside_down: usize,
    /// Episodes.
    pub episodes: Vec<EpisodeResult>,
}

/// Whole evaluation report (the `--json` file).
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Env id.
    pub env: String,
    /// What acted (`policy:<path>` or `expert`).
    pub controller: String,
    /// Episodes per task.
    pub episodes_per_task: usize,
    /// Seed.
    pub seed: u64,
    /// Episode cap.
    pub max_steps: usize,
    /// Mean of per-task success rates, 0..1.
    pub success_rate: f64,
    /// Per task.
    pub tasks: Vec<TaskResult>,
    /// Controller latency per step.
    pub policy_step: Latency,
    /// Physics latency per env step.
    pub physics_step: Latency,
    /// Real-time pacing summary (when requested).
    pub realtime: Option<RealtimeReport>,
    /// What the injected faults did (when any were given).
    pub faults: Option<FaultReport>,
    /// Wall time of the whole run in seconds.
    pub wall_s: f64,
}

/// Real-time pacing outcome.
#[derive(Clone, Debug, Serialize)]
pub struct RealtimeReport {
    /// Period in seconds.
    pub period_s: f64,
    /// Steps whose compute overran their deadline.
    pub deadline_misses: usize,
    /// Steps paced.
    pub steps: usize,
}

/// Errors of evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Env failure.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Controller failure.
    #[error("task {task} episode {episode} step {step}: controller failed: {msg}")]
    Controller {
        /// Task id.
        task: usize,
        /// Episode.
        episode: usize,
        /// Step.
        step: usize,
        /// Message.
        msg: String,
    },
    /// Bad task id.
    #[error("task id {task} out of range: expected 1..={count}")]
    Task {
        /// The id asked for.
        task: usize,
        /// The env's number of tasks.
        count: usize,
    },
    /// Bad fault list.
    #[error("--fault: {0}")]
    Fault(String),
}

/// Runs the evaluation. `progress` is called after every episode.
pub fn evaluate<E: GoalEnv + ?Sized>(
    env: &mut E,
    ctrl: &mut dyn Controller<E>,
    controller_name: &str,
    cfg: &EvalConfig,
    progress: &mut dyn FnMut(usize, bool),
) -> Result<Report, EvalError> {
    let start_wall = Instant::now();
    let cap = cfg.max_steps.unwrap_or(env.eval_cap());
    let ids: Vec<usize> = if cfg.tasks.is_empty() {
        (1..=env.task_count()).collect()
    } else {
        cfg.tasks.clone()
    };
    let mut pol_lat = Vec::new();
    let mut phys_lat = Vec::new();
    let mut misses = 0usize;
    let mut paced = 0usize;
    let mut results = Vec::new();
    let mut faults =
        FaultState::new(cfg.faults.clone(), env.action_dim()).map_err(EvalError::Fault)?;
    let mut command = vec![0.0; env.action_dim()];
    let mut action = vec![0.0; env.action_dim()];
    let mut obs = Vec::with_capacity(env.obs_dim());
    let mut sensed = Vec::with_capacity(env.obs_dim());
    for &tid in &ids {
        if tid == 0 || tid > env.task_count() {
            return Err(EvalError::Task {
                task: tid,
                count: env.task_count(),
            });
        }
        let cells = env.task_cells(tid);
        let mut eps = Vec::new();
        for e in 0..cfg.episodes {
            let mut rng = episode_rng(cfg.seed, (tid as u64) * 1_000_000 + e as u64);
            let (o, goal) = env.reset_for_task(tid, &mut rng)?;
            obs.clone_from(&o);
            ctrl.reset(&mut rng);
            // The faults draw from a stream of their own, so the episode's start, goal and any
            // expert noise are those of the run without faults.
            let stream = FAULT_STREAMS + (tid as u64) * 1_000_000 + e as u64;
            faults.reset(episode_rng(cfg.seed, stream), &obs);
            command.iter_mut().for_each(|a| *a = 0.0);
            let start = env.xy();
            let mut path: Vec<[f64; 2]> = match start {
                Some(xy) if cfg.keep_paths => vec![xy],
                _ => Vec::new(),
            };
            let mut success = false;
            let mut length = 0;
            let mut next_deadline = Instant::now();
            for step in 0..cap {
                faults.sense(&obs, &mut sensed);
                let t0 = Instant::now();
                let held = command.clone();
                match ctrl.act(env, &sensed, &goal, &mut rng, &mut command) {
                    Ok(()) => {}
                    // A controller's documented fallback for a reading it refuses: hold its
                    // last command.
                    Err(_) if sensed.iter().any(|x| !x.is_finite()) => {
                        command.copy_from_slice(&held);
                        faults.report.fallbacks += 1;
                    }
                    Err(msg) => {
                        return Err(EvalError::Controller {
                            task: tid,
                            episode: e,
                            step,
                            msg,
                        });
                    }
                }
                for a in command.iter_mut() {
                    *a = a.clamp(-1.0, 1.0);
                }
                let t1 = Instant::now();
                faults.actuate(&command, &mut action);
                let info = env.step(&action)?;
                env.observe(&mut obs);
                let t2 = Instant::now();
                pol_lat.push((t1 - t0).as_secs_f64());
                phys_lat.push((t2 - t1).as_secs_f64());
                length = step + 1;
                if let Some(xy) = env.xy().filter(|_| cfg.keep_paths) {
                    path.push(xy);
                }
                if let Some(period) = cfg.realtime_period {
                    next_deadline += period;
                    let now = Instant::now();
                    paced += 1;
                    if now > next_deadline {
                        misses += 1;
                        // Re-anchor so one overrun is not counted again on every later step.
                        next_deadline = now;
                    } else {
                        std::thread::sleep(next_deadline - now);
                    }
                }
                if info.success {
                    success = true;
                    break;
                }
            }
            progress(tid, success);
            eps.push(EpisodeResult {
                success,
                length,
                start,
                goal: env.goal_xy(),
                end: env.xy(),
                end_up_z: env.torso_up_z(),
                path,
            });
        }
        let n = eps.len().max(1) as f64;
        let succ: Vec<&EpisodeResult> = eps.iter().filter(|e| e.success).collect();
        results.push(TaskResult {
            task_id: tid,
            task_name: format!("task{tid}"),
            init_ij: cells.map(|c| c.0),
            goal_ij: cells.map(|c| c.1),
            success_rate: succ.len() as f64 / n,
            mean_length: eps.iter().map(|e| e.length as f64).sum::<f64>() / n,
            mean_success_length: if succ.is_empty() {
                None
            } else {
                Some(succ.iter().map(|e| e.length as f64).sum::<f64>() / succ.len() as f64)
            },
            ended_upside_down: eps
                .iter()
                .filter(|e| e.end_up_z.is_some_and(|z| z < 0.0))
                .count(),
            episodes: eps,
        });
    }
    let success_rate =
        results.iter().map(|t| t.success_rate).sum::<f64>() / results.len().max(1) as f64;
    Ok(Report {
        env: env.id(),
        controller: controller_name.to_string(),
        episodes_per_task: cfg.episodes,
        seed: cfg.seed,
        max_steps: cap,
        success_rate,
        tasks: results,
        policy_step: Latency::from_samples(pol_lat),
        physics_step: Latency::from_samples(phys_lat),
        realtime: cfg.realtime_period.map(|p| RealtimeReport {
            period_s: p.as_secs_f64(),
            deadline_misses: misses,
            steps: paced,
        }),
        faults: (!faults.is_empty()).then_some(faults.report),
        wall_s: start_wall.elapsed().as_secs_f64(),
    })
}
