"""Contenders and metrics: a contender of one's own runs through the protocol under its own key; a
metric registered once is in metrics.json, the printed summary, the plots' legends and the sweep
tables; metrics.json files written before contenders had their own keys still collect to the same
tables."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from snn_cl.data import make_synthetic_sequence
from snn_cl.eval import PRCurve, register_metric, unregister_metric
from snn_cl.eval.registry import contender_key, metric_names
from snn_cl.learn import Contender, ContinualDetector, InputSettings, LearnerConfig, run_protocol
from snn_cl.learn.loop import test_sequence as run_test

RESULTS = Path(__file__).resolve().parents[1] / "results"
DATA = Path(__file__).resolve().parent / "data" / "collect"


@pytest.fixture(scope="module")
def scenes():
    return {
        0: make_synthetic_sequence(0.3, 1, seed=0, progress=False),
        1: make_synthetic_sequence(0.3, 1, seed=1, progress=False),
    }


class UntrainedNetwork(Contender):
    """A contender that learns nothing: the initial network, tested (a cheap stand-in for a detector of one's own)."""

    key, label, trained = "untrained", "untrained SNN", "not trained"

    def __init__(self, detector):
        self.detector = detector
        self.window_steps = detector.config.window_steps

    def made_by(self):
        return {"untrained": self.detector.config.to_dict()}

    def learn(self, fold):
        return {"steps": 0}

    def test(self, fold, learn_row):
        return run_test(self.detector, fold.test_seq, fold.inputs, progress=False)


def _make(scenes):
    sensor = scenes[0].sensor_size
    config = LearnerConfig(
        height=sensor.height // 8, width=sensor.width // 8, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4
    )
    return lambda seed: UntrainedNetwork(ContinualDetector(config, seed=seed))


def _run(scenes, out, seeds=(0,)):
    return run_protocol(
        scenes, [(0, 1), (1, 0)], _make(scenes), out, seeds=list(seeds),
        inputs=InputSettings(downsample=8, label_source="ground_truth"), progress=False, tensorboard=False,
    )  # fmt: skip


def _keys(value, found=None):
    """Every dict key anywhere in a JSON document."""
    found = set() if found is None else found
    if isinstance(value, dict):
        for k, v in value.items():
            found.add(k)
            _keys(v, found)
    elif isinstance(value, list):
        for v in value:
            _keys(v, found)
    return found


def test_a_contender_of_ones_own_runs_through_the_protocol_under_its_own_key(scenes, tmp_path):
    metrics = _run(scenes, tmp_path)
    assert metrics["detector"] == "untrained" and contender_key(metrics) == "untrained"
    assert not any(k.startswith("snn") for k in _keys(metrics["runs"]) | _keys(metrics["summary"]))
    row = metrics["runs"][0]
    curve = PRCurve(**{k: np.asarray(v) for k, v in row["untrained_curve"].items()})
    assert row["untrained_peak_f1"] == float(curve.f1.max())
    assert metrics["summary"]["untrained"]["mean"] == metrics["untrained_peak_f1"]
    assert json.loads((tmp_path / "seed0" / "fold0" / "learn.json").read_text())["steps"] == 0
    # a rerun reuses the fold's files (the contender's made_by is part of its fingerprint)
    stamp = (tmp_path / "seed0" / "fold0" / "test.npz").stat().st_mtime_ns
    assert _run(scenes, tmp_path)["runs"][0]["untrained_curve"] == row["untrained_curve"]
    assert (tmp_path / "seed0" / "fold0" / "test.npz").stat().st_mtime_ns == stamp


@pytest.fixture
def recall_ceiling():
    """A metric registered for one test: the highest recall any threshold reaches."""
    register_metric("recall_ceiling", lambda curve: float(curve.recall.max()), label="recall ceiling")
    yield "recall_ceiling"
    unregister_metric("recall_ceiling")


def test_a_registered_metric_is_in_metrics_json_the_summary_the_plots_and_the_sweep_table(
    scenes, tmp_path, recall_ceiling, monkeypatch
):
    from snn_cl.app import summary_lines
    from snn_cl.eval import plots
    from snn_cl.eval.collect import collect_sweep

    legends, figure = [], plots.pr_curves_figure

    def pr_curves_figure(curves, *args, **kwargs):
        drawn = figure(curves, *args, **kwargs)
        legends.extend(text.get_text() for text in drawn.axes[0].get_legend().get_texts())
        return drawn

    monkeypatch.setattr(plots, "pr_curves_figure", pr_curves_figure)
    metrics = _run(scenes, tmp_path / "sweep" / "run0", seeds=(0, 1))
    stored = json.loads((tmp_path / "sweep" / "run0" / "metrics.json").read_text())
    assert stored["metric_names"] == ["peak_f1", "recall_ceiling"] == metric_names()
    for row in stored["runs"]:  # every fold's value is the metric of that fold's curve
        for prefix in ("untrained", "density", "reference"):
            assert row[f"{prefix}_recall_ceiling"] == max(row[f"{prefix}_curve"]["recall"])
    seed_row = stored["per_seed"][0]
    assert len(seed_row["untrained_recall_ceiling_per_fold"]) == 2 and "density_recall_ceiling" in seed_row
    summary = stored["by_metric"]["recall_ceiling"]
    assert summary["untrained"]["mean"] == pytest.approx(
        np.mean([r["untrained_recall_ceiling"] for r in stored["per_seed"]])
    )
    assert summary["untrained"]["n"] == 2 and "minus_reference" in summary
    assert stored["folds"][0]["by_metric"]["recall_ceiling"]["density"]["n"] == 2
    assert stored["by_metric"]["peak_f1"]["untrained"] == stored["summary"]["untrained"]
    assert any(
        line.startswith("recall ceiling (2-fold averaged PR curve): untrained ") for line in summary_lines(metrics)
    )
    assert any("recall ceiling" in text for text in legends)  # the folds' PR plots
    table = collect_sweep(tmp_path / "sweep", plot=True)["markdown"].read_text()
    header = next(line for line in table.splitlines() if line.startswith("| overrides"))
    assert "snn_recall_ceiling" in header and "snn_minus_density_recall_ceiling" in header


def test_a_metric_name_that_is_a_key_of_its_own_is_refused():
    for bad in ("curve", "peak F1", "x_per_fold", "peak_f1"):
        with pytest.raises(ValueError, match="register_metric"):
            register_metric(bad, lambda curve: 0.0)
    with pytest.raises(ValueError, match="headline"):
        unregister_metric("peak_f1")


def test_old_metrics_files_collect_to_the_same_tables(tmp_path):
    # results/2026-12-17-cnn-baselines: SNN and CNN runs written before contenders had their own keys
    # (a CNN's scores under snn_*); the tables were captured with the collector of that time
    from snn_cl.config import result_configuration
    from snn_cl.eval.collect import collect_sweep, override_configuration

    source = RESULTS / "2026-12-17-cnn-baselines"
    sweep = tmp_path / "2026-12-17-cnn-baselines"
    for metrics_file in source.glob("*/metrics.json"):
        shutil.copytree(metrics_file.parent, sweep / metrics_file.parent.name)
    cnn = json.loads((sweep / "e7_cnn_dvs4-0" / "metrics.json").read_text())
    assert cnn["detector"] == "cnn_dvs" and "snn_peak_f1" in cnn and contender_key(cnn) == "snn"
    paths = collect_sweep(sweep, plot=False, baseline="detector=snn", configuration=result_configuration)
    # the first line lists the settings every run shares, the stored ones completed with today's
    # defaults (a setting added since, e.g. model.neuron, joins it): the tables below it are the runs'
    table = paths["markdown"].read_text().splitlines()
    assert table[1:] == (DATA / "cnn-baselines.md").read_text().splitlines()[1:]
    assert paths["csv"].read_text() == (DATA / "cnn-baselines.csv").read_text()
    by_overrides = collect_sweep(sweep, plot=False, configuration=override_configuration)["markdown"].read_text()
    assert by_overrides.replace(str(sweep), sweep.name) == (DATA / "cnn-baselines-by-overrides.md").read_text()
