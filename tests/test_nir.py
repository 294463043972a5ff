"""NIR export of the inference network: the graph's structure and values against the modules, a
simulation of the graph's equations against the network, and the round trip through a NIR file."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from snn_cl.learn import ContinualDetector
from snn_cl.nn import ConvDLBP
from snn_cl.nn.nir_graph import SNN_NODES, conv_dlbp_from_nir, conv_dlbp_to_nir

nir = pytest.importorskip("nir")

SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)


def _spikes(steps, density=0.06, seed=0, shape=(2, 40, 50)):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(steps, *shape, generator=g) < density


def _learned_detector():
    det = ContinualDetector(**SMALL)
    y = torch.zeros(det.grid)
    y[2:5, 3:6] = 1.0
    det(_spikes(40, seed=1), {0: y, 20: y})
    return det


def _through_a_file(graph, tmp_path, name="graph.nir"):
    nir.write(tmp_path / name, graph)
    return nir.read(tmp_path / name)


def _simulate(graph, frames: torch.Tensor) -> torch.Tensor:
    """The graph's coding layer simulated from its nodes and edges, in float64: NIR's CubaLIF
    equations with this package's discretisation (the synaptic current averaged over each step of
    dt, an Euler step of the membrane, a spike at v >= threshold, reset), a recurrent edge reading
    the previous step's spikes.  Written apart from ConvDLBP, from the graph alone."""
    nodes, dt = graph.nodes, float(np.asarray(graph.metadata["dt"]))
    arr = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)
    conv_in = nodes["coding_input"]
    populations = ("coding_pos", "coding_neg")
    state = {p: (torch.zeros_like(arr(nodes[p].tau_mem)), torch.zeros_like(arr(nodes[p].tau_mem))) for p in populations}
    spikes = {p: torch.zeros_like(arr(nodes[p].tau_mem)) for p in populations}
    into = {p: [src for src, dst in graph.edges if dst == p] for p in populations}
    out = []
    for frame in frames.double():
        node_out = {
            "coding_input": F.conv2d(
                frame[None],
                arr(conv_in.weight),
                arr(conv_in.bias),
                stride=tuple(int(v) for v in np.atleast_1d(conv_in.stride)),
            )[0]
        }
        for src in ("lateral_pos", "lateral_neg"):  # recurrent: the spikes of the step before
            (pre,) = [a for a, b in graph.edges if b == src]
            node_out[src] = F.conv2d(spikes[pre][None], arr(nodes[src].weight), arr(nodes[src].bias))[0]
        for p in populations:
            n = nodes[p]
            total = sum(node_out[src] for src in into[p])
            beta = torch.exp(-dt / arr(n.tau_syn))
            current, v = state[p]
            current = beta * current + (1 - beta) / dt * arr(n.w_in) * total
            v = v + dt / arr(n.tau_mem) * (arr(n.v_leak) + arr(n.r) * current - v)
            z = (v >= arr(n.v_threshold)).double()
            v = torch.where(z > 0, arr(n.v_reset), v)
            state[p], spikes[p] = (current, v), z
        out.append(spikes["coding_pos"] + arr(nodes["coding_neg_sign"].scale) * spikes["coding_neg"])
    return torch.stack(out)


def test_the_coding_layer_graph_holds_the_network_weights_and_parameters():
    net = ConvDLBP(40, 50, 2, 10, 5, 8, init_std=0.05, error_layer=False, generator=torch.Generator().manual_seed(0))
    graph = conv_dlbp_to_nir(net)
    assert set(graph.nodes) == set(SNN_NODES)
    assert isinstance(graph.nodes["coding_pos"], nir.CubaLIF) and isinstance(graph.nodes["coding_input"], nir.Conv2d)
    assert ("lateral_pos", "coding_neg") in graph.edges and ("coding_neg", "coding_neg_sign") in graph.edges
    conv = graph.nodes["coding_input"]
    phi = torch.as_tensor(conv.weight).reshape(8, -1).t() / net.eta1  # [N, M], n = (c, ky, kx)
    assert torch.equal(phi.float(), net.phi) and tuple(conv.stride) == (5, 5)
    lat = torch.as_tensor(graph.nodes["lateral_pos"].weight).reshape(8, 8)
    expected = -net.spike_charge * (net.eta1 * net.w_tilde.double() - torch.eye(8, dtype=torch.float64))
    assert torch.equal(lat, expected)
    pos, neg = graph.nodes["coding_pos"], graph.nodes["coding_neg"]
    assert np.all(pos.w_in == 1) and np.all(neg.w_in == -1) and np.all(pos.v_reset == 0) and np.all(pos.r == 1)
    assert np.all(pos.tau_mem == 0.07) and np.all(pos.tau_syn == 0.01) and np.all(pos.v_threshold == 0.15)
    assert graph.nodes["output"].output_type["output"].tolist() == [8, 7, 9]
    assert graph.metadata["dt"] == 0.005 and "TD-feedback synapse" in graph.metadata["not_expressed"]


