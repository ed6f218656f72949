//! Dataset generation in OGBench's layout (`data_gen_scripts/generate_locomaze.py`).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{Body, DatasetKind, Env, EnvError, EnvSpec, add_noise};
use crate::expert::{AntGait, Expert};
use crate::maze::{Cell, Maze};
use lavl_datafiles::npy::{self, Array, Data, NpyError};

/// Generation settings.
#[derive(Clone, Debug)]
pub struct GenConfig {
    /// Environment.
    pub spec: EnvSpec,
    /// navigate or stitch.
    pub kind: DatasetKind,
    /// Train episodes (validation gets `episodes / 10` more).
    pub episodes: usize,
    /// Rows per episode (OGBench's `max_episode_steps`).
    pub steps: usize,
    /// Master seed: episode `k` uses its own ChaCha8 stream, so results do not depend on threads.
    pub seed: u64,
    /// Worker threads.
    pub threads: usize,
    /// Agent XML directory.
    pub assets: PathBuf,
    /// Action noise override (default: 0.5 point, 0.2 ant).
    pub sigma: Option<f64>,
    /// The ant expert's gait (ignored for the point expert).
    pub gait: AntGait,
    /// Which action the `actions` array records.
    pub label: ActionLabel,
}

/// Which action a dataset's `actions` array records (docs/ant-expert.md, "Action labels").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionLabel {
    /// The action applied, the expert's plus noise, clipped: OGBench's datasets.
    #[default]
    Executed,
    /// The expert's noise-free action at each state, while the noisy one is applied (DART:
    /// the noise widens the states the data covers, the labels stay the expert's); the applied
    /// actions go to `executed_actions`.
    Expert,
}

/// Errors of generation.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// Env failure.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Writing failed.
    #[error(transparent)]
    Npy(#[from] NpyError),
    /// No scripted expert.
    #[error(
        "no scripted expert for {0}: the humanoid needs a trained walking policy (docs/ant-expert.md, Limits); only pointmaze and antmaze datasets can be generated"
    )]
    NoExpert(String),
    /// Bad settings.
    #[error("{0}")]
    Config(String),
}

/// One generated episode.
#[derive(Clone, Debug, Default)]
pub struct Episode {
    /// Observations, row-major (steps x obs_dim).
    pub observations: Vec<f32>,
    /// Actions applied (steps x act_dim).
    pub actions: Vec<f32>,
    /// The expert's noise-free actions (steps x act_dim).
    pub expert_actions: Vec<f32>,
    /// The unit world direction the expert steered along (steps x 2).
    pub expert_directions: Vec<f32>,
    /// qpos before each action.
    pub qpos: Vec<f32>,
    /// qvel before each action.
    pub qvel: Vec<f32>,
    /// Gait phase of each action (ant only).
    pub gait_phase: Vec<f32>,
    /// Number of goals reached.
    pub goals_reached: usize,
    /// The torso was upside down (up-axis z below 0) at some step (agents with a torso only).
    pub flipped: bool,
    /// Rows.
    pub steps: usize,
}

/// Summary of a generation run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GenSummary {
    /// Train file.
    pub train_path: PathBuf,
    /// Validation file; `None` when there are too few train episodes for one validation episode
    /// (`episodes / 10` is 0), so that no empty file is written.
    pub val_path: Option<PathBuf>,
    /// Train episodes.
    pub train_episodes: usize,
    /// Validation episodes.
    pub val_episodes: usize,
    /// Rows per episode.
    pub steps: usize,
    /// Mean goals reached per train episode.
    pub mean_goals_per_episode: f64,
    /// Train and validation episodes in which the torso was upside down at some step.
    pub flipped_episodes: usize,
}

/// The RNG of episode `index` under master `seed`.
pub fn episode_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(index);
    r
}

