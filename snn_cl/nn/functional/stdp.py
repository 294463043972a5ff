"""Pair-based double-exponential STDP (eq. ``stdppp``) with traces, and its rate approximation (eq. ``approx``).

For a pre spike at t_pre and a post spike at t_post, tau = t_post - t_pre, the weight changes by
``+A+ e^{-tau/tau+}`` if tau >= 0 and ``-A- e^{tau/tau-}`` if tau < 0. Online and exact on the
simulation grid with two traces:

* pre trace ``x[k] = g+ x[k-1] + pre[k]`` (g+ = e^{-dt/tau+}; includes this step's pre spike, so a
  pre and a post spike in the same step count as tau = 0, the potentiation branch);
* post trace ``y`` (g- = e^{-dt/tau-}), decayed to this step and read *before* this step's post
  spikes are added (only strictly earlier post spikes, tau < 0);
* ``dw[k] = A+ post[k] (x) x[k] - A- (g- y[k-1]) (x) pre[k]``, then ``y[k] = g- y[k-1] + post[k]``.

Spikes may be signed (push-pull outputs in {-1, 0, +1}); a pair then counts with the product of the
two signs, which is what makes the rate form below hold for signed rates.

Rate approximation (eq. ``approx``): for independent trains of rates r_post, r_pre (Hz), the mean
update per step is ``K * r_post * r_pre * dt`` with the window integral ``K``. In continuous time
``K = A+ tau+ - A- tau-``; on the dt grid the sampled window sums to
``K_dt = dt * (A+ / (1 - g+) - A- g- / (1 - g-))`` (0.0180 s vs 0.0136 s at the paper's values, 32 %
apart at dt = 5 ms). :func:`stdp_rate_update` uses ``K_dt`` by default so that the rate rule is the
expectation of the trace rule it approximates; ``window="continuous"`` gives the paper's closed form.
All functions return the raw window sum; rules (``snn_cl.nn.plasticity``) apply eta, strength, sign
and weight decay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import torch
import torch.nn.functional as F

from .lif import _check_positive


@dataclass(frozen=True)
class STDPParameters:
    """STDP parameters; defaults from Table ``paramsdvstrain1``.

    Attributes:
        a_plus, a_minus: LTP / LTD amplitudes A+, A- (negative STDP uses A/100, :meth:`negative`).
        tau_plus, tau_minus: window time constants in seconds.
        eta: learning rate eta_2.
        weight_decay: lambda_2; each step the weight also moves by ``-eta * weight_decay * w``.
        dt: simulation step in seconds.
    """

    a_plus: float = 1.0
    a_minus: float = 0.8
    tau_plus: float = 0.02
    tau_minus: float = 0.008
    eta: float = 0.05
    weight_decay: float = 0.002
    dt: float = 0.005

    def __post_init__(self):
        _check_positive("STDPParameters", tau_plus=self.tau_plus, tau_minus=self.tau_minus, dt=self.dt)
        for name in ("a_plus", "a_minus", "eta", "weight_decay"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"STDPParameters: expected a finite {name} >= 0, got {v!r}")

    @property
    def decay_plus(self) -> float:
        return math.exp(-self.dt / self.tau_plus)

    @property
    def decay_minus(self) -> float:
        return math.exp(-self.dt / self.tau_minus)

    def negative(self) -> "STDPParameters":
        """Amplitudes of the negative (anti-Hebbian) rule, A+/100 and A-/100 (Table caption)."""
        return replace(self, a_plus=self.a_plus / 100.0, a_minus=self.a_minus / 100.0)

    def window_integral(self, window: str = "discrete") -> float:
        """K in seconds: ``"discrete"`` = the sampled window summed on the dt grid, ``"continuous"`` = A+tau+ - A-tau-."""
        if window == "continuous":
            return self.a_plus * self.tau_plus - self.a_minus * self.tau_minus
        if window == "discrete":
            gp, gm = self.decay_plus, self.decay_minus
            return self.dt * (self.a_plus / (1.0 - gp) - self.a_minus * gm / (1.0 - gm))
        raise ValueError(f"window: expected 'discrete' or 'continuous', got {window!r}")


def stdp_pair_window(delta_t: torch.Tensor | float, p: STDPParameters = STDPParameters()):
    """Eq. ``stdppp``: weight change for one pair at ``delta_t = t_post - t_pre`` (seconds)."""
    d = torch.as_tensor(delta_t, dtype=torch.float64)
    return torch.where(d >= 0, p.a_plus * torch.exp(-d / p.tau_plus), -p.a_minus * torch.exp(d / p.tau_minus))


class STDPTraceState(NamedTuple):
    """Pre trace ``x`` (time constant tau+) and post trace ``y`` (tau-), shaped like the spikes."""

    pre_trace: torch.Tensor
    post_trace: torch.Tensor


def spike_outer_sum(
    spikes: torch.Tensor,
    dense: torch.Tensor,
    *,
    sparse_below: float = 0.08,
    nnz: int | None = None,
    kernels=None,
) -> torch.Tensor:
    """``spikes^T @ dense`` summed over rows: ``[R, a]`` x ``[R, b]`` -> ``[a, b]``.

    The spike factor is mostly zeros; when its rows are narrower than ``dense``'s (``a < b``, e.g.
    coding spikes against error traces) and below ``sparse_below`` density, the cost follows the spike count
    (``embedding_bag`` sums the rows of ``dense`` at each spike, grouped by spike column, with the spike
    signs as weights, and allocates no ``[nnz, b]`` temporary), otherwise one GEMM. The default
    threshold is the crossover measured at the paper size (609 x 64 spikes against 609 x 1800: the
    gather path took 0.62 ms at 5 % density and 1.49 ms at 14 % vs 1.15 ms for the GEMM, 1 thread).

    ``nnz``: the number of nonzero spikes when the caller knows it (the layers' fused kernels count
    them), which saves counting; ``kernels``: the C++ kernels (:func:`snn_cl.nn.backend.kernels`),
    which group the spikes by column in one counting sort (``spikes_by_column``: the same indices
    and weights as ``nonzero``, a stable sort and ``searchsorted``, so the same sums bit for bit).
    """
    a, b = spikes.shape[1], dense.shape[1]

    def gemm():
        return spikes.to(dense.dtype).t() @ dense

    if a >= b:
        # gathering rows of length b < a does not beat the GEMM; skip even counting the spikes
        return gemm()
    if nnz is None:
        nnz = int(torch.count_nonzero(spikes))
    if nnz == 0:
        return torch.zeros(a, b, dtype=dense.dtype, device=dense.device)
    if nnz >= sparse_below * spikes.numel():
        return gemm()
    if (
        kernels is not None
        and spikes.dtype == dense.dtype == torch.float32
        and spikes.is_contiguous()
        and not spikes.is_cuda
    ):
        rows, offsets, values = kernels.spikes_by_column(spikes, nnz)
        return F.embedding_bag(rows, dense, offsets, mode="sum", per_sample_weights=values)
    rows, cols = spikes.nonzero().unbind(1)
    values = spikes[rows, cols].to(dense.dtype)
    order = torch.argsort(cols, stable=True)
    rows, cols, values = rows[order], cols[order], values[order]
    offsets = torch.searchsorted(cols, torch.arange(a, device=cols.device))
    return F.embedding_bag(rows, dense, offsets, mode="sum", per_sample_weights=values)


def stdp_trace_step(
    pre_spikes: torch.Tensor, post_spikes: torch.Tensor, state: STDPTraceState, p: STDPParameters = STDPParameters()
):
    """One step of trace STDP over ``R`` rows of synapses sharing one weight ``[n_post, n_pre]``.

    Args:
        pre_spikes: ``[R, n_pre]`` (signed or 0/1).
        post_spikes: ``[R, n_post]``.
        state: traces from the previous step (same shapes as the spikes).
    Returns:
        ``(dw, new_state)`` with ``dw[j, i] = sum_r A+ post[r, j] x[r, i] - A- g- y_old[r, j] pre[r, i]``,
        the raw eq. ``stdppp`` window sum of this step (no eta, no sign, no decay).
    """
    x = state.pre_trace * p.decay_plus + pre_spikes
    y_decayed = state.post_trace * p.decay_minus
    dw = p.a_plus * spike_outer_sum(post_spikes, x) - p.a_minus * spike_outer_sum(pre_spikes, y_decayed).t()
    y = y_decayed + post_spikes
    return dw, STDPTraceState(x, y)


def stdp_rate_update(
    post_rate: torch.Tensor, pre_rate: torch.Tensor, p: STDPParameters = STDPParameters(), window: str = "discrete"
) -> torch.Tensor:
    """Eq. ``approx`` per step: ``K * dt * sum_r post_rate[r] (x) pre_rate[r]`` (rates in Hz, ``[R, n]``)."""
    return (post_rate.t() @ pre_rate).mul_(p.window_integral(window) * p.dt)  # scaled in place, no copy
