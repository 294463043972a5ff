"""The learning loop and its observers: the hooks' sequence, resume through the checkpoint observer,
the TensorBoard log's cadence, and the loops (not ``ContinualDetector.step``) calling the thread policy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from snn_cl.learn import (
    ContinualDetector,
    InputSettings,
    Observer,
    learn_sequence,
    prepare_input,
    run_learning,
)
from snn_cl.learn import (
    test_sequence as run_test_sequence,  # (a name pytest would collect)
)

# 100 x 80 synthetic scenes halved to 40 x 50 input, 10 x 10 kernels at stride 5 -> 7 x 9 cells
SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)


def _tiny_sequence(seed=0, duration=0.6):
    from snn_cl.data.synthetic import SyntheticParams, make_synthetic_sequence

    return make_synthetic_sequence(duration, 1, seed, params=SyntheticParams(sensor_width=100, sensor_height=80))


class Recorder(Observer):
    """Every hook call, in order, with what the run showed at that moment."""

    def __init__(self):
        self.calls = []

    def on_start(self, run):
        self.calls.append(("start", run.start, run.done, run.n_steps))

    def on_label(self, run, k, frame):
        self.calls.append(("label", k, frame, run.held))

    def on_step(self, run, k, spikes, attention):
        assert tuple(attention.shape) == run.detector.grid and spikes.dtype == torch.bool
        self.calls.append(("step", k, run.done))

    def on_end(self, run):
        self.calls.append(("end", run.start, run.done))


def _expected_calls(data, first, last):
    """The hook sequence of a run over steps ``first .. last - 1`` (labels before their step)."""
    label_at = {int(k): i for i, k in enumerate(data.label_steps)}
    calls = [("start", first, first, last)]
    for k in range(first, last):
        if k in label_at:
            calls.append(("label", k, label_at[k], label_at[k]))
        calls.append(("step", k, k + 1))
    return calls + [("end", first, last)]


def test_an_observer_sees_start_labels_before_their_steps_every_step_and_end(one_thread):
    seq = _tiny_sequence()
    data = prepare_input(seq)
    seen = Recorder()
    summary = learn_sequence(ContinualDetector(**SMALL), seq, progress=False, observers=[seen])
    assert len(data.label_steps) > 1 and data.n_steps == summary.steps
    assert seen.calls == _expected_calls(data, 0, data.n_steps)


def test_run_learning_alone_steps_the_detector_like_learn_sequence(one_thread):
    seq = _tiny_sequence()
    by_hand, composed = ContinualDetector(**SMALL), ContinualDetector(**SMALL)
    run = run_learning(by_hand, prepare_input(seq), n_steps=40)
    learn_sequence(composed, seq, InputSettings(max_steps=40), progress=False)
    assert (run.start, run.done, run.n_steps) == (0, 40, 40) and run.wall_s > 0
    for key, value in by_hand.state_dict().items():
        assert torch.equal(value, composed.state_dict()[key]), key


def test_checkpoint_resume_gives_the_uninterrupted_state_history_and_hooks(tmp_path, one_thread):
    # tests/test_learn_detector.py checks the state dict and Adam's moments; here the history, the
    # summary and what the observers of the resumed run see
    seq = _tiny_sequence()
    data = prepare_input(seq)
    straight = learn_sequence(ContinualDetector(**SMALL), seq, progress=False)
    ckpt = tmp_path / "ckpt.pt"
    first_seen, resumed_seen = Recorder(), Recorder()
    learn_sequence(
        ContinualDetector(**SMALL),
        seq,
        progress=False,
        checkpoint=ckpt,
        checkpoint_every=17,
        inputs=InputSettings(max_steps=53),
        observers=[first_seen],
    )
    stored = torch.load(ckpt, weights_only=True)
    last_label = int(np.flatnonzero(data.label_steps < 53)[-1])
    assert stored["step"] == 53 and stored["extra"]["held"] == last_label
    resumed_detector = ContinualDetector(**SMALL)
    resumed = learn_sequence(
        resumed_detector, seq, progress=False, checkpoint=ckpt, checkpoint_every=17, observers=[resumed_seen]
    )
    assert first_seen.calls == _expected_calls(data, 0, 53)
    assert resumed_seen.calls == _expected_calls(data, 53, data.n_steps)
    assert resumed.history == straight.history
    assert (resumed.steps, resumed.steps_this_run) == (straight.steps, straight.steps - 53)
    # every learning figure but the run's own counts and wall-clock times
    own = {"steps", "steps_this_run", "wall_s", "simulated_s", "real_time_factor", "history"}
    for name in (f.name for f in dataclasses.fields(straight) if f.name not in own):
        assert getattr(resumed, name) == getattr(straight, name), name
    # a checkpoint at the end of the sequence: a rerun resumes there and steps no more
    again = Recorder()
    done = learn_sequence(resumed_detector, seq, progress=False, checkpoint=ckpt, observers=[again])
    assert done.steps_this_run == 0 and again.calls == [
        ("start", data.n_steps, data.n_steps, data.n_steps),
        ("end", data.n_steps, data.n_steps),
    ]


class _Writer:
    def __init__(self):
        self.scalars, self.figures = [], []

    def add_scalar(self, tag, value, step):
        self.scalars.append((tag, step))

    def add_figure(self, tag, figure, step):
        self.figures.append((tag, step))


def test_tensorboard_log_writes_scalars_and_figures_at_their_cadence(one_thread):
    writer = _Writer()
    learn_sequence(
        ContinualDetector(**SMALL),
        _tiny_sequence(),
        progress=False,
        writer=writer,
        inputs=InputSettings(max_steps=60),
        log_every=25,
        image_every=30,
        tag="t",
    )
    steps = sorted({step for _, step in writer.scalars})
    assert steps == [24, 49]
    tags = {tag for tag, step in writer.scalars if step == 49}
    assert {
        "t/loss",
        "t/pruned_fraction",
        "t/td_spike_rate",
        "t/coding_rate",
        "t/error_rate",
        "t/coding_saturated_fraction",
        "t/phi_norm",
        "t/eta1_lambda_max",
    } == tags
    assert writer.figures == [("t/attention", 29), ("t/phi_atoms", 29), ("t/attention", 59), ("t/phi_atoms", 59)]


class _CountingPolicy:
    """Stands in for snn_cl.runtime's policy: counts its ticks, changes nothing."""

    def __init__(self):
        self.threads, self.ticks = torch.get_num_threads(), 0

    def tick(self):
        self.ticks += 1
        return self.threads


