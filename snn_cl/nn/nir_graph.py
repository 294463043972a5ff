"""The inference network as a NIR graph (the Neuromorphic Intermediate Representation, the ``nir``
package), and back.

NIR describes a spiking network in continuous time, for simulators and neuromorphic hardware
(Norse, snnTorch, Lava, SpiNNaker2, ...) to read.  What of :class:`~snn_cl.nn.ConvDLBP` it can
express is the coding layer, the part inference needs (eq. ``infer``)::

    input [C, H, W] --> coding_input (Conv2d, eta_1 Phi^T as C -> M, l x l, stride d)
                        --> coding_pos (CubaLIF, w_in = +1)  --> lateral_pos (Conv2d 1 x 1, -q W)
                        --> coding_neg (CubaLIF, w_in = -1)  --> lateral_neg (Conv2d 1 x 1, +q W)
    lateral_pos, lateral_neg --> coding_pos, coding_neg              (the lateral recurrence)
    coding_pos, coding_neg --> coding_neg_sign (Scale -1) --> output [M, D_x, D_y]: c = z+ - z-

The push-pull pair is two LIF populations, one fed the current ``+J``, one ``-J`` (``w_in``), each
``tau_syn dI/dt = -I + w_in S`` (the PSC of eq. ``inee``: a spike of weight ``w`` adds ``w /
tau_syn``) and ``tau_mem dv/dt = -v + I`` (``r = 1``, ``v_leak = 0``), threshold mu, reset to 0.
The lateral weights ``-q W = -q (eta_1 W~ - I)`` act on the signed code c, so on ``z+`` with
``-q W`` and on ``z-`` with ``+q W``.

What NIR cannot express, and this graph therefore leaves out: the error layer and every
plasticity rule (STDP and negative STDP on Phi, the lateral rule), the TD-feedback synapse (none of
them is needed for inference); the discretisation (this network averages the continuous synaptic
kernel over each step of ``dt``, eq. ``inee``, and steps the membrane by Euler; a reader simulates
the continuous equations its own way, so its spikes follow ours only approximately); the firing
rule's equality (``v >= mu`` here, ``v > v_threshold`` in NIR); and the flush of values below
2^-60 every 64 steps.  The graph's metadata carries ``dt``, ``eta1`` and ``spike_charge`` (q), so
that :func:`conv_dlbp_from_nir` rebuilds this very network.

:meth:`snn_cl.learn.ContinualDetector.to_nir` adds the readout; the docs (docs/model.md, "NIR
export") say what it cannot express there (the rate window, eqs. ``norm`` and ``norm2``, the
sigmoid).

Needs the ``nir`` package (``pip install 'snn-cl[nir]'``).
"""

from __future__ import annotations

import numpy as np
import torch

from .dlbp import ConvDLBP
from .functional.lif import LIFParameters
from .functional.psc import PSCParameters
from .neuron_models import PushPullLIF

__all__ = ["conv_dlbp_to_nir", "conv_dlbp_from_nir", "SNN_NODES", "require_nir"]

#: the nodes of the coding layer's graph, by name
SNN_NODES = (
    "input",
    "coding_input",
    "coding_pos",
    "coding_neg",
    "lateral_pos",
    "lateral_neg",
    "coding_neg_sign",
    "output",
)

_EDGES = [
    ("input", "coding_input"),
    ("coding_input", "coding_pos"),
    ("coding_input", "coding_neg"),
    ("coding_pos", "lateral_pos"),
    ("coding_neg", "lateral_neg"),
    ("lateral_pos", "coding_pos"),
    ("lateral_pos", "coding_neg"),
    ("lateral_neg", "coding_pos"),
    ("lateral_neg", "coding_neg"),
    ("coding_pos", "output"),
    ("coding_neg", "coding_neg_sign"),
    ("coding_neg_sign", "output"),
]


def require_nir():
    """The ``nir`` module, or one :class:`~snn_cl._optional.MissingDependency` that says how to install it."""
    from snn_cl._optional import require

    return require("nir", "NIR export and import (snn_cl.nn.nir_graph)")


def _array(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float64).numpy().copy()


