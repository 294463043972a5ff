"""Detectors out of their training setting, through the protocol: a CNN trained elsewhere
(``train_keys``), fine-tuned on line over the fold's learning sequence (``BaselineConfig.finetune``),
one offline training reused by other runs (``offline_from``), and every detector's false alarms on a
recording without people (``negatives``).  The fine-tuning pass itself: tests/test_finetune.py."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from snn_cl.baselines import BaselineConfig, load_baseline
from snn_cl.learn import InputSettings

_INPUTS = InputSettings(downsample=8, label_source="ground_truth")


# ------------------------------------------------------------------ through the protocol
@pytest.fixture(scope="module")
def scenes():
    from snn_cl.data import make_synthetic_sequence

    return {
        0: make_synthetic_sequence(0.3, 1, seed=0, progress=False),
        1: make_synthetic_sequence(0.3, 1, seed=1, progress=False),
        "elsewhere": make_synthetic_sequence(0.3, 2, seed=5, progress=False),
    }


def _make(scene):
    from snn_cl.learn import ContinualDetector, LearnerConfig

    sensor = scene.sensor_size
    config = LearnerConfig(
        height=sensor.height // 8, width=sensor.width // 8, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4
    )
    return lambda seed: ContinualDetector(config, seed=seed)


def _empty_street(scene):
    """A recording without people: a scene's events, every frame's boxes empty but the first two."""
    from dataclasses import replace

    boxes = [np.zeros((0, 4)) for _ in scene.boxes]
    boxes[0], boxes[1] = scene.boxes[0], scene.boxes[1]  # two frames with someone: left out of the count
    return replace(scene, boxes=boxes, name="empty-street")


def test_a_cnn_trained_elsewhere_then_finetuned_on_the_fold_and_every_detectors_false_alarms(tmp_path, scenes):
    from snn_cl.learn import run_protocol

    common = dict(seeds=[0], inputs=_INPUTS, progress=False, tensorboard=False)
    negatives = _empty_street(scenes[0])
    cnn = BaselineConfig(modality="dvs", epochs=2, batch_size=4)
    own = run_protocol(scenes, [(0, 1)], _make(scenes[0]), tmp_path / "own", baseline=cnn, **common)
    elsewhere = run_protocol(
        scenes, [(0, 1)], _make(scenes[0]), tmp_path / "elsewhere", baseline=cnn, train_keys=["elsewhere"],
        negatives=negatives, **common,
    )  # fmt: skip
    stats = elsewhere["runs"][0]["learn_stats"]
    assert (
        stats["train_sequence"] == scenes["elsewhere"].name
        and own["runs"][0]["learn_stats"]["train_sequence"] == scenes[0].name
    )
    assert elsewhere["runs"][0]["learn_stats"]["train_frames"] == len(scenes["elsewhere"].frame_times)
    assert elsewhere["train_sequences"] == [scenes["elsewhere"].name] and "train_sequences" not in own
    assert elsewhere["runs"][0]["learn_stats"]["fingerprint"] != own["runs"][0]["learn_stats"]["fingerprint"]
    # the same test frames and references: only the CNN's training set differs
    assert elsewhere["runs"][0]["density_curve"] == own["runs"][0]["density_curve"]

    # false alarms per frame: the frames without anyone, each seed at its own peak threshold of the test
    neg = elsewhere["negatives"]
    assert neg["frames_per_fold"] == [len(negatives.boxes) - 2] and neg["frames_total_per_fold"] == [
        len(negatives.boxes)
    ]
    for row, run in zip(neg["per_seed"], elsewhere["runs"]):
        c = {k: np.asarray(v) for k, v in run["cnn_dvs_curve"].items()}
        f1 = np.divide(2 * c["precision"] * c["recall"], c["precision"] + c["recall"], out=np.zeros(len(c["tp"])),
                       where=(c["tp"] > 0) & (c["precision"] + c["recall"] > 0))  # fmt: skip
        peak = int(np.argmax(f1))
        assert row["threshold"] == pytest.approx(run["cnn_dvs_curve"]["thresholds"][peak])
        assert row["cnn_dvs"] == pytest.approx(run["negatives"]["fp"][peak] / neg["frames_per_fold"][0])
    assert neg["cnn_dvs"]["mean"] == pytest.approx(np.mean([r["cnn_dvs"] for r in neg["per_seed"]]))
    density = elsewhere["runs"][0]["negatives"]["references_fp"]["density"]
    assert max(density) > 0  # the events of an empty scene still fire the event-density reference
    assert (tmp_path / "elsewhere" / "seed0" / "fold0" / "negatives.npz").exists()
    on_disk = json.loads((tmp_path / "elsewhere" / "metrics.json").read_text())
    assert on_disk["negatives"]["per_seed"] == neg["per_seed"] and on_disk["negatives_recording"] == "empty-street"

    # fine-tuned on line over the fold's learning sequence, from the CNN trained elsewhere
    tuned_cfg = BaselineConfig(modality="dvs", epochs=2, batch_size=4, finetune=True, finetune_steps_per_s=40.0)
    tuned = run_protocol(
        scenes, [(0, 1)], _make(scenes[0]), tmp_path / "tuned", baseline=tuned_cfg, train_keys=["elsewhere"],
        negatives=negatives, **common,
    )  # fmt: skip
    assert tuned["detector"] == "cnn_dvs_finetuned"
    stats = tuned["runs"][0]["learn_stats"]
    assert stats["finetune_sequence"] == scenes[0].name and stats["finetune_steps"] >= 1
    assert stats["finetune_stream_s"] == pytest.approx(0.3, abs=0.06)
    fold = tmp_path / "tuned" / "seed0" / "fold0"
    assert load_baseline(fold / "cnn_finetuned.pt").config.finetune
    # the offline part is what the run trained elsewhere: the same weights as that run's cnn.pt
    offline = load_baseline(tmp_path / "elsewhere" / "seed0" / "fold0" / "cnn.pt").model.state_dict()
    assert all(
        torch.equal(a, b) for a, b in zip(offline.values(), load_baseline(fold / "cnn.pt").model.state_dict().values())
    )
    # a rerun reuses every fold's files, the false alarms' too
    stamps = {p.name: p.stat().st_mtime_ns for p in fold.iterdir() if p.suffix in (".npz", ".pt")}
    again = run_protocol(
        scenes, [(0, 1)], _make(scenes[0]), tmp_path / "tuned", baseline=tuned_cfg, train_keys=["elsewhere"],
        negatives=negatives, **common,
    )  # fmt: skip
    assert again["negatives"] == tuned["negatives"]
    assert {p.name: p.stat().st_mtime_ns for p in fold.iterdir() if p.suffix in (".npz", ".pt")} == stamps


def test_the_snn_counts_its_false_alarms_from_its_saved_network(tmp_path, scenes):
    from snn_cl.learn import run_protocol

    common = dict(seeds=[0], inputs=_INPUTS, progress=False, tensorboard=False)
    snn = run_protocol(
        scenes, [(0, 1)], _make(scenes[0]), tmp_path / "snn", train_keys=None, negatives=_empty_street(scenes[0]),
        checkpoint_every=20, **common,
    )  # fmt: skip
    assert snn["detector"] == "snn" and snn["negatives"]["frames_per_fold"] == [len(scenes[0].boxes) - 2]
    row = snn["negatives"]["per_seed"][0]
    assert 0 <= row["snn"] and row["references"]["density"] >= 0
    assert (tmp_path / "snn" / "seed0" / "fold0" / "negatives.npz").exists()
    # the references count the same recording whatever the detector: the same as the CNN run's
    with pytest.raises(ValueError, match="train_keys"):
        run_protocol(
            scenes, [(0, 1)], _make(scenes[0]), tmp_path / "x", baseline=BaselineConfig(), train_keys=[], **common
        )
    with pytest.raises(ValueError, match="'nowhere' is not a key"):
        run_protocol(
            scenes,
            [(0, 1)],
            _make(scenes[0]),
            tmp_path / "x",
            baseline=BaselineConfig(),
            train_keys=["nowhere"],
            **common,
        )


# ------------------------------------------------------------------ through the app
def test_the_app_counts_false_alarms_on_a_recording_and_the_script_finds_the_same_for_a_finished_run(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR, ConfigError, run
    from snn_cl.data import make_synthetic_sequence
    from snn_cl.data.sequence import save_sequence

    empty = save_sequence(make_synthetic_sequence(0.5, 0, seed=3, progress=False), tmp_path / "empty-room")
    quick = ["data=synthetic", "data.duration_s=0.5", "progress=false", "prepare_workers=1", "tensorboard=false"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[*quick, f"negatives={empty}"])
        missing = compose(config_name="config", overrides=[*quick, f"negatives={tmp_path / 'nowhere.aedat4'}"])
        folds = compose(config_name="config", overrides=[*quick, "baseline=cnn_dvs", "train_data=synthetic_paper"])
    with pytest.raises(ConfigError, match=r"config key negatives: .*nowhere\.aedat4"):
        run(missing, tmp_path / "bad")
    with pytest.raises(
        ConfigError, match=r"config key train_data\.data\.folds: expected as many folds as data\.folds \(1"
    ):
        run(folds, tmp_path / "bad")
    assert not (tmp_path / "bad").exists()  # refused before any work

    metrics = run(cfg, tmp_path / "run")
    neg = metrics["negatives"]
    assert metrics["negatives_recording"] == "synthetic-s3-p0"
    assert neg["frames_per_fold"] == neg["frames_total_per_fold"] == [11]  # nobody in any frame (20 fps, 0 to 0.5 s)
    script = Path(__file__).parents[1] / "experiments" / "false_alarms.py"
    out = tmp_path / "fa.json"
    subprocess.run([sys.executable, str(script), str(tmp_path / "run"), "--recording", str(empty), "--json", str(out)],
                   check=True, capture_output=True)  # fmt: skip
    again = json.loads(out.read_text())["runs"][0]["per_seed"][0]
    row = neg["per_seed"][0]
    assert (again["detector"], again["density"], again["reference"]) == pytest.approx(
        (row["snn"], row["references"]["density"], row["references"][metrics["reference"]])
    )


def test_one_offline_training_serves_other_runs_and_a_training_of_another_setting_is_refused(
    tmp_path, scenes, monkeypatch
):
    from snn_cl.baselines import train as train_module
    from snn_cl.learn import run_protocol

    common = dict(seeds=[0], inputs=_INPUTS, progress=False, tensorboard=False)
    cnn = BaselineConfig(modality="dvs", epochs=2, batch_size=4)
    run_protocol(scenes, [(0, 1)], _make(scenes[0]), tmp_path / "own", baseline=cnn, **common)
    source = tmp_path / "own" / "seed0" / "fold0" / "cnn.pt"
    steps = []
    real_step = train_module._train_step
    monkeypatch.setattr(train_module, "_train_step", lambda *a: steps.append(1) or real_step(*a))
    # the same offline training (scene 0) tested elsewhere, and fine-tuned there: reused, not trained again
    shifted = run_protocol(
        scenes, [(1, "elsewhere")], _make(scenes[0]), tmp_path / "shifted", baseline=cnn, train_keys=[0],
        offline_from=tmp_path / "own", **common,
    )  # fmt: skip
    copied = tmp_path / "shifted" / "seed0" / "fold0" / "cnn.pt"
    assert copied.read_bytes() == source.read_bytes()
    assert not steps  # not one offline gradient step
    assert shifted["runs"][0]["learn_stats"]["train_sequence"] == scenes[0].name
    tuned = run_protocol(
        scenes, [(1, "elsewhere")], _make(scenes[0]), tmp_path / "tuned",
        baseline=BaselineConfig(modality="dvs", epochs=2, batch_size=4, finetune=True, finetune_steps_per_s=40.0),
        train_keys=[0], offline_from=tmp_path / "own", **common,
    )  # fmt: skip
    assert (tmp_path / "tuned" / "seed0" / "fold0" / "cnn.pt").read_bytes() == source.read_bytes()
    assert len(steps) == tuned["runs"][0]["learn_stats"]["finetune_steps"] >= 1  # the fine-tuning's steps only
    assert tuned["runs"][0]["learn_stats"]["finetune_sequence"] == scenes[1].name
    tuned_weights = load_baseline(tmp_path / "tuned" / "seed0" / "fold0" / "cnn_finetuned.pt").model.state_dict()
    offline_weights = load_baseline(source).model.state_dict()
    assert not all(torch.equal(a, b) for a, b in zip(tuned_weights.values(), offline_weights.values()))
    # another training set, another seed or another schedule: refused, naming the file, before training
    for kwargs in (
        dict(train_keys=["elsewhere"]),
        dict(seeds=[1]),
        dict(baseline=BaselineConfig(modality="dvs", epochs=3, batch_size=4)),
    ):
        run = {**common, "baseline": cnn, "train_keys": [0], **kwargs}
        with pytest.raises(ValueError, match="baseline.offline_from: .*cnn.pt"):
            run_protocol(
                scenes, [(1, "elsewhere")], _make(scenes[0]), tmp_path / "x", offline_from=tmp_path / "own", **run
            )
    with pytest.raises(ValueError, match="no such run folder"):
        run_protocol(
            scenes,
            [(0, 1)],
            _make(scenes[0]),
            tmp_path / "y",
            baseline=cnn,
            offline_from=tmp_path / "nowhere",
            **common,
        )


def test_shift_figures_groups_runs_by_test_setting_and_contender_and_compares_the_snn_with_cnn_dvs(tmp_path):
    import importlib.util
    from pathlib import Path

    from scipy import stats

    path = Path(__file__).parents[1] / "experiments" / "shift_figures.py"
    spec = importlib.util.spec_from_file_location("shift_figures", path)
    shift_figures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(shift_figures)
    data = {"kind": "vtest_drone", "folds": [[0, 1], [1, 2], [2, 0]]}
    people = {"kernel_size": 10, "stride": 3, "readout_kernel": 5}
    synthetic = {"data": {"kind": "synthetic", "duration_s": 120.0, "sequences": [0, 1, 2], "n_people": 1}}
    runs = {
        "snn-0": ("snn", {"data": data, "model": people}, [(0, 0.50), (1, 0.48)]),
        "snn-1": ("snn", {"data": data, "model": people}, [(2, 0.52)]),
        "cnn-own": ("cnn_dvs", {"data": data, "train_data": None}, [(0, 0.75), (1, 0.76), (2, 0.74)]),
        "cnn-away": ("cnn_dvs", {"data": data, "train_data": synthetic}, [(0, 0.30), (1, 0.40)]),
        "snn-part": ("snn", {"data": {**data, "folds": [[0, 1]]}, "model": people}, [(0, 0.65)]),
    }
    for name, (detector, config, rows) in runs.items():
        (tmp_path / name).mkdir()
        per_seed = [{"seed": s, f"{detector}_peak_f1": f} for s, f in rows]
        metrics = {"detector": detector, "config": config, "per_seed": per_seed, "metrics_format": 2}
        (tmp_path / name / "metrics.json").write_text(json.dumps(metrics))
    summary = shift_figures.summarize(shift_figures.read_runs([tmp_path]))
    assert set(summary) == {"vtest-drone", "vtest-drone folds=[[0, 1]]"}  # a part of the protocol stands apart
    rows = summary["vtest-drone"]["contenders"]
    assert rows["SNN (preset=people)"]["seeds"] == [0, 1, 2]  # the SNN's runs pool by seed
    away = "CNN-DVS, offline on synthetic 120.0 s x 3, 1 person(s)"
    assert set(rows) == {"SNN (preset=people)", "CNN-DVS, offline on its own learning sequence", away}
    d = summary["vtest-drone"]["differences"][f"SNN (preset=people) - {away}"]
    ci = stats.ttest_ind([0.50, 0.48, 0.52], [0.30, 0.40], equal_var=False).confidence_interval(0.95)
    assert (d["welch"]["ci_low"], d["welch"]["ci_high"]) == pytest.approx((ci.low, ci.high))
    assert d["relative"] == pytest.approx((0.50 - 0.35) / 0.35) and d["paired"]["mean"] == pytest.approx(0.14)
    own = summary["vtest-drone"]["differences"]["SNN (preset=people) - CNN-DVS, offline on its own learning sequence"]
    assert own["paired"]["n"] == 3 and own["welch"]["mean"] == pytest.approx(0.50 - 0.75)


def test_runs_that_read_their_offline_training_from_another_run_pool_with_runs_that_trained_it():
    from snn_cl.config import result_configuration

    config = {"baseline": {"cnn": True, "modality": "dvs", "offline_from": None}, "train_data": None}
    reused = {**config, "baseline": {**config["baseline"], "offline_from": "/runs/own_dvs"}}
    made = result_configuration({"detector": "cnn_dvs", "config": config})
    assert result_configuration({"detector": "cnn_dvs", "config": reused}) == made
    assert "baseline.offline_from" not in made and made["baseline.modality"] == "dvs"
