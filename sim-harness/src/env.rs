//! Locomaze environments (`ogbench/locomaze/{maze,point,ant,humanoid}.py`) on MuJoCo.

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::*;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::maze::{Cell, Maze, MazeSize, XY_NOISE};
use crate::mjcf;

/// The robot body of a locomaze env (OGBench calls it the agent: `pointmaze`, `antmaze`,
/// `humanoidmaze`); not an RL agent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Body {
    /// Point mass moved by position increments (2-d obs, 2-d action).
    Point,
    /// Quadruped (29-d obs, 8-d action).
    Ant,
    /// DMC humanoid (69-d obs, 21-d action).
    Humanoid,
}

impl Body {
    /// Env-id prefix (`pointmaze`, ...).
    pub fn prefix(self) -> &'static str {
        match self {
            Body::Point => "pointmaze",
            Body::Ant => "antmaze",
            Body::Humanoid => "humanoidmaze",
        }
    }
    /// Agent XML file name in the OGBench assets.
    pub fn xml_name(self) -> &'static str {
        match self {
            Body::Point => "point.xml",
            Body::Ant => "ant.xml",
            Body::Humanoid => "humanoid.xml",
        }
    }
    /// Observation dimension (docs/ogbench.md 1.4).
    pub fn obs_dim(self) -> usize {
        match self {
            Body::Point => 2,
            Body::Ant => 29,
            Body::Humanoid => 69,
        }
    }
    /// Action dimension.
    pub fn action_dim(self) -> usize {
        match self {
            Body::Point => 2,
            Body::Ant => 8,
            Body::Humanoid => 21,
        }
    }
    /// Success radius on xy.
    pub fn goal_tolerance(self) -> f64 {
        match self {
            Body::Point => 1.0,
            _ => 0.5,
        }
    }
    /// Random actions applied before recording the goal observation.
    pub fn goal_random_actions(self) -> usize {
        match self {
            Body::Humanoid => 40,
            _ => 5,
        }
    }
    /// Control period in seconds (timestep x frame skip).
    pub fn control_dt(self) -> f64 {
        match self {
            Body::Humanoid => 0.025,
            _ => 0.1,
        }
    }
}

/// The dataset flavour named in an env id.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetKind {
    /// New goals whenever the current one is reached.
    Navigate,
    /// One goal four cells away per short episode.
    Stitch,
}

impl DatasetKind {
    /// Name in env ids.
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Navigate => "navigate",
            DatasetKind::Stitch => "stitch",
        }
    }
}

