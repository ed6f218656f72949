"""The direction-conditioned behaviour-cloning probe: can the ant's gait be cloned from a dataset?

    .venv/bin/python scripts/probe_bc.py --data data/antmaze-medium-navigate-reflex-v0.npz \\
        --steps 20000 --episodes 10 --json probe.json

Trains a 2 x 256 ReLU MLP by mean-squared error to map (observation, expert direction) to the
dataset's action, where the direction is the unit world vector the expert steered along at that
row (the dataset's ``expert_directions``, written by ``sim-harness generate``). It then drives
OGBench's own antmaze environment (``ogbench==1.2.2``) in closed loop, the MLP's input direction
pointing at the BFS oracle's subgoal (OGBench's ``get_oracle_subgoal``: the next cell centre on
the shortest path, or the goal itself inside the goal cell, as the harness's expert steers).
The success it reaches says whether the dataset teaches a low-level policy to follow subgoals
when the subgoal is perfect and given in the expert's own terms: an upper bound for what a
hierarchical agent's low level can learn from the same data.

``--condition offset`` conditions on the xy displacement to the state ``--offset-steps`` (25)
ahead in the same episode instead, what a hierarchical agent's subgoal carries, and is driven by
the oracle direction scaled to the data's median displacement.

``--blob B`` trains nothing: it drives the low-level actor of a ``lavl-export`` blob whose
subgoals are xy directions (``lavl-train`` ``subgoals = "xy_direction"``) with the oracle
direction, scaled to length sqrt(2) as the blob's subgoals are, through the ``lavl`` Python
package: the same evaluation, for a trained agent's low level.

numpy only (Adam, batch 256, learning rate 3e-4, observations standardised by the dataset's
mean and std); one thread is enough. The report: the per-task and overall success after every
``--eval-every`` training steps, and the training MSE on 8192 held rows.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


class Mlp:
    """ReLU MLP trained by Adam on the mean-squared error."""

    def __init__(self, sizes: list[int], rng: np.random.Generator):
        self.w = [rng.normal(0, np.sqrt(2 / i), (i, o)).astype(np.float32) for i, o in zip(sizes[:-1], sizes[1:])]
        self.b = [np.zeros(o, np.float32) for o in sizes[1:]]
        self.m = [np.zeros_like(p) for p in self.w + self.b]
        self.v = [np.zeros_like(p) for p in self.w + self.b]
        self.t = 0

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        hs = [x]
        for i, (w, b) in enumerate(zip(self.w, self.b)):
            x = x @ w + b
            if i < len(self.w) - 1:
                x = np.maximum(x, 0)
            hs.append(x)
        return x, hs

    def step(self, x: np.ndarray, y: np.ndarray, lr: float) -> float:
        out, hs = self.forward(x)
        g = 2 * (out - y) / len(x)
        gw, gb = [], []
        for i in reversed(range(len(self.w))):
            gw.append(hs[i].T @ g)
            gb.append(g.sum(0))
            if i > 0:
                g = (g @ self.w[i].T) * (hs[i] > 0)
        grads = gw[::-1] + gb[::-1]
        self.t += 1
        for p, gr, m, v in zip(self.w + self.b, grads, self.m, self.v):
            m *= 0.9
            m += 0.1 * gr
            v *= 0.999
            v += 0.001 * gr * gr
            p -= lr * (m / (1 - 0.9**self.t)) / (np.sqrt(v / (1 - 0.999**self.t)) + 1e-8)
        return float(((out - y) ** 2).sum(1).mean())


def oracle_direction(u, xy: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Unit direction to the oracle subgoal, or to the goal inside the goal cell."""
    if u.xy_to_ij(xy) == u.xy_to_ij(goal):
        target = goal
    else:
        target, _ = u.get_oracle_subgoal(xy, goal)
    d = np.asarray(target) - xy
    return d / (np.linalg.norm(d) + 1e-6)


def evaluate(env, act, episodes: int, seed: int) -> list[float]:
    """Per-task success over OGBench's five tasks (numpy's global seed per episode, as
    OGBench draws its start and goal noise from it)."""
    u = env.unwrapped
    rates = []
    for task in range(1, 6):
        wins = 0.0
        for e in range(episodes):
            np.random.seed(seed * 100_000 + 1000 * task + e)
            ob, _ = env.reset(options=dict(task_id=task, render_goal=False))
            goal = np.asarray(u.cur_goal_xy)
            done = False
            while not done:
                d = oracle_direction(u, np.asarray(u.data.qpos[:2]), goal)
                ob, _, term, trunc, info = env.step(np.clip(act(ob, d), -1, 1))
                done = term or trunc
            wins += info["success"]
        rates.append(wins / episodes)
    return rates


