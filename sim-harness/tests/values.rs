//! Value-landscape states, their plot, expert trajectories and the Kendall statistic, checked
//! against hand-computed references.

use lavl_datafiles::npy::{self, Array, Data};
use plotters::prelude::*;
use sim_harness::generate::episode_rng;
use sim_harness::maze::{MAZE_UNIT, Maze, MazeSize};
use sim_harness::valueplot::{self, GOAL, Layout, ValuePanel, WALL, viridis};
use sim_harness::values::{self, GridLayout, StatesFile, TrajConfig};
use sim_harness::{Env, EnvSpec};

fn env(id: &str) -> Env {
    Env::from_id(id).unwrap_or_else(|e| panic!("{id}: {e}"))
}

#[test]
fn grid_covers_exactly_the_free_cells() {
    for (size, res) in [
        (MazeSize::Medium, 1.0),
        (MazeSize::Large, 2.0),
        (MazeSize::Giant, 0.5),
    ] {
        let maze = Maze::new(size);
        let g = GridLayout::new(&maze, res).unwrap();
        let (x0, x1, y0, y1) = maze.bounds();
        assert_eq!(g.extent, [x0, x1, y0, y1]);
        assert_eq!(g.nx, ((x1 - x0) * res) as usize);
        assert_eq!(g.ny, ((y1 - y0) * res) as usize);
        // A free cell is MAZE_UNIT x MAZE_UNIT, so it holds (MAZE_UNIT * res)^2 grid points.
        let per_cell = (MAZE_UNIT * res).powi(2) as usize;
        assert_eq!(g.xy.len(), maze.free_cells().len() * per_cell, "{size:?}");
        assert_eq!(g.index.len(), g.xy.len());
        assert!(
            g.index.windows(2).all(|w| w[0] < w[1]),
            "row-major, increasing"
        );
        for (&k, p) in g.index.iter().zip(&g.xy) {
            let (iy, ix) = (k / g.nx, k % g.nx);
            let cx = x0 + (ix as f64 + 0.5) / res;
            let cy = y0 + (iy as f64 + 0.5) / res;
            assert!((p[0] - cx).abs() < 1e-9 && (p[1] - cy).abs() < 1e-9);
            let (i, j) = Maze::xy_to_ij(*p);
            assert!(maze.is_free(i, j), "{p:?} is not in a free cell");
        }
    }
    assert!(GridLayout::new(&Maze::new(MazeSize::Medium), 0.0).is_err());
    let e = GridLayout::new(&Maze::new(MazeSize::Medium), f64::NAN).unwrap_err();
    assert!(e.to_string().starts_with("--resolution: expected"), "{e}");
}

#[test]
fn point_states_are_the_grid_and_the_goal_is_the_task_goal_cell() {
    let mut e = env("pointmaze-medium");
    let vs = values::value_states(&mut e, 3, 1.0, 0).unwrap();
    let (_, goal_cell) = Maze::new(MazeSize::Medium).tasks()[2];
    assert_eq!(vs.goal_xy, Maze::ij_to_xy(goal_cell));
    // The point's observation is its xy (qpos), so the goal observation is the goal xy.
    assert_eq!(vs.goal, Maze::ij_to_xy(goal_cell).to_vec());
    assert_eq!(vs.obs_dim, 2);
    for (row, p) in vs.observations.chunks_exact(2).zip(&vs.grid.xy) {
        assert_eq!(row, p);
    }
    let e2 = values::value_states(&mut e, 6, 1.0, 0).unwrap_err();
    assert_eq!(
        e2.to_string(),
        "--task: expected an evaluation task id in 1..=5, found 6"
    );
}

#[test]
fn ant_states_are_the_noise_free_reset_pose_moved_to_each_xy() {
    let mut e = env("antmaze-medium");
    let qpos0 = e.model().qpos0().to_vec();
    let vs = values::value_states(&mut e, 1, 0.5, 7).unwrap();
    assert_eq!(vs.obs_dim, 29);
    let (_, goal_cell) = Maze::new(MazeSize::Medium).tasks()[0];
    for (row, p) in vs.observations.chunks_exact(29).zip(&vs.grid.xy) {
        assert_eq!(&row[..2], p);
        assert_eq!(&row[2..15], &qpos0[2..15], "joints and torso as qpos0");
        assert!(row[15..].iter().all(|&v| v == 0.0), "zero velocity");
    }
    // Goal: at the goal cell's centre, but the pose after the reset noise and 5 random actions.
    assert_eq!(&vs.goal[..2], &Maze::ij_to_xy(goal_cell));
    assert!(
        vs.goal[2..15]
            .iter()
            .zip(&qpos0[2..15])
            .any(|(a, b)| (a - b).abs() > 1e-3)
    );
    assert!(vs.goal[15..].iter().any(|&v| v != 0.0));
    // Same seed, same goal; another seed, another goal pose.
    let again = values::value_states(&mut e, 1, 0.5, 7).unwrap();
    assert_eq!(again.goal, vs.goal);
    assert_eq!(again.observations, vs.observations);
    let other = values::value_states(&mut e, 1, 0.5, 8).unwrap();
    assert_ne!(other.goal, vs.goal);
}