def test_a_simulation_of_the_graph_spikes_as_the_network_does(tmp_path):
    net = ConvDLBP(40, 50, 2, 10, 5, 8, init_std=0.05, error_layer=False, generator=torch.Generator().manual_seed(2))
    graph = _through_a_file(conv_dlbp_to_nir(net), tmp_path)
    frames = _spikes(100, seed=3)
    simulated = _simulate(graph, frames)
    reference = net.double()
    coded = torch.stack([reference(f[None])[0].clone() for f in frames])
    assert coded.abs().sum() > 500  # the layer is active: the comparison means something
    assert torch.equal(simulated, coded)


@pytest.mark.filterwarnings("ignore:Using padding='same' with even kernel lengths")
def test_the_round_trip_through_a_nir_file_gives_the_same_maps(tmp_path):
    det = _learned_detector()
    graph = _through_a_file(det.to_nir(), tmp_path)
    assert {"readout_input", "readout", "readout_output"} <= set(graph.nodes)
    assert graph.nodes["readout"].padding == "same"
    torch.testing.assert_close(
        torch.as_tensor(graph.nodes["readout"].weight).float(), det.readout.weight.detach(), rtol=0, atol=0
    )
    assert "eq. norm2" in graph.metadata["readout_link"]
    back = ContinualDetector.from_nir(graph)
    assert not back.has_learning_state and not back.training
    inference = det.export_inference()
    for key, value in inference.inference_state_dict().items():
        assert torch.equal(value, back.state_dict()[key]), key
    x = _spikes(60, seed=4)
    assert torch.equal(back(x), inference(x))
    # the readout node is the readout: "same" padding is PyTorch's split for the even kernel
    t_star = torch.randn(1, 8, 7, 9, dtype=torch.float64)
    node = graph.nodes["readout"]
    logits = F.conv2d(t_star, torch.as_tensor(node.weight), torch.as_tensor(node.bias), padding="same")
    torch.testing.assert_close(logits.float(), det.readout(t_star.float()).detach(), rtol=1e-5, atol=1e-6)


def test_a_batched_inference_network_round_trips_with_its_per_stream_scaler(tmp_path):
    det = _learned_detector()
    batch = det.export_inference(streams=3).train()  # the scaler adapts per stream
    batch(_spikes(30, seed=5).unsqueeze(1).expand(30, 3, 2, 40, 50))
    back = ContinualDetector.from_nir(_through_a_file(batch.eval().to_nir(), tmp_path))
    assert back.n_streams == 3 and torch.equal(back.scaler.mean, batch.scaler.mean)
    batch.reset_state()  # a graph holds weights and statistics, not the dynamics' state
    x = _spikes(20, seed=6).unsqueeze(1).expand(20, 3, 2, 40, 50).contiguous()
    assert torch.equal(back(x), batch(x))


def test_lateral_weights_other_than_phi_t_phi_come_back_as_learned(tmp_path):
    net = ConvDLBP(40, 50, 2, 10, 5, 8, init_std=0.05, error_layer=False, lateral="learned")
    with torch.no_grad():
        net.w_tilde.mul_(0.5)
    back = conv_dlbp_from_nir(_through_a_file(conv_dlbp_to_nir(net), tmp_path))
    assert back.lateral == "learned" and torch.equal(back.w_tilde, net.w_tilde) and torch.equal(back.phi, net.phi)
    frames = _spikes(40, seed=7)[:, None]
    assert torch.equal(back.run(frames), net.run(frames))


def test_what_cannot_be_exported_or_read_is_refused_in_one_line(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=r"det.stream\(b\)"):
        ContinualDetector(**SMALL, streams=2).to_nir()
    graph = conv_dlbp_to_nir(ConvDLBP(40, 50, 2, 10, 5, 8, error_layer=False))
    with pytest.raises(ValueError, match="written by ContinualDetector.to_nir.*config"):
        ContinualDetector.from_nir(graph)
    del graph.metadata["eta1"]
    with pytest.raises(ValueError, match=r"no 'eta1': pass eta1="):
        conv_dlbp_from_nir(graph)
    assert conv_dlbp_from_nir(graph, eta1=0.07).eta1 == 0.07
    graph.nodes.pop("lateral_neg")
    with pytest.raises(ValueError, match="expected a Conv2d node 'lateral_neg'"):
        conv_dlbp_from_nir(graph, eta1=0.07)
    monkeypatch.setitem(sys.modules, "nir", None)
    with pytest.raises(ImportError, match=r"pip install 'snn-cl\[nir\]'"):
        ContinualDetector(**SMALL).to_nir()


def test_a_rectangular_readout_round_trips_and_its_config_keeps_the_shape(tmp_path):
    det = ContinualDetector(**{**SMALL, "readout_kernel": [3, 1]})
    assert det.config.readout_kernel == (3, 1) and det.readout.weight.shape[-2:] == (3, 1)
    y = torch.zeros(det.grid)
    y[2:5, 3:6] = 1.0
    det(_spikes(30, seed=2), {0: y})
    back = ContinualDetector.from_nir(_through_a_file(det.to_nir(), tmp_path))
    assert back.config.readout_kernel == (3, 1)
    x = _spikes(30, seed=5)
    assert torch.equal(back(x), det.export_inference()(x))