def evaluate_blob(a: argparse.Namespace) -> int:
    """The oracle-direction evaluation of a blob's low-level actor (``--blob``)."""
    import lavl
    from ogbench.utils import make_env_and_datasets

    policy = lavl.Policy.load(a.blob)
    dims = policy.dims
    if dims["subgoal_dim"] != 2:
        print(f"{a.blob}: subgoal_dim: expected 2 (xy-direction subgoals), found {dims['subgoal_dim']}", file=sys.stderr)
        return 2
    env = make_env_and_datasets(a.env, env_only=True)

    def act(ob: np.ndarray, d: np.ndarray) -> np.ndarray:
        sub = (np.sqrt(2.0) * d).astype(np.float32)
        return np.asarray(policy.action(ob.astype(np.float32), sub), dtype=np.float64)

    rates = evaluate(env, act, a.episodes, a.seed)
    report = {"blob": a.blob, "env": a.env, "tasks": rates, "success": float(np.mean(rates))}
    print(f"{a.blob}: success {report['success']:.3f} (tasks {rates})", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(report, f, indent=1)
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", help="a sim-harness antmaze dataset (.npz); required unless --blob")
    p.add_argument("--env", default="antmaze-medium-navigate-v0", help="OGBench dataset-style id")
    p.add_argument("--steps", type=int, default=20000, help="training steps")
    p.add_argument("--eval-every", type=int, default=5000)
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes per task")
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--condition",
        default="direction",
        choices=["direction", "offset", "state", "subgoal-xy"],
        help="direction: the expert's own steering direction (expert_directions); offset: the xy "
        "displacement to the state --offset-steps ahead in the same episode (what a hierarchical "
        "agent's subgoal says), driven at evaluation by the oracle direction times the data's "
        "median displacement; state: the whole observation --offset-steps ahead (a "
        "hierarchical agent's subgoal state), driven by the current observation with its xy "
        "moved that far along the oracle direction, as sim-harness --oracle-subgoals builds it; subgoal-xy: only the xy of that state "
        "(normalised as the observation's xy is), what an agent trained with goals of the first "
        "two coordinates (lavl-train goal_dims = 2) gives its low-level actor, driven by the current "
        "xy moved along the oracle direction",
    )
    p.add_argument("--offset-steps", type=int, default=25)
    p.add_argument("--json", help="write the report here")
    p.add_argument("--raw-obs", action="store_true", help="do not standardise the observations (as the trainer's networks, and OGBench's, read them)")
    p.add_argument("--blob", help="evaluate this blob's low-level actor instead of training a clone")
    a = p.parse_args()
    if a.blob:
        return evaluate_blob(a)

    if not a.data:
        p.error("--data is required (unless --blob)")
    d = np.load(a.data)
    if a.condition == "direction" and "expert_directions" not in d.files:
        print(f"{a.data}: expected an array 'expert_directions' (sim-harness generate writes it), found {d.files}", file=sys.stderr)
        return 2
    obs = d["observations"].astype(np.float32)
    act = d["actions"].astype(np.float32)
    mu, sd = obs.mean(0), obs.std(0) + 1e-3
    if a.raw_obs:
        # The trainer's networks read observations as they are (OGBench's agents do).
        mu, sd = np.zeros_like(mu), np.ones_like(sd)
    scale = 1.0
    if a.condition == "direction":
        cond = d["expert_directions"].astype(np.float32)
    else:
        # Rows whose episode lasts `offset_steps` more rows; the offset to that row's xy.
        k = a.offset_steps
        episode = np.concatenate([[0], np.cumsum(d["terminals"])[:-1]])
        rows = np.arange(len(obs) - k)
        rows = rows[episode[rows] == episode[rows + k]]
        ahead = obs[rows + k]
        obs, act = obs[rows], act[rows]
        cond = ahead[:, :2] - obs[:, :2]
        scale = float(np.median(np.linalg.norm(cond, axis=1)))
        if a.condition == "state":
            cond = (ahead - mu) / sd
        if a.condition == "subgoal-xy":
            cond = (ahead[:, :2] - mu[:2]) / sd[:2]
    x = np.concatenate([(obs - mu) / sd, cond], 1).astype(np.float32)
    rng = np.random.default_rng(a.seed)
    held = rng.integers(0, len(x), 8192)
    net = Mlp([x.shape[1], a.hidden, a.hidden, act.shape[1]], rng)

    from ogbench.utils import make_env_and_datasets

    env = make_env_and_datasets(a.env, env_only=True)
    def policy(ob: np.ndarray, dv: np.ndarray) -> np.ndarray:
        if a.condition == "state":
            goal = ob.copy()
            goal[:2] += scale * dv
            c = (goal - mu) / sd
        elif a.condition == "subgoal-xy":
            c = (ob[:2] + scale * dv - mu[:2]) / sd[:2]
        else:
            c = scale * dv
        return net.forward(np.concatenate([(ob - mu) / sd, c]).astype(np.float32)[None])[0][0]

    report = {"data": a.data, "env": a.env, "condition": a.condition, "offset_scale": scale, "hidden": [a.hidden, a.hidden], "batch": 256, "points": []}
    t0 = time.time()
    for step in range(1, a.steps + 1):
        bi = rng.integers(0, len(x), 256)
        net.step(x[bi], act[bi], 3e-4)
        if step % a.eval_every == 0 or step == a.steps:
            mse = float(((net.forward(x[held])[0] - act[held]) ** 2).sum(1).mean())
            rates = evaluate(env, policy, a.episodes, a.seed)
            point = {"step": step, "mse": mse, "tasks": rates, "success": float(np.mean(rates)), "wall_s": time.time() - t0}
            report["points"].append(point)
            print(f"step {step}: mse {mse:.3f}, success {point['success']:.3f} (tasks {rates})", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