/// Runs one data-collection episode (`generate_locomaze.py` main loop).
pub fn run_episode(
    env: &mut Env,
    expert: &mut Expert,
    kind: DatasetKind,
    steps: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Episode, EnvError> {
    let maze = env.maze().clone();
    let free = maze.free_cells();
    let vertex = maze.vertex_cells();
    let init: Cell = free[rng.random_range(0..free.len())];
    let goal: Cell = match kind {
        DatasetKind::Navigate => vertex[rng.random_range(0..vertex.len())],
        DatasetKind::Stitch => {
            let adj = maze.cells_at_distance(init, 4);
            if adj.is_empty() {
                init
            } else {
                adj[rng.random_range(0..adj.len())]
            }
        }
    };
    let (mut ob, _goal_ob) = env.reset_task(init, goal, rng)?;
    expert.reset(rng);
    let (od, ad, nq, nv) = (env.obs_dim(), env.action_dim(), env.nq(), env.nv());
    let mut ep = Episode {
        observations: Vec::with_capacity(steps * od),
        actions: Vec::with_capacity(steps * ad),
        expert_actions: Vec::with_capacity(steps * ad),
        expert_directions: Vec::with_capacity(steps * 2),
        qpos: Vec::with_capacity(steps * nq),
        qvel: Vec::with_capacity(steps * nv),
        steps,
        ..Default::default()
    };
    let mut action = vec![0.0; ad];
    for _ in 0..steps {
        ep.observations.extend(ob.iter().map(|&x| x as f32));
        ep.qpos.extend(env.qpos().iter().map(|&x| x as f32));
        ep.qvel.extend(env.qvel().iter().map(|&x| x as f32));
        // The same draws as `Expert::act`: the noise after the noise-free action.
        let direction = expert.clean_act(env, &mut action);
        ep.expert_directions
            .extend(direction.iter().map(|&x| x as f32));
        ep.expert_actions.extend(action.iter().map(|&x| x as f32));
        expert.add_noise(&mut action, rng);
        if matches!(expert, Expert::Ant { .. }) {
            ep.gait_phase.push(expert.phase() as f32);
        }
        ep.actions.extend(action.iter().map(|&x| x as f32));
        let info = env.step(&action)?;
        if info.success && kind == DatasetKind::Navigate {
            ep.goals_reached += 1;
            let g = vertex[rng.random_range(0..vertex.len())];
            env.set_goal_xy(add_noise(Maze::ij_to_xy(g), rng));
        }
        env.observe(&mut ob);
        ep.flipped |= env.torso_up_z().is_some_and(|z| z < 0.0);
    }
    Ok(ep)
}

/// Generates `episodes` episodes starting at global index `first`, in parallel.
pub fn generate_episodes(
    cfg: &GenConfig,
    first: usize,
    count: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<Episode>, GenError> {
    let expert = Expert::for_body(cfg.spec.body)
        .ok_or_else(|| GenError::NoExpert(cfg.spec.body.prefix().to_string()))?
        .with_gait(cfg.gait);
    let expert = match cfg.sigma {
        Some(s) => expert.with_sigma(s),
        None => expert,
    };
    let next = AtomicUsize::new(0);
    let threads = cfg.threads.clamp(1, count.max(1));
    let results: Vec<Result<Vec<(usize, Episode)>, GenError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                let next = &next;
                let expert = expert.clone();
                s.spawn(move || -> Result<Vec<(usize, Episode)>, GenError> {
                    let mut env = Env::new(cfg.spec, &cfg.assets)?;
                    let mut expert = expert;
                    let mut out = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        if k >= count {
                            break;
                        }
                        let mut rng = episode_rng(cfg.seed, (first + k) as u64);
                        let ep = run_episode(&mut env, &mut expert, cfg.kind, cfg.steps, &mut rng)?;
                        out.push((k, ep));
                        progress();
                    }
                    Ok(out)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(GenError::Config("worker panicked".into())))
            })
            .collect()
    });
    let mut all: Vec<(usize, Episode)> = Vec::with_capacity(count);
    for r in results {
        all.extend(r?);
    }
    all.sort_by_key(|(k, _)| *k);
    Ok(all.into_iter().map(|(_, e)| e).collect())
}

