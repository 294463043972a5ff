"""Results are keyed to what made them: a fold's files are reused only for the same learner, data,
inputs and code; a changed eval setting only rescores; reordered folds and foreign checkpoints are
recomputed."""

from __future__ import annotations

import json
import logging
import shutil

import numpy as np
import pytest

from snn_cl.data import make_synthetic_sequence
from snn_cl.eval import EvalSettings
from snn_cl.learn import ContinualDetector, InputSettings, LearnerConfig, run_protocol

# a small network on the synthetic scenes downsampled by 8 (32 x 43 input -> 5 x 7 cells)
SMALL = dict(kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)


@pytest.fixture(scope="module")
def scenes():
    return {
        0: make_synthetic_sequence(0.3, 1, seed=0, progress=False),
        1: make_synthetic_sequence(0.3, 1, seed=1, progress=False),
    }


def _config(scenes, **changes):
    sensor = scenes[0].sensor_size
    return LearnerConfig(height=sensor.height // 8, width=sensor.width // 8, **{**SMALL, **changes})


def _run(scenes, out, folds=((0, 1),), settings=EvalSettings(), **changes):
    config = _config(scenes, **changes)

    def make(seed):
        return ContinualDetector(config, seed=seed)

    return run_protocol(
        scenes,
        folds,
        make,
        out,
        seeds=[0],
        settings=settings,
        inputs=InputSettings(downsample=8),
        progress=False,
        tensorboard=False,
        checkpoint_every=20,
    )


def _stamp(out, fold=0):
    return (out / "seed0" / f"fold{fold}" / "test.npz").stat().st_mtime_ns


def test_same_config_reuses_a_changed_learner_value_recomputes(scenes, tmp_path, caplog):
    first = _run(scenes, tmp_path)
    stamp = _stamp(tmp_path)
    caplog.set_level(logging.INFO, logger="snn_cl")
    caplog.clear()
    assert _run(scenes, tmp_path)["runs"][0]["snn_curve"] == first["runs"][0]["snn_curve"]
    # the fold's results are logged (snn_cl.learn.protocol), the reuse is silent
    assert _stamp(tmp_path) == stamp and "peak F1" in caplog.text and "recomputing" not in caplog.text
    changed = _run(scenes, tmp_path, gamma=2.0)
    assert _stamp(tmp_path) != stamp
    assert "another configuration" in caplog.text
    # the stored results are the new configuration's: a fresh run of it gives the same maps
    fresh = _run(scenes, tmp_path / "fresh", gamma=2.0)
    assert changed["runs"][0]["snn_curve"] == fresh["runs"][0]["snn_curve"]
    stored = json.loads((tmp_path / "seed0" / "fold0" / "learn.json").read_text())
    assert (
        stored["fingerprint"]
        == json.loads((tmp_path / "fresh" / "seed0" / "fold0" / "learn.json").read_text())["fingerprint"]
    )


def test_a_changed_eval_setting_only_rescores(scenes, tmp_path):
    first = _run(scenes, tmp_path)
    stamp = _stamp(tmp_path)
    coarse = _run(scenes, tmp_path, settings=EvalSettings(n_thresholds=11))
    assert _stamp(tmp_path) == stamp  # nothing learned or tested again
    assert len(coarse["runs"][0]["snn_curve"]["thresholds"]) == 11
    fine = np.array(first["runs"][0]["snn_curve"]["tp"])[::10]
    assert coarse["runs"][0]["snn_curve"]["tp"] == fine.tolist()  # the same maps, scored on a subgrid


def test_reordered_folds_are_recomputed(scenes, tmp_path, caplog):
    _run(scenes, tmp_path, folds=((0, 1),))
    swapped = _run(scenes, tmp_path, folds=((1, 0),))
    assert "another configuration" in caplog.text
    fresh = _run(scenes, tmp_path / "fresh", folds=((1, 0),))
    assert swapped["runs"][0]["snn_curve"] == fresh["runs"][0]["snn_curve"]
    assert swapped["runs"][0]["test_name"] == scenes[0].name


def test_a_checkpoint_of_another_config_is_not_resumed(scenes, tmp_path, caplog):
    _run(scenes, tmp_path / "other", gamma=2.0)
    fold = tmp_path / "run" / "seed0" / "fold0"
    fold.mkdir(parents=True)
    shutil.copy(tmp_path / "other" / "seed0" / "fold0" / "checkpoint.pt", fold / "checkpoint.pt")
    resumed = _run(scenes, tmp_path / "run")
    assert "holds a run of another configuration" in caplog.text
    fresh = _run(scenes, tmp_path / "fresh")
    assert resumed["runs"][0]["snn_curve"] == fresh["runs"][0]["snn_curve"]


def test_identical_builds_of_a_sequence_are_equal_and_share_a_digest(scenes):
    from dataclasses import replace

    again = make_synthetic_sequence(0.3, 1, seed=0, progress=False)
    # wall-clock figures (build time, the oracle's ms per frame) are kept out of the comparison
    again = replace(
        again, metadata={**again.metadata, "build_time_s": 123.0, "oracle": {"cache_key": "k", "ms_per_frame": 9.0}}
    )
    same = replace(scenes[0], metadata={**scenes[0].metadata, "oracle": {"cache_key": "k", "ms_per_frame": 1.0}})
    assert again == same and again.content_digest() == same.content_digest()
    other = replace(same, metadata={**same.metadata, "oracle": {"cache_key": "other", "ms_per_frame": 1.0}})
    assert other != same and other.content_digest() != same.content_digest()
    assert scenes[1].content_digest() != scenes[0].content_digest()


def test_a_test_run_on_the_exported_inference_network_equals_the_learner_in_eval_mode(scenes, one_thread):
    from snn_cl.learn import learn_sequence, test_sequence
    from snn_cl.learn.loop import prepare_input

    det = ContinualDetector(_config(scenes))
    learn_sequence(det, scenes[0], InputSettings(downsample=8), progress=False)
    result = test_sequence(det, scenes[1], InputSettings(downsample=8), progress=False)
    # the same test by hand on the learning network itself, learning off
    det.eval()
    det.reset_state()
    data = prepare_input(scenes[1], InputSettings(downsample=8))
    wanted = {int(k): i for i, k in enumerate(data.label_steps)}
    maps = {}
    for k, spikes in data.steps():
        a = det.step(spikes)
        if k in wanted:
            maps[wanted[k]] = a.numpy()
    assert len(maps) == len(result.attention_cells) > 0
    for i, cells in enumerate(result.attention_cells):
        np.testing.assert_array_equal(cells, maps[i])


def test_the_reports_scores_are_score_fold_and_summarize_over_the_stored_test_files(scenes, tmp_path):
    # the protocol's parts: rescoring needs only each fold's test.npz (no detector, no sequence)
    from snn_cl.learn.protocol import _curve_json, load_test, score_fold, summarize

    folds = ((0, 1), (1, 0))
    settings = EvalSettings(n_thresholds=21)
    metrics = _run(scenes, tmp_path, folds=folds, settings=settings)
    scores = {
        0: [score_fold(load_test(tmp_path / "seed0" / f"fold{i}" / "test.npz"), settings) for i in range(len(folds))]
    }
    entries, seed_curves = summarize([0], folds, scores)
    stored = json.loads((tmp_path / "metrics.json").read_text())
    for key, value in entries.items():
        assert stored[key] == json.loads(json.dumps(value, default=float)), key
    for i, score in enumerate(scores[0]):
        assert stored["runs"][i]["snn_curve"] == _curve_json(score.snn)
        assert stored["runs"][i]["density_curve"] == _curve_json(score.density)
    assert len(seed_curves["SNN"]) == len(seed_curves["event density"]) == 1
    assert metrics["per_seed"] == entries["per_seed"]
    # what computed it, for results from two machines to be told apart (experiments/blocked_sweep.py)
    import torch

    platform = stored["platform"]
    assert platform["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert platform["torch"] == torch.__version__ and platform["threads"] >= 1
    assert set(platform["isa_variables"]) <= {
        "ATEN_CPU_CAPABILITY",
        "ONEDNN_MAX_CPU_ISA",
        "MKL_ENABLE_INSTRUCTIONS",
        "MKL_CBWR",
    }


def test_eval_refine_adds_the_refined_score_beside_the_raw_one_without_relearning(scenes, tmp_path):
    # eval.refine=events: a second score of the same stored maps (attention x event density);
    # the SNN's own figure, the reference and the learned files stay exactly as without it
    from snn_cl.eval import pr_curve
    from snn_cl.eval.refine import refine_maps
    from snn_cl.eval.stats import paired_difference
    from snn_cl.learn.protocol import _curve_json, load_test

    folds = ((0, 1), (1, 0))
    settings = EvalSettings(n_thresholds=21)
    raw = _run(scenes, tmp_path, folds=folds, settings=settings)
    stamp = _stamp(tmp_path)
    refined = _run(scenes, tmp_path, folds=folds, settings=EvalSettings(n_thresholds=21, refine="events"))
    assert _stamp(tmp_path) == stamp  # rescored only
    assert "refined" not in raw and "refined_peak_f1" not in raw["runs"][0]
    for key in ("snn_peak_f1", "density_peak_f1", "summary", "folds"):
        assert refined[key] == raw[key], key
    for i, row in enumerate(refined["runs"]):
        result = load_test(tmp_path / "seed0" / f"fold{i}" / "test.npz")
        expected = pr_curve(
            list(refine_maps(result.attention, result.density, "events")), result.boxes, **settings.pr_kwargs()
        )
        assert row["refined_curve"] == _curve_json(expected)
    seed_row = refined["per_seed"][0]
    assert refined["refined"]["refined"]["mean"] == seed_row["refined_peak_f1"]
    expected_gap = paired_difference([seed_row["refined_peak_f1"]], [seed_row["snn_peak_f1"]]).as_dict()
    assert refined["refined"]["minus_snn"] == expected_gap
    assert json.loads((tmp_path / "metrics.json").read_text())["eval"]["refine"] == "events"


def test_a_bad_refinement_is_refused_at_the_boundary():
    with pytest.raises(ValueError, match="refine"):
        EvalSettings(refine="gated")
