"""ConvDLBP network: sizes, memory, sparse paths vs dense references, Lasso reading, stop/resume."""

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from sklearn.linear_model import Lasso

from snn_cl.nn import ConvDLBP, LIFParameters, TDFeedbackSynapse, conv_dlbp, patch_grid

pytestmark = pytest.mark.usefixtures("one_thread")


def test_paper_configuration_sizes_memory_and_one_step():
    net = conv_dlbp()
    assert net.grid == (21, 29) and patch_grid(130, 173, 30, 5) == (21, 29)
    assert net.n_patches == 609 and net.n_inputs == 1800
    assert net.phi.shape == (1800, 64) and net.w_tilde.shape == (64, 64)
    # the paper's 514 KB: Phi 64*2*30*30 = 115,200 + W 64*64 = 4,096
    assert net.parameter_count() == 119_296
    assert sum(p.numel() for p in net.parameters()) == 119_296
    assert all(not p.requires_grad for p in net.parameters())
    assert float(net.phi.std()) == pytest.approx(0.01, rel=0.02)
    g = torch.Generator().manual_seed(0)
    out = net(torch.rand(1, 2, 130, 173, generator=g) < 0.03)
    assert out.shape == (1, 64, 21, 29)
    assert out.grad_fn is None and not out.requires_grad
    assert set(torch.unique(out).tolist()) <= {-1.0, 0.0, 1.0}


def _small(**kw):
    args = dict(height=20, width=24, in_channels=2, kernel_size=10, stride=5, n_kernels=8, batch_size=2)
    args.update(kw)
    return ConvDLBP(**args, generator=torch.Generator().manual_seed(7))


def test_sparse_input_path_equals_dense_convolution():
    net = _small(init_std=0.3)
    g = torch.Generator().manual_seed(1)
    s = torch.rand(2, 2, 20, 24, generator=g) < 0.1
    net(s)
    weight = net.phi.t().reshape(8, 2, 10, 10)
    dense = F.conv2d(s.float(), weight, stride=5)  # [B, M, Dx, Dy]
    expected = net.psc_params.gain * net.eta1 * dense.permute(0, 2, 3, 1).reshape(2, -1, 8)
    assert torch.allclose(net.input_current, expected, atol=1e-5)
    # the patch-wise input is F.unfold of the frame
    unf = F.unfold(s.float(), 10, stride=5).transpose(1, 2)
    assert torch.equal(net.patch_input(), unf)


def test_error_current_is_psc_of_phi_c_minus_s():
    net = _small(init_std=0.5)
    g = torch.Generator().manual_seed(2)
    gain, beta, q = net.psc_params.gain, net.psc_params.decay, net.spike_charge
    expected = torch.zeros(2, net.n_patches, net.n_inputs)
    for _ in range(6):
        s = torch.rand(2, 2, 20, 24, generator=g) < 0.2
        net(s)
        drive = q * net.coding_spikes @ net.phi.t() - net.patch_input()
        expected = beta * expected + gain * drive
        assert torch.allclose(net.error_current, expected, atol=1e-4)
    assert float(net.coding_spikes.abs().sum()) > 0


def test_lateral_exact_mode_tracks_phi():
    net = _small()
    with torch.no_grad():
        net.phi.mul_(2.0)
    net(torch.zeros(2, 2, 20, 24, dtype=torch.bool))
    assert torch.allclose(net.w_tilde, net.phi.t() @ net.phi, atol=1e-6)
    assert torch.allclose(net.lateral_weights, net.eta1 * net.phi.t() @ net.phi - torch.eye(8), atol=1e-6)


