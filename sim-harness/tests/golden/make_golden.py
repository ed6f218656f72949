"""Write the golden files that sim-harness's fidelity tests (tests/fidelity.rs) compare against.

Drives OGBench's own environments (pip `ogbench==1.2.2` on `mujoco==3.17.0`, the same libmujoco
that sim-harness links) and records facts that the Rust re-implementation must reproduce:

* maze.json: for medium/large/giant: map, wall boxes and floor as compiled by MuJoCo, every geom
  of the compiled pointmaze model in id order, the five evaluation tasks, free and vertex cells,
  and the oracle subgoal at 150 sampled (xy, goal) pairs.
* agents.json: for point/ant/humanoid in the medium maze: model sizes, timestep, qpos0, mass, every
  geom of the compiled model, and 3 episodes (4 for point) of (state after reset, actions) ->
  observations and success flags (random actions in [-1.2, 1.2]; one point episode pushes into a
  wall, one walks onto its goal),
  plus the goal-observation construction of each reset (base-reset state + the 5 / 40 random
  actions + goal xy -> info['goal'], and the start observation).

Output is deterministic (seeded env, action space, NumPy global RNG): reruns write identical files.
CI does not run this script; it only runs the Rust side on the committed JSON. Regenerate, from the
repository root, with:

    python3 -m venv /tmp/ogvenv
    /tmp/ogvenv/bin/pip install ogbench==1.2.2 mujoco==3.17.0
    /tmp/ogvenv/bin/python sim-harness/tests/golden/make_golden.py

(ogbench 1.2.2 pulls in gymnasium 1.x and dm_control; the files were written with gymnasium 1.4.0
and numpy 2.4.)
"""

import json
import os

import gymnasium
import mujoco
import numpy as np

import ogbench  # noqa: F401  (registers the environments)
import ogbench.locomaze  # noqa: F401

HERE = os.path.dirname(os.path.abspath(__file__))
RNG = np.random.default_rng(12345)


def floats(a):
    # repr of float64 round-trips exactly; the Rust side parses these as f64.
    return [float(x) for x in np.asarray(a, dtype=np.float64).ravel()]


def geoms(m):
    # Every geom of a compiled model in id order: MuJoCo's contact order follows geom ids, so the
    # Rust MJCF must produce the same list, not just the same walls.
    return [{
        'name': mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or '',
        'type': int(m.geom_type[g]), 'body': int(m.geom_bodyid[g]),
        'contype': int(m.geom_contype[g]), 'conaffinity': int(m.geom_conaffinity[g]),
        'pos': floats(m.geom_pos[g]), 'size': floats(m.geom_size[g]),
    } for g in range(m.ngeom)]


def make(name, **kw):
    return gymnasium.make(name, **kw).unwrapped


def maze_facts():
    out = {}
    for size in ['medium', 'large', 'giant']:
        env = make(f'pointmaze-{size}-v0')
        m = env.model
        walls = []
        for g in range(m.ngeom):
            nm = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            if nm and nm.startswith('block_'):
                walls.append({'name': nm, 'pos': floats(m.geom_pos[g]), 'size': floats(m.geom_size[g])})
        floor = m.geom('floor')
        maze_map = env.maze_map
        # Vertex cells exactly as data_gen_scripts/generate_locomaze.py computes them.
        vertex = []
        free = []
        for i in range(maze_map.shape[0]):
            for j in range(maze_map.shape[1]):
                if maze_map[i, j] != 0:
                    continue
                free.append([i, j])
                if maze_map[i - 1, j] == 0 and maze_map[i + 1, j] == 0 and maze_map[i, j - 1] == 1 and maze_map[i, j + 1] == 1:
                    continue
                if maze_map[i, j - 1] == 0 and maze_map[i, j + 1] == 0 and maze_map[i - 1, j] == 1 and maze_map[i + 1, j] == 1:
                    continue
                vertex.append([i, j])
        # Oracle subgoals at random agent positions (anywhere inside the maze's free cells, with the
        # U(-2,2) spread that covers cell borders) and random goals.
        oracle = []
        for _ in range(150):
            a = free[RNG.integers(len(free))]
            g = free[RNG.integers(len(free))]
            axy = np.array(env.ij_to_xy(a)) + RNG.uniform(-1.99, 1.99, size=2)
            gxy = np.array(env.ij_to_xy(g)) + RNG.uniform(-1.0, 1.0, size=2)
            sub, _ = env.get_oracle_subgoal(axy, gxy)
            oracle.append({'xy': floats(axy), 'goal_xy': floats(gxy), 'subgoal': floats(sub)})
        out[size] = {
            'map': maze_map.tolist(),
            'walls': walls,
            'floor_pos': floats(floor.pos),
            'floor_size': floats(floor.size),
            'tasks': [[list(t['init_ij']), list(t['goal_ij'])] for t in env.task_infos],
            'free_cells': free,
            'vertex_cells': vertex,
            'oracle': oracle,
            'geoms': geoms(m),
        }
    return out


