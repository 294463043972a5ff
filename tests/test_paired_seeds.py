"""experiments/paired_seeds.py: candidates paired with a baseline by learner seed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import paired_seeds as script


def _run(folder, seeds_scores, overrides="- data=vtest_drone_tune\n"):
    (folder / ".hydra").mkdir(parents=True)
    (folder / ".hydra" / "overrides.yaml").write_text(overrides)
    rows = [{"seed": s, "snn_peak_f1": v} for s, v in seeds_scores.items()]
    (folder / "metrics.json").write_text(json.dumps({"per_seed": rows}))


def test_pairs_by_seed_and_filters_by_override(tmp_path, capsys):
    base = {0: 0.50, 1: 0.60, 2: 0.55}
    for s, v in base.items():
        _run(tmp_path / f"base-{s}", {s: v})
    # seeds out of order across folders, one extra seed the baseline lacks
    _run(tmp_path / "cand-a", {2: 0.60, 0: 0.58}, "- learner.lr=5e-05\n")
    _run(tmp_path / "cand-b", {1: 0.61, 7: 0.9}, "- learner.lr=5e-05\n")
    _run(tmp_path / "other", {0: 0.1}, "- learner.lr=5e-04\n")
    out = tmp_path / "rows.json"
    assert (
        script.main(
            [
                "--baseline",
                str(tmp_path / "base-*"),
                "--candidate",
                f"lr={tmp_path}/cand-*,{tmp_path}/other:lr=5e-05",
                "--reference",
                "0.5",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    rows = json.loads(out.read_text())
    cand = rows[1]
    assert cand["seeds"] == [0, 1, 2, 7]
    # the paired difference uses seeds 0, 1, 2 only: (0.08 + 0.01 + 0.05) / 3
    assert cand["minus_baseline"]["n"] == 3
    assert cand["minus_baseline"]["mean"] == pytest.approx(np.mean([0.08, 0.01, 0.05]))
    assert cand["minus_reference"]["mean"] == pytest.approx(np.mean([0.58, 0.61, 0.60, 0.9]) - 0.5)
    assert "(n = 3)" in capsys.readouterr().out


def test_a_seed_twice_or_no_run_is_one_line(tmp_path):
    _run(tmp_path / "a", {0: 0.5})
    _run(tmp_path / "b", {0: 0.6})
    with pytest.raises(SystemExit, match="seed 0 appears twice"):
        script.main(["--baseline", str(tmp_path / "*")])
    with pytest.raises(SystemExit, match="no finished run"):
        script.main(["--baseline", str(tmp_path / "none-*")])
