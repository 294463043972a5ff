"""The user documentation runs and points where it says: the quickstart script on a synthetic and on a
real recording, every Python block of docs/extending.md, every docs path the docs and the code name,
and no internal process words in the user docs (the lab notebook, docs/lab/, is dated and may).

The site with the API reference is built with warnings as errors (mkdocs build --strict, as .ci/run does)
where mkdocs is installed (the docs and dev extras)."""

from __future__ import annotations

import re
import runpy
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch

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
    out = capsys.readouterr().out
    assert "-> map.png" in out and "loaded back: the same maps" in out and "attention [15, 2, " in out
    assert (tmp_path / "map.pt").is_file()


def test_the_quickstart_takes_the_real_davis_recording(monkeypatch, tmp_path, davis346_path):
    attention = _quickstart(
        monkeypatch, tmp_path, str(davis346_path), "--box", "120", "60", "180", "220", "--seconds", "0.2"
    )
    assert attention.shape == (130, 173) and np.isfinite(attention).all()


def test_the_quickstart_page_includes_its_script():
    # pymdownx.snippets' marker, exactly: a mangled one (``--8 < --``, as ruff format writes it outside
    # <!-- fmt: off -->) renders as text, without an error
    assert '--8<-- "docs/tutorial/quickstart.py"' in (ROOT / "docs" / "tutorial" / "quickstart.md").read_text()


def test_the_twenty_line_script_runs_on_events_in_tonics_layout(monkeypatch, tmp_path, capsys):
    # the user's own file: a synthetic DAVIS346 recording saved in tonic's layout (tonic.io.events_struct)
    monkeypatch.chdir(tmp_path)
    quickstart = runpy.run_path(str(ROOT / "docs" / "tutorial" / "quickstart.py"))
    path, _ = quickstart["synthetic_recording"](tmp_path / "synthetic.npz", seconds=0.4)
    ours = np.load(path)
    tonic_layout = np.dtype([("x", np.int16), ("y", np.int16), ("t", np.int64), ("p", bool)])
    try:
        import tonic.io

        assert tonic.io.events_struct == tonic_layout
    except ImportError:  # the core install: tonic's layout as tonic 1.x defines it
        pass
    events = np.empty(ours["t"].size, tonic_layout)
    for name in "xytp":
        events[name] = ours[name]
    np.save(tmp_path / "my_events.npy", events)

    text = (ROOT / "docs" / "tutorial" / "quickstart.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    script = blocks[0]
    assert len(script.strip().splitlines()) <= 25 and "--8<--" not in script
    namespace = {"__name__": "docs_quickstart"}
    exec(compile(script, "docs/tutorial/quickstart.md", "exec"), namespace)
    detector, attention, attention64 = namespace["detector"], namespace["attention"], namespace["attention64"]
    assert attention.shape == (20, 2, *detector.grid) and attention.dtype == torch.float32
    # float64 against float32: the same maps up to the few spikes whose membranes round across the threshold
    difference = (attention64 - attention.double()).abs()
    assert attention64.dtype == torch.float64 and difference.max() < 0.05 and difference.mean() < 1e-3
    assert 0 < float(attention.max()) <= 1 and not torch.equal(attention[:, 0], attention[:, 1])
    assert (tmp_path / "detector.pt").stat().st_size < 2_000_000
    assert "torch.Size([20, 2," in capsys.readouterr().out


def test_every_python_block_of_the_extending_page_runs(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    text = (ROOT / "docs" / "extending.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    # a neuron, the network's neuron model, two oracles, a contender, a metric, its reports, a knob
    assert len(blocks) == 8
    module = types.ModuleType("docs_extending")  # dataclasses look their module up in sys.modules
    monkeypatch.setitem(sys.modules, module.__name__, module)
    from snn_cl.eval.registry import metric_names, unregister_metric

    before = metric_names()
    try:
        for block in blocks:
            exec(compile(block, "docs/extending.md", "exec"), module.__dict__)
    finally:  # the page registers a metric: the other tests see the library's own
        for name in set(metric_names()) - set(before):
            unregister_metric(name)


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


def test_the_site_and_its_api_reference_build_without_a_warning(tmp_path):
    pytest.importorskip("mkdocstrings_handlers.python", reason="the docs extra (mkdocs, mkdocstrings) is not installed")
    import subprocess

    # not -q: mkdocs -q drops the warnings (griffe's on the docstrings) before --strict counts them
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    warnings = [line for line in run.stderr.splitlines() if not line.startswith("INFO")]
    assert run.returncode == 0 and warnings == [], "\n".join(warnings)
    page = (tmp_path / "site" / "tutorial" / "quickstart" / "index.html").read_text()
    assert "synthetic_recording" in page and "--8&lt;--" not in page  # the script is included, not its marker
    assert 'ContinualDetector.forward"' in (tmp_path / "site" / "api" / "learn" / "index.html").read_text()
