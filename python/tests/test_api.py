"""The Python API around the runtime: metadata, step errors, argument checks, the GIL."""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import lavl
from conftest import MODELS, ROOT

POINT = MODELS / "pointmaze-medium.bin"
ANT = MODELS / "antmaze-medium.bin"


def test_shipped_blobs_dims_and_metadata():
    # The values models/README.md gives for the shipped blobs.
    p = lavl.Policy.load(POINT)
    assert p.dims == {"obs_dim": 2, "goal_dim": 2, "action_dim": 2, "subgoal_dim": 10, "latent_dim": 64}
    m = p.metadata
    assert (m["env_id"], m["kind"], m["dtype"], m["has_value"]) == ("pointmaze-medium-navigate-v0", "hierarchical", "f32", True)
    assert (m["agent"], m["train_steps"], m["trainer_revision"], m["blob_bytes"]) == ("lavl", 65000, "7b4b330-dirty", 432320)
    assert m["action_low"] == [-1.0, -1.0] and m["action_high"] == [1.0, 1.0]
    assert m["networks"]["high_actor"] == {"input_dim": 4, "widths": [128, 128, 10], "dtypes": ["f32"] * 3, "layer_norm": False}
    assert m["kernels"] == p.kernels
    a = lavl.Policy.load(str(ANT))
    # Goals of xy and xy-direction subgoals; a policy without value networks.
    assert a.dims == {"obs_dim": 29, "goal_dim": 2, "action_dim": 8, "subgoal_dim": 2, "latent_dim": 0}
    assert (a.metadata["crc"], a.metadata["blob_bytes"]) == (0x73E51ACD, 170400)
    assert (a.metadata["agent"], a.metadata["train_steps"], a.metadata["has_value"]) == ("lavl", 500000, False)
    assert "antmaze-medium-navigate-v0 hierarchical f32" in repr(a) and "with value" not in repr(a)


def test_a_missing_file_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        lavl.Policy.load(tmp_path / "nope.bin")


def test_from_bytes_refuses_non_bytes():
    with pytest.raises(TypeError, match="expected bytes or a bytes-like object"):
        lavl.Policy.from_bytes(3)


def test_kernels_argument():
    with pytest.raises(ValueError, match=r"kernels: expected one of best, generic, avx512, avxvnni, avx2, neondot, neon, found 'fast'"):
        lavl.Policy.load(POINT, kernels="fast")
    assert lavl.Policy.load(POINT, kernels="generic").kernels == "generic"


def step_error(call, kind, message, row=None):
    with pytest.raises(lavl.StepError) as e:
        call()
    assert isinstance(e.value, ValueError)
    assert (e.value.kind, str(e.value), e.value.row) == (kind, message, row)
    return e.value


def test_step_errors_carry_the_runtimes_messages():
    p = lavl.Policy.load(POINT)
    step_error(lambda: p.step([0.0, 0.0, 0.0], [1.0, 1.0]), "WrongLength", "observation: expected length 2, found 3")
    step_error(lambda: p.step([0.0, 0.0], [1.0]), "WrongLength", "goal: expected length 2, found 1")
    step_error(lambda: p.action([0.0, 0.0], [0.0] * 9), "WrongLength", "subgoal: expected length 10, found 9")
    step_error(
        lambda: p.step([0.0, np.nan], [1.0, 1.0]), "NonFinite", "observation[1]: expected a finite number, found NaN or infinity"
    )
    step_error(lambda: p.value([0.0, 0.0], [np.inf, 1.0]), "NonFinite", "goal[0]: expected a finite number, found NaN or infinity")
    # Finite inputs whose activations overflow f32.
    step_error(
        lambda: p.step([3e38, -3e38], [3e38, 3e38]),
        "NonFiniteOutput",
        "high_actor: produced a non-finite output (input magnitude out of range)",
    )
    with pytest.raises(ValueError, match=r"out: expected a C-contiguous float32 array of shape \[2\], found shape \[3\]"):
        p.step([0.0, 0.0], [1.0, 1.0], out=np.zeros(3, np.float32))
    with pytest.raises(TypeError, match="out: expected a float32 numpy array"):
        p.step([0.0, 0.0], [1.0, 1.0], out=np.zeros(2, np.float64))


def test_a_refused_step_leaves_out_untouched():
    p = lavl.Policy.load(POINT)
    out = np.array([0.25, -0.5], np.float32)
    with pytest.raises(lavl.StepError):
        p.step([np.nan, 0.0], [1.0, 1.0], out=out)
    assert out.tolist() == [0.25, -0.5]


