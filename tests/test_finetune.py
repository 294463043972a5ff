"""The CNN fine-tuned on line at a budget of steps per stream second (``finetune_online``), its
file (``save_baseline`` / ``load_baseline``), and Welch's interval for unpaired seeds."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from snn_cl.baselines import BaselineConfig, FrameSet, finetune_online, load_baseline, save_baseline, train_baseline
from snn_cl.eval import welch_difference


def _squares(n: int, seed: int, *, dark: bool = False, fps: float = 30.0) -> FrameSet:
    """Noise frames with one square (the person) at a random place: bright on dark, or (``dark``)
    dark on bright, a scene the other kind of training never showed."""
    rng = np.random.default_rng(seed)
    H, W = 48, 64
    images = rng.uniform(0, 0.3, (n, 2, H, W)).astype(np.float32)
    if dark:
        images += 1.0
    boxes = []
    for i in range(n):
        x, y = rng.integers(2, W - 18), rng.integers(2, H - 26)
        images[i, :, y : y + 24, x : x + 16] += -1.0 if dark else 1.0
        boxes.append(np.array([[x, y, x + 16, y + 24]], np.float64))
    times = np.round(np.arange(n) * 1e6 / fps).astype(np.int64)
    return FrameSet(f"squares-{seed}", "dvs", images, boxes, times)


# ------------------------------------------------------------------ Welch's interval
def test_welch_difference_is_scipys_welch_interval_and_refuses_what_it_cannot_compute():
    from scipy import stats

    a, b = [0.50, 0.46, 0.52, 0.49], [0.81, 0.85, 0.80]
    got = welch_difference(a, b)
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert got.mean == pytest.approx(np.mean(a) - np.mean(b))
    assert (got.low, got.high) == pytest.approx((ci.low, ci.high))
    # wider than the interval a (wrong) pairing of equal-variance samples would give: unequal sizes count
    assert got.n == 3 and got.high < 0
    assert welch_difference([0.5], b).low is None  # one value: no spread, no interval
    with pytest.raises(ValueError, match="finite"):
        welch_difference([0.5, float("nan")], b)


# ------------------------------------------------------------------ fine-tuning on line
def test_finetuning_spends_its_budget_per_stream_second_on_past_frames_only(monkeypatch):
    from snn_cl.baselines import train as train_module

    offline = train_baseline(_squares(8, 0), BaselineConfig(modality="dvs", epochs=1, batch_size=4), progress=False)
    before = {k: v.clone() for k, v in offline.model.state_dict().items()}
    seen = []
    real_step = train_module._train_step

    def recording_step(model, optimiser, images, targets, idx, flip, use_flip):
        seen.append(idx.tolist())
        return real_step(model, optimiser, images, targets, idx, flip, use_flip)

    monkeypatch.setattr(train_module, "_train_step", recording_step)
    config = BaselineConfig(modality="dvs", finetune=True, finetune_steps_per_s=6.0, finetune_window=3)
    counts = {}
    for fps in (10.0, 20.0):  # two seconds of stream at two frame rates: the same compute
        seen.clear()
        stream = _squares(int(2 * fps), 1, fps=fps)
        tuned, stats = finetune_online(offline, stream, config, progress=False)
        counts[fps] = stats["finetune_steps"]
        assert stats["finetune_stream_s"] == pytest.approx(2.0)
        assert stats["finetune_steps"] == len(seen) and stats["finetune_real_time_factor"] > 0
        # each step's batch: the newest <= 3 frames up to the one just arrived, in time order
        last = -1
        for idx in seen:
            assert idx == list(range(idx[-1] - len(idx) + 1, idx[-1] + 1)) and 1 <= len(idx) <= 3
            assert idx[-1] >= last and (len(idx) == 3 or idx[0] == 0)
            last = idx[-1]
    assert counts[10.0] == counts[20.0] == 12  # 6 steps per stream second x 2 s
    # the offline CNN is left as it was; the pass is deterministic for a seed
    assert all(torch.equal(before[k], v) for k, v in offline.model.state_dict().items())
    again, _ = finetune_online(offline, _squares(40, 1, fps=20.0), config, progress=False)
    assert all(torch.equal(a, b) for a, b in zip(tuned.model.state_dict().values(), again.model.state_dict().values()))


def test_finetuning_refuses_frames_out_of_order_or_of_another_modality():
    offline = train_baseline(_squares(8, 0), BaselineConfig(modality="dvs", epochs=1, batch_size=4), progress=False)
    frames = _squares(6, 1)
    frames.frame_times = frames.frame_times[::-1].copy()
    with pytest.raises(ValueError, match="not in time order"):
        finetune_online(offline, frames, progress=False)
    with pytest.raises(ValueError, match="'rgb'"):
        finetune_online(offline, _squares(6, 1), BaselineConfig(modality="rgb", finetune=True), progress=False)


def test_a_cnn_trained_offline_keeps_the_fingerprint_it_had_before_finetuning_existed():
    from snn_cl.learn.contenders import CNNContender

    made_by = CNNContender(BaselineConfig(modality="dvs", seed=3), 5).made_by()["baseline"]
    assert set(made_by) == {
        "modality",
        "epochs",
        "batch_size",
        "lr",
        "weight_decay",
        "flip",
        "top_k",
        "min_score",
        "seed",
    }
    tuned = CNNContender(BaselineConfig(modality="dvs", finetune=True), 5).made_by()["baseline"]
    assert tuned["finetune_steps_per_s"] == 20.0


def test_a_finetuned_cnn_is_saved_and_loaded_as_it_was(tmp_path):
    offline = train_baseline(_squares(8, 0), BaselineConfig(modality="dvs", epochs=1, batch_size=4), progress=False)
    config = BaselineConfig(modality="dvs", finetune=True, finetune_steps_per_s=4.0)
    tuned, stats = finetune_online(offline, _squares(10, 1, fps=10.0), config, progress=False)
    path = save_baseline(tuned, tmp_path / "cnn_finetuned.pt", {"finetune": stats})
    loaded = load_baseline(path)
    assert loaded.config == config and loaded.history["finetune_loss"] == tuned.history["finetune_loss"]
    assert all(torch.equal(a, b) for a, b in zip(tuned.model.state_dict().values(), loaded.model.state_dict().values()))
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a CNN baseline file"):
        load_baseline(tmp_path / "junk.pt")