def test_the_loops_call_the_thread_policy_once_per_step_and_step_does_not(monkeypatch, one_thread):
    from snn_cl import runtime

    policy = _CountingPolicy()
    # the policy on, whoever calls adapt_threads (however imported) ticks it
    monkeypatch.setattr(runtime, "_enabled", True)
    monkeypatch.setattr(runtime, "_policy", policy)
    seq = _tiny_sequence()
    det = ContinualDetector(**SMALL)
    summary = learn_sequence(det, seq, InputSettings(max_steps=30), progress=False)
    assert policy.ticks == summary.steps == 30
    run_test_sequence(det, seq, InputSettings(max_steps=20), progress=False)
    assert policy.ticks == 50
    for k, spikes in prepare_input(seq).steps():
        det.step(spikes)
        if k == 9:
            break
    assert policy.ticks == 50  # a step of its own leaves the threads to its caller


def test_the_input_settings_are_one_checked_value_and_the_loose_keywords_still_give_the_same_run(one_thread):
    seq = _tiny_sequence()
    inputs = InputSettings(downsample=2, dt_us=5000, label_source="ground_truth", max_steps=30)
    new, old = ContinualDetector(**SMALL), ContinualDetector(**SMALL)
    learned = learn_sequence(new, seq, inputs, progress=False)
    with pytest.warns(FutureWarning, match=r"inputs=InputSettings\(label_source='ground_truth', max_steps=30\)"):
        learned_before = learn_sequence(old, seq, progress=False, label_source="ground_truth", max_steps=30)
    assert learned.steps == learned_before.steps == 30 and learned.history == learned_before.history
    for key, value in new.state_dict().items():
        assert torch.equal(value, old.state_dict()[key]), key
    tested = run_test_sequence(new, seq, inputs, progress=False)
    with pytest.warns(FutureWarning):
        tested_before = run_test_sequence(old, seq, progress=False, label_source="ground_truth", max_steps=30)
    np.testing.assert_array_equal(tested.attention, tested_before.attention)
    # the fingerprint's input part: the same dict the loose keywords made
    assert inputs.to_dict() == {"downsample": 2, "dt_us": 5000, "label_source": "ground_truth", "max_steps": 30}
    # a bad value is refused when the value is made, naming the field and what was expected
    for bad, message in [
        (dict(downsample=0), r"^InputSettings\.downsample: expected an integer >= 1, got 0$"),
        (dict(dt_us=2.5), r"^InputSettings\.dt_us: expected an integer >= 1, got 2\.5$"),
        (dict(label_source="boxes"), r"^InputSettings\.label_source: expected one of 'auto', 'oracle', 'ground_truth'"),
        (dict(max_steps=0), r"^InputSettings\.max_steps: expected null or an integer >= 1, got 0$"),
    ]:
        with pytest.raises(ValueError, match=message):
            InputSettings(**bad)
    with pytest.raises(TypeError, match="give the input settings once"):
        learn_sequence(ContinualDetector(**SMALL), seq, inputs, max_steps=3)
    with pytest.raises(TypeError, match="unexpected keyword argument 'max_step'"):
        learn_sequence(ContinualDetector(**SMALL), seq, max_step=3)