def _code_rates(input_kind: str, T: int = 3000):
    """One patch covering an 8x8 single-channel frame, fixed unit-norm random dictionary, exact W~."""
    g = torch.Generator().manual_seed(1)
    N, M = 64, 32
    phi = torch.randn(N, M, generator=g)
    phi /= phi.norm(dim=0, keepdim=True)
    code = torch.zeros(M)
    code[torch.randperm(M, generator=g)[:5]] = torch.rand(5, generator=g) + 0.5
    rates = (phi @ code).clamp(min=0)
    rates = rates / rates.max() * 100.0  # Hz
    # units: mu = 15 makes one coding spike/s decode to q = tau_m mu = 1.05 (input in Hz); LIF dynamics
    # are invariant under scaling J and mu together, so this is the paper's mu with a 100x dictionary
    net = ConvDLBP(8, 8, 1, 8, 1, M, eta1=0.2, lif=LIFParameters(v_th=15.0), dictionary=phi, error_layer=False)
    dt, burn = net.dt, T // 5
    phase = torch.zeros(N)
    count = torch.zeros(M)
    for k in range(T):
        if input_kind == "rate":  # regular spike trains at the given rates
            phase += rates * dt
            s = phase >= 1
            phase[s] -= 1
        else:  # Bernoulli spikes with p = rate * dt
            s = torch.rand(N, generator=g) < rates * dt
        net(s.view(1, 1, 8, 8))
        if k >= burn:
            count += net.coding_spikes.view(M)
    return phi.double().numpy(), rates.double().numpy(), (count / ((T - burn) * dt)).double().numpy()


@pytest.mark.parametrize("input_kind", ["rate", "bernoulli"])
def test_coding_rates_match_sklearn_lasso(input_kind):
    phi, s, rates = _code_rates(input_kind)
    best, best_nnz = -1.0, 0
    for alpha in np.logspace(-3, 1, 40) * s.std():
        w = Lasso(alpha=alpha, fit_intercept=False, max_iter=50_000).fit(phi, s).coef_
        if np.count_nonzero(w) == 0:
            continue
        corr = np.corrcoef(w, rates)[0, 1]
        if corr > best:
            best, best_nnz = corr, np.count_nonzero(w)
    assert best >= 0.95
    assert best_nnz >= 4  # not a trivial one-atom solution


def test_stop_resume_is_bit_identical():
    def build():
        net = _small(init_std=0.3)
        net.add_phi_stdp("trace", negative=True, strength=0.2)
        return net

    g = torch.Generator().manual_seed(3)
    # 80 steps: the run crosses the step-64 flush of tiny state values (functional/numerics.py)
    steps = [torch.rand(2, 2, 20, 24, generator=g) < 0.15 for _ in range(80)]
    v = torch.randn(2, 8, 3, 3, generator=g) * 0.5

    straight = build()
    td = TDFeedbackSynapse(straight, strength=0.8)
    out_straight = []
    for s in steps:
        out_straight.append(straight(s).clone())
        td(v)

    first = build()
    td1 = TDFeedbackSynapse(first, strength=0.8)
    for s in steps[:50]:
        first(s)
        td1(v)
    saved = copy.deepcopy(first.state_dict())
    saved_td = copy.deepcopy(td1.state_dict())
    resumed = build()
    resumed.load_state_dict(saved)
    td2 = TDFeedbackSynapse(resumed, strength=0.8)
    td2.load_state_dict(saved_td)
    out_resumed = [resumed(s).clone() for s in steps[50:51]]
    td2(v)
    for s in steps[51:]:
        out_resumed.append(resumed(s).clone())
        td2(v)
    assert len(out_resumed) == 30
    for a, b in zip(out_straight[50:], out_resumed):
        assert torch.equal(a, b)
    for key, value in straight.state_dict().items():
        assert torch.equal(value, resumed.state_dict()[key]), key
    assert int(resumed.step) == 80
    assert float((straight.phi - build().phi).abs().max()) > 0  # learning happened


def test_reset_state_returns_to_rest():
    net = _small(init_std=0.3)
    net.add_phi_stdp()
    g = torch.Generator().manual_seed(4)
    for _ in range(3):
        net(torch.rand(2, 2, 20, 24, generator=g) < 0.2)
    net.reset_state()
    assert int(net.step) == 0 and float(net.error_current.abs().sum()) == 0.0
    assert float(net.plasticity["phi_stdp"].pre_trace.abs().sum()) == 0.0


@pytest.mark.parametrize(
    "bad, message",
    [
        (torch.zeros(1, 2, 20, 24), r"shape \[B, C, H, W\] = \[2, 2, 20, 24\], got \[1, 2, 20, 24\]"),
        (torch.full((2, 2, 20, 24), 0.5), "binary input spikes"),
        (np.zeros((2, 2, 20, 24)), "torch.Tensor"),
    ],
)
def test_bad_input_refused_with_clear_message(bad, message):
    with pytest.raises(ValueError, match=message):
        _small()(bad)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"kernel_size": 30}, "kernel_size <= min"),
        ({"stride": 0}, "stride to be a positive int"),
        ({"lateral": "magic"}, "lateral 'exact' or 'learned'"),
        ({"spike_charge": "volts"}, "spike_charge"),
        ({"dictionary": torch.zeros(3, 3)}, r"dictionary of shape \(200, 8\)"),
    ],
)
def test_bad_configuration_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        _small(**kwargs)


