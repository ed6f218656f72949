//! Fidelity against OGBench itself: the golden JSON files are written by
//! `tests/golden/make_golden.py` from OGBench 1.2.2 on MuJoCo 3.17.0 (the same libmujoco that
//! this crate links), so the physics is expected to agree to rounding; tolerances are stated per
//! check.

use serde_json::Value;
use sim_harness::env::{Env, EnvSpec, default_assets_dir};
use sim_harness::maze::{Maze, MazeSize};

fn load(name: &str) -> Value {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name);
    serde_json::from_str(
        &std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .expect("golden JSON")
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn cells(v: &Value) -> Vec<(usize, usize)> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c[0].as_u64().unwrap() as usize,
                c[1].as_u64().unwrap() as usize,
            )
        })
        .collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Every geom of the compiled model against OGBench's compiled model, in id order (MuJoCo's
/// contact order follows geom ids): names, types, bodies, collision bits exactly, pos and size to
/// 1e-12 (they are parsed from the same decimal text).
fn check_geoms(env: &Env, golden: &Value, what: &str) {
    use mujoco_rs::prelude::MjtObjBase;
    let m = env.model();
    let g = golden.as_array().expect("geoms");
    assert_eq!(m.ffi().ngeom as usize, g.len(), "{what}: ngeom");
    for (k, gg) in g.iter().enumerate() {
        let name = m.id_to_name(MjtObjBase::mjOBJ_GEOM, k).unwrap_or("");
        assert_eq!(name, gg["name"].as_str().unwrap(), "{what}: geom {k} name");
        let ints = [
            ("type", m.geom_type()[k] as i64),
            ("body", m.geom_bodyid()[k] as i64),
            ("contype", m.geom_contype()[k] as i64),
            ("conaffinity", m.geom_conaffinity()[k] as i64),
        ];
        for (field, ours) in ints {
            assert_eq!(
                ours,
                gg[field].as_i64().unwrap(),
                "{what}: geom {k} ({name}) {field}"
            );
        }
        let d = max_abs_diff(&m.geom_pos()[k], &f64s(&gg["pos"]));
        assert!(d <= 1e-12, "{what}: geom {k} ({name}) pos differs by {d:e}");
        let d = max_abs_diff(&m.geom_size()[k], &f64s(&gg["size"]));
        assert!(
            d <= 1e-12,
            "{what}: geom {k} ({name}) size differs by {d:e}"
        );
    }
}

#[test]
fn maze_geometry_tasks_cells_and_oracle() {
    let g = load("maze.json");
    for size in MazeSize::ALL {
        let m = &g["mazes"][size.name()];
        let maze = Maze::new(size);
        // Map.
        let map: Vec<Vec<bool>> = m["map"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_i64() == Some(1))
                    .collect()
            })
            .collect();
        assert_eq!(map.len(), maze.rows());
        for (i, row) in map.iter().enumerate() {
            for (j, &w) in row.iter().enumerate() {
                assert_eq!(maze.is_wall((i, j)), w, "{size:?} cell ({i},{j})");
            }
        }
        // Walls as MuJoCo compiled them (exact: these are small integers).
        let walls = maze.walls();
        let gw = m["walls"].as_array().unwrap();
        assert_eq!(walls.len(), gw.len(), "{size:?} wall count");
        for (w, gw) in walls.iter().zip(gw) {
            assert_eq!(
                gw["name"].as_str().unwrap(),
                format!("block_{}_{}", w.cell.0, w.cell.1)
            );
            assert_eq!(f64s(&gw["pos"]), w.pos.to_vec());
            assert_eq!(f64s(&gw["size"]), w.half_size.to_vec());
        }
        let (fp, fs) = maze.floor();
        assert_eq!(f64s(&m["floor_pos"]), fp.to_vec(), "{size:?} floor pos");
        assert_eq!(f64s(&m["floor_size"]), fs.to_vec(), "{size:?} floor size");
        // The compiled MJCF (walls appended to the agent XML, floor moved and resized, target).
        let env = Env::new(
            EnvSpec::parse(&format!("pointmaze-{}", size.name())).unwrap(),
            &default_assets_dir(),
        )
        .expect("env");
        check_geoms(&env, &m["geoms"], &format!("pointmaze-{}", size.name()));
        // Tasks.
        let tasks = m["tasks"].as_array().unwrap();
        for (k, (init, goal)) in maze.tasks().iter().enumerate() {
            assert_eq!(cells(&tasks[k])[0], *init, "{size:?} task {} init", k + 1);
            assert_eq!(cells(&tasks[k])[1], *goal, "{size:?} task {} goal", k + 1);
        }
        assert_eq!(
            maze.free_cells(),
            cells(&m["free_cells"]),
            "{size:?} free cells"
        );
        assert_eq!(
            maze.vertex_cells(),
            cells(&m["vertex_cells"]),
            "{size:?} vertex cells"
        );
        // Oracle subgoals (exact: cell centres).
        for (k, o) in m["oracle"].as_array().unwrap().iter().enumerate() {
            let xy = f64s(&o["xy"]);
            let gxy = f64s(&o["goal_xy"]);
            let sub = maze.oracle_subgoal([xy[0], xy[1]], [gxy[0], gxy[1]]);
            assert_eq!(
                sub.to_vec(),
                f64s(&o["subgoal"]),
                "{size:?} oracle sample {k} at {xy:?} -> {gxy:?}"
            );
        }
    }
}