#[test]
fn states_file_roundtrip_and_layout() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("s.npz");
    let mut e = env("antmaze-large");
    let vs = values::value_states(&mut e, 2, 1.0, 0).unwrap();
    vs.write_npz(&p).unwrap();
    let a = npy::read_npz(&p).unwrap();
    let n = vs.len();
    let shape = |name: &str| npy::get(&p, &a, name).unwrap().shape.clone();
    assert_eq!(shape("observations"), vec![n, 29]);
    assert_eq!(shape("goal"), vec![29]);
    assert_eq!(shape("xy"), vec![n, 2]);
    assert_eq!(shape("grid_index"), vec![n]);
    let gs = npy::get(&p, &a, "grid_shape").unwrap();
    assert_eq!(
        gs.data,
        Data::I64(vec![36, 48]),
        "[ny, nx] of the 9 x 12 maze at 1 per unit"
    );
    assert!(matches!(
        npy::get(&p, &a, "observations").unwrap().data,
        Data::F32(_)
    ));
    let back = StatesFile::read(&p).unwrap();
    assert_eq!(back.env_id, "antmaze-large-navigate-v0");
    assert_eq!(back.goal_xy, vs.goal_xy);
    assert_eq!(back.grid.index, vs.grid.index);
    assert_eq!((back.grid.nx, back.grid.ny), (vs.grid.nx, vs.grid.ny));
    assert_eq!(back.grid.extent, vs.grid.extent);
    // xy went through f32; the grid points are multiples of 0.5, exact in f32.
    assert_eq!(back.grid.xy, vs.grid.xy);
}

#[test]
fn read_values_checks_length_dtype_and_finiteness() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.npy");
    npy::write_npy(
        &p,
        &Array {
            shape: vec![3],
            data: Data::F32(vec![1.0, 2.0, 3.0]),
        },
    )
    .unwrap();
    assert_eq!(values::read_values(&p, 3).unwrap(), vec![1.0, 2.0, 3.0]);
    let e = values::read_values(&p, 4).unwrap_err().to_string();
    assert!(
        e.contains("expected shape [4] or [4, 1]") && e.contains("found shape [3]"),
        "{e}"
    );
    npy::write_npy(
        &p,
        &Array {
            shape: vec![2, 1],
            data: Data::F64(vec![1.0, f64::NAN]),
        },
    )
    .unwrap();
    let e = values::read_values(&p, 2).unwrap_err().to_string();
    assert!(e.contains("finite values") && e.contains("row 1"), "{e}");
    npy::write_npy(
        &p,
        &Array {
            shape: vec![1],
            data: Data::I64(vec![1]),
        },
    )
    .unwrap();
    assert!(
        values::read_values(&p, 1)
            .unwrap_err()
            .to_string()
            .contains("float32 or float64")
    );
}

#[test]
fn viridis_endpoints() {
    assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
    assert_eq!(viridis(0.5), RGBColor(33, 144, 141));
    assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
    assert_eq!(viridis(-3.0), viridis(0.0));
    assert_eq!(viridis(7.0), viridis(1.0));
    // Halfway between the first two anchors.
    assert_eq!(viridis(0.0625), RGBColor(70, 23, 103));
}

fn pixel(buf: &[u8], w: u32, (x, y): (i32, i32)) -> RGBColor {
    let k = 3 * (y as usize * w as usize + x as usize);
    RGBColor(buf[k], buf[k + 1], buf[k + 2])
}

#[test]
fn heat_map_pixels_follow_the_values() {
    // Synthetic V = -distance to the goal, two panels (the second negated), rendered in memory.
    let maze = Maze::new(MazeSize::Medium);
    let grid = GridLayout::new(&maze, 1.0).unwrap();
    let goal = Maze::ij_to_xy(maze.tasks()[0].1);
    let v: Vec<f64> = grid
        .xy
        .iter()
        .map(|p| -((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2)).sqrt())
        .collect();
    let neg: Vec<f64> = v.iter().map(|x| -x).collect();
    let panels = [
        ValuePanel {
            label: "LAVL",
            values: &v,
        },
        ValuePanel {
            label: "HIQL",
            values: &neg,
        },
    ];
    let layout = Layout::new(&maze, 2);
    let (w, h) = layout.canvas();
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        valueplot::render_values(&root, &maze, &grid, goal, &panels).unwrap();
        root.present().unwrap();
    }
    let (lo, hi) = (
        v.iter().copied().fold(f64::INFINITY, f64::min),
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    let mut checked = 0;
    for (p, &val) in grid.xy.iter().zip(&v) {
        // Skip the squares under the goal star.
        if (p[0] - goal[0]).abs() < 1.5 && (p[1] - goal[1]).abs() < 1.5 {
            continue;
        }
        let f = (val - lo) / (hi - lo);
        assert_eq!(
            pixel(&buf, w, layout.to_pixel(0, *p)),
            viridis(f),
            "panel 0 at {p:?}"
        );
        assert_eq!(
            pixel(&buf, w, layout.to_pixel(1, *p)),
            viridis(1.0 - f),
            "panel 1 at {p:?}"
        );
        checked += 1;
    }
    assert!(checked > 300, "{checked}");
    // The square farthest from the goal is the minimum colour in panel 0.
    let far = grid.xy[v
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .unwrap()
        .0];
    assert_eq!(pixel(&buf, w, layout.to_pixel(0, far)), viridis(0.0));
    // Walls, goal, colour bar ends.
    let wall = maze.walls()[0].pos;
    assert_eq!(pixel(&buf, w, layout.to_pixel(0, [wall[0], wall[1]])), WALL);
    assert_eq!(pixel(&buf, w, layout.to_pixel(1, goal)), GOAL);
    let (ox, oy) = layout.map_origin(0);
    let bar_x = ox + layout.map_size().0 as i32 + 12;
    assert_eq!(pixel(&buf, w, (bar_x, oy)), viridis(1.0));
    assert_eq!(
        pixel(&buf, w, (bar_x, oy + layout.map_size().1 as i32 - 1)),
        viridis(0.0)
    );
}

