"""The user documentation runs and points where it says: the quickstart script on a synthetic and on a
real recording, every Python block of docs/extending.md, every docs path the docs and the code name,
and no internal process words in the user docs (the lab notebook, docs/lab/, is dated and may).

The API reference itself is built by .ci/run (mkdocs build --strict)."""

from __future__ import annotations

import re
import runpy
import sys
import types
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
USER_DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs").glob("*/*.md"))]
USER_DOCS = [p for p in USER_DOCS if "lab" not in p.relative_to(ROOT).parts]


def _quickstart(monkeypatch, tmp_path, *args):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["quickstart.py", *args])
    namespace = runpy.run_path(str(ROOT / "docs" / "tutorial" / "quickstart.py"))
    return namespace["main"]([*args])


def test_the_quickstart_takes_a_synthetic_recording_to_an_attention_map(monkeypatch, tmp_path, capsys):
    attention = _quickstart(monkeypatch, tmp_path, "--seconds", "0.3", "--out", "map.png")
    assert attention.shape == (130, 173) and np.isfinite(attention).all() and attention.max() > 0
    assert (tmp_path / "map.png").is_file() and (tmp_path / "quickstart_events.npz").is_file()
    assert "-> map.png" in capsys.readouterr().out


def test_the_quickstart_takes_the_real_davis_recording(monkeypatch, tmp_path, davis346_path):
    attention = _quickstart(
        monkeypatch, tmp_path, str(davis346_path), "--box", "120", "60", "180", "220", "--seconds", "0.2"
    )
    assert attention.shape == (130, 173) and np.isfinite(attention).all()


def test_every_python_block_of_the_extending_page_runs(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    text = (ROOT / "docs" / "extending.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 3  # a neuron, an oracle, a metric
    module = types.ModuleType("docs_extending")  # dataclasses look their module up in sys.modules
    monkeypatch.setitem(sys.modules, module.__name__, module)
    for block in blocks:
        exec(compile(block, "docs/extending.md", "exec"), module.__dict__)


def test_every_docs_path_named_in_the_docs_and_the_code_exists():
    named = set()
    sources = [*USER_DOCS, *(ROOT / "docs" / "lab").glob("*.md"), *(ROOT / "snn_cl").rglob("*.py")]
    sources += [*(ROOT / "tests").glob("*.py"), *(ROOT / "configs").rglob("*.yaml"), ROOT / "results" / "README.md"]
    for path in sources:
        named |= set(re.findall(r"\bdocs/[A-Za-z0-9_/]+\.(?:md|py)\b", path.read_text()))
    missing = sorted(p for p in named if not (ROOT / p).is_file())
    assert missing == []
    assert {"docs/lab/measurements.md", "docs/lab/decisions.md", "docs/lab/results.md"} <= named


@pytest.mark.parametrize("path", USER_DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_user_docs_speak_of_the_software_not_of_its_making(path):
    text = path.read_text()
    words = re.findall(r"\bissue \d+|\bSPEC\b|\blater issue\b|\bsession\b|paper/[\w-]+\.tex", text)
    assert words == []
