"""STDP rules: pair window (eq. stdppp), rate approximation (eq. approx), negative STDP, hooks."""

import math

import pytest
import torch
from torch import nn

from snn_cl.nn import RateSTDP, STDPParameters, TraceSTDP
from snn_cl.nn.functional import STDPTraceState, spike_outer_sum, stdp_pair_window, stdp_trace_step

pytestmark = pytest.mark.usefixtures("one_thread")


class Synapses(nn.Module):
    """R rows of n_pre -> n_post synapses sharing one weight; spikes are set from outside."""

    def __init__(self, rows, n_pre, n_post):
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(n_post, n_pre), requires_grad=False)
        self.pre = torch.zeros(rows, n_pre)
        self.post = torch.zeros(rows, n_post)

    def forward(self, pre, post):
        self.pre, self.post = pre, post
        return post


def _rule(cls, module, **kw):
    params = STDPParameters(eta=1.0, weight_decay=0.0)
    return cls("weight", "pre", "post", params, **kw).attach(module)


@pytest.mark.parametrize("lag", [0, 1, 3, 7])
def test_single_pair_reproduces_window(lag):
    p = STDPParameters()
    for order in ("pre_first", "post_first"):
        syn = Synapses(1, 1, 1)
        _rule(TraceSTDP, syn)
        T = lag + 40
        pre = torch.zeros(T, 1, 1)
        post = torch.zeros(T, 1, 1)
        if order == "pre_first":
            pre[0] = 1
            post[lag] = 1
            expected = p.a_plus * math.exp(-lag * p.dt / p.tau_plus)
        else:
            if lag == 0:
                continue  # same step is the tau = 0 (potentiation) case above
            post[0] = 1
            pre[lag] = 1
            expected = -p.a_minus * math.exp(-lag * p.dt / p.tau_minus)
        for k in range(T):
            syn(pre[k], post[k])
        assert syn.weight.item() == pytest.approx(expected, rel=1e-6)
        delta_t = (lag if order == "pre_first" else -lag) * p.dt
        assert float(stdp_pair_window(delta_t, p)) == pytest.approx(expected, rel=1e-12)


def test_signed_spikes_multiply_signs():
    syn = Synapses(1, 1, 1)
    _rule(TraceSTDP, syn)
    syn(torch.tensor([[-1.0]]), torch.tensor([[0.0]]))
    syn(torch.tensor([[0.0]]), torch.tensor([[1.0]]))
    p = STDPParameters()
    assert syn.weight.item() == pytest.approx(-p.a_plus * math.exp(-p.dt / p.tau_plus), rel=1e-6)


def test_trace_rule_mean_matches_rate_approximation_for_poisson_trains():
    g = torch.Generator().manual_seed(0)
    rows, T, dt = 4000, 1500, 0.005
    r_pre, r_post = 40.0, 25.0
    trace_syn, rate_syn = Synapses(rows, 1, 1), Synapses(rows, 1, 1)
    _rule(TraceSTDP, trace_syn)
    _rule(RateSTDP, rate_syn)
    n_pre = n_post = 0.0
    for k in range(T):
        pre = (torch.rand(rows, 1, generator=g) < r_pre * dt).float()
        post = (torch.rand(rows, 1, generator=g) < r_post * dt).float()
        n_pre += float(pre.sum())
        n_post += float(post.sum())
        trace_syn(pre, post)
        rate_syn(pre, post)
    trace_dw, rate_dw = trace_syn.weight.item(), rate_syn.weight.item()
    assert rate_dw == pytest.approx(trace_dw, rel=0.05)
    # both match eq. approx with the window summed on the dt grid: K_dt * r_post * r_pre * dt per step
    p = STDPParameters()
    analytic = p.window_integral("discrete") * r_post * r_pre * dt * T
    assert trace_dw == pytest.approx(analytic, rel=0.05)
    # the continuous window integral A+tau+ - A-tau- is 32 % lower at dt = 5 ms (documented choice)
    assert p.window_integral("continuous") / p.window_integral("discrete") == pytest.approx(0.7557, abs=1e-3)


