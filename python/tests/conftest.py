"""Shared fixtures: the Rust runtime's reference outputs and the repository's paths."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """The manifest written by `cargo run --example reference` (python/examples/reference.rs):
    random blobs, their inputs and the runtime's outputs on every kernel set this CPU runs.
    LAVL_REFERENCE_DIR names a directory that already holds them; otherwise cargo builds and
    runs the example (a failure to do so fails the tests that need it)."""
    given = os.environ.get("LAVL_REFERENCE_DIR")
    if given:
        out = Path(given)
    else:
        out = tmp_path_factory.mktemp("reference")
        cmd = ["cargo", "run", "--quiet", "--release", "--locked", "-p", "lavl-python", "--example", "reference", "--", str(out)]
        subprocess.run(cmd, cwd=ROOT, check=True)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["dir"] = out
    return manifest
