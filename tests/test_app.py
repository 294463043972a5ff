"""The main job: the protocol's outputs, resume, config errors before any work, sweeps and their collector."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from snn_cl.app import CONFIG_DIR, ConfigError, run, summary_lines

QUICK = ["data=synthetic", "data.duration_s=0.5", "progress=false", "log_every=10", "image_every=50",
         "checkpoint_every=40"]


def _cfg(*overrides):
    # in-process runs load their two tiny sequences lazily unless a test asks for worker processes
    lazy = [] if any(o.startswith("prepare_workers=") for o in overrides) else ["prepare_workers=1"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=[*QUICK, *lazy, *overrides])


def test_defaults_are_the_papers():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config")
    assert cfg.data.kind == "vtest_drone" and [list(f) for f in cfg.data.folds] == [[0, 1], [1, 2], [2, 0]]
    assert cfg.oracle.name == "yolov3-tiny"
    assert (cfg.learner.lambda_u, cfg.learner.lambda_s, cfg.learner.gamma, cfg.learner.theta_th) == (0.2, 0.8, 0.5, 0.2)
    assert cfg.learner.lr == 5e-6 and cfg.eval.eps == 5.0 and cfg.eval.min_samples == 2
    assert (cfg.model.kernel_size, cfg.model.stride, cfg.model.n_kernels, cfg.model.readout_kernel) == (30, 5, 64, 12)
    assert _cfg().oracle.name == "ground-truth"  # synthetic data learns from its exact boxes


def test_protocol_writes_metrics_plots_and_tensorboard_and_a_rerun_reuses_finished_folds(tmp_path, capsys):
    metrics = run(_cfg(), tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["snn_peak_f1"] == pytest.approx(metrics["snn_peak_f1"])
    for key in ("snn_peak_f1", "density_peak_f1"):
        assert 0.0 <= on_disk[key] <= 1.0
    assert len(on_disk["snn_peak_f1_per_fold"]) == 1 and len(on_disk["snn_curve"]["precision"]) == 101
    assert on_disk["config"]["data"]["kind"] == "synthetic" and on_disk["seeds"]["seed"] == 0
    assert "package" in on_disk["code_version"]
    fold = tmp_path / "fold0"
    for name in ("checkpoint.pt", "test.npz", "learn.json", "pr.png", "montage.png"):
        assert (fold / name).stat().st_size > 0, name
    assert (tmp_path / "pr.png").stat().st_size > 0 and any((tmp_path / "tb").iterdir())
    lines = summary_lines(on_disk)
    assert "fold 0: learn 0 -> test 1" in lines[0] and "averaged PR curve" in lines[1]
    stamp = (fold / "test.npz").stat().st_mtime_ns
    again = run(_cfg(), tmp_path)
    assert (fold / "test.npz").stat().st_mtime_ns == stamp  # the finished fold was not rerun
    assert again["snn_peak_f1"] == metrics["snn_peak_f1"]


@pytest.mark.parametrize("override,key", [
    ("learner.lambda_u=1.5", "learner.lambda_u"),
    ("learner.lambda_s=-0.1", "learner.lambda_s"),
    ("learner.lr=-1", "learner.lr"),
    ("model.lif.tau_mem=-0.07", "model.lif.tau_mem"),
    ("model.kernel_size=200", "model.kernel_size"),
    ("oracle.name=yolov9", "oracle.name"),
    ("eval.eps=0", "eval.eps"),
    ("data.folds=[[0,5]]", "data.folds"),
    ("learner.readout_every=sometimes", "learner.readout_every"),
    ("prepare_workers=0", "prepare_workers"),
])
def test_a_bad_config_value_is_refused_before_any_work_naming_its_key(tmp_path, override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        run(_cfg(override), tmp_path / "run")
    assert not (tmp_path / "run").exists()  # nothing was built or written


def test_sequences_prepared_in_worker_processes_equal_the_lazily_loaded_ones():
    from snn_cl.app import prepare_sequences, sequence_loaders

    cfg = _cfg("prepare_workers=2")
    lazy = sequence_loaders(cfg)
    prepared = prepare_sequences(cfg, sequence_loaders(cfg))
    assert sorted(prepared) == sorted(lazy) == [0, 1]
    for key in lazy:
        a, b = lazy[key](), prepared[key]()
        assert a.name == b.name and a.events.size > 0
        assert np.array_equal(a.events, b.events)
        assert len(a.oracle_boxes) == len(b.oracle_boxes)
        assert all(np.array_equal(x, y) for x, y in zip(a.oracle_boxes, b.oracle_boxes))
    assert prepare_sequences(_cfg(), lazy) is lazy  # prepare_workers=1: the lazy loaders themselves


def _snn_cl_run(args, cwd, timeout=900):
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "snn_cl", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.mark.slow
def test_joblib_multirun_and_the_collector(tmp_path):
    sweep = tmp_path / "sweep"
    _snn_cl_run(["-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}",
                 *QUICK, "tensorboard=false", "learner.gamma=0,2"], tmp_path)
    assert sorted(p.name for p in sweep.iterdir() if (p / "metrics.json").exists()) == ["0", "1"]
    from snn_cl.eval.collect import collect_sweep

    paths = collect_sweep(sweep)
    rows = paths["rows"]
    assert sorted(r["overrides"] for r in rows) == ["learner.gamma=0", "learner.gamma=2"]
    table = paths["csv"].read_text().splitlines()
    assert table[0].startswith("folder,overrides,snn_peak_f1,density_peak_f1") and len(table) == 3
    assert paths["markdown"].read_text().count("learner.gamma=") == 2
    assert paths["plot"].stat().st_size > 0


@pytest.mark.slow
def test_submitit_local_executor_runs_one_job(tmp_path):
    sweep = tmp_path / "sweep"
    _snn_cl_run(["-m", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=15", f"hydra.sweep.dir={sweep}",
                 *QUICK, "tensorboard=false", "learner.lambda_u=0.2"], tmp_path)
    metrics = json.loads((sweep / "0" / "metrics.json").read_text())
    assert metrics["config"]["learner"]["lambda_u"] == 0.2
    assert (sweep / ".submitit").is_dir()  # the job went through submitit's executor


def test_collector_refuses_a_folder_without_runs(tmp_path):
    from snn_cl.eval.collect import collect_sweep

    with pytest.raises(ValueError, match="no run folder"):
        collect_sweep(tmp_path)
