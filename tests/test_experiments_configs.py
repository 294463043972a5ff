"""configs/experiment/*: each composes (the swept keys exist in the structured config), and one runs end to
end on tiny synthetic scenes into experiments/paper_figures.py's figure."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from snn_cl.app import CONFIG_DIR, check_config

EXPERIMENTS = sorted(p.stem for p in (CONFIG_DIR / "experiment").glob("*.yaml"))


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_composes_and_each_swept_setting_passes_the_config_check(name):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"+experiment={name}"], return_hydra_config=True)
        params = OmegaConf.to_container(cfg.hydra.sweeper.params)
        assert cfg.hydra.mode.name == "MULTIRUN" and "seeds" in params
        # every value of the swept keys (the first of each other key) composes and is accepted
        for key, values in params.items():
            if key == "seeds":
                continue
            for value in str(values).split(","):
                fixed = [f"{k}={str(v).split(',')[0]}" for k, v in params.items() if k not in (key, "seeds")]
                job = compose(config_name="config", overrides=[f"+experiment={name}", f"{key}={value}", *fixed])
                check_config(job)


def test_lambdas_pairs_set_both_strengths():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+lambdas=u02_s08"])
    assert (cfg.learner.lambda_u, cfg.learner.lambda_s) == (0.2, 0.8)


@pytest.mark.slow
def test_an_experiment_runs_on_tiny_scenes_into_its_figure(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    sweep = tmp_path / "sweep"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "snn_cl",
            "+experiment=stdp_sign",
            "learner.unsupervised=negative,positive",  # the paper's two (the control is a third)
            "data=synthetic",
            "data.duration_s=0.3",
            "hydra.sweeper.params.seeds='[0],[1]'",
            "tensorboard=false",
            "prepare_workers=1",
            f"hydra.sweep.dir={sweep}",
        ],
        check=True,
        env=env,
        cwd=tmp_path,
        capture_output=True,
    )
    out = subprocess.run(
        [
            sys.executable,
            str(Path(__file__).resolve().parents[1] / "experiments" / "paper_figures.py"),
            "stdp_sign",
            str(sweep),
        ],
        check=True,
        env=env,
        capture_output=True,
        text=True,
    ).stdout
    assert (sweep / "stdp_sign.png").exists() and (sweep / "sweep.md").exists()
    assert "learner.unsupervised=negative" in out and "learner.unsupervised=positive" in out
    assert "over seeds [0, 1]" in out
    # the false alarms and the learning passes' end figures per point, paired against negative STDP
    assert (
        "learner.unsupervised=positive: false alarms at the peak" in out
        and "minus learner.unsupervised=negative" in out
    )
    assert "learner.unsupervised=negative: learning passes: phi_norm_end" in out


def _jobs(cmdline: list[str]) -> list[list[str]]:
    """The jobs Hydra's basic sweeper forms from an experiment and a command line (its own code)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    experiment = next(a for a in cmdline if a.startswith("+experiment="))
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[experiment], return_hydra_config=True)
    params = [f"{k}={v}" for k, v in OmegaConf.to_container(cfg.hydra.sweeper.params).items()]
    overrides = OverridesParser.create().parse_overrides(params + cmdline)
    return BasicSweeper.split_arguments(overrides, None)[0]


def test_a_sweep_is_narrowed_by_giving_its_keys_on_the_command_line():
    # docs/lab/results.md: a later session runs only the missing points of an experiment this way
    jobs = _jobs(["+experiment=lambdas", "+lambdas=u0_s1,u04_s06", "seeds=[3],[4]"])
    assert sorted(" ".join(sorted(j)) for j in jobs) == sorted(
        f"+experiment=lambdas +lambdas={p} seeds=[{s}]" for p in ("u0_s1", "u04_s06") for s in (3, 4)
    )
    jobs = _jobs(["+experiment=gamma", "learner.gamma=0.25", "seeds=[0]"])
    assert len(jobs) == 1 and "learner.gamma=0.25" in jobs[0] and "learner.lambda_u=0.0" in jobs[0]


def _paper_figures():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "experiments" / "paper_figures.py"
    spec = importlib.util.spec_from_file_location("paper_figures", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_figure_takes_only_the_points_of_its_experiment_from_a_pooled_folder():
    common = ["detector=snn", "learner.unsupervised=negative"]

    def row(**settings):
        return {"overrides": " ".join(f"learner.{k}={v}" for k, v in settings.items()), "_common": common}

    default = row(gamma=0.5, lambda_u=0.2, lambda_s=0.8)
    rows = [
        default,
        row(gamma=0.5, lambda_u=0.0, lambda_s=1.0),
        row(gamma=0.0, lambda_u=0.0, lambda_s=1.0),
        row(gamma=2.0, lambda_u=0.0, lambda_s=1.0),
        row(gamma=0.5, lambda_u=0.4, lambda_s=0.6),
    ]
    figures = _paper_figures()
    gamma = figures.experiment_points("gamma", rows)
    assert [value for _, value, _ in gamma] == ["0.0", "0.5", "2.0"]  # the default (0.2, 0.8) is no gamma point
    lambdas = figures.experiment_points("lambdas", rows)
    assert [value for _, value, _ in lambdas] == ["0.0", "0.2", "0.4"]  # the gamma sweep's others are not
    assert figures.experiment_points("stdp_sign", rows) == [(("negative"), "negative", default)]
    assert len(figures.experiment_points("gamma", rows, with_reference=True)) == 1


def test_false_alarm_figures_pair_each_setting_with_the_reference_on_shared_seeds():
    from snn_cl.eval import PRCurve

    def curve(fp_at_peak, precision_at_quarter):
        # peak F1 at the middle threshold; recall 0.25 is reached by the first two thresholds
        return PRCurve(
            thresholds=[0.1, 0.5, 0.9],
            precision=[0.1, precision_at_quarter, 0.99],
            recall=[0.9, 0.5, 0.01],
            tp=[90, 50, 1],
            fp=[810, fp_at_peak, 0],
            fn=[10, 50, 99],
        )

    def row(per_seed):
        return {"seeds": sorted(per_seed), "_curves": ([per_seed[s] for s in sorted(per_seed)], [])}

    negative = row({0: curve(40, 0.6), 1: curve(60, 0.5), 2: curve(50, 0.55)})
    positive = row({0: curve(70, 0.5), 1: curve(80, 0.45)})  # seed 2 not run
    points = [("negative", "negative", negative), ("positive", "positive", positive)]
    out = _paper_figures().false_alarm_figures(points, "learner.unsupervised=negative", recalls=(0.25, 0.95))
    assert out["per_seed"]["positive"]["false alarms at the peak"] == {0: 70.0, 1: 80.0}
    assert out["per_seed"]["negative"]["precision at recall 0.25"] == {0: 0.6, 1: 0.5, 2: 0.55}
    assert np.isnan(out["per_seed"]["negative"]["precision at recall 0.95"][0])  # no threshold reaches it
    line = dict(out["lines"])["positive"]
    assert "false alarms at the peak 25.0 [" in line and "precision at recall 0.25 -0.075 [" in line
    assert "recall ceiling 0.000 [" in line  # both settings' curves reach recall 0.9 at most
    assert line.count("(n = 2)") == 3 and "not reached (0 of 2 seeds)" in line
    assert "paired" not in dict(out["lines"])["negative"]
