"""Dictionary learning by STDP on patches from a planted sparse dictionary (bars), negative STDP, W~."""

import pytest
import torch

from snn_cl.nn import ConvDLBP, LIFParameters

pytestmark = pytest.mark.usefixtures("one_thread")


SIDE, BATCH, HOLD, DT = 6, 32, 40, 0.005


def _bars():
    k = 2 * SIDE
    atoms = torch.zeros(k, SIDE, SIDE)
    for i in range(SIDE):
        atoms[i, i, :] = 1
        atoms[SIDE + i, :, i] = 1
    atoms = atoms.view(k, -1).t()
    return atoms / atoms.norm(dim=0)


def _train(n_steps, *, negative=False, lateral="exact", seed=0, mode="trace"):
    """B streams of 1-patch 6x6 frames; each holds 2 random bars for 40 steps, Bernoulli spikes <= 80 Hz.

    Units as in the Lasso test (mu = 15, q = tau_m mu ~ 1: a coding rate in Hz decodes to ~the input
    rate it explains). Returns the relative reconstruction error of each 1000-step block
    ``|Phi x - r|^2 / |r|^2`` (x = decoded coding rates over the hold window), the net and the atoms.
    """
    g = torch.Generator().manual_seed(seed)
    atoms = _bars()
    k = atoms.shape[1]
    net = ConvDLBP(
        SIDE,
        SIDE,
        1,
        SIDE,
        1,
        k,
        eta1=0.2,
        lif=LIFParameters(v_th=15.0),
        init_std=0.3,
        batch_size=BATCH,
        lateral=lateral,
        generator=g,
    )
    net.add_phi_stdp(mode, negative=negative)
    if lateral == "learned":
        net.add_lateral_stdp()
    errors, num, den = [], 0.0, 0.0
    acc = torch.zeros(BATCH, k)
    rates = None  # set at step 0 (step % HOLD == 0), before its first use
    for step in range(n_steps):
        if step % HOLD == 0:
            if step:
                x = acc / (HOLD - 10) / DT * net.spike_charge
                num += float(((x @ net.phi.t() - rates) ** 2).sum())
                den += float((rates**2).sum())
            code = torch.zeros(BATCH, k)
            for b in range(BATCH):
                code[b, torch.randperm(k, generator=g)[:2]] = torch.rand(2, generator=g) * 0.5 + 0.5
            rates = code @ atoms.t() * (80.0 / float(atoms.max()))
            acc.zero_()
        s = torch.rand(BATCH, SIDE * SIDE, generator=g) < rates * DT
        net(s.view(BATCH, 1, SIDE, SIDE))
        if step % HOLD >= 10:
            acc += net.coding_spikes.view(BATCH, k)
        if (step + 1) % 1000 == 0:
            errors.append(num / den)
            num = den = 0.0
    return errors, net, atoms


def _best_cosines(phi, atoms):
    learned = phi / phi.norm(dim=0, keepdim=True)
    return (atoms.t() @ learned).abs().max(dim=1).values


def test_standard_stdp_descends_error_recovers_atoms_and_learned_lateral_tracks_phi():
    errors, net, atoms = _train(8000, lateral="learned")
    # steadily lower: every 1000-step block at most marginally above the previous, and far below the start
    assert all(b < a + 0.01 for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.35 * errors[0], errors
    assert float(_best_cosines(net.phi, atoms).mean()) >= 0.8
    gram = net.phi.t() @ net.phi
    assert float((net.w_tilde - gram).norm() / gram.norm()) < 0.1
    assert torch.isfinite(net.phi).all()


def test_negative_stdp_keeps_weights_bounded_and_error_from_collapsing():
    errors, net, atoms = _train(3000, negative=True)
    init_norm = 0.3 * SIDE  # E|column| of N(0, 0.3^2) over 36 inputs
    norms = net.phi.norm(dim=0)
    assert torch.isfinite(net.phi).all() and float(norms.max()) < 2 * init_norm
    # ascends the reconstruction error instead of descending it
    assert errors[-1] > errors[0] and errors[-1] > 0.7, errors
    assert float(_best_cosines(net.phi, atoms).mean()) < 0.6


def test_rate_mode_stdp_also_descends():
    errors, net, atoms = _train(3000, mode="rate", seed=1)
    assert errors[-1] < 0.7 * errors[0], errors
    assert torch.isfinite(net.phi).all()
