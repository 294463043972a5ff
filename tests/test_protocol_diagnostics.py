"""The run-diagnosis experiments (protocol_diagnostics, retest, feature_shift) on a tiny finished run, and
the refusal of an unfinished run folder by every script that reads run folders."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from snn_cl.app import CONFIG_DIR, run


def _load_script():
    from experiments import protocol_diagnostics

    return protocol_diagnostics


TINY = ["data=synthetic", "data.duration_s=0.5"]


def _finished_run(out, overrides):
    """``snn-cl-run`` with ``overrides`` (quiet, in-process) into ``out``; returns ``out``."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            config_name="config", overrides=[*overrides, "progress=false", "tensorboard=false", "prepare_workers=1"]
        )
    run(cfg, out)
    return out


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return _finished_run(tmp_path_factory.mktemp("run"), TINY)


def test_diagnostics_reproduce_the_runs_scores_and_account_for_every_box(tiny_run, tmp_path):
    script = _load_script()
    assert script.main([str(tiny_run), "--cross", "--out", str(tmp_path / "d.json")]) == 0
    result = json.loads((tmp_path / "d.json").read_text())
    metrics = json.loads((tiny_run / "metrics.json").read_text())
    for row, fold in zip(result["folds"], metrics["runs"]):
        assert row["snn"]["peak_f1"] == round(fold["snn_peak_f1"], 3)
        assert row["density"]["peak_f1"] == round(fold["density_peak_f1"], 3)
        assert row["boxes"] == fold["test_boxes"]
        missed = row["snn"]["missed_under_a_detection"] + row["snn"]["missed_under_none"]
        # a box with no centroid in it is a false negative; greedy matching can add more
        assert missed <= round(row["boxes"] * (1 - row["snn"]["recall"]))
    # the cross matrix re-tests each fold's final weights; on the fold's own test sequence it is
    # the run's test again (same checkpoint, state reset), so the score is the same
    folds, sequences = metrics["config"]["data"]["folds"], metrics["config"]["data"]["sequences"]
    assert sorted((r["fold"], r["tested_on"]) for r in result["cross"]) == [
        (fold, key) for fold in range(len(folds)) for key in range(len(sequences))
    ]
    assert all(r["learned_on"] == folds[r["fold"]][0] for r in result["cross"])
    for fold, (learn, test) in enumerate(folds):
        same = [r for r in result["cross"] if r["fold"] == fold and r["tested_on"] == test]
        assert len(same) == 1 and same[0]["snn_peak_f1"] == round(metrics["folds"][fold]["snn_peak_f1"], 3)


def test_diagnostics_of_a_hand_made_run_equal_the_values_computed_by_hand(tmp_path):
    """A 40 x 50 test map, 10 x 10 fields at stride 5 (7 x 9 cells), two frames, two boxes each:
    the SNN lights box A exactly (1 inside, 0 elsewhere) and misses box B; the density lights B."""
    import numpy as np

    from snn_cl.learn.loop import TestResult
    from snn_cl.learn.protocol import _save_test

    H, W = 40, 50
    box_a, box_b = [5.0, 5.0, 20.0, 20.0], [30.0, 20.0, 45.0, 35.0]
    att, den = np.zeros((2, H, W), np.float32), np.zeros((2, H, W), np.float32)
    att[:, 5:20, 5:20] = 1.0  # rows y1..y2-1, columns x1..x2-1 of box A
    den[:, 20:35, 30:45] = 0.5  # box B at half the maximum
    den[:, 0:2, 48:50] = 1.0  # and a small bright blob away from both boxes
    boxes = [np.array([box_a, box_b])] * 2
    fold = tmp_path / "seed0" / "fold0"
    fold.mkdir(parents=True)
    _save_test(
        fold / "test.npz",
        TestResult(
            "hand", np.array([0, 1]), att, np.zeros((2, 7, 9), np.float32), den, boxes, np.zeros((2, H, W), np.int8)
        ),
        "hand-made",
    )
    config = {
        "eval": {"eps": 5.0, "min_samples": 2, "n_thresholds": 101, "match_method": "centroid", "assignment": "greedy"},
        "model": {"kernel_size": 10, "stride": 5},
        "learner": {},
        "data": {"folds": [[0, 1]]},
    }
    (tmp_path / "metrics.json").write_text(json.dumps({"config": config, "seeds": [0]}))
    script = _load_script()
    assert script.main([str(tmp_path), "--out", str(tmp_path / "d.json")]) == 0
    row = json.loads((tmp_path / "d.json").read_text())["folds"][0]
    # SNN: one cluster per frame, its centroid in A: P = 1, R = 1/2, F1 = 2/3, at every d_th in (0, 1]
    assert (row["snn"]["precision"], row["snn"]["recall"], row["snn"]["peak_f1"]) == (1.0, 0.5, 0.667)
    assert row["snn"]["missed_under_none"] == 2 and row["snn"]["missed_under_a_detection"] == 0
    # pixels inside the boxes: 2 x 225 per frame; A's are all 1 -> inside mean 0.5, outside 0
    assert (row["snn"]["inside"], row["snn"]["outside"]) == (0.5, 0.0)
    assert row["box_area_fraction"] == round(450 / 2000, 4) and row["boxes"] == 4
    # density: at d_th <= 0.5 the B cluster (TP) and the blob (FP): P = R = 1/2; above 0.5 only the
    # blob: no TP. Peak F1 = 1/2
    assert (row["density"]["precision"], row["density"]["recall"], row["density"]["peak_f1"]) == (0.5, 0.5, 0.5)
    assert row["density"]["inside"] == 0.25 and row["density"]["outside"] == round(4 / (2000 - 450), 3)


