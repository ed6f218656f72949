"""Evaluate a lavl model blob in OGBench's own environment, with OGBench's evaluation protocol.

    python -m lavl.ogbench_eval --policy models/antmaze-medium.bin --env antmaze-medium-navigate-v0 \\
        --episodes 50 --json r.json

The environment is OGBench's (``ogbench==1.2.2``: ``ogbench.make_env_and_datasets(name,
env_only=True)``, which builds the gymnasium env and downloads nothing), and the protocol that of
OGBench's ``impls/utils/evaluation.py`` (docs/ogbench.md 4.7): for each task ``t`` of 1..5,
``env.reset(options=dict(task_id=t, render_goal=False))``, the goal observation from
``info['goal']``, the policy's action (its mean, clipped to [-1, 1]) until ``terminated or
truncated``, and the episode scored by the last step's ``info['success']``; the overall success
is the mean of the per-task rates.

The JSON report has the fields and shapes of ``sim-harness --json`` (sim-harness/src/eval.rs,
``Report``), measured here:

- ``policy_step``: the time of ``Policy.step`` as Python calls it (the float64 observation's
  conversion and the call included); ``physics_step``: the time of ``env.step`` (OGBench's
  MuJoCo step and gymnasium's wrappers); ``realtime`` and ``faults`` are always null (no
  pacing and no fault injection here: sim-harness's ``--realtime`` and ``--fault``).
- Episode ``start`` / ``goal`` / ``end``: the agent's xy after reset, the (noisy) goal xy,
  the xy at the end; ``end_up_z``: the world z of the ant's or humanoid's torso up axis at the
  end (null for the point), as sim-harness computes it from the root quaternion.

Seeds: episode ``e`` of task ``t`` is seeded from ``numpy.random.SeedSequence([seed, t, e])``,
whose three 32-bit words seed numpy's global generator (OGBench draws the start and goal noise
from it), the env's ``np_random`` (the base reset's joint noise) and the env's action space
(the random steps before the goal observation is taken). The same seed gives the same episodes;
they are not sim-harness's episodes (another simulator binding, other random streams).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, Optional

import numpy as np

import lavl

OGBENCH_VERSION = "1.2.2"


def env_names(name: str) -> tuple[str, str]:
    """(dataset-style id, OGBench gymnasium id) for ``antmaze-medium-navigate-v0`` or
    ``antmaze-medium-v0``: OGBench registers the env without the dataset kind and
    ``make_env_and_datasets`` strips it (``-navigate``, ``-stitch``, ...)."""
    parts = name.split("-")
    if len(parts) >= 4:
        return name, "-".join(parts[:-2] + parts[-1:])
    if len(parts) == 3:
        return "-".join(parts[:2] + ["navigate"] + parts[2:]), name
    raise ValueError(f"--env: expected an OGBench id like antmaze-medium-navigate-v0, found {name!r}")


def make_env(name: str, max_steps: Optional[int]):
    """OGBench's environment for ``name``, built the way OGBench's own code builds it."""
    import ogbench  # noqa: F401  (importing registers the gymnasium ids)
    from ogbench.utils import make_env_and_datasets

    kwargs: dict[str, Any] = {}
    if max_steps is not None:
        kwargs["max_episode_steps"] = max_steps
    dataset_name, _ = env_names(name)
    return make_env_and_datasets(dataset_name, env_only=True, **kwargs)


def latency(samples: list[float]) -> dict[str, float]:
    """sim-harness's ``Latency::from_samples``: median, p99 (nearest rank on the sorted
    samples), max, in microseconds."""
    if not samples:
        return {"median_us": 0.0, "p99_us": 0.0, "max_us": 0.0, "count": 0}
    s = sorted(samples)
    q = lambda p: s[int(round((len(s) - 1) * p))] * 1e6  # noqa: E731
    return {"median_us": q(0.5), "p99_us": q(0.99), "max_us": s[-1] * 1e6, "count": len(s)}


#: The goal width of a model whose goals are xy positions (the first two coordinates of a maze
#: observation), as sim-harness accepts it.
XY_GOAL_DIM = 2


def check_policy(policy: lavl.Policy, env, dataset_id: str, any_maze: bool) -> Optional[str]:
    """Why the blob cannot drive this env, or None: it must be for this env (same agent and
    maze; with ``any_maze`` the same agent) and have its observation, goal and action sizes."""
    meta = policy.metadata
    want_agent, want_maze = dataset_id.split("-")[:2]
    got = meta["env_id"].split("-")
    if got[:1] != [want_agent] or (not any_maze and got[1:2] != [want_maze]):
        return f"model was trained for '{meta['env_id']}' but the env is '{dataset_id}' (--any-maze accepts another maze)"
    dims = policy.dims
    obs = env.observation_space.shape[0]
    act = env.action_space.shape[0]
    # A goal is the goal observation, or its xy alone (a model trained with goal_dims = 2:
    # OGBench's oracle goal representation for the mazes).
    goal = XY_GOAL_DIM if dims["goal_dim"] == XY_GOAL_DIM else obs
    have = (("obs_dim", dims["obs_dim"], obs), ("goal_dim", dims["goal_dim"], goal), ("action_dim", dims["action_dim"], act))
    for field, found, need in have:
        if found != need:
            return f"model {field} is {found}, but {dataset_id} needs {need}"
    return None


def seed_episode(env, seed: int, task: int, episode: int) -> None:
    """Seeds every random stream an OGBench reset draws from (see the module doc)."""
    import gymnasium

    a, b, c = np.random.SeedSequence([seed, task, episode]).generate_state(3)
    np.random.seed(int(a))
    env.unwrapped.np_random, _ = gymnasium.utils.seeding.np_random(int(b))
    env.unwrapped.action_space.seed(int(c))


def torso_up_z(env) -> Optional[float]:
    """World z of the torso's up axis (ant, humanoid), from the root quaternion as sim-harness
    does; None for the point mass, which has no orientation."""
    data = env.unwrapped.data
    if data.qpos.shape[0] < 7:
        return None
    w, x, y, z = (float(v) for v in data.qpos[3:7])
    n2 = w * w + x * x + y * y + z * z
    return 1.0 - 2.0 * (x * x + y * y) / n2


def evaluate(
    policy: lavl.Policy,
    env,
    env_id: str,
    controller: str,
    episodes: int,
    seed: int,
    tasks: list[int],
    progress=None,
) -> dict[str, Any]:
    """Runs the evaluation and returns the report (sim-harness's ``Report`` fields)."""
    start_wall = time.perf_counter()
    u = env.unwrapped
    cap = env.spec.max_episode_steps
    pol_lat: list[float] = []
    phys_lat: list[float] = []
    results = []
    clock = time.perf_counter
    for tid in tasks:
        info_t = u.task_infos[tid - 1]
        eps: list[dict[str, Any]] = []
        for e in range(episodes):
            seed_episode(env, seed, tid, e)
            ob, info = env.reset(options=dict(task_id=tid, render_goal=False))
            goal = info["goal"][: policy.dims["goal_dim"]]
            policy.reset()
            start = [float(v) for v in u.get_xy()]
            success, length, done = False, 0, False
            while not done:
                t0 = clock()
                action = policy.step(ob, goal)
                t1 = clock()
                action = np.clip(action, -1, 1)
                ob, _reward, terminated, truncated, info = env.step(action)
                t2 = clock()
                pol_lat.append(t1 - t0)
                phys_lat.append(t2 - t1)
                length += 1
                done = terminated or truncated
            success = bool(info["success"])
            eps.append(
                {
                    "success": success,
                    "length": length,
                    "start": start,
                    "goal": [float(v) for v in u.cur_goal_xy],
                    "end": [float(v) for v in u.get_xy()],
                    "end_up_z": torso_up_z(env),
                }
            )
            if progress is not None:
                progress(tid, e, success)
        n = max(len(eps), 1)
        succ = [x for x in eps if x["success"]]
        results.append(
            {
                "task_id": tid,
                "task_name": info_t["task_name"],
                "init_ij": [int(v) for v in info_t["init_ij"]],
                "goal_ij": [int(v) for v in info_t["goal_ij"]],
                "success_rate": len(succ) / n,
                "mean_length": sum(x["length"] for x in eps) / n,
                "mean_success_length": (sum(x["length"] for x in succ) / len(succ)) if succ else None,
                "ended_upside_down": sum(1 for x in eps if x["end_up_z"] is not None and x["end_up_z"] < 0),
                "episodes": eps,
            }
        )
    return {
        "env": env_id,
        "controller": controller,
        "episodes_per_task": episodes,
        "seed": seed,
        "max_steps": cap,
        "success_rate": sum(t["success_rate"] for t in results) / max(len(results), 1),
        "tasks": results,
        "policy_step": latency(pol_lat),
        "physics_step": latency(phys_lat),
        "realtime": None,
        "faults": None,
        "wall_s": time.perf_counter() - start_wall,
    }


def print_report(r: dict[str, Any]) -> None:
    """The summary sim-harness prints."""
    print(f"env {r['env']}  controller {r['controller']}  seed {r['seed']}  cap {r['max_steps']} steps")
    print(f"{'task':<7} {'episodes':>9} {'success':>9} {'mean len':>12} {'mean succ len':>14} {'upside down':>12}")
    for t in r["tasks"]:
        sl = "-" if t["mean_success_length"] is None else f"{t['mean_success_length']:.1f}"
        print(
            f"{t['task_name']:<7} {len(t['episodes']):>9} {100 * t['success_rate']:>8.1f}% "
            f"{t['mean_length']:>12.1f} {sl:>14} {t['ended_upside_down']:>12}"
        )
    print(f"overall success {100 * r['success_rate']:.1f}%")
    for name, key in (("policy step", "policy_step"), ("physics step", "physics_step")):
        lat = r[key]
        print(
            f"{name:<13} median {lat['median_us']:>9.1f} us  p99 {lat['p99_us']:>9.1f} us  "
            f"max {lat['max_us']:>9.1f} us  ({lat['count']} steps)"
        )
    print(f"wall time {r['wall_s']:.1f} s")


def parse_tasks(s: str) -> list[int]:
    try:
        tasks = [int(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected task ids 1..5, comma separated, found {s!r}")
    bad = [t for t in tasks if not 1 <= t <= 5]
    if bad or not tasks:
        raise argparse.ArgumentTypeError(f"task id out of range: expected 1..=5, found {s!r}")
    return tasks


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lavl.ogbench_eval",
        description="Evaluate a lavl model blob in OGBench's own environment (ogbench==1.2.2) with OGBench's evaluation protocol.",
    )
    ap.add_argument("--policy", required=True, help="model blob (lavl-runtime format)")
    ap.add_argument("--env", help="OGBench id, e.g. antmaze-medium-navigate-v0 (default: the blob's env id)")
    ap.add_argument("--episodes", type=int, default=50, help="episodes per task (default 50)")
    ap.add_argument("--seed", type=int, default=0, help="seed (default 0; see the module doc)")
    ap.add_argument("--tasks", type=parse_tasks, default=[1, 2, 3, 4, 5], help="only these tasks (1..5, comma separated)")
    ap.add_argument("--max-steps", type=int, help="episode cap override (default: OGBench's, 1000 for point and ant)")
    ap.add_argument("--kernels", default="best", choices=["best", "generic", "avx512", "avxvnni", "avx2", "neondot", "neon"], help="the runtime's kernel set (default: what the CPU runs best)")
    ap.add_argument("--any-maze", action="store_true", help="accept a blob trained on another maze of the same agent")
    ap.add_argument("--json", help="write the report here (sim-harness --json's fields)")
    ap.add_argument("--quiet", action="store_true", help="no per-episode progress on stderr")
    a = ap.parse_args(argv)
    if a.episodes < 1:
        ap.error(f"--episodes: expected at least 1, found {a.episodes}")

    try:
        policy = lavl.Policy.load(a.policy, kernels=a.kernels)
    except (OSError, lavl.LoadError, ValueError) as e:
        print(f"error: {a.policy}: {e}", file=sys.stderr)
        return 1
    name = a.env or policy.metadata["env_id"]
    try:
        dataset_id, gym_id = env_names(name)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    env = make_env(dataset_id, a.max_steps)
    mismatch = check_policy(policy, env, dataset_id, a.any_maze)
    if mismatch is not None:
        print(f"error: {mismatch}", file=sys.stderr)
        return 1

    controller = (
        f"policy:{a.policy} ({policy.kernels} kernels; lavl.ogbench_eval, OGBench {OGBENCH_VERSION} env {gym_id})"
    )

    def progress(tid: int, e: int, success: bool) -> None:
        if not a.quiet:
            print(f"task {tid} episode {e + 1}/{a.episodes}: {'success' if success else 'failure'}", file=sys.stderr)

    report = evaluate(policy, env, dataset_id, controller, a.episodes, a.seed, a.tasks, progress)
    print_report(report)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(report, f, indent=2)
            f.write("\n")
        print(f"report: {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