def test_batch_streams_are_independent_without_learning():
    g = torch.Generator().manual_seed(5)
    frames = [torch.rand(2, 2, 20, 24, generator=g) < 0.15 for _ in range(25)]
    batched = _small(init_std=0.3)
    singles = [_small(init_std=0.3, batch_size=1) for _ in range(2)]
    for s in frames:
        out = batched(s)
        for b, net in enumerate(singles):
            assert torch.equal(net(s[b : b + 1])[0], out[b])
    assert float(batched.coding_spikes.abs().sum()) > 0


def test_run_returns_int8_spike_history():
    net = _small(init_std=0.3)
    g = torch.Generator().manual_seed(6)
    history = net.run(torch.rand(5, 2, 2, 20, 24, generator=g) < 0.2)
    assert history.shape == (5, 2, net.n_patches, 8) and history.dtype == torch.int8
    assert torch.equal(history[-1].float(), net.coding_spikes)


def test_fused_error_layer_is_bit_identical_to_eager():
    from snn_cl.nn import backend

    if not backend.available():
        pytest.skip("the fused C++ kernel cannot be built here (no compiler)")
    g = torch.Generator().manual_seed(9)
    frames = [torch.rand(2, 2, 20, 24, generator=g) < 0.15 for _ in range(25)]
    eager, fused = _small(init_std=0.3, fused=False), _small(init_std=0.3)
    assert fused.fused and not eager.fused  # fused is the default
    for net in (eager, fused):
        net.add_phi_stdp()
    for s in frames:
        assert torch.equal(eager(s), fused(s))
        assert torch.equal(eager.input_pairs, fused.input_pairs)  # C++ counting sort = numpy's sort
        assert torch.equal(eager.error_spikes, fused.error_spikes)
    assert float(eager.error_spikes.abs().sum()) > 0
    for key, value in eager.state_dict().items():
        assert torch.equal(value, fused.state_dict()[key]), key


def test_with_the_eager_backend_the_default_runs_the_eager_kernels():
    # what the layers do where the C++ kernels cannot be built (tested with no compiler in
    # tests/test_speed_paths.py) or are turned off by snn_cl.nn.backend.use("eager") / SNN_CL_KERNELS
    from snn_cl.nn import backend

    g = torch.Generator().manual_seed(10)
    frames = [torch.rand(2, 2, 20, 24, generator=g) < 0.15 for _ in range(10)]
    eager = _small(init_std=0.3, fused=False)
    fallback = _small(init_std=0.3)
    with backend.use("eager"):
        assert backend.kernels(fallback, "exact", frames[0]) is None
        for s in frames:
            assert torch.equal(eager(s), fallback(s))
            assert torch.equal(eager.error_spikes, fallback.error_spikes)


def _subnormal_state_after_silence(silent_steps):
    net = _small(init_std=0.3)
    net.add_phi_stdp()
    g = torch.Generator().manual_seed(11)
    for _ in range(10):
        net(torch.rand(2, 2, 20, 24, generator=g) < 0.3)
    for _ in range(silent_steps):
        net(torch.zeros(2, 2, 20, 24, dtype=torch.bool))
    smallest_normal = torch.finfo(torch.float32).tiny
    return sum(
        int(((t != 0) & (t.abs() < smallest_normal)).sum()) for t in net.state_dict().values() if t.is_floating_point()
    )


def test_silent_state_never_becomes_subnormal(monkeypatch):
    from snn_cl.nn import dlbp, plasticity
    from snn_cl.nn.functional.numerics import TINY, flush_tiny_

    t = torch.tensor([1e-20, -1e-20, 1e-17, -0.15, 0.0, 3e-39])
    flush_tiny_(t)
    assert t.tolist() == [0.0, 0.0, pytest.approx(1e-17), pytest.approx(-0.15), 0.0, 0.0]
    assert TINY == 2.0**-60
    # after 190 silent steps the error current (x 0.61 per step) sits in the subnormal range ...
    assert _subnormal_state_after_silence(190) == 0
    # ... as the control without the periodic flush shows
    monkeypatch.setattr(dlbp, "FLUSH_EVERY", 10**9)
    monkeypatch.setattr(plasticity, "FLUSH_EVERY", 10**9)
    assert _subnormal_state_after_silence(190) > 100