# every script that reads finished run folders, with the rest of a valid command line
RUN_READING_SCRIPTS = {
    "protocol_diagnostics": lambda run, out: [run, "--out", out],
    "feature_shift": lambda run, out: [run, "--json", out],
    "phi_drift": lambda run, out: [run, "--json", out],
    "rescore": lambda run, out: [run, "--json", out],
    "retest": lambda run, out: [run, "--set", "scaler_adapts_in_eval=true", "--json", out],
    "background_response": lambda run, out: ["--a", run, "--out", out],
    "grid_pooling": lambda run, out: [run, "--json", out],
}


@pytest.mark.parametrize("name", sorted(RUN_READING_SCRIPTS))
def test_a_folder_without_a_finished_run_is_refused_before_any_work(name, tmp_path, capsys):
    """A run folder that was never finished (its seed folders there, no metrics.json) is refused at
    the command line, exit status 2, with a message naming the folder; nothing is written."""
    import importlib

    script = importlib.import_module(f"experiments.{name}")
    unfinished = tmp_path / "unfinished"
    (unfinished / "seed0" / "fold0").mkdir(parents=True)
    out = tmp_path / "out.json"
    with pytest.raises(SystemExit) as exit_info:
        script.main(RUN_READING_SCRIPTS[name](str(unfinished), str(out)))
    assert exit_info.value.code == 2
    assert f"{unfinished}: no metrics.json (not a finished snn-cl-run folder)" in capsys.readouterr().err
    assert not out.exists()


def test_retest_with_the_runs_own_setting_reproduces_its_scores_and_refuses_learning_fields(tiny_run, tmp_path):
    from experiments import retest as script

    assert script.main([str(tiny_run), "--set", "scaler_adapts_in_eval=false", "--json", str(tmp_path / "r.json")]) == 0
    result = json.loads((tmp_path / "r.json").read_text())
    assert [r["retested"] for r in result["rows"]] == [r["stored"] for r in result["rows"]]
    assert result["difference"]["mean"] == 0.0
    with pytest.raises(SystemExit, match="only test-time fields"):
        script.main([str(tiny_run), "--set", "gamma=2"])


def test_feature_shift_is_measured_against_the_checkpoints_frozen_statistics(tiny_run, tmp_path):
    """Moving one channel's stored learning mean up by k of its standard deviations moves that
    channel's measured test-time shift down by exactly k and leaves every other channel's alone."""
    import shutil

    import numpy as np
    import torch

    from experiments import feature_shift as script

    assert script.main([str(tiny_run), "--json", str(tmp_path / "a.json")]) == 0
    before = json.loads((tmp_path / "a.json").read_text())
    metrics = json.loads((tiny_run / "metrics.json").read_text())
    assert len(before) == len(metrics["runs"])
    for row in before:
        assert row["frames"] > 0 and len(row["shift"]) == len(row["weight"]) == 64
        assert row["logit_shift"] == pytest.approx(float(np.dot(row["shift"], row["weight"])))
    moved = tmp_path / "moved"
    shutil.copytree(tiny_run, moved)
    channel, k = 5, 2.0
    for row in before:
        path = moved / f"seed{row['seed']}" / f"fold{row['fold']}" / "checkpoint.pt"
        checkpoint = torch.load(path, weights_only=True)
        scaler = checkpoint["detector"]["module"]
        scaler["scaler.mean"][channel] += k * (scaler["scaler.var"][channel] + 1e-5).sqrt()
        torch.save(checkpoint, path)
    assert script.main([str(moved), "--json", str(tmp_path / "b.json")]) == 0
    after = json.loads((tmp_path / "b.json").read_text())
    for a, b in zip(before, after):
        difference = np.subtract(b["shift"], a["shift"])
        assert difference[channel] == pytest.approx(-k, abs=1e-4)
        assert np.abs(np.delete(difference, channel)).max() < 1e-6


