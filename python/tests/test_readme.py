"""The Python examples of python/README.md run as written (from the repository root)."""

import re

import pytest

from conftest import ROOT

BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "python" / "README.md").read_text(), re.S)


def test_the_readme_has_examples():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index, monkeypatch, capsys):
    if "ogbench" in BLOCKS[index]:
        pytest.importorskip("ogbench")
    monkeypatch.chdir(ROOT)
    exec(compile(BLOCKS[index], f"python/README.md block {index}", "exec"), {})
    out = capsys.readouterr().out
    if "LoadError" in BLOCKS[index]:
        assert out.startswith("BadMagic not a lavl model blob")
    if "success" in BLOCKS[index]:
        assert out == "success 1.0\n"
