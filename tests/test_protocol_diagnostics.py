"""experiments/protocol_diagnostics.py on a tiny finished run: it reproduces the run's own scores."""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from snn_cl.app import CONFIG_DIR, run

ROOT = Path(__file__).resolve().parents[1]


def _load_script():
    spec = importlib.util.spec_from_file_location("protocol_diagnostics", ROOT / "experiments" / "protocol_diagnostics.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            "data=synthetic", "data.duration_s=0.5", "progress=false", "tensorboard=false", "prepare_workers=1"])
    run(cfg, out)
    return out


def test_diagnostics_reproduce_the_runs_scores_and_account_for_every_box(tiny_run, tmp_path):
    script = _load_script()
    assert script.main([str(tiny_run), "--cross", "--out", str(tmp_path / "d.json")]) == 0
    result = json.loads((tmp_path / "d.json").read_text())
    metrics = json.loads((tiny_run / "metrics.json").read_text())
    for row, fold in zip(result["folds"], metrics["folds"]):
        assert row["snn"]["peak_f1"] == round(fold["snn_peak_f1"], 3)
        assert row["density"]["peak_f1"] == round(fold["density_peak_f1"], 3)
        assert row["boxes"] == fold["test_boxes"]
        missed = row["snn"]["missed_under_a_detection"] + row["snn"]["missed_under_none"]
        # a box with no centroid in it is a false negative; greedy matching can add more
        assert missed <= round(row["boxes"] * (1 - row["snn"]["recall"]))
        for name in ("snn_max_norm", "density_on_grid", "label_grid"):
            assert 0.0 <= row[name]["peak_f1"] <= 1.0
    # the cross matrix re-tests each fold's final weights; on the fold's own test sequence it is
    # the run's test again (same checkpoint, state reset), so the score is the same
    for fold, (learn, test) in enumerate(metrics["config"]["data"]["folds"]):
        same = [r for r in result["cross"] if r["fold"] == fold and r["tested_on"] == test]
        assert len(same) == 1 and same[0]["snn_peak_f1"] == round(metrics["folds"][fold]["snn_peak_f1"], 3)


def test_a_folder_without_a_finished_run_is_refused(tmp_path, capsys):
    assert _load_script().main([str(tmp_path)]) == 2
    assert "no metrics.json" in capsys.readouterr().err
