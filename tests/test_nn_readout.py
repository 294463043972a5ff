"""The readout side: rate window, eqs. norm / norm2, the convolutional readout and the focal loss (foc1, foc2)."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
import torchvision

from snn_cl.nn import (
    AttentionReadout,
    ConvDLBP,
    OnlineStandardScaler,
    RateWindow,
    channel_normalize,
    focal_loss,
    median_frequency_weights,
)

pytestmark = pytest.mark.usefixtures("one_thread")


def _spikes(generator, shape):
    return torch.randint(-1, 2, shape, generator=generator).to(torch.float32)


# ----------------------------------------------------------------------------------------- rate window
def test_rate_window_equals_brute_force_mean_bit_for_bit():
    g = torch.Generator().manual_seed(0)
    window = RateWindow(3, (4, 5), n_steps=20, batch_size=2)
    seen = []
    for k in range(137):
        c = _spikes(g, (2, 3, 4, 5))
        seen.append(c.numpy().astype(np.float64))
        T = window(c)
        # fixed denominator N_s = 20: steps before the first count as silent
        brute = (np.sum(seen[-20:], axis=0) / 20.0).astype(np.float32)
        assert torch.equal(T, torch.from_numpy(brute)), k
    assert T.dtype == torch.float32 and int(window.steps) == 137


def test_rate_window_ramps_up_then_forgets():
    window = RateWindow(1, (1, 1), n_steps=20)
    one = torch.ones(1, 1, 1, 1)
    assert window(one).item() == np.float32(1 / 20)  # one spike seen: 1/N_s, not 1
    for _ in range(19):
        T = window(one)
    assert T.item() == 1.0
    for _ in range(20):
        T = window(torch.zeros(1, 1, 1, 1))
    assert T.item() == 0.0


def test_rate_window_state_dict_resumes_bit_for_bit_and_reset_forgets():
    g = torch.Generator().manual_seed(1)
    steps = [_spikes(g, (1, 2, 3, 3)) for _ in range(60)]
    straight = RateWindow(2, (3, 3), n_steps=7)
    expected = [straight(c) for c in steps]
    first = RateWindow(2, (3, 3), n_steps=7)
    for c in steps[:33]:
        first(c)
    resumed = RateWindow(2, (3, 3), n_steps=7)
    resumed.load_state_dict(first.state_dict())
    for c, want in zip(steps[33:], expected[33:]):
        assert torch.equal(resumed(c), want)
    resumed.reset_state()
    assert torch.equal(resumed(steps[0]), expected[0])


def test_rate_window_refuses_badly_shaped_spikes():
    with pytest.raises(
        ValueError,
        match=r"RateWindow: expected coding spikes of shape \[B, M, D_x, D_y\] = "
        r"\[1, 64, 21, 29\], got \[1, 64, 29, 21\]",
    ):
        RateWindow(64, (21, 29))(torch.zeros(1, 64, 29, 21))


# ----------------------------------------------------------------------------------------- eq. norm
def test_channel_normalize_hand_values():
    T = torch.zeros(1, 4, 1, 3)
    T[0, :, 0, 0] = torch.tensor([0.1, -0.3, 0.0, 0.0])  # -> 0.25, 0.75, 0, 0
    T[0, 1, 0, 1] = 1 / 20  # one spike in the window -> exactly 1
    # position 2 silent -> 0, not 0/0
    out = channel_normalize(T)
    assert torch.allclose(out[0, :, 0, 0], torch.tensor([0.25, 0.75, 0.0, 0.0]))
    assert torch.equal(out[0, :, 0, 1], torch.tensor([0.0, 1.0, 0.0, 0.0]))
    assert torch.equal(out[0, :, 0, 2], torch.zeros(4))
    T64 = T.double().requires_grad_()
    channel_normalize(T64)[:, 0].sum().backward()
    assert torch.isfinite(T64.grad).all() and torch.equal(T64.grad[0, :, 0, 2], torch.zeros(4, dtype=torch.float64))
    with pytest.raises(ValueError, match="channel_normalize: expected a finite eps > 0"):
        channel_normalize(T, eps=0.0)


# ----------------------------------------------------------------------------------------- eq. norm2
def _scaler_steps(seed, n=7):
    g = torch.Generator().manual_seed(seed)
    # channels with different means and spreads, drifting over the steps
    return [
        (
            torch.randn(2, 3, 4, 5, generator=g, dtype=torch.float64) * torch.tensor([1.0, 0.1, 3.0]).view(1, 3, 1, 1)
            + torch.tensor([0.0, 5.0, -2.0]).view(1, 3, 1, 1)
            + 0.3 * k
        )
        for k in range(n)
    ]


def _per_channel(x):
    return x.transpose(0, 1).reshape(3, -1).numpy()


def test_cumulative_scaler_statistics_equal_numpy_over_everything_seen():
    scaler = OnlineStandardScaler(3, eps=1e-5)
    seen = []
    for x in _scaler_steps(0):
        out = scaler(x)
        seen.append(_per_channel(x))
        everything = np.concatenate(seen, axis=1)
        mean, var = everything.mean(axis=1), everything.var(axis=1)
        np.testing.assert_allclose(scaler.mean.numpy(), mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(scaler.var.numpy(), var, rtol=1e-12)
        # the step is scaled with statistics that already include it (adapting: update first)
        expected = (x.numpy() - mean.reshape(1, 3, 1, 1)) / np.sqrt(var.reshape(1, 3, 1, 1) + 1e-5)
        np.testing.assert_allclose(out.numpy(), expected, rtol=1e-10, atol=1e-12)
    assert int(scaler.count) == 7 * 2 * 4 * 5


def test_exponential_scaler_equals_the_weighted_statistics():
    a = 0.3
    scaler = OnlineStandardScaler(3, momentum=a)
    steps = _scaler_steps(1)
    for x in steps:
        scaler(x)
    K = len(steps)
    # the first step weighs (1 - a)^(K - 1), step k >= 1 weighs a (1 - a)^(K - 1 - k)
    step_weight = [(1 - a) ** (K - 1)] + [a * (1 - a) ** (K - 1 - k) for k in range(1, K)]
    samples = np.concatenate([_per_channel(x) for x in steps], axis=1)
    w = np.repeat(step_weight, 2 * 4 * 5)
    mean = np.average(samples, axis=1, weights=w)
    var = np.average((samples - mean[:, None]) ** 2, axis=1, weights=w)
    np.testing.assert_allclose(scaler.mean.numpy(), mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(scaler.var.numpy(), var, rtol=1e-12)


@pytest.mark.parametrize("momentum", [None, 0.1])
def test_frozen_scaler_leaves_its_statistics_unchanged(momentum):
    scaler = OnlineStandardScaler(3, momentum=momentum)
    steps = _scaler_steps(2)
    for x in steps[:3]:
        scaler(x)
    before = {k: v.clone() for k, v in scaler.state_dict().items()}
    scaler.adapting = False
    x = steps[5].to(torch.float32)
    out = scaler(x)
    for k, v in scaler.state_dict().items():
        assert torch.equal(v, before[k]), k
    expected = (x - before["mean"].view(1, 3, 1, 1)) / torch.sqrt(before["var"].view(1, 3, 1, 1) + 1e-5)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, expected.to(torch.float32))


def test_scaler_refuses_the_wrong_channel_count():
    with pytest.raises(
        ValueError, match=r"OnlineStandardScaler: expected a tensor \[B, C = 64, ...\], got \[1, 32, 21, 29\]"
    ):
        OnlineStandardScaler(64)(torch.zeros(1, 32, 21, 29))
    with pytest.raises(ValueError, match=r"expected momentum None \(cumulative\) or a float in \(0, 1\]"):
        OnlineStandardScaler(64, momentum=1.5)


# ----------------------------------------------------------------------------------------- readout
@pytest.mark.filterwarnings("ignore:Using padding='same' with even kernel lengths")
def test_readout_same_padding_is_pytorchs_split_5_before_6_after():
    readout = AttentionReadout(64, 12, generator=torch.Generator().manual_seed(0))
    assert readout.padding == (5, 6)
    T = torch.randn(2, 64, 21, 29, generator=torch.Generator().manual_seed(1))
    logits = readout(T)
    assert logits.shape == (2, 1, 21, 29)
    torch.testing.assert_close(logits, F.conv2d(T, readout.weight, readout.bias, padding="same"))
    other_split = F.conv2d(F.pad(T, (6, 5, 6, 5)), readout.weight, readout.bias)
    assert not torch.allclose(logits, other_split)
    assert torch.equal(readout.attention(T), torch.sigmoid(logits))


def test_readout_cell_sees_cells_i_minus_5_to_i_plus_6():
    readout = AttentionReadout(3, 12, generator=torch.Generator().manual_seed(2))
    T = torch.zeros(1, 3, 21, 29)
    p, q, m = 10, 14, 1
    T[0, m, p, q] = 1.0
    out = readout(T)[0, 0].detach()
    w, b = readout.weight.detach()[0, m], readout.bias.detach()[0]
    for i in range(21):
        for j in range(29):
            u, v = p - i + 5, q - j + 5  # output (i, j) reads input (i + u - 5, j + v - 5)
            want = b + w[u, v] if (0 <= u < 12 and 0 <= v < 12) else b
            assert torch.allclose(out[i, j], want), (i, j)


def test_readout_init_is_pytorch_default_and_seedable():
    torch.manual_seed(3)
    reference = torch.nn.Conv2d(64, 1, 12)
    torch.manual_seed(3)
    readout = AttentionReadout()
    assert torch.equal(readout.weight, reference.weight) and torch.equal(readout.bias, reference.bias)
    a = AttentionReadout(generator=torch.Generator().manual_seed(4))
    b = AttentionReadout(generator=torch.Generator().manual_seed(4))
    assert torch.equal(a.weight, b.weight) and torch.equal(a.bias, b.bias)
    assert a.weight.requires_grad and a.bias.requires_grad


def test_parameter_memory_is_the_papers_514_kb():
    net = ConvDLBP(error_layer=False, generator=torch.Generator().manual_seed(0))
    readout = AttentionReadout()
    assert readout.parameter_count() == 64 * 12 * 12 + 1 == 9217
    assert net.parameter_count() + readout.parameter_count() == 128_513
    tensors = [net.phi, net.w_tilde, readout.weight, readout.bias]
    assert sum(t.numel() * t.element_size() for t in tensors) == 514_052


def _readout_run(readout, x0, threads):
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        x = x0.clone().requires_grad_(True)
        readout.zero_grad()
        y = readout(x)
        (y * torch.linspace(-1, 1, y.numel()).reshape_as(y)).sum().backward()
        return y.detach(), x.grad.clone(), readout.weight.grad.clone(), readout.bias.grad.clone()
    finally:
        torch.set_num_threads(previous)


def test_readout_gradients_do_not_depend_on_the_thread_count_and_match_float64():
    # oneDNN's backward-data kernel gave other bits at 1 and 2 threads on an AVX2 CPU (AMD EPYC):
    # the gradient for T* is a forward convolution instead; Psi's and b's are autograd's own call
    g = torch.Generator().manual_seed(0)
    readout = AttentionReadout(64, 12, generator=g)
    x0 = torch.randn(1, 64, 21, 29, generator=g)
    one, two = _readout_run(readout, x0, 1), _readout_run(readout, x0, 2)
    for name, a, b in zip(("logits", "dT", "dPsi", "db"), one, two):
        assert torch.equal(a, b), name
    w = readout.weight.detach().clone().requires_grad_(True)
    b = readout.bias.detach().clone().requires_grad_(True)
    x = x0.clone().requires_grad_(True)
    y = F.conv2d(F.pad(x, (5, 6, 5, 6)), w, b)
    (y * torch.linspace(-1, 1, y.numel()).reshape_as(y)).sum().backward()
    assert torch.equal(one[0], y.detach()) and torch.equal(one[2], w.grad) and torch.equal(one[3], b.grad)
    xd = x0.double().requires_grad_(True)
    yd = F.conv2d(F.pad(xd, (5, 6, 5, 6)), w.detach().double(), b.detach().double())
    (yd * torch.linspace(-1, 1, yd.numel(), dtype=torch.float64).reshape_as(yd)).sum().backward()
    assert (one[1].double() - xd.grad).abs().max() < 1e-6 * xd.grad.abs().max()


@pytest.mark.parametrize("shape", [(5, 1), (4, 7), (1, 3)])
def test_a_rectangular_readout_is_a_same_padded_conv_of_height_by_width_with_exact_gradients(shape):
    kh, kw = shape
    g = torch.Generator().manual_seed(3)
    readout = AttentionReadout(8, shape, generator=g)
    assert readout.weight.shape == (1, 8, kh, kw) and readout.kernel_size == shape
    bound = 1.0 / (8 * kh * kw) ** 0.5  # nn.Conv2d's default initialisation for this shape
    assert readout.weight.abs().max() <= bound and readout.bias.abs().max() <= bound
    x0 = torch.randn(2, 8, 13, 17, generator=g)
    x = x0.clone().requires_grad_(True)
    y = readout(x)
    assert y.shape == (2, 1, 13, 17)
    w = readout.weight.detach().double().requires_grad_(True)
    xd = x0.double().requires_grad_(True)
    yd = F.conv2d(xd, w, readout.bias.detach().double(), padding="same")  # torch's own split per dimension
    torch.testing.assert_close(y.double(), yd, rtol=1e-5, atol=1e-6)
    probe = torch.linspace(-1, 1, y.numel()).reshape_as(y)
    (y * probe).sum().backward()
    (yd * probe.double()).sum().backward()
    torch.testing.assert_close(x.grad.double(), xd.grad, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(readout.weight.grad.double(), w.grad, rtol=1e-5, atol=1e-5)


def test_a_square_pair_is_the_square_kernel_and_bad_shapes_are_one_line():
    a = AttentionReadout(4, 5, generator=torch.Generator().manual_seed(0))
    b = AttentionReadout(4, [5, 5], generator=torch.Generator().manual_seed(0))
    assert b.kernel_size == 5 and b.padding == a.padding and torch.equal(a.weight, b.weight)
    for bad in (0, (5, 0), (5, 2, 1), "5", 2.5, (True, 3)):
        with pytest.raises(ValueError, match="AttentionReadout: expected kernel_size to be a positive int r or"):
            AttentionReadout(4, bad)


def test_readout_refuses_the_wrong_channel_count():
    with pytest.raises(
        ValueError, match=r"AttentionReadout: expected T\* of shape \[B, M = 64, D_x, D_y\], got \[64, 21, 29\]"
    ):
        AttentionReadout()(torch.zeros(64, 21, 29))


# ----------------------------------------------------------------------------------------- focal loss
def _hand_maps():
    """Two 3 x 4 maps: 3 ones / 9 zeros (f_m = 6: w_1 = 6/3 = 2, w_0 = 6/9 = 2/3) and all zeros (w = 1)."""
    target = torch.zeros(2, 1, 3, 4)
    target[0, 0, 0, 1] = target[0, 0, 1, 1] = target[0, 0, 1, 2] = 1.0
    weights = torch.full((2, 1, 3, 4), 2 / 3)
    weights[0, 0, 0, 1] = weights[0, 0, 1, 1] = weights[0, 0, 1, 2] = 2.0
    weights[1] = 1.0
    return target, weights


def test_median_frequency_weights_hand_computed():
    target, weights = _hand_maps()
    torch.testing.assert_close(median_frequency_weights(target), weights)
    torch.testing.assert_close(median_frequency_weights(target.bool()), weights)
    assert torch.equal(median_frequency_weights(torch.ones(5, 7)), torch.ones(5, 7))  # one class only


@pytest.mark.parametrize("gamma", [0.5, 2.0])
def test_focal_loss_equals_torchvision_times_weights(gamma):
    target, weights = _hand_maps()
    logits = torch.randn(2, 1, 3, 4, generator=torch.Generator().manual_seed(5)) * 3
    reference = torchvision.ops.sigmoid_focal_loss(logits, target, alpha=-1, gamma=gamma, reduction="none") * weights
    w = median_frequency_weights(target)
    torch.testing.assert_close(focal_loss(logits, target, gamma, w, reduction="none"), reference)
    torch.testing.assert_close(focal_loss(logits, target, gamma, w, reduction="sum"), reference.sum())
    # sum of the weights: 12 per map (3 * 2 + 9 * 2/3, and 12 * 1)
    torch.testing.assert_close(focal_loss(logits, target, gamma, w), reference.sum() / 24)
    unweighted = torchvision.ops.sigmoid_focal_loss(logits, target, alpha=-1, gamma=gamma, reduction="mean")
    torch.testing.assert_close(focal_loss(logits, target, gamma), unweighted)


def test_focal_loss_with_gamma_zero_is_weighted_bce():
    target, weights = _hand_maps()
    logits = torch.randn(2, 1, 3, 4, generator=torch.Generator().manual_seed(6))
    bce = F.binary_cross_entropy_with_logits(logits, target, weight=weights, reduction="sum") / weights.sum()
    torch.testing.assert_close(focal_loss(logits, target, gamma=0.0, weights=weights), bce)


def test_focal_loss_is_finite_with_finite_gradients_at_extreme_logits():
    logits = torch.tensor([50.0, -50.0, 50.0, -50.0], requires_grad=True)
    target = torch.tensor([1.0, 1.0, 0.0, 0.0])
    loss = focal_loss(logits, target, gamma=0.5, reduction="none")
    # confident and right: ~0; confident and wrong: -log sigmoid(-50) = 50 (times (1 - p)^gamma = 1)
    torch.testing.assert_close(loss.detach(), torch.tensor([0.0, 50.0, 50.0, 0.0]), atol=1e-20, rtol=1e-6)
    loss.sum().backward()
    assert torch.isfinite(logits.grad).all()
    torch.testing.assert_close(logits.grad, torch.tensor([0.0, -1.0, 1.0, 0.0]), atol=1e-6, rtol=1e-6)


def test_focal_loss_refuses_bad_inputs():
    target, _ = _hand_maps()
    logits = torch.zeros(2, 1, 3, 4)
    with pytest.raises(ValueError, match=r"focal_loss: expected a binary target .* \(e.g. 0.5\)"):
        focal_loss(logits, torch.full((2, 1, 3, 4), 0.5))
    with pytest.raises(ValueError, match=r"focal_loss: expected target of the logits' shape \[2, 1, 3, 4\]"):
        focal_loss(logits, target[0])
    with pytest.raises(ValueError, match="focal_loss: expected reduction 'none', 'sum' or 'weighted_mean'"):
        focal_loss(logits, target, reduction="mean")
    with pytest.raises(ValueError, match="focal_loss: expected a finite gamma >= 0"):
        focal_loss(logits, target, gamma=-1.0)


# ----------------------------------------------------------------------------------------- v = dL/dT
def test_gradient_wrt_rates_matches_central_differences():
    """v = dL/dT through channel_normalize -> scaler (frozen) -> readout -> weighted-mean focal loss, float64."""
    g = torch.Generator().manual_seed(7)
    B, M, Dx, Dy = 1, 4, 6, 7
    # rate-window values: multiples of 1/20, signed, with zeros and one silent position
    T = torch.randint(-6, 7, (B, M, Dx, Dy), generator=g).to(torch.float64) / 20
    T[0, :, 2, 3] = 0.0
    scaler = OnlineStandardScaler(M)
    for _ in range(3):
        scaler(channel_normalize(torch.randint(-6, 7, (B, M, Dx, Dy), generator=g).to(torch.float64) / 20))
    scaler.adapting = False
    readout = AttentionReadout(M, 4, generator=g).double()
    target = torch.zeros(B, 1, Dx, Dy, dtype=torch.float64)
    target[..., 1:4, 2:5] = 1.0
    weights = median_frequency_weights(target)

    def loss_of(rates):
        return focal_loss(readout(scaler(channel_normalize(rates))), target, 0.5, weights)

    rates = T.clone().requires_grad_()
    (autograd,) = torch.autograd.grad(loss_of(rates), rates)
    h = 1e-6
    numeric = torch.zeros_like(T)
    with torch.no_grad():
        for idx in np.ndindex(*T.shape):
            plus, minus = T.clone(), T.clone()
            plus[idx] += h
            minus[idx] -= h
            numeric[idx] = (loss_of(plus) - loss_of(minus)) / (2 * h)
    scale = numeric.abs().max()
    assert scale > 1e-3  # the check is not vacuous
    assert (autograd - numeric).abs().max() <= 1e-6 * scale
    assert torch.equal(autograd[0, :, 2, 3], torch.zeros(M, dtype=torch.float64))  # silent position