def test_negative_stdp_uses_a_over_100_and_opposite_sign():
    p = STDPParameters()
    assert p.negative().a_plus == pytest.approx(0.01) and p.negative().a_minus == pytest.approx(0.008)
    std, neg = Synapses(1, 1, 1), Synapses(1, 1, 1)
    _rule(TraceSTDP, std)
    _rule(TraceSTDP, neg, negative=True)
    for s in (std, neg):
        s(torch.tensor([[1.0]]), torch.tensor([[0.0]]))
        s(torch.tensor([[0.0]]), torch.tensor([[1.0]]))
    assert neg.weight.item() == pytest.approx(-std.weight.item() / 100, rel=1e-6)


def test_strength_weight_decay_enabled_and_mean_over_rows():
    syn = Synapses(4, 2, 3)
    rule = TraceSTDP("weight", "pre", "post", STDPParameters(eta=0.5, weight_decay=0.1), strength=0.2).attach(syn)
    with torch.no_grad():
        syn.weight.fill_(1.0)
    pre = torch.zeros(4, 2)
    pre[0, 1] = 1
    post = torch.zeros(4, 3)
    post[0, 2] = 1
    syn(pre, post)
    expected = torch.full((3, 2), 1.0 - 0.5 * 0.1)
    expected[2, 1] += 0.2 * 0.5 * 1.0 / 4  # A+ * 1 pair at tau = 0, mean over 4 rows
    assert torch.allclose(syn.weight, expected)
    rule.enabled = False
    before = syn.weight.clone()
    syn(pre, post)
    assert torch.equal(syn.weight, before)
    assert not syn.weight.requires_grad


def test_functional_trace_step_equals_rule():
    g = torch.Generator().manual_seed(3)
    syn = Synapses(6, 4, 5)
    _rule(TraceSTDP, syn)
    state = STDPTraceState(torch.zeros(6, 4), torch.zeros(6, 5))
    total = torch.zeros(5, 4)
    for _ in range(60):
        pre = torch.randint(-1, 2, (6, 4), generator=g).float()
        post = torch.randint(-1, 2, (6, 5), generator=g).float()
        dw, state = stdp_trace_step(pre, post, state)
        total += dw / 6
        syn(pre, post)
    assert torch.allclose(syn.weight, total, atol=1e-5)


def test_sparse_and_dense_outer_sum_agree():
    g = torch.Generator().manual_seed(4)
    spikes = torch.zeros(300, 40)
    mask = torch.rand(300, 40, generator=g) < 0.01
    spikes[mask] = torch.randint(0, 2, (int(mask.sum()),), generator=g).float() * 2 - 1
    dense = torch.randn(300, 70, generator=g)  # rows wider than the spike rows: sparse path eligible
    sparse_path = spike_outer_sum(spikes, dense, sparse_below=0.05)
    dense_path = spike_outer_sum(spikes, dense, sparse_below=0.0)
    assert torch.allclose(sparse_path, spikes.t() @ dense, atol=1e-5)
    assert torch.allclose(dense_path, spikes.t() @ dense, atol=1e-5)


def test_rule_validation_messages():
    with pytest.raises(ValueError, match="no tensor attribute 'nope'"):
        TraceSTDP("nope", "pre", "post").attach(Synapses(1, 1, 1))
    with pytest.raises(ValueError, match="eta"):
        STDPParameters(eta=-1.0)
    with pytest.raises(ValueError, match="direction"):
        TraceSTDP("weight", "pre", "post", direction=2)


def test_a_network_with_stdp_attached_moves_dtype_and_device_like_any_module():
    """``.to()`` / ``.double()`` recurse into the rules: a rule must not shadow ``nn.Module._apply``."""
    from snn_cl.nn import conv_dlbp

    net = conv_dlbp(height=20, width=24, kernel_size=10, stride=5, n_kernels=4)
    rule = net.add_phi_stdp("trace", negative=True, strength=0.2)
    net.double()
    assert net.phi.dtype == torch.float64
    assert all(b.dtype == torch.float64 for b in rule.buffers() if b.is_floating_point())
