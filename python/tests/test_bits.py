"""lavl.Policy's outputs are the Rust runtime's, bit for bit, on random blobs of every dtype,
hierarchical and flat, with and without value networks, on every kernel set this CPU runs
(reference outputs: python/examples/reference.rs)."""

import numpy as np
import pytest

import lavl

CASES = [f"{d}-{k}-{v}" for d in ("f32", "f16", "bf16", "i8") for k in ("hier", "flat") for v in ("value", "novalue")]


def assert_bits(got, want, what):
    got = np.asarray(got)
    assert got.dtype == np.float32, f"{what}: dtype {got.dtype}"
    assert got.shape == want.shape, f"{what}: shape {got.shape}, runtime {want.shape}"
    # Compare the bit patterns, not the values: -0.0 vs 0.0 or a NaN payload would differ.
    diff = np.flatnonzero(got.view(np.uint32).ravel() != want.view(np.uint32).ravel())
    assert diff.size == 0, f"{what}: {diff.size} values differ, first at {diff[0]}: {got.ravel()[diff[0]]!r} vs {want.ravel()[diff[0]]!r}"


def case(reference, name):
    found = [c for c in reference["cases"] if c["name"] == name]
    assert len(found) == 1, f"reference has no case {name}"
    c = found[0]
    d = reference["dir"]
    return c, d / c["blob"], np.load(d / c["obs"]), np.load(d / c["goals"]), np.load(d / c["subgoals"])


def test_reference_covers_every_case_and_the_best_kernels(reference):
    assert sorted(c["name"] for c in reference["cases"]) == sorted(CASES)
    assert "generic" in reference["kernels"]
    assert reference["best"] in reference["kernels"]
    # Policy.load without `kernels` runs on what Model::from_bytes picks (Kernels::best()).
    c, blob, *_ = case(reference, "f32-hier-value")
    assert lavl.Policy.load(blob).kernels == reference["best"]


@pytest.mark.parametrize("name", CASES)
def test_outputs_are_the_runtimes_bits(reference, name):
    c, blob, obs, goals, subgoals = case(reference, name)
    rows = obs.shape[0]
    for kernels in reference["kernels"]:
        outputs = c["outputs"][kernels]
        p = lavl.Policy.load(blob, kernels=kernels)
        assert p.kernels == kernels
        replan3 = lavl.Policy.load(blob, kernels=kernels, replan_every=3)
        single = {
            "step": lambda r: p.step(obs[r], goals[r]),
            "step_replan3": lambda r: replan3.step(obs[r], goals[r]),
            "subgoal": lambda r: p.subgoal(obs[r], goals[r]),
            "action": lambda r: p.action(obs[r], subgoals[r]),
            "value": lambda r: np.float32(p.value(obs[r], goals[r])),
            "encode_goal": lambda r: p.encode_goal(goals[r]),
        }
        batched = {
            "step": lambda: p.step_batch(obs, goals),
            "subgoal": lambda: p.subgoal_batch(obs, goals),
            "action": lambda: p.action_batch(obs, subgoals),
            "value": lambda: p.value_batch(obs, goals),
            "encode_goal": lambda: p.encode_goal_batch(goals),
        }
        assert sorted(outputs) == sorted(single)
        for call, want in outputs.items():
            what = f"{name} {kernels} {call}"
            if "error" in want:
                with pytest.raises(lavl.StepError) as e:
                    single[call](0)
                assert (str(e.value), e.value.kind, e.value.row) == (want["error"], want["kind"], None), what
                if call in batched:
                    with pytest.raises(lavl.StepError) as e:
                        batched[call]()
                    assert (str(e.value), e.value.kind, e.value.row) == (want["error"], want["kind"], 0), what
                continue
            ref = np.load(reference["dir"] / want["file"])
            assert_bits(np.stack([single[call](r) for r in range(rows)]), ref, what + " (one row a call)")
            if call in batched:
                assert_bits(batched[call](), ref, what + " (batch)")


def test_the_inputs_reach_the_action_bounds(reference):
    """The clip is part of what is compared: some reference actions sit on the bounds."""
    c, *_ = case(reference, "f32-hier-value")
    actions = np.load(reference["dir"] / c["outputs"]["generic"]["step"]["file"])
    assert np.any(np.abs(actions) == 1.0) and np.any(np.abs(actions) < 1.0)


@pytest.mark.parametrize("name", ["f32-hier-value", "i8-flat-novalue"])
def test_other_input_layouts_give_the_same_bits(reference, name):
    """float64, Fortran-order, strided and list inputs are converted once; the bits stay."""
    c, blob, obs, goals, _ = case(reference, name)
    p = lavl.Policy.load(blob)
    want = p.step_batch(obs, goals)
    assert_bits(p.step_batch(obs.astype(np.float64), goals), want, "float64")
    assert_bits(p.step_batch(np.asfortranarray(obs), goals), want, "Fortran order")
    wide = np.zeros((obs.shape[0], 2 * obs.shape[1]), np.float32)
    wide[:, ::2] = obs
    assert_bits(p.step_batch(wide[:, ::2], goals), want, "strided")
    assert_bits(p.step(obs[3].tolist(), goals[3].tolist()), want[3], "lists")
    # from_bytes (bytes, bytearray, memoryview) loads the same model.
    data = blob.read_bytes()
    for buf in (data, bytearray(data), memoryview(data)):
        assert_bits(lavl.Policy.from_bytes(buf).step_batch(obs, goals), want, type(buf).__name__)


def test_out_arrays_are_written_in_place(reference):
    c, blob, obs, goals, subgoals = case(reference, "bf16-hier-value")
    p = lavl.Policy.load(blob)
    n, act, sub = obs.shape[0], p.dims["action_dim"], p.dims["subgoal_dim"]
    out = np.empty((n, act), np.float32)
    assert p.step_batch(obs, goals, out=out) is out
    assert_bits(out, p.step_batch(obs, goals), "step_batch out")
    row = np.empty(act, np.float32)
    assert p.step(obs[0], goals[0], out=row) is row
    assert_bits(row, out[0], "step out")
    vals = np.empty(n, np.float32)
    assert p.value_batch(obs, goals, out=vals) is vals
    s = np.empty(sub, np.float32)
    assert p.encode_goal(goals[0], out=s) is s
    assert p.subgoal(obs[0], goals[0], out=s) is s
    assert p.action(obs[0], subgoals[0], out=row) is row