/// Parsed env id such as `antmaze-large-navigate-v0` (or the shorthand `antmaze-large`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct EnvSpec {
    /// Body.
    pub body: Body,
    /// Maze layout.
    pub maze: MazeSize,
    /// Dataset kind when the id names one.
    pub kind: Option<DatasetKind>,
}

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The env id cannot be parsed.
    #[error(
        "unknown env id '{0}': expected {{pointmaze,antmaze,humanoidmaze}}-{{medium,large,giant}}[-{{navigate,stitch}}][-v0], e.g. antmaze-medium-navigate-v0"
    )]
    BadId(String),
    /// An env id of no family the harness knows ([`crate::registry::FAMILIES`]).
    #[error(
        "unknown env id '{id}': expected an id of one of the families {known} (`sim-harness envs` lists every id)"
    )]
    UnknownFamily {
        /// The id given.
        id: String,
        /// The families, comma-separated.
        known: String,
    },
    /// The agent XML cannot be read.
    #[error("cannot read agent XML {path}: {source} (run scripts/setup-mujoco.sh first)")]
    Xml {
        /// Path tried.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// MJCF edit failed.
    #[error(transparent)]
    Mjcf(#[from] mjcf::MjcfError),
    /// MuJoCo refused the model.
    #[error("MuJoCo could not compile the maze model: {0}")]
    Compile(String),
    /// The compiled model does not have the sizes this env expects.
    #[error("compiled model field {field}: expected {expected}, found {found}")]
    Layout {
        /// Field name.
        field: &'static str,
        /// Expected value.
        expected: usize,
        /// Found value.
        found: usize,
    },
    /// A vector passed in has the wrong length.
    #[error("{what}: expected length {expected}, found {found}")]
    Length {
        /// What was passed.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Found length.
        found: usize,
    },
    /// A value passed in is NaN or infinite.
    #[error("{what} contains a non-finite value at index {index}")]
    NonFinite {
        /// What was passed.
        what: &'static str,
        /// First bad index.
        index: usize,
    },
    /// The humanoid reset could not find a contact-free pose.
    #[error("humanoid reset found no contact-free pose in {0} tries")]
    NoFreePose(usize),
    /// A task id the maze does not have (each has OGBench's five).
    #[error("task id {0} out of range: expected 1..=5")]
    Task(usize),
}

impl EnvSpec {
    /// Parses an OGBench env id; `-v0` and the dataset kind are optional.
    pub fn parse(id: &str) -> Result<Self, EnvError> {
        // An id of no known family is named as such; a maze id spelt wrong, by the maze grammar.
        crate::registry::family_of(id)?;
        let bad = || EnvError::BadId(id.to_string());
        let s = id.strip_suffix("-v0").unwrap_or(id);
        let mut parts = s.split('-');
        let agent = match parts.next() {
            Some("pointmaze") => Body::Point,
            Some("antmaze") => Body::Ant,
            Some("humanoidmaze") => Body::Humanoid,
            _ => return Err(bad()),
        };
        let maze = parts.next().and_then(MazeSize::from_name).ok_or_else(bad)?;
        let kind = match parts.next() {
            None => None,
            Some("navigate") => Some(DatasetKind::Navigate),
            Some("stitch") => Some(DatasetKind::Stitch),
            Some(_) => return Err(bad()),
        };
        if parts.next().is_some() {
            return Err(bad());
        }
        Ok(EnvSpec {
            body: agent,
            maze,
            kind,
        })
    }

    /// Canonical OGBench id (`navigate` when no kind was given).
    pub fn id(&self) -> String {
        format!(
            "{}-{}-{}-v0",
            self.body.prefix(),
            self.maze.name(),
            self.kind.unwrap_or(DatasetKind::Navigate).name()
        )
    }

    /// Evaluation episode cap (`ogbench/locomaze/__init__.py`).
    pub fn eval_cap(&self) -> usize {
        match (self.body, self.maze) {
            (Body::Humanoid, MazeSize::Giant) => 4000,
            (Body::Humanoid, _) => 2000,
            _ => 1000,
        }
    }

    /// Dataset defaults `(train episodes, episode length)` from `commands.sh` (docs/ogbench.md 2.4).
    pub fn dataset_defaults(&self, kind: DatasetKind) -> (usize, usize) {
        match (self.body, kind, self.maze) {
            (Body::Humanoid, DatasetKind::Navigate, MazeSize::Giant) => (1000, 4001),
            (Body::Humanoid, DatasetKind::Navigate, _) => (1000, 2001),
            (Body::Humanoid, DatasetKind::Stitch, MazeSize::Giant) => (10000, 401),
            (Body::Humanoid, DatasetKind::Stitch, _) => (5000, 401),
            (_, DatasetKind::Navigate, MazeSize::Giant) => (500, 2001),
            (_, DatasetKind::Navigate, _) => (1000, 1001),
            (_, DatasetKind::Stitch, _) => (5000, 201),
        }
    }
}

/// Directory holding `point.xml`, `ant.xml`, `humanoid.xml`: `$SIM_HARNESS_ASSETS` if set, else
/// the `third_party/ogbench/assets` that `scripts/setup-mujoco.sh` fills.
pub fn default_assets_dir() -> PathBuf {
    match std::env::var_os("SIM_HARNESS_ASSETS") {
        Some(p) => PathBuf::from(p),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../third_party/ogbench/assets"),
    }
}

/// Result of one environment step.
#[derive(Clone, Copy, Debug)]
pub struct StepInfo {
    /// `||xy - goal_xy|| <= tolerance` after the step.
    pub success: bool,
}

/// One locomaze environment instance.
pub struct Env {
    spec: EnvSpec,
    maze: Maze,
    data: MjData<Box<MjModel>>,
    goal_xy: [f64; 2],
    /// Body ids used by the humanoid observation: torso, head, left_hand, left_foot, right_hand,
    /// right_foot.
    humanoid_bodies: [usize; 6],
}

impl Env {
    /// Builds the env from the agent XML in `assets_dir`.
    pub fn new(spec: EnvSpec, assets_dir: &Path) -> Result<Self, EnvError> {
        let path = assets_dir.join(spec.body.xml_name());
        let agent_xml =
            std::fs::read_to_string(&path).map_err(|source| EnvError::Xml { path, source })?;
        let maze = Maze::new(spec.maze);
        let xml = mjcf::build_maze_xml(&agent_xml, &maze)?;
        let model = MjModel::from_xml_string(&xml).map_err(|e| EnvError::Compile(e.to_string()))?;
        let model = Box::new(model);
        let (nu, obs) = (model.ffi().nu as usize, spec.body.action_dim());
        if nu != obs {
            return Err(EnvError::Layout {
                field: "nu",
                expected: obs,
                found: nu,
            });
        }
        let mut humanoid_bodies = [0; 6];
        if spec.body == Body::Humanoid {
            for (k, name) in [
                "torso",
                "head",
                "left_hand",
                "left_foot",
                "right_hand",
                "right_foot",
            ]
            .iter()
            .enumerate()
            {
                humanoid_bodies[k] =
                    model
                        .name_to_id(MjtObjBase::mjOBJ_BODY, name)
                        .ok_or(EnvError::Layout {
                            field: "humanoid body",
                            expected: 1,
                            found: 0,
                        })?;
            }
        }
        let data = MjData::new(model);
        Ok(Env {
            spec,
            maze,
            data,
            goal_xy: [0.0; 2],
            humanoid_bodies,
        })
    }

    /// Convenience: parse the id and use the default assets dir.
    pub fn from_id(id: &str) -> Result<Self, EnvError> {
        Env::new(EnvSpec::parse(id)?, &default_assets_dir())
    }

    /// The env spec.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    /// The maze.
    pub fn maze(&self) -> &Maze {
        &self.maze
    }
    /// `nq`.
    pub fn nq(&self) -> usize {
        self.data.model().ffi().nq as usize
    }
    /// `nv`.
    pub fn nv(&self) -> usize {
        self.data.model().ffi().nv as usize
    }
    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.spec.body.obs_dim()
    }
    /// Action dimension.
    pub fn action_dim(&self) -> usize {
        self.spec.body.action_dim()
    }
    /// Physics timestep of the compiled model.
    pub fn timestep(&self) -> f64 {
        self.data.model().opt().timestep
    }
    /// Current qpos.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }
    /// Current qvel.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }
    /// Body xy (`qpos[0..2]`).
    pub fn xy(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [q[0], q[1]]
    }
    /// Current goal xy.
    pub fn goal_xy(&self) -> [f64; 2] {
        self.goal_xy
    }
    /// Sets the goal xy used for success (`set_goal`). The `target` marker geom is not moved:
    /// it never collides, and nothing here renders.
    pub fn set_goal_xy(&mut self, xy: [f64; 2]) {
        self.goal_xy = xy;
    }
    /// World z component of the torso's up axis (1 upright, below 0 upside down), from the free
    /// root joint's quaternion; `None` for the point, which has no orientation.
    pub fn torso_up_z(&self) -> Option<f64> {
        if self.spec.body == Body::Point {
            return None;
        }
        let q = &self.data.qpos()[3..7];
        let n2: f64 = q.iter().map(|c| c * c).sum();
        // Third row, third column of the rotation matrix of the (normalised) quaternion.
        Some(1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]) / n2)
    }

    /// True when the agent is within the success radius of the goal.
    pub fn is_success(&self) -> bool {
        let [x, y] = self.xy();
        let d = ((x - self.goal_xy[0]).powi(2) + (y - self.goal_xy[1]).powi(2)).sqrt();
        d <= self.spec.body.goal_tolerance()
    }

    /// The compiled MuJoCo model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// `mj_resetData`: qpos0, zero velocities, zero ctrl and a cleared solver warm start.
    pub fn reset_physics(&mut self) {
        self.data.reset();
    }

    /// Sets qpos and qvel and recomputes derived quantities (gymnasium `set_state`).
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        check("qpos", qpos, self.nq())?;
        check("qvel", qvel, self.nv())?;
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        Ok(())
    }

    /// Moves the agent to `xy` keeping everything else (`set_xy`).
    pub fn set_xy(&mut self, xy: [f64; 2]) {
        let q = self.data.qpos_mut();
        q[0] = xy[0];
        q[1] = xy[1];
        self.data.forward();
    }

    /// `mj_resetData` followed by the agent's `reset_model` noise (docs/ogbench.md 1.5 item 5).
    pub fn base_reset<R: Rng>(&mut self, rng: &mut R) -> Result<(), EnvError> {
        self.data.reset();
        let (nq, nv) = (self.nq(), self.nv());
        match self.spec.body {
            Body::Point | Body::Ant => {
                let qpos0 = self.data.model().qpos0().to_vec();
                let qpos: Vec<f64> = qpos0
                    .iter()
                    .map(|q| q + rng.random_range(-0.1..0.1))
                    .collect();
                let qvel: Vec<f64> = (0..nv).map(|_| 0.1 * normal(rng)).collect();
                self.set_state(&qpos, &qvel)?;
            }
            Body::Humanoid => {
                let ranges: Vec<[f64; 2]> = self.data.model().jnt_range().to_vec();
                const TRIES: usize = 10_000;
                let mut ok = false;
                for _ in 0..TRIES {
                    // Root position stays at qpos0; orientation = normalised U[0,1)^4, as
                    // OGBench does (not uniform on SO(3)).
                    let mut quat = [0.0f64; 4];
                    for c in &mut quat {
                        *c = rng.random::<f64>();
                    }
                    let n = quat.iter().map(|c| c * c).sum::<f64>().sqrt();
                    let qvel: Vec<f64> = (0..nv).map(|_| 0.1 * normal(rng)).collect();
                    let qpos = self.data.qpos_mut();
                    for k in 0..4 {
                        qpos[3 + k] = quat[k] / n;
                    }
                    for (jid, r) in ranges.iter().enumerate().skip(1) {
                        qpos[6 + jid] = r[0] + (r[1] - r[0]) * rng.random::<f64>();
                    }
                    debug_assert!(6 + ranges.len() <= nq);
                    self.data.qvel_mut().copy_from_slice(&qvel);
                    // OGBench disables actuation for this forward pass; ctrl is zero after
                    // mj_resetData, so actuation adds nothing and the contact count is the same.
                    self.data.forward();
                    if self.data.ncon() == 0 {
                        ok = true;
                        break;
                    }
                }
                if !ok {
                    return Err(EnvError::NoFreePose(TRIES));
                }
            }
        }
        Ok(())
    }

    /// Advances one control step with `action` (no clipping here, as in OGBench; MuJoCo clamps
    /// ctrl to ctrlrange for ant and humanoid, the point moves by 0.2 * action).
    pub fn step(&mut self, action: &[f64]) -> Result<StepInfo, EnvError> {
        check("action", action, self.action_dim())?;
        match self.spec.body {
            Body::Point => {
                // Position increment, velocity zeroed, then 5 physics steps that only resolve
                // wall contacts (point.py; the actuators are unused).
                let q = self.data.qpos_mut();
                q[0] += 0.2 * action[0];
                q[1] += 0.2 * action[1];
                self.data.qvel_mut().fill(0.0);
                for _ in 0..5 {
                    self.data.step();
                }
            }
            Body::Ant => {
                self.data.ctrl_mut().copy_from_slice(action);
                for _ in 0..5 {
                    self.data.step();
                }
                // gymnasium also calls mj_rnePostConstraint here; it only fills cacc/cfrc_*,
                // which neither the observation nor the next step reads.
            }
            Body::Humanoid => {
                // DMC step order (humanoid.py): step2 (finishing the step1 of the previous call
                // or of the reset's forward), 4 full steps, then step1.
                self.data.ctrl_mut().copy_from_slice(action);
                self.data.step2();
                for _ in 0..4 {
                    self.data.step();
                }
                self.data.step1();
            }
        }
        Ok(StepInfo {
            success: self.is_success(),
        })
    }

    /// Writes the current observation (docs/ogbench.md 1.4) into `out`.
    pub fn observe(&self, out: &mut Vec<f64>) {
        out.clear();
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        match self.spec.body {
            Body::Point => out.extend_from_slice(qpos),
            Body::Ant => {
                out.extend_from_slice(qpos);
                out.extend_from_slice(qvel);
            }
            Body::Humanoid => {
                let [torso, head, lh, lf, rh, rf] = self.humanoid_bodies;
                let xpos = self.data.xpos();
                let xmat = self.data.xmat();
                out.extend_from_slice(&qpos[0..2]);
                out.extend_from_slice(&qpos[7..]);
                out.push(xpos[head][2]);
                let m = xmat[torso];
                for b in [lh, lf, rh, rf] {
                    let d = [
                        xpos[b][0] - xpos[torso][0],
                        xpos[b][1] - xpos[torso][1],
                        xpos[b][2] - xpos[torso][2],
                    ];
                    // Row vector times the torso rotation matrix (row-major xmat).
                    for c in 0..3 {
                        out.push(d[0] * m[c] + d[1] * m[3 + c] + d[2] * m[6 + c]);
                    }
                }
                out.extend_from_slice(&m[6..9]);
                out.extend_from_slice(&self.data.sensordata()[0..3]);
                out.extend_from_slice(qvel);
            }
        }
    }

    /// Observation as a fresh vector.
    pub fn obs(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.obs_dim());
        self.observe(&mut v);
        v
    }

    /// From the current (base-reset) state: apply `actions`, move to `goal_xy`, and return the
    /// observation there: OGBench's goal observation (docs/ogbench.md 1.5 item 3).
    pub fn goal_obs_after(
        &mut self,
        actions: &[Vec<f64>],
        goal_xy: [f64; 2],
    ) -> Result<Vec<f64>, EnvError> {
        for a in actions {
            self.step(a)?;
        }
        self.set_xy(goal_xy);
        Ok(self.obs())
    }

    /// `MazeEnv.reset` with a given task: noisy start and goal, goal observation built from a
    /// base reset plus random actions, then the actual start. Returns `(obs, goal_obs)`.
    pub fn reset_task<R: Rng>(
        &mut self,
        init: Cell,
        goal: Cell,
        rng: &mut R,
    ) -> Result<(Vec<f64>, Vec<f64>), EnvError> {
        let init_xy = add_noise(Maze::ij_to_xy(init), rng);
        let goal_xy = add_noise(Maze::ij_to_xy(goal), rng);
        self.base_reset(rng)?;
        let na = self.action_dim();
        let actions: Vec<Vec<f64>> = (0..self.spec.body.goal_random_actions())
            .map(|_| (0..na).map(|_| rng.random_range(-1.0..=1.0)).collect())
            .collect();
        let goal_obs = self.goal_obs_after(&actions, goal_xy)?;
        self.base_reset(rng)?;
        self.set_goal_xy(goal_xy);
        self.set_xy(init_xy);
        Ok((self.obs(), goal_obs))
    }
}