def record_resets(env):
    """Wrap reset_model and action_space.sample to capture the hidden parts of MazeEnv.reset."""
    log = {'states': [], 'actions': []}
    orig_reset_model = env.reset_model
    orig_sample = env.action_space.sample

    def reset_model():
        ob = orig_reset_model()
        log['states'].append((env.data.qpos.copy(), env.data.qvel.copy()))
        return ob

    def sample(*a, **k):
        act = orig_sample(*a, **k)
        log['actions'].append(np.array(act, dtype=np.float64))
        return act

    env.reset_model = reset_model
    env.action_space.sample = sample
    return log


def agent_facts():
    out = {}
    spec = {'point': ('pointmaze', 60), 'ant': ('antmaze', 60), 'humanoid': ('humanoidmaze', 40)}
    for agent, (prefix, steps) in spec.items():
        env = make(f'{prefix}-medium-v0')
        env.action_space.seed(7)
        log = record_resets(env)
        m = env.model
        info_out = {
            'nq': int(m.nq), 'nv': int(m.nv), 'nu': int(m.nu),
            'timestep': float(m.opt.timestep), 'integrator': int(m.opt.integrator),
            'frame_skip': int(env.frame_skip), 'ob_dim': int(env.observation_space.shape[0]),
            'qpos0': floats(m.qpos0), 'total_mass': float(mujoco.mj_getTotalmass(m)),
            'geoms': geoms(m),
            'episodes': [], 'goal_construction': [],
        }
        # Point gets a fourth episode that walks to a goal one cell away, so that the success
        # flag (radius 1.0, checked after the step) turns on inside the recording.
        steered = agent == 'point'
        for ep in range(4 if steered else 3):
            log['states'].clear()
            log['actions'].clear()
            if ep == 3:
                options = {'task_info': {'init_ij': (1, 1), 'goal_ij': (1, 2)}}
            else:
                options = {'task_id': ep + 1}
            ob, info = env.reset(seed=100 + ep, options=options)
            (gq, gv), (sq, sv) = log['states']
            n_rand = len(log['actions'])
            info_out['goal_construction'].append({
                'base_qpos': floats(gq), 'base_qvel': floats(gv),
                'actions': [floats(a) for a in log['actions'][:n_rand]],
                'goal_xy': floats(env.cur_goal_xy),
                'goal_ob': floats(info['goal']),
                'start_base_qpos': floats(sq), 'start_base_qvel': floats(sv),
                'ob': floats(ob),
            })
            qpos0 = env.data.qpos.copy()
            qvel0 = env.data.qvel.copy()
            acts, obs, succ = [], [], []
            for _ in range(steps):
                # Actions a bit outside [-1, 1] check that the env (not the caller) handles them as
                # OGBench does: point adds 0.2*a unclipped, MuJoCo clamps ctrl for ant/humanoid.
                a = RNG.uniform(-1.2, 1.2, size=m.nu)
                if agent == 'point' and ep == 2:
                    # Push into the walls (down-left from the start cell) so that the episode
                    # exercises the contact resolution that stops the point at a wall face.
                    a = np.array([-1.0, -0.6]) + RNG.uniform(-0.2, 0.2, size=2)
                if agent == 'point' and ep == 3:
                    d = np.asarray(env.cur_goal_xy) - env.data.qpos[:2]
                    a = 0.5 * d / (np.linalg.norm(d) + 1e-6) + RNG.uniform(-0.2, 0.2, size=2)
                ob, _, term, trunc, info = env.step(a)
                acts.append(floats(a))
                obs.append(floats(ob))
                succ.append(float(info['success']))
            info_out['episodes'].append({
                'qpos': floats(qpos0), 'qvel': floats(qvel0),
                'goal_xy': floats(env.cur_goal_xy),
                'actions': acts, 'observations': obs, 'success': succ,
            })
        out[agent] = info_out
    return out


def main():
    # MazeEnv draws the start/goal xy noise and random task ids from NumPy's global RNG (not the
    # env's seeded np_random), so seed it too: reruns then write byte-identical files.
    np.random.seed(2024)
    with open(os.path.join(HERE, 'maze.json'), 'w') as f:
        json.dump({'ogbench': '1.2.2', 'mujoco': mujoco.__version__, 'mazes': maze_facts()}, f)
    with open(os.path.join(HERE, 'agents.json'), 'w') as f:
        json.dump({'ogbench': '1.2.2', 'mujoco': mujoco.__version__, 'agents': agent_facts()}, f)
    for n in ['maze.json', 'agents.json']:
        print(n, os.path.getsize(os.path.join(HERE, n)), 'bytes')


if __name__ == '__main__':
    main()
