"""The C++ kernels as torch operators, ``torch.ops.snn_cl.*``, for ``torch.compile``.

The extension (``csrc/bindings.cpp``) registers each kernel twice: as a function of its Python
module, which the layers call in eager mode (:func:`snn_cl.nn.backend.kernels`), and as an operator
with a schema that says which arguments it mutates (``Tensor(a!)``) and a CPU kernel that calls the
same function: the same numerics.  While ``torch.compile`` traces a layer, ``backend.kernels``
returns :data:`OPS` (``torch.ops.snn_cl``) instead, so the kernels enter the graph as operators
rather than breaking it.  This module gives them their fake (meta) implementations: the shapes
and dtypes of the outputs, computed without the data, which the compiler traces with.

============================  =================================================================
operator                      fake
============================  =================================================================
``lif_pp_fused_``             mutates ``v_pos``, ``v_neg_negated``, ``e``; returns nothing (the
                              eager function's spike count is not part of the operator)
``trace_step_``               mutates ``x``, ``y`` and, when given, ``z``
``active_pairs``              ``[flat, row, col]`` of a data-dependent length (the active
                              (patch, offset) pairs) and ``row_start`` ``[B P]``, int64
``welford_var``               ``[C]``, float64 (the variance of each row of ``[C, n]``)
``spikes_by_column``          ``[rows [nnz], column starts [a], values [nnz]]`` (``nnz`` given)
``error_layer_sparse_``       mutates ``j``, ``v_pos``, ``v_neg_negated``, ``e``
``trace_stdp_sparse_``        mutates ``y``; returns ``dw`` ``[n_post, n_pre]``
``td_sparse_update``          ``dw`` ``[C l l, M]``
``readout_forward``           ``[B, 1, Hp - K + 1, Wp - K + 1]``
``readout_backward``          ``(d x, d w)``, each empty (``[0]``) where not asked for
============================  =================================================================

:func:`snn_cl.nn.backend.load` registers them (:func:`register_fakes`) once the extension is loaded.
``torch.library.opcheck`` checks every operator against its fake (``tests/test_compile.py``).
"""

from __future__ import annotations

import torch

__all__ = ["OPS", "OPERATORS", "register_fakes"]

#: the operators' namespace, ``torch.ops.snn_cl``
OPS = torch.ops.snn_cl

OPERATORS = (
    "lif_pp_fused_",
    "trace_step_",
    "active_pairs",
    "welford_var",
    "spikes_by_column",
    "error_layer_sparse_",
    "trace_stdp_sparse_",
    "td_sparse_update",
    "readout_forward",
    "readout_backward",
)


_registered = False


def register_fakes() -> None:
    """Register the fake implementations (once; the operators must exist: the extension loaded)."""
    global _registered
    if _registered:
        return
    for name, fake in _FAKES.items():
        torch.library.register_fake(f"snn_cl::{name}")(fake)
    _registered = True


def _lif_pp_fused_fake(j, v_pos, v_neg_negated, e, alpha, v_th):
    return None


def _trace_step_fake(s, x, y, z, g_plus, g_minus, a_plus, a_minus):
    return None


def _active_pairs_fake(spikes, l, d, Dx, Dy):
    total = torch.library.get_ctx().new_dynamic_size()  # as many as the frame has active pairs
    pairs = [spikes.new_empty(total, dtype=torch.int64) for _ in range(3)]
    return [*pairs, spikes.new_empty(spikes.shape[0] * Dx * Dy, dtype=torch.int64)]


def _welford_var_fake(x):
    return x.new_empty(x.shape[0])


def _spikes_by_column_fake(spikes, nnz):
    return [
        spikes.new_empty(nnz, dtype=torch.int64),
        spikes.new_empty(spikes.shape[1], dtype=torch.int64),
        spikes.new_empty(nnz),
    ]


def _error_layer_sparse_fake(
    j, v_pos, v_neg_negated, e, c, phi_t, pairs, row_start, beta, alpha, gain, lif_alpha, v_th
):
    return None


def _trace_stdp_sparse_fake(pre, post, x, y, a_plus, a_minus_g, g_minus):
    return pre.new_empty(post.shape[1], pre.shape[1])


def _td_sparse_update_fake(pairs, z_u, u, z_s, Dy, l, d):
    return z_u.new_empty(z_s.shape[1] * l * l, z_u.shape[1])


def _readout_forward_fake(x, w, bias):
    K = w.shape[2]
    return x.new_empty(x.shape[0], 1, x.shape[2] - K + 1, x.shape[3] - K + 1)


def _readout_backward_fake(grad_out, x, w, need_x, need_w):
    return (x.new_empty(x.shape) if need_x else x.new_empty(0), w.new_empty(w.shape) if need_w else x.new_empty(0))


_FAKES = {
    "lif_pp_fused_": _lif_pp_fused_fake,
    "trace_step_": _trace_step_fake,
    "active_pairs": _active_pairs_fake,
    "welford_var": _welford_var_fake,
    "spikes_by_column": _spikes_by_column_fake,
    "error_layer_sparse_": _error_layer_sparse_fake,
    "trace_stdp_sparse_": _trace_stdp_sparse_fake,
    "td_sparse_update": _td_sparse_update_fake,
    "readout_forward": _readout_forward_fake,
    "readout_backward": _readout_backward_fake,
}
