//! Every environment id the harness knows, in one table: its families, the ids of each, and how
//! to open one behind [`GoalEnv`]. A new family (an OGBench manipulation env, say) is one more
//! row here and one more [`GoalEnv`] implementation; evaluation needs nothing else.

use std::path::Path;

use crate::env::{Body, DatasetKind, Env, EnvError, EnvSpec};
use crate::goal_env::GoalEnv;
use crate::maze::MazeSize;

/// An env behind the trait, or why it could not be opened.
pub type Opened = Result<Box<dyn GoalEnv>, EnvError>;

/// A family of environment ids.
pub struct Family {
    /// The ids' first part, e.g. `antmaze`.
    pub name: &'static str,
    /// What the family is, for `sim-harness envs`.
    pub about: &'static str,
    /// Every canonical id of the family (OGBench's spelling, with `-v0`).
    pub ids: fn() -> Vec<String>,
    /// Opens the env of an id of this family (any spelling its parser accepts).
    pub open: fn(&str, &Path) -> Opened,
}

/// The families, in the order `sim-harness envs` lists them.
pub static FAMILIES: [Family; 3] = [
    Family {
        name: "pointmaze",
        about: "OGBench's point mass in the medium, large and giant mazes (2-d obs, 2-d action); scripted expert for `generate`",
        ids: || maze_ids(Body::Point),
        open: open_maze,
    },
    Family {
        name: "antmaze",
        about: "OGBench's quadruped in the mazes (29-d obs, 8-d action); scripted expert for `generate`",
        ids: || maze_ids(Body::Ant),
        open: open_maze,
    },
    Family {
        name: "humanoidmaze",
        about: "OGBench's humanoid in the mazes (69-d obs, 21-d action); evaluation only (no scripted expert)",
        ids: || maze_ids(Body::Humanoid),
        open: open_maze,
    },
];

/// The family an id belongs to (by its first part); an unknown one is an error listing them.
pub fn family_of(id: &str) -> Result<&'static Family, EnvError> {
    let first = id.split('-').next().unwrap_or_default();
    FAMILIES
        .iter()
        .find(|f| f.name == first)
        .ok_or_else(|| EnvError::UnknownFamily {
            id: id.to_string(),
            known: FAMILIES
                .iter()
                .map(|f| f.name)
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// Opens the env of `id` with the agent XMLs in `assets`.
pub fn open(id: &str, assets: &Path) -> Opened {
    (family_of(id)?.open)(id, assets)
}

/// Every id of every family.
pub fn all_ids() -> Vec<String> {
    FAMILIES.iter().flat_map(|f| (f.ids)()).collect()
}

fn maze_ids(body: Body) -> Vec<String> {
    let mut ids = Vec::new();
    for maze in MazeSize::ALL {
        for kind in [DatasetKind::Navigate, DatasetKind::Stitch] {
            let spec = EnvSpec {
                body,
                maze,
                kind: Some(kind),
            };
            ids.push(spec.id());
        }
    }
    ids
}

fn open_maze(id: &str, assets: &Path) -> Opened {
    Ok(Box::new(Env::new(EnvSpec::parse(id)?, assets)?))
}
