"""LIF / push-pull LIF / PSC dynamics against their equations (eqs. liff, inee)."""

import math

import pytest
import torch

from snn_cl.nn import LIF, PSC, LIFParameters, LIFpp, PSCParameters
from snn_cl.nn.functional import (
    LIFState,
    PSCState,
    lif_interspike_steps,
    lif_pp_initial_state,
    lif_pp_step,
    lif_pp_step_,
    lif_step,
    psc_step,
)

pytestmark = pytest.mark.usefixtures("one_thread")


def _spike_times(current: float, n_steps: int, p=LIFParameters()):
    state = LIFState(torch.zeros(1, dtype=torch.float64))
    times = []
    j = torch.full((1,), current, dtype=torch.float64)
    for k in range(n_steps):
        z, state = lif_step(j, state, p)
        if z.item():
            times.append(k)
    return times


@pytest.mark.parametrize("current", [0.16, 0.2, 0.35, 1.0, 2.5])
def test_lif_interspike_interval_matches_euler_closed_form(current):
    p = LIFParameters()
    isi = lif_interspike_steps(current, p)
    # closed form of V[k] = J (1 - (1 - dt/tau)^k) reaching mu
    expected = math.ceil(math.log(1 - p.v_th / current) / math.log(1 - p.dt / p.tau_mem))
    assert isi == expected
    times = _spike_times(current, 400, p)
    assert len(times) >= 3
    gaps = {b - a for a, b in zip(times, times[1:])}
    assert gaps == {expected}
    assert times[0] == expected - 1  # first spike after `expected` updates from rest


def test_lif_paper_values_numbers():
    # mu = 0.15, dt/tau = 1/14: J = 0.2 -> ceil(18.7) = 19 steps, J = 2.1 and above -> every step
    assert lif_interspike_steps(0.2) == 19
    assert lif_interspike_steps(2.2) == 1


def test_lif_no_spike_below_threshold():
    assert _spike_times(0.9 * 0.15, 5000) == []
    assert math.isinf(lif_interspike_steps(0.15))


def test_lif_pp_is_antisymmetric():
    g = torch.Generator().manual_seed(0)
    p = LIFParameters()
    j = torch.randn(300, 50, generator=g) * 0.5
    s1, s2 = lif_pp_initial_state((50,)), lif_pp_initial_state((50,))
    total = 0
    for k in range(300):
        z1, s1 = lif_pp_step(j[k], s1, p)
        z2, s2 = lif_pp_step(-j[k], s2, p)
        assert torch.equal(z2, -z1)
        total += int(z1.abs().sum())
    assert total > 100
    assert set(torch.unique(z1).tolist()) <= {-1.0, 0.0, 1.0}


def test_inplace_lif_pp_equals_functional_bit_for_bit():
    g = torch.Generator().manual_seed(1)
    p = LIFParameters()
    state = lif_pp_initial_state((200,))
    v_pos, u = torch.zeros(200), torch.zeros(200)
    for k in range(200):
        j = torch.randn(200, generator=g)
        z, state = lif_pp_step(j, state, p)
        zp, zn = lif_pp_step_(j, v_pos, u, p.alpha, p.v_th)
        assert torch.equal(z, zp.float() - zn.float())
        assert torch.equal(v_pos, state.v_pos) and torch.equal(-u, state.v_neg)


def test_psc_impulse_response_matches_kernel():
    p = PSCParameters()
    n = 12
    x = torch.zeros(n, dtype=torch.float64)
    x[0] = 1.0
    state = PSCState(torch.zeros((), dtype=torch.float64))
    out = []
    for k in range(n):
        i, state = psc_step(x[k], state, p)
        out.append(i.item())
    expected = [math.exp(-k * p.dt / p.tau_syn) * (1 - math.exp(-p.dt / p.tau_syn)) / p.dt for k in range(n)]
    assert out == pytest.approx(expected, rel=1e-12)
    # the kernel averaged over each step: (1/dt) * int_{k dt}^{(k+1) dt} (1/tau) e^{-t/tau} dt
    avg = [(math.exp(-k * p.dt / p.tau_syn) - math.exp(-(k + 1) * p.dt / p.tau_syn)) / p.dt for k in range(n)]
    assert out == pytest.approx(avg, rel=1e-12)
    assert torch.allclose(p.kernel(n), torch.tensor(expected, dtype=torch.float64))
    # unit area: the current of a rate-r train has mean r (Hz)
    assert sum(expected) * p.dt == pytest.approx(1.0 - math.exp(-n * p.dt / p.tau_syn), rel=1e-12)


def test_psc_rate_estimate_in_hz():
    p = PSCParameters()
    mod = PSC(p)
    period = 4  # one spike every 4 steps = 50 Hz
    acc = 0.0
    for k in range(4000):
        i = mod(torch.tensor([1.0 if k % period == 0 else 0.0]))
        if k >= 1000:
            acc += i.item()
    assert acc / 3000 == pytest.approx(1.0 / (period * p.dt), rel=1e-3)


def test_modules_match_functional_and_reset():
    g = torch.Generator().manual_seed(2)
    j = torch.rand(50, 3, 7, generator=g) * 0.6 - 0.1
    lif, lifpp = LIF(), LIFpp()
    state = LIFState(torch.zeros(3, 7))
    for k in range(50):
        z, state = lif_step(j[k], state, LIFParameters())
        assert torch.equal(lif(j[k]), z)
        lifpp(j[k])
    assert torch.equal(lif.v, state.v)
    saved = lifpp.state_dict()
    fresh = LIFpp()
    fresh.load_state_dict(saved)
    assert torch.equal(fresh(j[0]), lifpp(j[0]))
    lif.reset_state()
    assert float(lif.v.abs().sum()) == 0.0


def test_batched_thresholds_sweep():
    # a [B, 1] threshold tensor sweeps mu over the batch in one call
    p = LIFParameters(v_th=torch.tensor([[0.15], [0.3]]))
    state = LIFState(torch.zeros(2, 1))
    counts = torch.zeros(2, 1)
    for _ in range(200):
        z, state = lif_step(torch.full((2, 1), 0.5), state, p)
        counts += z
    assert counts[0, 0] == 200 // lif_interspike_steps(0.5)
    assert counts[1, 0] == 200 // lif_interspike_steps(0.5, LIFParameters(v_th=0.3))


@pytest.mark.parametrize(
    "kwargs, word", [({"tau_mem": -1.0}, "tau_mem"), ({"v_th": 0.0}, "v_th"), ({"dt": 0.1}, "dt <= tau_mem")]
)
def test_lif_parameters_validated(kwargs, word):
    with pytest.raises(ValueError, match=word):
        LIFParameters(**kwargs)


def test_psc_parameters_validated():
    with pytest.raises(ValueError, match="tau_syn"):
        PSCParameters(tau_syn=0.0)
