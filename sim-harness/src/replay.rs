//! Open-loop replay of recorded actions from a recorded initial state.

use std::path::Path;

use crate::env::{Env, EnvError};
use lavl_datafiles::npy::{self, Array, NpyError};

/// Errors of replay.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading/writing arrays.
    #[error(transparent)]
    Npy(#[from] NpyError),
    /// Env failure.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Shapes do not fit the env.
    #[error("{what}: expected shape {expected}, found {found:?}")]
    Shape {
        /// Array.
        what: &'static str,
        /// Expected shape (text).
        expected: String,
        /// Found shape.
        found: Vec<usize>,
    },
}

/// Replay outcome.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ReplaySummary {
    /// Rows written.
    pub rows: usize,
    /// Max |replayed qpos - recorded qpos| over rows, when qpos had one row per action.
    pub max_qpos_dev: Option<f64>,
}

fn rows_of(what: &'static str, a: &Array, cols: usize) -> Result<usize, ReplayError> {
    match a.shape.as_slice() {
        [r, c] if *c == cols && *r > 0 => Ok(*r),
        // A single state may come as a 1-d array.
        [n] if *n == cols => Ok(1),
        _ => Err(ReplayError::Shape {
            what,
            expected: format!("(N, {cols}) with N >= 1"),
            found: a.shape.clone(),
        }),
    }
}

/// Starts from row 0 of `qpos`/`qvel`, applies every action row in turn and returns the
/// observation before each action (dataset alignment: row t = s_t). When `qpos` has as many rows
/// as `actions`, the replayed qpos is compared with the recorded one.
pub fn replay(
    env: &mut Env,
    qpos: &Array,
    qvel: &Array,
    actions: &Array,
) -> Result<(Array, ReplaySummary), ReplayError> {
    let (nq, nv, na, od) = (env.nq(), env.nv(), env.action_dim(), env.obs_dim());
    let rq = rows_of("qpos", qpos, nq)?;
    let rv = rows_of("qvel", qvel, nv)?;
    let ra = rows_of("actions", actions, na)?;
    if rv != rq {
        return Err(ReplayError::Shape {
            what: "qvel",
            expected: format!("({rq}, {nv}), as many rows as qpos"),
            found: qvel.shape.clone(),
        });
    }
    let (q, v, a) = (qpos.to_f64(), qvel.to_f64(), actions.to_f64());
    // A clean mj_resetData first, so that nothing of an earlier run (time, ctrl, warm start)
    // leaks into the replay.
    env.reset_physics();
    env.set_state(&q[..nq], &v[..nv])?;
    let mut out = Vec::with_capacity(ra * od);
    let mut dev: f64 = 0.0;
    let mut ob = Vec::new();
    for t in 0..ra {
        env.observe(&mut ob);
        out.extend(ob.iter().map(|&x| x as f32));
        if rq == ra {
            for (x, y) in env.qpos().iter().zip(&q[t * nq..(t + 1) * nq]) {
                dev = dev.max((x - y).abs());
            }
        }
        env.step(&a[t * na..(t + 1) * na])?;
    }
    Ok((
        Array::f32_2d(ra, od, out),
        ReplaySummary {
            rows: ra,
            max_qpos_dev: (rq == ra).then_some(dev),
        },
    ))
}

/// File-level replay: reads the three `.npy` files and writes the observations.
pub fn replay_files(
    env: &mut Env,
    qpos: &Path,
    qvel: &Path,
    actions: &Path,
    out: &Path,
) -> Result<ReplaySummary, ReplayError> {
    let (q, v, a) = (
        npy::read_npy(qpos)?,
        npy::read_npy(qvel)?,
        npy::read_npy(actions)?,
    );
    let (obs, summary) = replay(env, &q, &v, &a)?;
    npy::write_npy(out, &obs)?;
    Ok(summary)
}
