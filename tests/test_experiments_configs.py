"""configs/experiment/*: each composes (the swept keys exist in the structured config), and one runs end to
end on tiny synthetic scenes into experiments/paper_figures.py's figure."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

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