def test_a_run_on_recordings_is_retested_at_the_size_of_its_own_sensor(tmp_path):
    """Recordings (``data=recording``) have no sensor known in advance: the re-test sizes each learner
    from the run's first sequence, as the run did, and reproduces its stored scores."""
    from experiments import retest as script
    from snn_cl.data.sequence import save_sequence
    from snn_cl.data.synthetic import SyntheticParams, make_synthetic_sequence

    sensor = SyntheticParams(sensor_width=160, sensor_height=120)  # not a size the code knows of
    folders = [
        save_sequence(make_synthetic_sequence(0.5, 1, seed, sensor), tmp_path / f"recording{seed}") for seed in (0, 1)
    ]
    recordings = [f"data.sequences=[{folders[0]},{folders[1]}]", "data.folds=[[0,1],[1,0]]"]
    _finished_run(tmp_path / "run", ["data=recording", *recordings, "oracle=ground_truth"])
    assert (
        script.main([str(tmp_path / "run"), "--set", "scaler_adapts_in_eval=false", "--json", str(tmp_path / "r.json")])
        == 0
    )
    rows = json.loads((tmp_path / "r.json").read_text())["rows"]
    assert len(rows) == 1 and len(rows[0]["stored_per_fold"]) == 2
    assert rows[0]["retested_per_fold"] == rows[0]["stored_per_fold"]
    assert rows[0]["retested"] == rows[0]["stored"]


def test_feature_shift_tests_as_far_as_the_run_did_unless_told(tmp_path):
    from experiments import feature_shift as script

    _finished_run(tmp_path / "run", [*TINY, "max_steps=40"])

    def frames(*flags):
        assert script.main([str(tmp_path / "run"), *flags, "--json", str(tmp_path / "s.json")]) == 0
        return [row["frames"] for row in json.loads((tmp_path / "s.json").read_text())]

    as_run = frames()
    assert as_run == frames("--max-steps", "40")
    assert all(0 < a < b for a, b in zip(as_run, frames("--max-steps", "100")))


def test_rescore_with_the_runs_own_scoring_reproduces_it_and_scores_the_reference_alike(tiny_run, tmp_path):
    from experiments import rescore as script

    stored = json.loads((tiny_run / "metrics.json").read_text())
    out = tmp_path / "r.json"
    assert script.main([str(tiny_run), "--refine", "none", "--reference", "density", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["refined"] for r in rows] == [r["snn_peak_f1"] for r in stored["per_seed"]]
    assert [r["reference_peak_f1"] for r in rows] == [r["density_peak_f1"] for r in stored["per_seed"]]
    # another post-processing rescales both the same way, from the stored maps
    assert (
        script.main(
            [str(tiny_run), "--refine", "none", "--detector", "peaks", "--peak-radius", "3", "--json", str(out)]
        )
        == 0
    )
    result = json.loads(out.read_text())
    assert result["changes"] == {"detector": "peaks", "peak_radius": 3.0}
    assert all(0.0 <= r["refined"] <= 1.0 and r["reference"] == stored["reference"] for r in result["rows"])


def test_grid_pooling_of_one_cell_is_the_density_on_the_grid_and_a_window_smooths_it(tiny_run, tmp_path):
    from experiments import grid_pooling as script
    from snn_cl.labels.maps import through_grid
    from snn_cl.learn.protocol import load_test

    metrics = json.loads((tiny_run / "metrics.json").read_text())
    net = metrics["runs"][0]["network"]
    result = load_test(tiny_run / f"seed{metrics['seeds'][0]}" / "fold0" / "test.npz")
    l, d = int(net["kernel_size"]), int(net["stride"])
    one = script.pooled_maps(result.density, l, d, (1, 1))
    np.testing.assert_allclose(one, through_grid(result.density, l, d, normalise=True), rtol=1e-6, atol=1e-7)
    tall = script.pooled_maps(result.density, l, d, (3, 1))
    assert tall.shape == one.shape and not np.allclose(tall, one)
    assert script.main([str(tiny_run), "--shapes", "1x1", "3x1", "--json", str(tmp_path / "g.json")]) == 0
    out = json.loads((tmp_path / "g.json").read_text())
    assert set(out["averaged"]) == {"1x1", "3x1"} and len(out["per_fold"]["1x1"]) == len(metrics["runs"])