def test_reset_potential_other_than_zero_is_refused_not_ignored():
    # the in-place layer kernels reset to 0; a v_reset != 0 used to be dropped silently
    from snn_cl.nn import LIFParameters as LP

    with pytest.raises(ValueError, match="v_reset"):
        _small(lif=LP(v_reset=0.05))
    net = _small()
    with pytest.raises(ValueError, match="v_reset"):
        TDFeedbackSynapse(net, lif=LP(v_reset=0.05))


def test_rules_use_the_network_time_step():
    # a 1 ms network: the rate and lateral rules' PSC rate estimates must be in Hz at dt = 1 ms
    from snn_cl.nn import PSCParameters, STDPParameters

    lif, psc = LIFParameters(dt=0.001), PSCParameters(dt=0.001)
    net = _small(lif=lif, psc=psc, lateral="learned")
    rule = net.add_phi_stdp("rate", params=STDPParameters(dt=0.001))
    lateral = net.add_lateral_stdp()
    for f in (rule.rate_filter, lateral.rate_filter):
        assert f.dt == 0.001
        assert f.gain / (1 - f.decay) * 0.001 == pytest.approx(1.0)  # one spike per step -> 1000 Hz
    # STDP or TD parameters at another dt would give the wrong trace decays: refused, naming dt
    with pytest.raises(ValueError, match=r"dt = 0.005 .* dt = 0.001"):
        _small(lif=lif, psc=psc).add_phi_stdp("trace", params=STDPParameters())
    with pytest.raises(ValueError, match="dt"):
        TDFeedbackSynapse(net)
    TDFeedbackSynapse(net, lif=lif, params=STDPParameters(dt=0.001))


def test_subnormal_flush_changes_no_spike_and_no_weight(monkeypatch):
    # dropping tiny values must have a measured effect; here it is none
    from snn_cl.nn import dlbp, plasticity, td_feedback

    def run(flush_every):
        for module in (dlbp, plasticity, td_feedback):
            monkeypatch.setattr(module, "FLUSH_EVERY", flush_every)
        g = torch.Generator().manual_seed(12)
        net = _small(init_std=0.3)
        net.add_phi_stdp("trace", negative=True, strength=0.2)
        td = TDFeedbackSynapse(net, strength=0.8)
        v = torch.randn(2, 8, 3, 3, generator=g) * 0.3
        out = []
        for k in range(400):  # 100 active steps, 100 silent ones, ...
            density = 0.1 if (k // 100) % 2 == 0 else 0.0
            out.append(net(torch.rand(2, 2, 20, 24, generator=g) < density).clone())
            td(v)
        return torch.stack(out), net.phi.clone(), int(net.plasticity["phi_negative_stdp"].updates), net.error_current

    flushed, phi_flushed, n, current_flushed = run(64)
    exact, phi_exact, _, current_exact = run(10**9)
    assert n == 400 and float(flushed.abs().sum()) > 1000
    # the flush did act: after the last silent stretch the exact run holds tiny nonzero currents
    assert int((current_flushed != 0).sum()) < int((current_exact != 0).sum())
    assert torch.equal(flushed, exact) and torch.equal(phi_flushed, phi_exact)


def test_error_spikes_after_loading_an_earlier_state_into_a_used_network():
    # rolling a running network back to a checkpoint must not serve the old run's cached error spikes
    g = torch.Generator().manual_seed(13)
    frames = [torch.rand(2, 2, 20, 24, generator=g) < 0.2 for _ in range(4)]
    net = _small(init_std=0.5)
    net(frames[0])
    checkpoint = copy.deepcopy(net.state_dict())
    net(frames[1])
    _ = net.error_spikes  # cached for step 2 of the first run
    net.load_state_dict(checkpoint)  # back to step 1
    net(frames[2])  # a different step 2
    fresh = _small(init_std=0.5)
    fresh.load_state_dict(checkpoint)
    fresh(frames[2])
    assert float(fresh.error_spikes.abs().sum()) > 0
    assert torch.equal(net.error_spikes, fresh.error_spikes)