def snn_nodes(net: ConvDLBP) -> tuple[dict, list, dict]:
    """The coding layer's nodes, edges and metadata (for a graph of one's own)."""
    if type(net.neuron) is not PushPullLIF:
        raise ValueError(
            f"to_nir: NIR's CubaLIF holds the paper's LIF pair only, the network's neuron model is {net.neuron!r}"
        )
    nir = require_nir()
    net._refresh()  # W~ = Phi^T Phi as the next step would use it
    C, H, W, l, d = net.in_channels, net.height, net.width, net.kernel_size, net.stride
    M, (Dx, Dy), q, eta1 = net.n_kernels, net.grid, net.spike_charge, net.eta1
    phi = net.phi.detach().to("cpu", torch.float64)  # [N, M], n = (c, ky, kx)
    weight = (eta1 * phi).t().reshape(M, C, l, l).numpy().copy()
    lateral = q * (eta1 * net.w_tilde.detach().to("cpu", torch.float64) - torch.eye(M, dtype=torch.float64))
    ones = np.ones((M, Dx, Dy))
    lif, psc = net.lif_params, net.psc_params

    def population(sign: float):
        return nir.CubaLIF(
            tau_syn=psc.tau_syn * ones,
            tau_mem=float(lif.tau_mem) * ones,
            r=ones.copy(),
            v_leak=np.zeros_like(ones),
            v_threshold=float(lif.v_th) * ones,
            v_reset=np.zeros_like(ones),
            w_in=sign * ones,
        )

    def one_by_one(w: torch.Tensor):
        return nir.Conv2d(
            input_shape=(Dx, Dy),
            weight=w.reshape(M, M, 1, 1).numpy().copy(),
            stride=1,
            padding=0,
            dilation=1,
            groups=1,
            bias=np.zeros(M),
        )

    nodes = {
        "input": nir.Input(input_type=np.array([C, H, W])),
        "coding_input": nir.Conv2d(
            input_shape=(H, W), weight=weight, stride=d, padding=0, dilation=1, groups=1, bias=np.zeros(M)
        ),
        "coding_pos": population(1.0),
        "coding_neg": population(-1.0),
        "lateral_pos": one_by_one(-lateral),
        "lateral_neg": one_by_one(lateral),
        "coding_neg_sign": nir.Scale(scale=-ones),
        "output": nir.Output(output_type=np.array([M, Dx, Dy])),
    }
    metadata = {
        "producer": "snn_cl",
        "dt": float(net.dt),
        "eta1": float(eta1),
        "spike_charge": float(q),
        "lateral": net.lateral,
        "discretisation": (
            "synaptic current averaged over each step of dt (i <- beta i + (1 - beta)/dt x, "
            "beta = exp(-dt/tau_syn)), Euler membrane step, spike at v >= v_threshold"
        ),
        "not_expressed": "error layer, STDP and negative STDP on Phi, lateral rule, TD-feedback synapse",
    }
    return nodes, list(_EDGES), metadata


def conv_dlbp_to_nir(net: ConvDLBP):
    """The coding layer of ``net`` as a ``nir.NIRGraph`` (see the module docstring).

    The batch dimension is not part of the graph (NIR describes one stream).  Arrays are float64
    copies of the weights (exact), so :func:`conv_dlbp_from_nir` gets them back bit for bit.
    """
    nir = require_nir()
    if not isinstance(net, ConvDLBP):
        raise ValueError(f"conv_dlbp_to_nir: expected a ConvDLBP, got {type(net).__name__}")
    nodes, edges, metadata = snn_nodes(net)
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata=metadata)


def _uniform(node, field: str, where: str) -> float:
    values = np.asarray(getattr(node, field), dtype=np.float64)
    if values.size == 0 or not np.all(values == values.flat[0]):
        raise ValueError(f"{where}: expected one {field} for the whole population, got {np.unique(values)[:4]}")
    return float(values.flat[0])


def _check_structure(graph, where: str) -> None:
    nir = require_nir()
    kinds = {
        "input": nir.Input,
        "coding_input": nir.Conv2d,
        "coding_pos": nir.CubaLIF,
        "coding_neg": nir.CubaLIF,
        "lateral_pos": nir.Conv2d,
        "lateral_neg": nir.Conv2d,
        "coding_neg_sign": nir.Scale,
        "output": nir.Output,
    }
    for name, kind in kinds.items():
        if not isinstance(graph.nodes.get(name), kind):
            got = type(graph.nodes[name]).__name__ if name in graph.nodes else "nothing"
            raise ValueError(f"{where}: expected a {kind.__name__} node {name!r} (the coding layer's graph), got {got}")
    missing = sorted(set(_EDGES) - {tuple(e) for e in graph.edges})
    if missing:
        raise ValueError(f"{where}: expected the coding layer's edges, missing {missing}")