/// Per agent: (golden name, env id, obs tolerance over the recorded steps). All three agree to
/// rounding (largest deviations seen: point 3.6e-15, ant 2.2e-12, humanoid 1.3e-8, printed by
/// this test with `--nocapture`); the humanoid's contacts amplify rounding most, so its bound is
/// the loosest. A wrong step order, frame skip or observation term is off by far more.
const OBS_TOL: [(&str, &str, f64); 3] = [
    ("point", "pointmaze-medium", 1e-12),
    ("ant", "antmaze-medium", 1e-9),
    ("humanoid", "humanoidmaze-medium", 1e-6),
];

#[test]
fn agent_models_dynamics_and_goal_observations() {
    let g = load("agents.json");
    let assets = default_assets_dir();
    for (agent, id, tol) in OBS_TOL {
        let a = &g["agents"][agent];
        let mut env = Env::new(EnvSpec::parse(id).unwrap(), &assets).expect("env");
        assert_eq!(env.nq() as u64, a["nq"].as_u64().unwrap(), "{agent} nq");
        assert_eq!(env.nv() as u64, a["nv"].as_u64().unwrap(), "{agent} nv");
        assert_eq!(
            env.action_dim() as u64,
            a["nu"].as_u64().unwrap(),
            "{agent} nu"
        );
        assert_eq!(
            env.obs_dim() as u64,
            a["ob_dim"].as_u64().unwrap(),
            "{agent} ob_dim"
        );
        assert_eq!(
            env.timestep(),
            a["timestep"].as_f64().unwrap(),
            "{agent} timestep"
        );
        assert_eq!(
            env.model().qpos0().to_vec(),
            f64s(&a["qpos0"]),
            "{agent} qpos0"
        );
        check_geoms(&env, &a["geoms"], id);
        let mass = env.model().totalmass();
        assert!(
            (mass - a["total_mass"].as_f64().unwrap()).abs() < 1e-9,
            "{agent} mass {mass}"
        );

        for (k, ep) in a["episodes"].as_array().unwrap().iter().enumerate() {
            env.reset_physics();
            env.set_state(&f64s(&ep["qpos"]), &f64s(&ep["qvel"]))
                .unwrap();
            let gxy = f64s(&ep["goal_xy"]);
            env.set_goal_xy([gxy[0], gxy[1]]);
            let mut worst: f64 = 0.0;
            for (t, (act, ob)) in ep["actions"]
                .as_array()
                .unwrap()
                .iter()
                .zip(ep["observations"].as_array().unwrap())
                .enumerate()
            {
                let info = env.step(&f64s(act)).unwrap();
                let d = max_abs_diff(&env.obs(), &f64s(ob));
                worst = worst.max(d);
                assert!(
                    d <= tol,
                    "{agent} episode {k} step {t}: obs differs by {d:e} (tolerance {tol:e})"
                );
                let gs = ep["success"][t].as_f64().unwrap() > 0.5;
                assert_eq!(info.success, gs, "{agent} episode {k} step {t} success");
            }
            eprintln!("{agent} episode {k}: max obs deviation {worst:e}");
        }

        for (k, gc) in a["goal_construction"]
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
        {
            env.reset_physics();
            env.set_state(&f64s(&gc["base_qpos"]), &f64s(&gc["base_qvel"]))
                .unwrap();
            let actions: Vec<Vec<f64>> =
                gc["actions"].as_array().unwrap().iter().map(f64s).collect();
            assert_eq!(
                actions.len(),
                env.spec().body.goal_random_actions(),
                "{agent} random actions"
            );
            let gxy = f64s(&gc["goal_xy"]);
            let goal = env.goal_obs_after(&actions, [gxy[0], gxy[1]]).unwrap();
            let d = max_abs_diff(&goal, &f64s(&gc["goal_ob"]));
            assert!(d <= tol, "{agent} goal construction {k}: differs by {d:e}");
            assert_eq!(goal[..2], gxy[..], "{agent} goal xy");
            // Actual start: second base reset, then the start xy.
            let ob = f64s(&gc["ob"]);
            env.reset_physics();
            env.set_state(&f64s(&gc["start_base_qpos"]), &f64s(&gc["start_base_qvel"]))
                .unwrap();
            env.set_xy([ob[0], ob[1]]);
            let d = max_abs_diff(&env.obs(), &ob);
            assert!(d <= 1e-9, "{agent} start observation {k}: differs by {d:e}");
        }
    }
}
