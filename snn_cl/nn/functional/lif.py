"""Leaky integrate-and-fire dynamics (eq. ``liff``) as pure step functions.

One Euler step of ``dV/dt = (J - V) / tau_m`` at ``dt``, spike and reset to ``v_reset`` when
``V >= v_th``::

    V[k] = V[k-1] + (dt / tau_m) * (J[k] - V[k-1]);   z[k] = V[k] >= v_th;   V[k] = v_reset where z[k]

The spike is decided on the membrane *after* this step's update (Norse's order), so a neuron at rest
fed a constant ``J > v_th`` spikes every ``ceil(log(1 - v_th/J) / log(1 - dt/tau_m))`` steps and
never for ``J <= v_th`` (see :func:`lif_interspike_steps`).

The push-pull pair ``LIF_pp`` (Fig. ``fig1`` c) is two such neurons, one fed ``+J`` and one fed
``-J``; its output is the signed spike ``z_pos - z_neg`` in {-1, 0, +1}. Parameters may be floats or
tensors broadcastable to the state (e.g. ``[B, 1, 1]`` to sweep thresholds over a batch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Union

import torch

Number = Union[float, torch.Tensor]


def _check_positive(owner: str, **values: Number) -> None:
    for name, value in values.items():
        if isinstance(value, torch.Tensor):
            if not bool((value > 0).all()):
                raise ValueError(f"{owner}: expected {name} > 0 everywhere, got min {float(value.min())}")
        elif not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}: expected a finite {name} > 0, got {value!r}")


@dataclass(frozen=True)
class LIFParameters:
    """LIF parameters; defaults from Table ``paramsdvstrain1`` (mu = 0.15, tau_m = 0.07 s, dt = 5 ms).

    Attributes:
        tau_mem: membrane time constant tau_m in seconds.
        v_th: firing threshold mu (in the units of the input current J, see docs/model.md, "Units").
        v_reset: potential after a spike (eq. ``liff`` resets to 0).
        dt: simulation step in seconds.
    """

    tau_mem: Number = 0.07
    v_th: Number = 0.15
    v_reset: Number = 0.0
    dt: float = 0.005

    def __post_init__(self):
        _check_positive("LIFParameters", tau_mem=self.tau_mem, v_th=self.v_th, dt=self.dt)
        alpha = self.dt / self.tau_mem
        if isinstance(alpha, torch.Tensor):
            ok = bool((alpha <= 1).all())
        else:
            ok = alpha <= 1
        if not ok:
            raise ValueError(
                f"LIFParameters: expected dt <= tau_mem for a stable Euler step, got dt={self.dt}, "
                f"tau_mem={self.tau_mem}"
            )

    @property
    def alpha(self) -> Number:
        """Euler factor dt / tau_m."""
        return self.dt / self.tau_mem


class LIFState(NamedTuple):
    """Membrane potential ``v`` of a population of LIF neurons."""

    v: torch.Tensor


class LIFppState(NamedTuple):
    """Membranes of a push-pull pair: ``v_pos`` is fed +J, ``v_neg`` is fed -J."""

    v_pos: torch.Tensor
    v_neg: torch.Tensor


def lif_initial_state(shape, *, dtype=torch.float32, device=None) -> LIFState:
    return LIFState(torch.zeros(shape, dtype=dtype, device=device))


def lif_pp_initial_state(shape, *, dtype=torch.float32, device=None) -> LIFppState:
    return LIFppState(torch.zeros(shape, dtype=dtype, device=device), torch.zeros(shape, dtype=dtype, device=device))


def lif_step(input_current: torch.Tensor, state: LIFState, p: LIFParameters = LIFParameters()):
    """One Euler step of eq. ``liff``. Returns ``(spikes, new_state)``; spikes are 0/1 of the input dtype."""
    # torch.lerp(v, J, a) = v + a (J - v): the Euler step, with the rounding of the in-place layer kernels
    alpha = p.alpha if not isinstance(p.alpha, torch.Tensor) else p.alpha.to(input_current.dtype)
    v = torch.lerp(state.v, input_current, alpha)
    z = v >= p.v_th
    v = torch.where(z, torch.as_tensor(p.v_reset, dtype=v.dtype, device=v.device), v)
    return z.to(input_current.dtype), LIFState(v)


def lif_pp_step(input_current: torch.Tensor, state: LIFppState, p: LIFParameters = LIFParameters()):
    """One step of the push-pull pair ``LIF_pp``. Returns ``(signed_spikes, new_state)``.

    ``signed_spikes = z_pos - z_neg`` with ``z_pos`` from the neuron fed ``+J`` and ``z_neg`` from the
    neuron fed ``-J``. Feeding ``-J`` with the two membranes swapped gives exactly the negated spikes.
    """
    z_pos, s_pos = lif_step(input_current, LIFState(state.v_pos), p)
    z_neg, s_neg = lif_step(-input_current, LIFState(state.v_neg), p)
    return z_pos - z_neg, LIFppState(s_pos.v, s_neg.v)


def lif_pp_step_(
    input_current: torch.Tensor,
    v_pos: torch.Tensor,
    v_neg_negated: torch.Tensor,
    alpha: float,
    v_th: float,
    z_pos: torch.Tensor | None = None,
    z_neg: torch.Tensor | None = None,
):
    """In-place push-pull step for the large layers (same arithmetic as :func:`lif_pp_step`, reset 0).

    ``v_neg_negated`` holds ``-v_neg``: ``lerp(u, J, a) == -lerp(v_neg, -J, a)`` exactly in IEEE
    arithmetic, so both membranes move with one ``lerp_`` towards ``J`` and no ``-J`` temporary is
    needed. Spikes are written as float 0/1 indicators into ``z_pos`` / ``z_neg`` (allocated if None;
    float comparisons and the reset ``v <- v - v * z`` avoid slow boolean kernels, and ``v - v = 0``
    exactly). Returns ``(z_pos, z_neg)``; the membranes are updated in place.
    """
    if z_pos is None:
        z_pos = torch.empty_like(v_pos)
    if z_neg is None:
        z_neg = torch.empty_like(v_pos)
    v_pos.lerp_(input_current, alpha)  # same kernel as lif_step: bit-identical membranes
    v_neg_negated.lerp_(input_current, alpha)
    torch.ge(v_pos, v_th, out=z_pos)
    torch.le(v_neg_negated, -v_th, out=z_neg)
    v_pos.addcmul_(v_pos, z_pos, value=-1.0)
    v_neg_negated.addcmul_(v_neg_negated, z_neg, value=-1.0)
    return z_pos, z_neg


def lif_interspike_steps(current: float, p: LIFParameters = LIFParameters()) -> float:
    """Closed form of the Euler recurrence: steps between spikes for a constant current.

    From rest, ``V[k] = J (1 - (1 - a)^k)`` with ``a = dt / tau_m``; the first ``k`` with
    ``V[k] >= v_th`` is ``ceil(log(1 - v_th / J) / log(1 - a))``. Returns ``inf`` for ``J <= v_th``.
    """
    v_th, a = float(p.v_th), float(p.alpha)
    if current <= v_th:
        return math.inf
    if a == 1.0:
        return 1.0
    return float(math.ceil(math.log(1.0 - v_th / current) / math.log(1.0 - a) - 1e-12))


def lif_rate(current: float, p: LIFParameters = LIFParameters()) -> float:
    """Firing rate in Hz of the discrete LIF for a constant current (1 / (ISI * dt))."""
    isi = lif_interspike_steps(current, p)
    return 0.0 if math.isinf(isi) else 1.0 / (isi * p.dt)
