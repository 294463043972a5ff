"""The CNN baselines (snn_cl.baselines): weight budget, DVS framing, targets and decoding, the
score-filled box map, learning, resume."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from snn_cl.baselines import (
    BaselineConfig,
    FrameSet,
    centernet_targets,
    decode,
    dvs_frames,
    predict_boxes,
    rgb_frames,
    score_filled_maps,
    squeeze_centernet,
    train_baseline,
)
from snn_cl.eval import pr_curve
from snn_cl.eval.metrics import box_attention_map
from snn_cl.events import SensorSize, make_events
from snn_cl.events.binning import event_count_frames


# ------------------------------------------------------------------ the weight budget (paper: ~500 KB)
@pytest.mark.parametrize("channels", [3, 2])
def test_parameter_bytes_are_the_papers_500_kb_within_ten_percent(channels):
    model = squeeze_centernet(channels)
    assert 450_000 <= model.parameter_bytes() <= 550_000
    assert model.parameter_bytes() == 4 * sum(p.numel() for p in model.parameters())
    assert model(torch.zeros(1, channels, 130, 173)).shape == (1, 5, *model.output_size(130, 173))


# ------------------------------------------------------------------ DVS frames: the window ends at the frame
def test_event_count_frames_counts_the_window_ending_at_each_frame_by_hand():
    sensor = SensorSize(4, 3)
    #            t     x  y  p
    rows = [
        (1000, 0, 0, 1),  # frame 0 (t=1000) includes it: t <= frame
        (0, 1, 0, 1),  # t = frame 0 - window: excluded (t > frame - window)
        (1, 1, 0, 0),  # just inside frame 0's window
        (1500, 2, 1, 1),
        (1600, 2, 1, 1),  # frame 1 (t=2000) twice on one pixel
        (2001, 3, 2, 0),
    ]  # after every frame: nowhere
    events = make_events(*map(np.array, zip(*rows)))
    frames = event_count_frames(events, sensor, np.array([1000, 2000]), window_us=1000)
    expected = np.zeros((2, 2, 3, 4), np.float32)
    expected[0, 1, 0, 0] = 1  # ON at (0, 0)
    expected[0, 0, 0, 1] = 1  # OFF at (1, 0)
    expected[1, 1, 1, 2] = 2
    np.testing.assert_array_equal(frames, expected)
    with pytest.raises(ValueError, match="frame_times"):
        event_count_frames(events, sensor, np.array([0.5]))


def test_dvs_and_rgb_frames_of_a_synthetic_sequence_share_the_inputs_boxes():
    from snn_cl.data.synthetic import make_synthetic_sequence

    seq = make_synthetic_sequence(0.5, n_people=1, seed=3)
    dvs, rgb = dvs_frames(seq, label_source="ground_truth"), rgb_frames(seq, label_source="ground_truth")
    H, W = seq.sensor_size.height // 2, seq.sensor_size.width // 2
    assert dvs.images.shape == (seq.n_frames, 2, H, W) and rgb.images.shape == (seq.n_frames, 3, H, W)
    assert 0.0 <= rgb.images.min() and rgb.images.max() <= 1.0
    for a, b, s in zip(dvs.boxes, rgb.boxes, seq.label_boxes("ground_truth")):
        np.testing.assert_allclose(a, b)
        np.testing.assert_allclose(a, s * np.array([W / seq.sensor_size.width, H / seq.sensor_size.height] * 2))
    # the walker moves: after the first frame its box holds more events per pixel than the rest
    inside, outside = [], []
    for image, boxes in zip(dvs.images[1:], dvs.boxes[1:]):
        mask = box_attention_map(boxes, (H, W)) > 0
        inside.append(image.sum(0)[mask].mean())
        outside.append(image.sum(0)[~mask].mean())
    assert np.mean(inside) > 2 * np.mean(outside)


# ------------------------------------------------------------------ targets and decoding agree
def test_decoding_perfect_head_outputs_gives_the_boxes_back():
    boxes = np.array([[10.0, 20.0, 30.0, 70.0], [90.0, 40.0, 120.0, 100.0]])
    out_size, stride = (16, 21), 8
    t = centernet_targets(boxes, out_size, stride)
    assert t["mask"].sum() == 2 and (t["heatmap"] == 1).sum() == 2
    logit = np.where(t["heatmap"] == 1, 8.0, -8.0)
    output = torch.from_numpy(np.concatenate([logit[None], t["size"], t["offset"]])[None].astype(np.float32))
    found = decode(output, stride, (130, 173), top_k=5, min_score=0.5)[0]
    assert found.shape == (2, 5)
    order = np.argsort(found[:, 0])
    np.testing.assert_allclose(found[order, :4], boxes, atol=1e-3)
    assert np.all(found[:, 4] > 0.99)


# ------------------------------------------------------------------ score-filled maps trace a curve
def test_score_filled_box_map_takes_the_maximum_and_its_sweep_keeps_boxes_above_d_th():
    boxes = np.array([[0.0, 0.0, 10.0, 10.0, 0.3], [5.0, 5.0, 15.0, 15.0, 0.8], [30.0, 30.0, 40.0, 40.0, 0.6]])
    m = box_attention_map(boxes, (50, 50), fill="score")
    assert m[2, 2] == np.float32(0.3) and m[7, 7] == np.float32(0.8) and m[35, 35] == np.float32(0.6)
    assert m[20, 20] == 0.0
    np.testing.assert_array_equal(box_attention_map(boxes, (50, 50)) > 0, m > 0)
    with pytest.raises(ValueError, match=r"\[k, 5\]"):
        box_attention_map(boxes[:, :4], (50, 50), fill="score")
    with pytest.raises(ValueError, match="fill"):
        box_attention_map(boxes, (50, 50), fill="max")
    truth = [np.array([[30.0, 30.0, 40.0, 40.0]])]
    curve = pr_curve([m], truth, thresholds=[0.1, 0.7, 0.9])
    # d_th 0.1: the true box plus the merged pair (a false alarm); 0.7: the 0.6 box is gone, only
    # the 0.8 part of the pair remains (a false alarm); 0.9: nothing
    assert list(curve.tp) == [1, 0, 0] and list(curve.fp) == [1, 1, 0]


# ------------------------------------------------------------------ it learns, and resumes bit for bit
def _squares(n: int, seed: int) -> FrameSet:
    """Noise frames with one or two bright squares (the people) at random places."""
    rng = np.random.default_rng(seed)
    H, W = 64, 96
    images = rng.uniform(0, 0.3, (n, 2, H, W)).astype(np.float32)
    boxes = []
    for i in range(n):
        b = []
        for _ in range(1 + i % 2):
            x, y = rng.integers(2, W - 18), rng.integers(2, H - 26)
            images[i, :, y : y + 24, x : x + 16] += 1.0
            b.append([x, y, x + 16, y + 24])
        boxes.append(np.array(b, np.float64))
    return FrameSet("squares", "dvs", images, boxes, np.arange(n, dtype=np.int64) * 33_333)


def test_a_baseline_learns_a_synthetic_scene():
    train, test = _squares(48, 0), _squares(12, 1)
    trained = train_baseline(train, BaselineConfig(modality="dvs", epochs=25, batch_size=8, lr=5e-3), progress=False)
    assert trained.history["loss"][-1] < 0.5 * trained.history["loss"][0]
    maps = score_filled_maps(predict_boxes(trained, test), test.size)
    inside = np.mean([m[box_attention_map(b, test.size) > 0].mean() for m, b in zip(maps, test.boxes)])
    outside = np.mean([m[box_attention_map(b, test.size) == 0].mean() for m, b in zip(maps, test.boxes)])
    assert inside > outside + 0.2


def test_training_resumes_from_its_checkpoint_bit_for_bit_and_refuses_another_config(tmp_path):
    frames = _squares(16, 2)
    config = BaselineConfig(modality="dvs", epochs=3, batch_size=8)
    whole = train_baseline(frames, config, progress=False)
    ckpt = tmp_path / "cnn.pt"
    train_baseline(frames, config, checkpoint=ckpt, progress=False, max_epochs=1)
    resumed = train_baseline(frames, config, checkpoint=ckpt, progress=False)
    for a, b in zip(whole.model.state_dict().values(), resumed.model.state_dict().values()):
        assert torch.equal(a, b)
    assert resumed.history["loss"] == whole.history["loss"]
    with pytest.raises(ValueError, match="another baseline config"):
        train_baseline(frames, BaselineConfig(modality="dvs", epochs=3, batch_size=4), checkpoint=ckpt, progress=False)


def test_bad_settings_are_refused_with_the_field_named():
    with pytest.raises(ValueError, match="modality"):
        BaselineConfig(modality="depth")
    with pytest.raises(ValueError, match="epochs"):
        BaselineConfig(epochs=0)
    with pytest.raises(ValueError, match="'dvs'.*'rgb'"):
        train_baseline(_squares(4, 0), BaselineConfig(modality="rgb"), progress=False)


# ------------------------------------------------------------------ through the protocol, beside the SNN
def test_the_protocol_runs_a_cnn_beside_the_same_reference_and_reuses_its_results(tmp_path, caplog):
    from snn_cl.data import make_synthetic_sequence
    from snn_cl.learn import ContinualDetector, InputSettings, LearnerConfig, run_protocol

    scenes = {
        0: make_synthetic_sequence(0.3, 1, seed=0, progress=False),
        1: make_synthetic_sequence(0.3, 1, seed=1, progress=False),
    }
    sensor = scenes[0].sensor_size
    config = LearnerConfig(
        height=sensor.height // 8,
        width=sensor.width // 8,
        kernel_size=10,
        stride=5,
        n_kernels=8,
        readout_kernel=4,
        init_std=0.05,
    )

    def make(seed):
        return ContinualDetector(config, seed=seed)

    common = dict(
        seeds=[0], inputs=InputSettings(downsample=8, label_source="ground_truth"), progress=False, tensorboard=False
    )
    snn = run_protocol(scenes, [(0, 1)], make, tmp_path / "snn", checkpoint_every=20, **common)
    cnn_config = BaselineConfig(modality="dvs", epochs=2, batch_size=4)
    cnn = run_protocol(scenes, [(0, 1)], make, tmp_path / "cnn", baseline=cnn_config, **common)
    assert cnn["detector"] == "cnn_dvs" and snn["detector"] == "snn"
    # the CNN's scores under its own key, none under the SNN's
    stored = (tmp_path / "cnn" / "metrics.json").read_text()
    assert '"snn' not in stored and '"minus_snn' not in stored
    assert cnn["summary"]["cnn_dvs"]["mean"] == cnn["cnn_dvs_peak_f1"] == cnn["runs"][0]["cnn_dvs_peak_f1"]
    # the collector reads both runs, each contender's scores in the table's columns
    from snn_cl.eval.collect import read_sweep

    rows = {
        r["overrides"] or "defaults": r for r in read_sweep(tmp_path, lambda metrics, run: {"d": metrics["detector"]})
    }
    assert (
        rows["d=cnn_dvs"]["snn"]["mean"] == cnn["cnn_dvs_peak_f1"]
        and rows["d=snn"]["snn"]["mean"] == snn["snn_peak_f1"]
    )
    # the same test frames, boxes and event-density reference as the SNN's run of that fold
    assert cnn["runs"][0]["density_curve"] == snn["runs"][0]["density_curve"]
    assert cnn["runs"][0]["test_boxes"] == snn["runs"][0]["test_boxes"] > 0
    stats = cnn["runs"][0]["learn_stats"]
    assert 450_000 <= stats["parameter_bytes"] <= 550_000 and stats["epochs"] == 2
    assert stats["test_ms_per_frame"] > 0 and (tmp_path / "cnn" / "seed0" / "fold0" / "cnn.pt").exists()
    # a rerun reuses the fold; another CNN config retrains
    stamp = (tmp_path / "cnn" / "seed0" / "fold0" / "test.npz").stat().st_mtime_ns
    again = run_protocol(scenes, [(0, 1)], make, tmp_path / "cnn", baseline=cnn_config, **common)
    assert again["runs"][0]["cnn_dvs_curve"] == cnn["runs"][0]["cnn_dvs_curve"]
    assert (tmp_path / "cnn" / "seed0" / "fold0" / "test.npz").stat().st_mtime_ns == stamp
    run_protocol(
        scenes,
        [(0, 1)],
        make,
        tmp_path / "cnn",
        baseline=BaselineConfig(modality="dvs", epochs=1, batch_size=4),
        **common,
    )
    assert "another configuration" in caplog.text  # a warning logged by snn_cl.learn.protocol