def conv_dlbp_from_nir(graph, *, dt: float | None = None, eta1: float | None = None, spike_charge: float | None = None):
    """A :class:`ConvDLBP` (``error_layer=False``) from a graph of :func:`conv_dlbp_to_nir`'s form.

    ``dt``, ``eta1`` and ``spike_charge`` come from the graph's metadata unless given (a graph of
    another producer has the nodes but not them).  When the lateral weights are ``-q (eta_1 Phi^T
    Phi - I)`` of the input weights (as this package writes them) the network has ``lateral=
    "exact"``; otherwise ``"learned"``, with ``W~`` taken from the graph.
    """
    where = "conv_dlbp_from_nir"
    _check_structure(graph, where)
    meta = dict(getattr(graph, "metadata", None) or {})
    values = {"dt": dt, "eta1": eta1, "spike_charge": spike_charge}
    for key in values:
        if values[key] is None:
            if key not in meta:
                raise ValueError(f"{where}: the graph's metadata has no {key!r}: pass {key}=... (snn_cl writes it)")
            values[key] = float(np.asarray(meta[key]))
    dt, eta1, q = values["dt"], values["eta1"], values["spike_charge"]
    conv, pos, neg = graph.nodes["coding_input"], graph.nodes["coding_pos"], graph.nodes["coding_neg"]
    weight = np.asarray(conv.weight, dtype=np.float64)
    M, C, l, l2 = weight.shape
    C_in, H, W = (int(v) for v in np.asarray(graph.nodes["input"].input_type["input"]))
    stride = np.atleast_1d(np.asarray(conv.stride))
    if l != l2 or C != C_in or not np.all(stride == stride[0]) or np.any(np.asarray(conv.padding) != 0):
        raise ValueError(
            f"{where}: expected coding_input as square C -> M kernels at one stride, unpadded, "
            f"got weight {list(weight.shape)} for {C_in} channels, stride {conv.stride}, padding {conv.padding}"
        )
    for node, sign, name in ((pos, 1.0, "coding_pos"), (neg, -1.0, "coding_neg")):
        fixed = {"w_in": sign, "r": 1.0, "v_leak": 0.0, "v_reset": 0.0}
        for field, expected in fixed.items():
            if _uniform(node, field, f"{where}, {name}") != expected:
                raise ValueError(f"{where}: expected {name}.{field} = {expected}, got {getattr(node, field).flat[0]}")
    params = {}
    for field in ("tau_syn", "tau_mem", "v_threshold"):
        a, b = _uniform(pos, field, f"{where}, coding_pos"), _uniform(neg, field, f"{where}, coding_neg")
        if a != b:
            raise ValueError(f"{where}: expected the two populations to share {field}, got {a} and {b}")
        params[field] = a
    phi = torch.from_numpy(weight.reshape(M, C * l * l).T / eta1).to(torch.float32)
    lateral = torch.from_numpy(np.asarray(graph.nodes["lateral_neg"].weight, dtype=np.float64).reshape(M, M))

    def coding_layer(**lateral):
        return ConvDLBP(
            H,
            W,
            C,
            l,
            int(stride[0]),
            M,
            eta1=eta1,
            lif=LIFParameters(tau_mem=params["tau_mem"], v_th=params["v_threshold"], dt=dt),
            psc=PSCParameters(tau_syn=params["tau_syn"], dt=dt),
            spike_charge=q,
            dictionary=phi,
            error_layer=False,
            **lateral,
        )

    net = coding_layer()
    exact = q * (eta1 * net.w_tilde.detach().double() - torch.eye(M, dtype=torch.float64))
    if not torch.equal(exact, lateral):
        # not the exact W~ of these input weights: keep the graph's own
        w_tilde = ((lateral / q + torch.eye(M, dtype=torch.float64)) / eta1).to(torch.float32)
        net = coding_layer(lateral="learned")
        with torch.no_grad():
            net.w_tilde.copy_(w_tilde)
        net._refresh()
    return net
