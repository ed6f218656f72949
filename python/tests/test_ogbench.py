"""python -m lavl.ogbench_eval: the shipped pointmaze blob in OGBench's own environment
(ogbench==1.2.2), a few episodes, and its report against sim-harness's JSON layout."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

import lavl
from conftest import MODELS, ROOT

ogbench_eval = pytest.importorskip("lavl.ogbench_eval", reason="needs ogbench==1.2.2 (pip install 'lavl[ogbench]')")
POINT = MODELS / "pointmaze-medium.bin"

# OGBench's medium maze tasks (docs/ogbench.md 1.6): init cell -> goal cell.
MEDIUM_TASKS = {1: ((1, 1), (6, 6)), 2: ((6, 1), (1, 6)), 3: ((5, 3), (4, 2)), 4: ((6, 5), (6, 1)), 5: ((2, 6), (1, 1))}


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "lavl.ogbench_eval", *map(str, args)], capture_output=True, text=True, cwd=ROOT
    )


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("ogbench") / "r.json"
    r = run_cli("--policy", POINT, "--env", "pointmaze-medium-navigate-v0", "--episodes", 2, "--json", out, "--quiet")
    assert r.returncode == 0, r.stderr
    assert "overall success" in r.stdout
    return json.loads(out.read_text())


def test_the_env_is_ogbenchs():
    env = ogbench_eval.make_env("pointmaze-medium-navigate-v0", None)

    assert type(env.unwrapped).__module__ == "ogbench.locomaze.maze"
    assert env.spec.id == "pointmaze-medium-v0" and env.spec.max_episode_steps == 1000
    from importlib.metadata import version

    assert version("ogbench") == "1.2.2"


def test_report_follows_the_protocol(report):
    assert report["env"] == "pointmaze-medium-navigate-v0"
    assert report["controller"].startswith(f"policy:{POINT} (")
    assert (report["episodes_per_task"], report["seed"], report["max_steps"]) == (2, 0, 1000)
    assert (report["realtime"], report["faults"]) == (None, None)
    assert [t["task_id"] for t in report["tasks"]] == [1, 2, 3, 4, 5]
    steps = 0
    for t in report["tasks"]:
        init, goal = MEDIUM_TASKS[t["task_id"]]
        assert (t["task_name"], tuple(t["init_ij"]), tuple(t["goal_ij"])) == (f"task{t['task_id']}", init, goal)
        eps = t["episodes"]
        assert len(eps) == 2
        assert t["success_rate"] == sum(e["success"] for e in eps) / 2
        assert t["mean_length"] == sum(e["length"] for e in eps) / 2
        assert t["ended_upside_down"] == 0
        for e in eps:
            steps += e["length"]
            # Start and goal: the cells' centres plus U(-1, 1) noise per axis (docs/ogbench.md 1.5).
            for xy, (i, j) in ((e["start"], init), (e["goal"], goal)):
                assert abs(xy[0] - (4 * j - 4)) <= 1 and abs(xy[1] - (4 * i - 4)) <= 1, (xy, i, j)
            dist = math.dist(e["end"], e["goal"])
            if e["success"]:
                # OGBench ends an episode at success (terminate_at_goal): within the point's 1.0.
                assert dist <= 1.0 and e["length"] < 1000
            else:
                assert dist > 1.0 and e["length"] == 1000
            assert e["end_up_z"] is None
    assert report["success_rate"] == pytest.approx(sum(t["success_rate"] for t in report["tasks"]) / 5)
    # The shipped policy reaches task 1's goal in sim-harness every time (models/README.md).
    assert report["tasks"][0]["success_rate"] >= 0.5
    for key in ("policy_step", "physics_step"):
        lat = report[key]
        assert lat["count"] == steps and 0 < lat["median_us"] <= lat["p99_us"] <= lat["max_us"]


def test_the_same_seed_gives_the_same_episodes():
    policy = lavl.Policy.load(POINT)
    env = ogbench_eval.make_env("pointmaze-medium-navigate-v0", None)

    def episodes(seed):
        r = ogbench_eval.evaluate(policy, env, "pointmaze-medium-navigate-v0", "test", 1, seed, [1, 5])
        return [t["episodes"] for t in r["tasks"]]

    first = episodes(3)
    assert episodes(3) == first
    assert episodes(4) != first


def shape(v):
    """The JSON structure without the values: keys, value kinds, fixed lengths."""
    if isinstance(v, dict):
        return {k: shape(x) for k, x in v.items()}
    if isinstance(v, list):
        # Lists of numbers are fixed-size pairs (xy, cells); others are records.
        if v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return ("numbers", len(v))
        return [shape(v[0])] if v else []
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, (int, float)):
        return "number"
    return type(v).__name__


def test_report_has_sim_harness_fields(report, tmp_path):
    """The same fields and shapes as `sim-harness --json` (sim-harness/src/eval.rs, Report).
    LAVL_SIM_HARNESS names the binary (scripts/test.sh sets it); else target/release's is used
    when it was built."""
    given = os.environ.get("LAVL_SIM_HARNESS")
    binary = Path(given) if given else ROOT / "target" / "release" / "sim-harness"
    if not binary.is_file():
        if given:
            pytest.fail(f"LAVL_SIM_HARNESS={given} is not a file")
        pytest.skip("no sim-harness binary (cargo build --release -p sim-harness, or set LAVL_SIM_HARNESS)")
    out = tmp_path / "sim.json"
    r = subprocess.run(
        [str(binary), "--policy", str(POINT), "--episodes", "2", "--quiet", "--json", str(out)],
        capture_output=True, text=True, cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    sim = json.loads(out.read_text())
    ours = report
    # Values that may be null in one report and not the other, by outcome (no success in a
    # task) or by agent (end_up_z for the point is null in both).
    for rep in (sim, ours):
        for t in rep["tasks"]:
            t["mean_success_length"] = 0.0 if t["mean_success_length"] is None else t["mean_success_length"]
    assert shape(ours) == shape(sim)


def test_a_blob_for_another_env_is_refused():
    r = run_cli("--policy", POINT, "--env", "antmaze-medium-navigate-v0", "--episodes", 1)
    assert r.returncode == 1
    assert "model was trained for 'pointmaze-medium-navigate-v0' but the env is 'antmaze-medium-navigate-v0'" in r.stderr


def test_a_malformed_blob_is_reported(tmp_path):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"")
    r = run_cli("--policy", bad)
    assert r.returncode == 1 and "model blob is empty (0 bytes)" in r.stderr
