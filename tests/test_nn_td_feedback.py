"""Task-driven feedback synapse (eqs. epsig, firstlololffff, stdprew1): E[dPhi] = -lambda_s eta_2 K s v^T."""

import pytest
import torch
import torch.nn.functional as F

from snn_cl.nn import ConvDLBP, STDPParameters, TDFeedbackSynapse
from snn_cl.nn.functional import lif_interspike_steps

pytestmark = pytest.mark.usefixtures("one_thread")


def _net():
    return ConvDLBP(12, 12, 1, 6, 3, 4, batch_size=2, error_layer=False, generator=torch.Generator().manual_seed(0))


def test_td_update_follows_minus_s_v_transpose():
    net = _net()
    td = TDFeedbackSynapse(net, strength=0.8)
    g = torch.Generator().manual_seed(1)
    x = torch.arange(12, dtype=torch.float32)
    pixel_rate = (20.0 + 60.0 * x / 11.0).expand(12, 12)  # Hz, grows along x
    v = torch.zeros(2, 4, 3, 3)
    v[:, 1] = 0.5  # only coding channel 1 gets feedback
    phi0 = net.phi.clone()
    T = 3000
    for _ in range(T):
        s = torch.rand(2, 1, 12, 12, generator=g) < pixel_rate * net.dt
        net(s)
        u = td(v)
    dphi = net.phi - phi0
    # channels without feedback are untouched
    assert torch.equal(dphi[:, [0, 2, 3]], torch.zeros(36, 3))
    assert set(torch.unique(u).tolist()) <= {0.0, 1.0}
    # prediction from the rate form: -lambda_s eta_2 K_dt dt * mean_patches(r_s[n]) * r_u * T
    p = STDPParameters()
    r_u = 1.0 / (lif_interspike_steps(0.5) * net.dt)
    mean_patch_rate = F.unfold(pixel_rate.view(1, 1, 12, 12), 6, stride=3).mean(dim=2).view(36)
    expected = -0.8 * p.eta * p.window_integral() * net.dt * mean_patch_rate * r_u * T
    assert torch.allclose(dphi[:, 1], expected, rtol=0.1)
    corr = torch.corrcoef(torch.stack([dphi[:, 1], expected]))[0, 1]
    assert corr > 0.9


def test_td_disabled_produces_spikes_but_leaves_phi():
    net = _net()
    td = TDFeedbackSynapse(net, enabled=False)
    phi0 = net.phi.clone()
    total = 0.0
    for _ in range(48):
        net(torch.ones(2, 1, 12, 12, dtype=torch.bool))
        total += float(td(torch.full((2, 9, 4), -1.0)).sum())
    assert torch.equal(net.phi, phi0)
    assert total == -48 * 2 * 9 * 4 / lif_interspike_steps(1.0)  # u = LIF_pp{v}: negative v, negative spikes


def test_td_refuses_badly_shaped_v():
    net = _net()
    with pytest.raises(ValueError, match=r"expected v of shape \[B, M, D_x, D_y\] = \[2, 4, 3, 3\]"):
        TDFeedbackSynapse(net)(torch.zeros(2, 4, 4, 4))


def test_fused_td_synapse_is_bit_identical_to_eager():
    from snn_cl.nn import backend

    if not backend.available():
        pytest.skip("the C++ kernels cannot be built here (no compiler)")
    g = torch.Generator().manual_seed(3)
    v = torch.randn(2, 4, 3, 3, generator=g)
    nets = [
        ConvDLBP(
            12,
            12,
            1,
            6,
            3,
            4,
            batch_size=2,
            error_layer=False,
            init_std=0.3,
            fused=fused,
            generator=torch.Generator().manual_seed(0),
        )
        for fused in (False, True)
    ]
    tds = [TDFeedbackSynapse(net, strength=0.8, weight_decay=0.002) for net in nets]
    spikes = 0.0
    for k in range(80):
        s = torch.rand(2, 1, 12, 12, generator=g) < 0.2
        tds[0].enabled = tds[1].enabled = (k % 10) < 7  # both branches: learning and pruned
        outs = [td(v * (1 + k % 3)) for net, td in zip(nets, tds) if net(s) is not None]
        assert torch.equal(outs[0], outs[1])
        spikes += float(outs[0].abs().sum())
    assert spikes > 0
    assert torch.equal(nets[0].phi, nets[1].phi)
    for key, value in tds[0].state_dict().items():
        assert torch.equal(value, tds[1].state_dict()[key]), key
