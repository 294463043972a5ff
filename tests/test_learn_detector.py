"""The continual learner: continual rules, the TD signal, whole-state resume, export, parameter memory."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from snn_cl.learn import ContinualDetector, InputSettings, LearnerConfig, learn_sequence, prepare_input
from snn_cl.nn.losses import focal_loss, median_frequency_weights
from snn_cl.nn.readout import channel_normalize

# a small network: 40 x 50 input, 10 x 10 kernels at stride 5 -> 7 x 9 cells, 8 kernels, 4 x 4 readout
SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)


def _spikes(steps, density=0.08, seed=0, shape=(2, 40, 50)):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(steps, *shape, generator=g) < density


def _label(grid, rows=slice(2, 5), cols=slice(3, 6)):
    y = torch.zeros(grid)
    y[rows, cols] = 1.0
    return y


def test_parameter_bytes_at_the_paper_configuration():
    det = ContinualDetector()
    assert det.grid == (21, 29)
    assert det.parameter_count() == 64 * 2 * 30 * 30 + 64 * 64 + 64 * 12 * 12 + 1 == 128_513
    assert det.parameter_bytes() == 514_052


def test_config_refuses_bad_values_naming_the_key():
    with pytest.raises(ValueError, match="lambda_u"):
        LearnerConfig(lambda_u=1.5)
    with pytest.raises(ValueError, match="lr"):
        LearnerConfig(lr=-1.0)
    with pytest.raises(ValueError, match="kernel_size"):
        LearnerConfig(height=20, width=20, kernel_size=30)
    with pytest.raises(ValueError, match="readout_every"):
        LearnerConfig(readout_every="sometimes")


def test_psi_is_frozen_while_the_label_holds_no_person_and_phi_still_learns(one_thread):
    det = ContinualDetector(**SMALL)
    psi0 = [p.detach().clone() for p in det.readout.parameters()]
    phi0 = det.snn.phi.clone()
    empty = torch.zeros(det.grid)
    for k, s in enumerate(_spikes(60)):
        det.step(s, empty if k == 0 else None)
        assert det.last_stats["psi_frozen"]
    for p, q in zip(det.readout.parameters(), psi0):
        assert torch.equal(p, q)
    assert not torch.equal(det.snn.phi, phi0)
    # a label with a person unfreezes the readout
    det.step(_spikes(1, seed=5)[0], _label(det.grid))
    assert any(not torch.equal(p, q) for p, q in zip(det.readout.parameters(), psi0))


def _run_phi(steps, **overrides):
    det = ContinualDetector(**{**SMALL, **overrides})
    lab = _label(det.grid)
    det.td_spike_total = 0.0
    for k, s in enumerate(steps):
        det.step(s, lab if k == 0 else None)
        det.td_spike_total += float(det.td.td_spikes.abs().sum())
    return det


def test_td_term_is_zero_while_the_loss_is_below_theta(one_thread):
    steps = _spikes(80, seed=1)
    # theta above any loss: the TD term is pruned every step, so Phi moves only by the unsupervised
    # rule and equals a run whose TD strength is 0
    pruned = _run_phi(steps, theta_th=1e9)
    no_td = _run_phi(steps, theta_th=1e9, lambda_s=0.0)
    assert all(torch.equal(a, b) for a, b in zip(pruned.snn.phi, no_td.snn.phi))
    # theta = 0: never pruned, the TD term changes Phi once u spikes
    live = _run_phi(steps, theta_th=0.0, v_gain=50.0)
    assert live.td_spike_total > 0  # u spiked
    assert not torch.equal(live.snn.phi, pruned.snn.phi)


def test_the_sign_only_control_moves_phi_exactly_opposite_to_negative_stdp(one_thread):
    """``unsupervised="positive_a100"``: standard STDP at negative STDP's amplitudes A/100, so where
    the unsupervised rule alone moves Phi (no TD term, no decay), the two moves are each other's
    negatives while the states agree (the first steps); ``"positive"`` (amplitudes A) moves 100x as far."""
    steps = _spikes(6, density=0.3, seed=3)
    fixed = dict(lambda_s=0.0, lambda_u=1.0, weight_decay=0.0)
    runs = {}
    for rule in ("negative", "positive_a100", "positive"):
        det = ContinualDetector(**{**SMALL, **fixed, "unsupervised": rule})
        phi0 = det.snn.phi.detach().clone()
        moves = []
        for s in steps:
            before = det.snn.phi.detach().clone()
            det.step(s)
            moves.append(det.snn.phi.detach() - before)
        runs[rule] = (phi0, moves)
    assert torch.equal(runs["negative"][0], runs["positive_a100"][0])  # same seed, same start
    first = next(k for k, m in enumerate(runs["negative"][1]) if m.abs().max() > 0)  # pairs need traces
    neg, pos, full = (runs[r][1][first] for r in ("negative", "positive_a100", "positive"))
    # moves read back from float32 weights: equal up to the weights' rounding (1e-7 of |Phi|)
    atol = 1e-6 * float(runs["negative"][0].abs().max())
    assert float(neg.abs().max()) > 100 * atol  # a move well above that rounding
    torch.testing.assert_close(pos, -neg, rtol=0.0, atol=atol)
    torch.testing.assert_close(full, 100.0 * pos, rtol=1e-3, atol=100 * atol)
    with pytest.raises(ValueError, match="unsupervised"):
        LearnerConfig(unsupervised="positive_a10")


def test_v_equals_a_finite_difference_estimate_of_the_summed_loss_gradient():
    torch.manual_seed(0)
    det = ContinualDetector(**SMALL).double()
    det.scaler.adapting = False
    M, (Dx, Dy) = SMALL["n_kernels"], det.grid
    rates = torch.randint(-3, 4, (1, M, Dx, Dy)).double() / 20.0
    target = _label(det.grid).double()[None, None]
    det.held_label.copy_(target[0, 0])
    det.has_label.fill_(True)
    det.train()
    det.scaler.adapting = False
    det.optimizer.param_groups[0]["lr"] = 0.0  # keep Psi fixed so the function below is the same one
    det._supervised_step(rates)
    v = det.held_v.view(Dx, Dy, M).permute(2, 0, 1)  # back to [M, Dx, Dy]

    def loss_sum(r):
        logits = det.readout(det.scaler(channel_normalize(r, eps=det.config.norm_eps)))
        w = median_frequency_weights(target)
        return float(focal_loss(logits, target, gamma=det.config.gamma, weights=w, reduction="sum").detach())

    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(12):
        m, i, j = int(rng.integers(M)), int(rng.integers(Dx)), int(rng.integers(Dy))
        if rates[0, m, i, j] == 0:
            continue  # |T| has a kink at 0
        up, down = rates.clone(), rates.clone()
        up[0, m, i, j] += h
        down[0, m, i, j] -= h
        fd = (loss_sum(up) - loss_sum(down)) / (2 * h)
        assert float(v[m, i, j]) == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_label_of_a_frame_applies_from_the_first_step_at_or_after_its_time():
    from snn_cl.data import Sequence
    from snn_cl.events.types import SensorSize, make_events

    ev = make_events(np.array([0, 12_000, 30_000]), np.array([1, 2, 3]), np.array([1, 1, 1]), np.array([1, 0, 1]))
    frames = np.zeros((3, 20, 20, 3), np.uint8)
    seq = Sequence(ev, SensorSize(20, 20), frames, np.array([0, 10_000, 12_500]), [np.zeros((0, 4))] * 3, name="t")
    data = prepare_input(seq, InputSettings(downsample=1, dt_us=5000))
    assert data.label_steps.tolist() == [0, 2, 3]
    assert data.n_steps == 7  # last event at 30 ms -> step 6


def _tiny_sequence(seed=0, duration=0.6):
    from snn_cl.data.synthetic import SyntheticParams, make_synthetic_sequence

    p = SyntheticParams(sensor_width=100, sensor_height=80)
    return make_synthetic_sequence(duration, 1, seed, params=p)


def test_whole_state_resume_equals_an_uninterrupted_run(tmp_path, one_thread):
    seq = _tiny_sequence()
    straight = ContinualDetector(**SMALL)
    learn_sequence(straight, seq, progress=False)
    first = ContinualDetector(**SMALL)
    ckpt = tmp_path / "ckpt.pt"
    learn_sequence(first, seq, progress=False, checkpoint=ckpt, checkpoint_every=17, inputs=InputSettings(max_steps=53))
    resumed = ContinualDetector(**SMALL)  # a fresh process would build the same object
    learn_sequence(resumed, seq, progress=False, checkpoint=ckpt, checkpoint_every=17)
    a, b = straight.state_dict(), resumed.state_dict()
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    sa, sb = straight.optimizer.state_dict()["state"], resumed.optimizer.state_dict()["state"]
    for i in sa:
        for name in sa[i]:
            assert torch.equal(torch.as_tensor(sa[i][name]), torch.as_tensor(sb[i][name])), (i, name)


def test_export_to_an_inference_network_gives_the_same_attention(one_thread):
    det = ContinualDetector(**SMALL)
    lab = _label(det.grid)
    for k, s in enumerate(_spikes(40, seed=2)):
        det.step(s, lab if k == 0 else None)
    inference = det.export_inference()
    assert not inference.snn.error_layer and inference.td is None and inference.optimizer is None
    with pytest.raises(RuntimeError, match="error_current|Unexpected key"):
        # today's learning state (error layer, TD synapse, rules' traces) does not fit it
        det.export_inference().load_state_dict(det.state_dict(), strict=True)
    det.eval()
    det.reset_state()
    for s in _spikes(30, seed=3):
        a = det.step(s)
        b = inference.step(s)
        assert torch.equal(a, b)


def test_eval_mode_does_not_learn(one_thread):
    det = ContinualDetector(**SMALL)
    det.eval()
    phi0 = det.snn.phi.clone()
    psi0 = [p.detach().clone() for p in det.readout.parameters()]
    stats0 = {k: v.clone() for k, v in det.scaler.state_dict().items()}
    lab = _label(det.grid)
    for k, s in enumerate(_spikes(30, seed=4)):
        det.step(s, lab if k == 0 else None)
    assert torch.equal(det.snn.phi, phi0)
    assert all(torch.equal(p, q) for p, q in zip(det.readout.parameters(), psi0))
    assert all(torch.equal(v, stats0[k]) for k, v in det.scaler.state_dict().items())


def test_class_weights_follow_the_held_label(one_thread):
    # the median-frequency weights are computed once per new label, not per step: a learner that
    # recomputes them every step must stay equal, across labels with and without a person
    labels = {
        0: _label((7, 9)),
        7: _label((7, 9), slice(0, 2), slice(0, 9)),
        13: torch.zeros(7, 9),
        19: _label((7, 9), slice(4, 7), slice(6, 9)),
    }
    cached, fresh = ContinualDetector(**SMALL), ContinualDetector(**SMALL)
    for k, s in enumerate(_spikes(26, seed=3)):
        fresh.__dict__.pop("_label_weights_cache", None)
        a = cached.step(s, labels.get(k))
        b = fresh.step(s, labels.get(k))
        assert torch.equal(a, b), k
    assert torch.equal(cached.readout.weight, fresh.readout.weight)
    assert torch.equal(cached.snn.phi, fresh.snn.phi)
    assert torch.equal(cached._label_weights(), median_frequency_weights(labels[19][None, None]))
    cached.reset_state()  # a reset (and a checkpoint load) writes the buffer in place: weights follow
    assert torch.equal(cached._label_weights(), median_frequency_weights(torch.zeros(1, 1, 7, 9)))


def _person_stimulus(steps, seed):
    """Sparse background events (2 % of bins) and a dense 'person' (30 %) on input rows 12-27,
    columns 18-32: inside the 10 x 10 receptive fields of cells rows 2-4, columns 3-5."""
    g = torch.Generator().manual_seed(seed)
    s = torch.rand(steps, 2, 40, 50, generator=g) < 0.02
    s[:, :, 12:28, 18:33] |= torch.rand(steps, 2, 16, 15, generator=g) < 0.3
    return s


def _mean_attention(det, steps, seed):
    det.eval()
    det.reset_state()
    maps = [det.step(s) for s in _person_stimulus(steps, seed)]
    return torch.stack(maps[det.config.window_steps :]).mean(0)  # once the rate window is full


def test_the_learner_learns_to_attend_to_the_labelled_person_on_held_out_input(one_thread):
    # learn 400 steps (2 s) with the label held, then test with learning off on another draw
    det = ContinualDetector(**SMALL, lr=1e-3)  # a test-sized budget: 400 Adam steps instead of ~5,000
    label = _label(det.grid)
    inside = label.bool()
    before = _mean_attention(det, 60, seed=1)
    det.train()
    for k, s in enumerate(_person_stimulus(400, seed=0)):
        det.step(s, label if k % 20 == 0 else None)
    after = _mean_attention(det, 60, seed=1)
    margin_before = float(before[inside].mean() - before[~inside].mean())
    margin_after = float(after[inside].mean() - after[~inside].mean())
    assert abs(margin_before) < 0.1  # a fresh readout does not know where the person is
    assert margin_after > 0.4  # measured 0.62 (0.82 inside, 0.20 outside)
    assert float(after[inside].min()) > float(after[~inside].median())


def test_a_test_step_may_skip_the_readout_and_leaves_the_same_state_and_maps(one_thread):
    # test_sequence needs the map only at label frames; skipping the readout elsewhere changes nothing
    det = ContinualDetector(**SMALL)
    lab = _label(det.grid)
    for k, s in enumerate(_spikes(30, seed=4)):
        det.step(s, lab if k == 0 else None)
    every, sparse = det.export_inference(), det.export_inference()
    for k, s in enumerate(_spikes(40, seed=5)):
        a = every.step(s)
        b = sparse.step(s, readout=k % 7 == 3)
        if k % 7 == 3:
            assert torch.equal(a, b)
        else:
            assert b is None
    for key, value in every.state_dict().items():
        assert torch.equal(value, sparse.state_dict()[key]), key
    # the flag is ignored where the readout changes state: learning, or a scaler that adapts at test time
    assert det.train().step(_spikes(1, seed=6)[0], readout=False) is not None
    adapting = ContinualDetector(**SMALL, scaler_adapts_in_eval=True).eval()
    assert adapting.step(_spikes(1, seed=6)[0], readout=False) is not None


def test_per_entry_pruning_drops_only_the_easy_cells_from_the_td_signal(one_thread):
    # prune="entry": a cell whose own focal loss is below theta_th leaves v, the others keep the full
    # signal; theta_th = 0 prunes nothing (as prune="step"), a huge theta_th prunes every cell
    spikes = _spikes(6, seed=7)

    def held_v(**changes):
        det = ContinualDetector(**SMALL, **changes)
        lab = _label(det.grid)
        for k, s in enumerate(spikes):  # unlabelled steps (no TD), then one labelled step: same rates for all
            det.step(s, lab if k == len(spikes) - 1 else None)
        return det.held_v.clone(), det.last_stats, det

    full, _, _ = held_v(theta_th=0.0)
    same, stats, _ = held_v(theta_th=0.0, prune="entry")
    assert torch.equal(full, same) and stats["pruned"] == 0.0
    rows = full[0].abs().sum(1) > 0  # cells with a signal at all
    none, stats, det = held_v(theta_th=1e9, prune="entry")
    assert torch.all(none == 0) and stats["pruned"] == 1.0 and not det.td.enabled
    # at initialisation every cell's loss is near -log(1/2) (1/2)^gamma = 0.49: a threshold among them
    for theta in np.linspace(0.40, 0.60, 41):
        some, stats, det = held_v(theta_th=float(theta), prune="entry")
        if 0.0 < stats["pruned"] < 1.0:
            break
    kept = some[0].abs().sum(1) > 0
    assert torch.equal(some[0][kept], full[0][kept])  # a kept cell has the whole signal ...
    assert kept.any() and (rows & ~kept).any()  # ... and both kinds occur
    assert 0.0 < stats["pruned"] < 1.0 and det.td.enabled
    with pytest.raises(ValueError, match="prune"):
        LearnerConfig(prune="batch")