/// Assembles episodes into OGBench's arrays, `actions` holding `label`'s actions; plus
/// `expert_directions`, `gait_phase` (ant) and, for [`ActionLabel::Expert`], `executed_actions`.
pub fn to_arrays(
    agent: Body,
    eps: &[Episode],
    nq: usize,
    nv: usize,
    label: ActionLabel,
) -> Vec<(&'static str, Array)> {
    let rows: usize = eps.iter().map(|e| e.steps).sum();
    let cat = |f: &dyn Fn(&Episode) -> &Vec<f32>| -> Vec<f32> {
        let mut v = Vec::new();
        for e in eps {
            v.extend_from_slice(f(e));
        }
        v
    };
    let mut terminals = Vec::with_capacity(rows);
    for e in eps {
        terminals.extend((0..e.steps).map(|t| t + 1 == e.steps));
    }
    let mut out = vec![
        (
            "observations",
            Array::f32_2d(rows, agent.obs_dim(), cat(&|e| &e.observations)),
        ),
        (
            "actions",
            Array::f32_2d(
                rows,
                agent.action_dim(),
                match label {
                    ActionLabel::Executed => cat(&|e| &e.actions),
                    ActionLabel::Expert => cat(&|e| &e.expert_actions),
                },
            ),
        ),
        (
            "terminals",
            Array {
                shape: vec![rows],
                data: Data::Bool(terminals),
            },
        ),
        ("qpos", Array::f32_2d(rows, nq, cat(&|e| &e.qpos))),
        ("qvel", Array::f32_2d(rows, nv, cat(&|e| &e.qvel))),
        (
            "expert_directions",
            Array::f32_2d(rows, 2, cat(&|e| &e.expert_directions)),
        ),
    ];
    if label == ActionLabel::Expert {
        out.push((
            "executed_actions",
            Array::f32_2d(rows, agent.action_dim(), cat(&|e| &e.actions)),
        ));
    }
    if agent == Body::Ant {
        out.push((
            "gait_phase",
            Array {
                shape: vec![rows],
                data: Data::F32(cat(&|e| &e.gait_phase)),
            },
        ));
    }
    out
}

/// `-val` path beside the train path (`data.npz` -> `data-val.npz`).
pub fn val_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    out.with_file_name(format!("{stem}-val.npz"))
}

/// Generates train and validation files.
pub fn generate(
    cfg: &GenConfig,
    out: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<GenSummary, GenError> {
    if cfg.episodes == 0 {
        return Err(GenError::Config("--episodes must be at least 1".into()));
    }
    if cfg.steps < 2 {
        return Err(GenError::Config(format!(
            "episode length must be at least 2, found {}",
            cfg.steps
        )));
    }
    let probe = Env::new(cfg.spec, &cfg.assets)?;
    let (nq, nv) = (probe.nq(), probe.nv());
    drop(probe);
    let n_val = cfg.episodes / 10;
    let train = generate_episodes(cfg, 0, cfg.episodes, progress)?;
    let mean_goals = train.iter().map(|e| e.goals_reached as f64).sum::<f64>() / train.len() as f64;
    let mut flipped = train.iter().filter(|e| e.flipped).count();
    write(out, &to_arrays(cfg.spec.body, &train, nq, nv, cfg.label))?;
    drop(train);
    let vp = if n_val > 0 {
        let val = generate_episodes(cfg, cfg.episodes, n_val, progress)?;
        let vp = val_path(out);
        write(&vp, &to_arrays(cfg.spec.body, &val, nq, nv, cfg.label))?;
        flipped += val.iter().filter(|e| e.flipped).count();
        Some(vp)
    } else {
        None
    };
    Ok(GenSummary {
        train_path: out.to_path_buf(),
        val_path: vp,
        train_episodes: cfg.episodes,
        val_episodes: n_val,
        steps: cfg.steps,
        mean_goals_per_episode: mean_goals,
        flipped_episodes: flipped,
    })
}

fn write(path: &Path, arrays: &[(&'static str, Array)]) -> Result<(), NpyError> {
    let refs: Vec<(&str, &Array)> = arrays.iter().map(|(n, a)| (*n, a)).collect();
    npy::write_npz(path, &refs)
}
