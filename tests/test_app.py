"""The main job: a short run writes its outputs, and stopping + resuming equals one straight run."""
import json

import torch
from hydra import compose, initialize_config_dir

from snn_cl.app import CONFIG_DIR, run


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=[
            "data=synthetic", "data.duration_s=0.4", "progress=false", "tensorboard=true",
            "log_every=5", "image_every=10", "checkpoint_every=7", *overrides,
        ])


def test_run_writes_summary_checkpoint_and_tensorboard(tmp_path):
    summary = run(_cfg("max_steps=20"), tmp_path)
    assert summary["steps"] == 20
    assert abs(summary["simulated_s"] - 20 * 0.005) < 1e-9
    assert 0 < summary["input_density"] < 0.5
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["steps"] == 20 and on_disk["config"]["data"]["kind"] == "synthetic"
    assert (tmp_path / "dictionary.png").stat().st_size > 0
    assert any((tmp_path / "tb").iterdir())
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert ckpt["step"] == 20


def test_stop_and_resume_equals_straight_run(tmp_path):
    straight = tmp_path / "straight"
    resumed = tmp_path / "resumed"
    run(_cfg("max_steps=30", "tensorboard=false"), straight)
    run(_cfg("max_steps=12", "tensorboard=false"), resumed)
    summary = run(_cfg("max_steps=30", "tensorboard=false"), resumed)
    assert summary["steps"] == 30 and summary["steps_this_run"] == 18
    a = torch.load(straight / "checkpoint.pt", weights_only=False)["net"]
    b = torch.load(resumed / "checkpoint.pt", weights_only=False)["net"]
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    # learning happened: with STDP off, Phi stays where the same seed initialised it
    frozen = tmp_path / "frozen"
    run(_cfg("max_steps=30", "tensorboard=false", "model.stdp.enabled=false"), frozen)
    c = torch.load(frozen / "checkpoint.pt", weights_only=False)["net"]
    assert float((a["phi"] - c["phi"]).abs().max()) > 0.0