def test_value_needs_the_value_networks(reference):
    p = lavl.Policy.load(reference["dir"] / "f32-hier-novalue.bin")
    step_error(
        lambda: p.value(np.zeros(29), np.zeros(29)),
        "MissingNetwork",
        "this model has no value_state network (export it with the value networks to use this call)",
    )


def test_batch_errors_name_the_row():
    p = lavl.Policy.load(POINT)
    obs = np.zeros((4, 2), np.float32)
    goals = np.ones((4, 2), np.float32)
    goals[2, 1] = np.nan
    e = step_error(lambda: p.step_batch(obs, goals), "NonFinite", "goal[1]: expected a finite number, found NaN or infinity", row=2)
    if hasattr(e, "__notes__"):
        assert e.__notes__ == ["in row 2 of the batch"]
    step_error(lambda: p.step_batch(np.zeros((4, 3)), goals), "WrongLength", "observation: expected length 2, found 3", row=0)
    with pytest.raises(ValueError, match="obs and goals: expected the same number of rows, found 4 and 3"):
        p.step_batch(obs, goals[:3])
    with pytest.raises(ValueError, match=r"obs: expected a 2-d array \(one row per sample\), found shape \[2\]"):
        p.step_batch(obs[0], goals[0])
    with pytest.raises(ValueError, match=r"obs: expected a 1-d array \(one vector\), found shape \[4, 2\]"):
        p.step(obs, goals[0])
    # An empty batch is an empty answer.
    assert p.step_batch(np.zeros((0, 2)), np.zeros((0, 2))).shape == (0, 2)
    # The output cannot be one of the inputs (numpy's borrow check, not aliased memory).
    with pytest.raises(ValueError, match="out: cannot write it"):
        p.step_batch(obs, goals[:, :2].copy(), out=obs)


def test_replan_every_and_reset():
    p = lavl.Policy.load(POINT, replan_every=1000)
    obs, g1, g2 = np.zeros(2), np.array([10.0, 10.0]), np.array([-2.0, 20.0])
    a1 = p.step(obs, g1)
    s1 = p.current_subgoal
    assert s1.shape == (10,) and np.allclose(np.linalg.norm(s1), np.sqrt(10), rtol=1e-5)
    # No re-plan: the new goal is ignored until reset.
    assert np.array_equal(p.step(obs, g2), a1)
    p.reset()
    fresh = lavl.Policy.load(POINT)
    assert np.array_equal(p.step(obs, g2), fresh.step(obs, g2))


def test_batched_calls_release_the_gil():
    """While one thread runs a long batch, another Python thread keeps running."""
    p = lavl.Policy.load(ANT)
    rng = np.random.default_rng(0)
    n = 40000
    obs = rng.uniform(-2, 2, (n, 29)).astype(np.float32)
    goals = rng.uniform(-2, 2, (n, p.dims["goal_dim"])).astype(np.float32)
    window = {}

    def work():
        window["start"] = time.perf_counter()
        p.step_batch(obs, goals)
        window["end"] = time.perf_counter()

    t = threading.Thread(target=work)
    ticks = []
    t.start()
    while t.is_alive():
        ticks.append(time.perf_counter())
    t.join()
    inside = sum(window["start"] < x < window["end"] for x in ticks)
    assert window["end"] - window["start"] > 0.05, "the batch must take long enough to measure"
    # With the GIL held this thread could not tick at all inside the window.
    assert inside > 100, f"{inside} ticks while the batch ran for {window['end'] - window['start']:.3f} s"


def test_type_stubs_are_shipped():
    import importlib.resources

    files = importlib.resources.files("lavl")
    assert (files / "py.typed").is_file()
    assert (files / "_lavl.pyi").is_file()
    assert lavl.FORMAT_VERSION == 1
    assert issubclass(lavl.LoadError, ValueError) and issubclass(lavl.StepError, ValueError)


def test_the_stubs_match_the_extension_and_the_package_type_checks():
    pytest.importorskip("mypy", reason="mypy checks the stubs (scripts/setup-python.sh installs it)")
    # From the repository root, so the installed package is the one checked.
    for args in (["mypy.stubtest", "lavl._lavl"], ["mypy", "--ignore-missing-imports", "-p", "lavl"]):
        r = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stdout + r.stderr
