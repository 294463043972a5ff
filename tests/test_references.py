"""The detectors that learn nothing (snn_cl.eval.references), the local-maxima detector that separates
neighbours, and the readout's extra channel that gives the event level back."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from snn_cl.data import make_synthetic_sequence
from snn_cl.eval import EvalSettings, peak_f1, pr_curve
from snn_cl.eval.references import parse_reference, reference_label, reference_maps
from snn_cl.learn import ContinualDetector, InputSettings, LearnerConfig, run_protocol


def test_reference_specs_parse_to_canonical_names_and_bad_specs_are_refused():
    assert parse_reference("density").name == "density"
    assert parse_reference("box:10").size == (10.0, 10.0)
    assert parse_reference("box:6x16").name == "box:6x16"
    assert parse_reference("box:6x6").name == "box:6"
    assert parse_reference("gaussian:2.5x6").size == (2.5, 6.0)
    assert reference_label("box:6x16") == "events, box 6x16 px"
    for bad in ("blur", "box", "box:0", "box:2.5", "density:3", "gaussian:-1", 3, None):
        with pytest.raises(ValueError, match="reference"):
            parse_reference(bad)
    with pytest.raises(ValueError, match="EvalSettings.reference"):
        EvalSettings(reference="blur:3")
    with pytest.raises(ValueError, match="EvalSettings.references"):
        EvalSettings(references=[])


def test_eval_settings_always_score_the_density_and_the_reference_once_each():
    settings = EvalSettings(references=["box:6x6", "gaussian:3"], reference="box:8")
    assert settings.references == ("density", "box:6", "gaussian:3", "box:8")
    assert EvalSettings(references=["density", "density"], reference="density").references == ("density",)


def test_a_box_reference_is_the_mean_over_the_window_with_zeros_beyond_the_edge_and_frame_max_one():
    rng = np.random.default_rng(0)
    density = (rng.random((3, 20, 30)) < 0.1).astype(np.float32)
    density[2] = 0  # a silent frame stays silent
    maps = reference_maps(density, "box:3x5")
    padded = np.pad(density, ((0, 0), (2, 2), (1, 1)))
    manual = np.stack(
        [[[padded[f, r : r + 5, c : c + 3].mean() for c in range(30)] for r in range(20)] for f in range(3)]
    )
    for f in range(2):
        np.testing.assert_allclose(maps[f], manual[f] / manual[f].max(), rtol=1e-5, atol=1e-6)
        assert maps[f].max() == pytest.approx(1.0)
    assert not maps[2].any()
    np.testing.assert_array_equal(reference_maps(density, "density"), density)
    gauss = reference_maps(density, "gaussian:2")
    assert gauss.min() >= 0 and gauss[0].max() == pytest.approx(1.0)


def _two_walkers():
    m = np.zeros((40, 60))
    m[10:20, 10:14] = 0.9
    m[10:20, 16:20] = 0.8
    m[14, 12], m[14, 18] = 1.0, 0.95
    boxes = [np.array([[10, 10, 14, 20], [16, 10, 20, 20]], float)]
    return m, boxes


def test_peaks_separate_two_walkers_that_one_dbscan_cluster_merges():
    m, boxes = _two_walkers()
    dbscan = pr_curve([m], boxes)
    peaks = pr_curve([m], boxes, detector="peaks", peak_radius=3)
    assert dbscan.tp.max() == 1  # the clusters touch within eps = 5: one detection for two people
    assert peaks.tp.max() == 2 and peak_f1(peaks) == pytest.approx(1.0)
    # a radius wider than their distance suppresses the second one again
    assert pr_curve([m], boxes, detector="peaks", peak_radius=8).tp.max() == 1


def test_peaks_keep_one_detection_per_plateau_and_none_on_a_silent_map():
    flat = np.zeros((20, 20))
    flat[5:9, 5:9] = 0.5
    curve = pr_curve([flat], [np.array([[5, 5, 9, 9]], float)], detector="peaks", peak_radius=2)
    assert curve.tp.max() == 1 and curve.fp.max() == 0
    silent = pr_curve([np.zeros((20, 20))], [np.zeros((0, 4))], detector="peaks")
    assert silent.fp.max() == 0
    with pytest.raises(ValueError, match="peak_radius"):
        pr_curve([flat], [np.zeros((0, 4))], detector="peaks", peak_radius=0)
    with pytest.raises(ValueError, match="detector"):
        pr_curve([flat], [np.zeros((0, 4))], detector="maxima")


SMALL = dict(height=40, width=52, kernel_size=10, stride=3, n_kernels=8, readout_kernel=4, init_std=0.05)


def _spikes(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.rand(2, 40, 52, generator=g) < 0.05 for _ in range(n)]


def test_the_events_channel_is_the_windowed_event_count_per_receptive_field():
    det = ContinualDetector(LearnerConfig(**SMALL, readout_input="rates_events", window_steps=4))
    steps = _spikes(7)
    for s in steps:
        det.step(s)
    fields = [
        torch.nn.functional.avg_pool2d(s.float().sum(0, keepdim=True)[None], 10, 3, divisor_override=1)[0, 0]
        for s in steps[-4:]
    ]
    torch.testing.assert_close(det._event_rates[0, 0], torch.stack(fields).mean(0), rtol=0, atol=0)
    assert det.readout.weight.shape[1] == SMALL["n_kernels"] + 1
    assert det.parameter_count() == ContinualDetector(LearnerConfig(**SMALL)).parameter_count() + 4 * 4


@pytest.mark.parametrize("readout_input", ["rates_magnitude", "rates_events"])
def test_an_extra_readout_channel_learns_and_resumes_bit_for_bit(readout_input, one_thread):
    config = LearnerConfig(**SMALL, readout_input=readout_input)
    det = ContinualDetector(config)
    label = det.label_from_boxes([[10, 5, 20, 35]])
    steps = _spikes(30, seed=3)
    before = det.readout.weight.detach().clone()
    for k, s in enumerate(steps[:15]):
        det.step(s, label if k == 0 else None)
    assert not torch.equal(det.readout.weight[0, -1], before[0, -1])  # the extra channel's weights learn
    state, rng = copy.deepcopy(det.checkpoint_state()), torch.get_rng_state()  # what a checkpoint holds
    straight = [det.step(s) for s in steps[15:]]
    resumed = ContinualDetector(config)
    resumed.load_checkpoint_state(state)
    torch.set_rng_state(rng)
    for a, s in zip(straight, steps[15:]):
        assert torch.equal(a, resumed.step(s))
    assert torch.equal(det.snn.phi, resumed.snn.phi)


def test_the_paper_readout_input_is_unchanged_by_the_option():
    """``readout_input="rates"`` builds the readout and scaler of M channels: the same network as before."""
    det = ContinualDetector(LearnerConfig(**SMALL))
    assert det.readout.weight.shape[1] == SMALL["n_kernels"] and det.event_window is None


def test_every_run_reports_the_references_and_the_paired_difference_against_the_strongest(tmp_path):
    scenes = {k: make_synthetic_sequence(0.3, 1, seed=k, progress=False) for k in (0, 1)}
    sensor = scenes[0].sensor_size
    config = LearnerConfig(
        height=sensor.height // 8, width=sensor.width // 8, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4
    )
    settings = EvalSettings(references=["box:3", "box:2x5"], reference="box:2x5")
    metrics = run_protocol(
        scenes, [(0, 1), (1, 0)], lambda seed: ContinualDetector(config, seed=seed), tmp_path, seeds=[0, 1],
        settings=settings, inputs=InputSettings(downsample=8), progress=False, tensorboard=False,
    )  # fmt: skip
    summary = metrics["summary"]
    assert metrics["reference"] == "box:2x5"
    assert set(summary["references"]) == {"density", "box:3", "box:2x5"}
    seeds = metrics["per_seed"]
    strong = [row["reference_peak_f1"] for row in seeds]
    assert strong == [row["references_peak_f1"]["box:2x5"] for row in seeds]
    expected = np.mean([row["snn_peak_f1"] - row["reference_peak_f1"] for row in seeds])
    assert summary["minus_reference"]["mean"] == pytest.approx(expected)
    assert summary["density"]["mean"] == pytest.approx(summary["references"]["density"]["mean"])
    run = metrics["runs"][0]
    assert run["reference"] == "box:2x5" and set(run["references_peak_f1"]) == set(summary["references"])
    assert "minus_reference" in metrics["folds"][0]


def test_the_network_sized_to_the_people_follows_their_median_box():
    from snn_cl.labels.scale import network_for_people, person_size

    frames = [np.array([[0, 0, 9, 25], [10, 0, 19, 26]], float), np.zeros((0, 4)), np.array([[5, 5, 14, 30, 0.9]])]
    assert person_size(frames) == (9.0, 25.0)
    # vtest-drone's people (~9 x 25 px of the 173 x 130 input): a person-wide patch, three cells across
    assert network_for_people(9.0, 25.4, (130, 173)) == {"kernel_size": 10, "stride": 3, "readout_kernel": 5}
    # larger people get a larger network, never wider than the input
    assert network_for_people(22.0, 60.0, (130, 173)) == {"kernel_size": 23, "stride": 8, "readout_kernel": 5}
    assert network_for_people(400.0, 900.0, (130, 173))["kernel_size"] == 130
    with pytest.raises(ValueError, match="no person box"):
        person_size([np.zeros((0, 4))])
    with pytest.raises(ValueError, match="width"):
        network_for_people(0, 10, (130, 173))


def test_the_close_flight_variant_flies_nearer_and_the_default_flight_builds_the_same_sequences():
    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR
    from snn_cl.data import VtestDroneParams
    from snn_cl.pipeline import sequence_loaders

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        close = compose(config_name="config", overrides=["data=vtest_drone_close_tune"])
        default = compose(config_name="config")
    assert list(close.data.zoom_range) == [3.0, 4.0] and close.data.trajectory_seeds == [100, 101, 102]
    # the benchmark's own flight keys equal the build parameters' defaults: its cached sequences stay valid
    assert tuple(default.data.zoom_range) == VtestDroneParams().zoom_range
    assert default.data.pan_speed_px_s == VtestDroneParams().pan_speed_px_s
    assert len(sequence_loaders(close.data, close.oracle)) == 3


def test_person_size_sizes_each_folds_network_from_its_learning_sequence(tmp_path):
    """``model.person_size=auto``: each fold's network comes from its learning sequence's median box;
    ``[w, h]`` gives the sizes directly; a bad value is refused by its key before any work."""
    import json

    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR, ConfigError, check_config, run

    overrides = [
        "data=synthetic", "data.duration_s=0.2", "data.downsample=4", "model.n_kernels=8", "max_steps=30",
        "progress=false", "tensorboard=false", "prepare_workers=1", f"data.cache_dir={tmp_path / 'cache'}",
        "data.sequences=[0,1]", "data.folds=[[0,1]]",
    ]  # fmt: skip
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        auto = compose(config_name="config", overrides=[*overrides, "model.person_size=auto"])
        fixed = compose(config_name="config", overrides=[*overrides, "model.person_size=[9,25]"])
        bad = compose(config_name="config", overrides=[*overrides, "model.person_size=[0,25]"])
    with pytest.raises(ConfigError, match="model.person_size"):
        check_config(bad)
    run(fixed, tmp_path / "fixed")
    stored = json.loads((tmp_path / "fixed" / "metrics.json").read_text())
    assert stored["config"]["model"]["person_size"] == [9, 25]
    network = stored["runs"][0]["network"]
    assert (network["kernel_size"], network["stride"], network["readout_kernel"]) == (10, 3, 5)
    run(auto, tmp_path / "auto")
    network = json.loads((tmp_path / "auto" / "metrics.json").read_text())["runs"][0]["network"]
    from snn_cl.app import _person_size
    from snn_cl.labels.scale import network_for_people
    from snn_cl.pipeline import sequence_loaders

    learn = sequence_loaders(auto.data, auto.oracle, progress=False)[0]()
    size = (learn.sensor_size.height // 4, learn.sensor_size.width // 4)
    expected = network_for_people(*_person_size(learn, str(auto.eval.label_source), size), size)
    assert {k: network[k] for k in expected} == expected
    assert expected != {"kernel_size": 10, "stride": 3, "readout_kernel": 5}  # not the fixed run's sizes


def test_the_events_channel_keeps_each_stream_of_a_batch_equal_to_its_single_run(one_thread):
    config = LearnerConfig(**SMALL, readout_input="rates_events")
    frames = torch.stack([torch.stack(_spikes(12, seed=s)) for s in (4, 5)], dim=1)  # [T, B, C, H, W]
    batched = ContinualDetector(config, learning_state=False, streams=2).eval()
    out = batched(frames)
    for b in range(2):
        single = ContinualDetector(config, learning_state=False).eval()
        assert torch.equal(out[:, b], single(frames[:, b]))


def test_core_targets_leave_a_gap_between_neighbours_that_box_targets_fill():
    from snn_cl.labels.maps import boxes_without_cells, label_map

    # two people 10 px wide side by side, touching, on the people-sized grid (stride 3)
    boxes = np.array([[40, 40, 50, 70], [50, 40, 60, 70]], float)
    full = label_map(boxes, (130, 173), 10, 3, rule="every_box")
    core = label_map(boxes, (130, 173), 10, 3, rule="core")
    cols_full, cols_core = full.any(0).nonzero().flatten(), core.any(0).nonzero().flatten()
    assert (torch.diff(cols_full) == 1).all()  # one band over both people
    assert (torch.diff(cols_core) > 1).any()  # a column without label between them
    assert core.sum() < full.sum() and bool((core <= full).all())
    # a person narrower than the cell spacing still gets a cell
    thin = np.array([[100.5, 60, 101.5, 80]])
    assert not boxes_without_cells(thin, (130, 173), 10, 3, rule="core").any()
    with pytest.raises(ValueError, match="rule"):
        label_map(boxes, (130, 173), 10, 3, rule="middle")