#[test]
fn plot_values_refuses_mismatched_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let maze = Maze::new(MazeSize::Medium);
    let grid = GridLayout::new(&maze, 1.0).unwrap();
    let short = vec![0.0; grid.xy.len() - 1];
    let e = valueplot::plot_values(
        &dir.path().join("x.png"),
        &maze,
        &grid,
        [0.0, 0.0],
        &[ValuePanel {
            label: "A",
            values: &short,
        }],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(&format!("expected {} values", grid.xy.len())),
        "{e}"
    );
    let ok = vec![0.0; grid.xy.len()];
    let e = valueplot::plot_values(
        &dir.path().join("x.png"),
        &Maze::new(MazeSize::Large),
        &grid,
        [0.0, 0.0],
        &[ValuePanel {
            label: "A",
            values: &ok,
        }],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("another maze"), "{e}");
}

#[test]
fn trajectories_reach_their_goals_and_match_the_evaluation_episodes() {
    let mut e = env("pointmaze-medium");
    let cfg = TrajConfig {
        episodes: 2,
        seed: 5,
        tasks: vec![1, 4],
        sigma: 0.0,
        max_steps: None,
        gait: Default::default(),
    };
    let mut calls = 0;
    let t = values::trajectories(&mut e, &cfg, &mut || calls += 1).unwrap();
    assert_eq!((t.episodes(), calls), (4, 4));
    assert_eq!(t.task, vec![1, 1, 4, 4]);
    assert_eq!(t.offsets.len(), 5);
    assert_eq!(*t.offsets.last().unwrap(), t.xy.len());
    assert_eq!(t.observations.len(), 2 * t.xy.len());
    let tasks = Maze::new(MazeSize::Medium).tasks();
    for k in 0..4 {
        let (tid, ep) = (t.task[k], k % 2);
        assert!(t.success[k], "noise-free expert reaches goal {k}");
        // Same start and goal as evaluation episode `ep` of task `tid` with this seed.
        let (init, goal) = tasks[tid - 1];
        let mut rng = episode_rng(5, tid as u64 * 1_000_000 + ep as u64);
        let (o0, g0) = e.reset_task(init, goal, &mut rng).unwrap();
        let (a, b) = (t.offsets[k], t.offsets[k + 1]);
        assert_eq!(&t.observations[2 * a..2 * a + 2], &o0[..]);
        assert_eq!(&t.goals[2 * k..2 * k + 2], &g0[..]);
        // The last row is within the success radius, no earlier row is.
        let d = |p: [f64; 2]| {
            ((p[0] - t.goal_xy[k][0]).powi(2) + (p[1] - t.goal_xy[k][1]).powi(2)).sqrt()
        };
        assert!(d(t.xy[b - 1]) <= 1.0);
        assert!(t.xy[a + 1..b - 1].iter().all(|&p| d(p) > 1.0));
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.npz");
    t.write_npz(&p, &e.spec().id()).unwrap();
    let a = npy::read_npz(&p).unwrap();
    let rows = t.xy.len();
    assert_eq!(
        npy::get(&p, &a, "observations").unwrap().shape,
        vec![rows, 2]
    );
    assert_eq!(npy::get(&p, &a, "goals").unwrap().shape, vec![rows, 2]);
    assert_eq!(npy::get(&p, &a, "episode_goals").unwrap().shape, vec![4, 2]);
    let Data::Bool(term) = &npy::get(&p, &a, "terminals").unwrap().data else {
        panic!("terminals dtype")
    };
    let ends: Vec<usize> = (0..rows).filter(|&r| term[r]).map(|r| r + 1).collect();
    assert_eq!(ends, t.offsets[1..].to_vec());
    let Data::I64(ep) = &npy::get(&p, &a, "episode").unwrap().data else {
        panic!("episode dtype")
    };
    assert_eq!(ep[t.offsets[2]], 2);
    // The humanoid has no expert.
    let mut h = env("humanoidmaze-medium");
    let e = values::trajectories(&mut h, &cfg, &mut || {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("no scripted expert"), "{e}");
    assert!(EnvSpec::parse("humanoidmaze-medium").is_ok());
}
