//! OGBench locomaze environments on MuJoCo, scripted experts, dataset generation in OGBench's
//! `.npz` layout, and evaluation of `lavl_runtime` policies on the five OGBench tasks.
//!
//! Facts re-implemented here are in `docs/ogbench.md` (sections 1 and 2) and
//! `docs/ant-expert.md`. The MuJoCo library and the agent XMLs come from
//! `scripts/setup-mujoco.sh`.
#![warn(missing_docs)]

pub mod curves;
pub mod env;
pub mod eval;
pub mod expert;
pub mod faults;
pub mod generate;
pub mod goal_env;
pub mod maze;
pub mod mjcf;
pub mod plot;
pub mod png;
pub mod policy;
pub mod registry;
pub mod replay;
pub mod valueplot;
pub mod values;

pub use env::{Body, DatasetKind, Env, EnvError, EnvSpec};
pub use goal_env::GoalEnv;
pub use maze::{Maze, MazeSize};
