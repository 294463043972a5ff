"""The network's neuron model as a parameter (snn_cl.nn.neuron_models): the LIF pair's bits, another
model's state in the network, registration by name and by entry point, the boundary checks."""

from __future__ import annotations

import math

import pytest
import torch

from snn_cl.learn import ContinualDetector, LearnerConfig
from snn_cl.nn import ConvDLBP, LIFParameters, PushPullLIF, PushPullNeuron, build_neuron, neuron_models
from snn_cl.nn.functional.lif import LIFppState, lif_pp_step

SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4)


class _LeakyPair(PushPullNeuron):
    """The LIF pair written as a user would (eager, a state of four tensors: the membranes and a
    spike count per neuron), to check that a model of one's own runs through every layer."""

    state_names = ("v_pos", "v_neg", "count_pos", "count_neg")

    def __init__(self, lif: LIFParameters):
        self.lif = lif

    @property
    def charge(self) -> float:
        return float(self.lif.tau_mem) * float(self.lif.v_th)

    def step_(self, current, state, spikes, kernels=None, count_spikes=False):
        v_pos, v_neg, count_pos, count_neg = state
        out, new = lif_pp_step(current, LIFppState(v_pos, v_neg), self.lif)
        v_pos.copy_(new.v_pos)
        v_neg.copy_(new.v_neg)
        count_pos.add_(out > 0)
        count_neg.add_(out < 0)
        spikes.copy_(out)
        return None


def _run(config: LearnerConfig, steps: int = 40):
    g = torch.Generator().manual_seed(5)
    frames = torch.rand(steps, 2, 40, 50, generator=g) < 0.08
    label = torch.zeros(7, 9)
    label[1:5, 2:6] = 1.0
    det = ContinualDetector(config)
    maps = [det.step(f, label if k == 0 else None) for k, f in enumerate(frames)]
    return det, torch.stack(maps)


def test_a_neuron_of_ones_own_runs_the_learner_with_the_lifs_bits(one_thread, monkeypatch):
    monkeypatch.setitem(neuron_models.NEURONS, "leaky_pair", _LeakyPair)
    reference, maps = _run(LearnerConfig(**SMALL))
    mine, my_maps = _run(LearnerConfig(neuron="leaky_pair", **SMALL))
    assert torch.equal(maps, my_maps)
    assert torch.equal(reference.snn.phi, mine.snn.phi) and torch.equal(reference.readout.weight, mine.readout.weight)
    # the model's own state lives in the network (checkpoints, reset) and counted its spikes
    state = mine.state_dict()
    for key in ("snn.coding_count_pos", "snn.error_count_neg", "td.count_pos"):
        assert key in state
    assert float(state["snn.coding_count_pos"].sum()) > 0
    mine.reset_state()
    assert float(mine.snn.coding_count_pos.abs().sum()) == 0.0
    with pytest.raises(ValueError, match="to_nir: NIR's CubaLIF holds the paper's LIF pair only"):
        mine.to_nir()


def test_the_lif_model_is_the_default_and_its_checks_name_the_layer():
    net = ConvDLBP(40, 50, 2, 10, 5, 8)
    assert type(net.neuron) is PushPullLIF and net.spike_charge == pytest.approx(0.07 * 0.15)
    with pytest.raises(ValueError, match="ConvDLBP: expected LIF v_reset = 0"):
        ConvDLBP(40, 50, 2, 10, 5, 8, lif=LIFParameters(v_reset=0.05))
    with pytest.raises(ValueError, match="ConvDLBP: expected neuron to be a PushPullNeuron, got str"):
        ConvDLBP(40, 50, 2, 10, 5, 8, neuron="lif")
    with pytest.raises(
        ValueError, match=r"LearnerConfig.neuron: expected the name of a registered neuron model.*'izh'"
    ):
        LearnerConfig(neuron="izh")
    with pytest.raises(ValueError, match=r"expected a neuron model in \[.*'lif'.*\], got 'izh'"):
        build_neuron("izh", LIFParameters())


def test_an_installed_packages_model_is_found_by_its_entry_point(monkeypatch):
    class Point:
        name = "from_package"

        def load(self):
            return lambda lif: PushPullLIF(lif)

    monkeypatch.setattr("importlib.metadata.entry_points", lambda group: [Point()] if group == "snn_cl.neurons" else [])
    monkeypatch.delitem(neuron_models.NEURONS, "from_package", raising=False)
    config = LearnerConfig(neuron="from_package", **SMALL)
    neuron = build_neuron(config.neuron, LIFParameters())
    assert isinstance(neuron, PushPullLIF) and math.isclose(neuron.v_th, 0.15)
    monkeypatch.delitem(neuron_models.NEURONS, "from_package")