/// Cell centre plus U(-1, 1) noise per axis (`add_noise`).
pub fn add_noise<R: Rng>(xy: [f64; 2], rng: &mut R) -> [f64; 2] {
    let nx = rng.random_range(-1.0..1.0) * XY_NOISE;
    let ny = rng.random_range(-1.0..1.0) * XY_NOISE;
    [xy[0] + nx, xy[1] + ny]
}

fn normal<R: Rng>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

fn check(what: &'static str, v: &[f64], expected: usize) -> Result<(), EnvError> {
    if v.len() != expected {
        return Err(EnvError::Length {
            what,
            expected,
            found: v.len(),
        });
    }
    if let Some(index) = v.iter().position(|x| !x.is_finite()) {
        return Err(EnvError::NonFinite { what, index });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dataset_defaults_and_caps_match_spec() {
        // docs/ogbench.md 2.4 (episodes x rows) and 1.3 (eval caps).
        for (id, eps, rows, cap) in [
            ("pointmaze-medium-navigate-v0", 1000, 1001, 1000),
            ("pointmaze-giant-navigate-v0", 500, 2001, 1000),
            ("pointmaze-large-stitch-v0", 5000, 201, 1000),
            ("antmaze-large-navigate-v0", 1000, 1001, 1000),
            ("antmaze-giant-navigate-v0", 500, 2001, 1000),
            ("antmaze-giant-stitch-v0", 5000, 201, 1000),
            ("humanoidmaze-large-navigate-v0", 1000, 2001, 2000),
            ("humanoidmaze-giant-navigate-v0", 1000, 4001, 4000),
            ("humanoidmaze-medium-stitch-v0", 5000, 401, 2000),
            ("humanoidmaze-giant-stitch-v0", 10000, 401, 4000),
        ] {
            let s = EnvSpec::parse(id).unwrap();
            assert_eq!(s.dataset_defaults(s.kind.unwrap()), (eps, rows), "{id}");
            assert_eq!(s.eval_cap(), cap, "{id}");
            assert_eq!(s.id(), id);
        }
    }

    #[test]
    fn parse_ids() {
        let s = EnvSpec::parse("antmaze-medium-navigate-v0").unwrap();
        assert_eq!(
            (s.body, s.maze, s.kind),
            (Body::Ant, MazeSize::Medium, Some(DatasetKind::Navigate))
        );
        let s = EnvSpec::parse("humanoidmaze-giant").unwrap();
        assert_eq!(
            (s.body, s.maze, s.kind),
            (Body::Humanoid, MazeSize::Giant, None)
        );
        assert_eq!(s.id(), "humanoidmaze-giant-navigate-v0");
        assert_eq!(
            EnvSpec::parse("pointmaze-large-stitch").unwrap().kind,
            Some(DatasetKind::Stitch)
        );
        for bad in [
            "antmaze",
            "antmaze-huge",
            "cube-single-play-v0",
            "antmaze-medium-explore",
            "antmaze-medium-navigate-x",
        ] {
            assert!(EnvSpec::parse(bad).is_err(), "{bad}");
        }
    }
}
