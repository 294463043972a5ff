"""Post-synaptic current filter (eq. ``inee``): ``J = PSC{w^T s}``, kernel ``(1/tau_s) e^{-t/tau_s}``.

Discretisation: the continuous kernel averaged over each step of length ``dt``,

    h[k] = (1/dt) * integral_{k dt}^{(k+1) dt} (1/tau_s) e^{-t/tau_s} dt = e^{-k dt/tau_s} (1 - e^{-dt/tau_s}) / dt,

realised by the recursion ``i[k] = beta * i[k-1] + (1 - beta)/dt * x[k]`` with ``beta = e^{-dt/tau_s}``.
The discrete kernel keeps the continuous kernel's unit area (sum_k h[k] dt = 1), so a spike train of
rate r (spikes/s) gives a current of mean exactly r: J is a rate estimate in Hz, as the paper says
("estimating the spiking rate"). See docs/lab/decisions.md, "PSC kernel", for why this and not the
point-sampled kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch

from .lif import _check_positive


@dataclass(frozen=True)
class PSCParameters:
    """PSC filter parameters; defaults from Table ``paramsdvstrain1`` (tau_s = 0.01 s, dt = 5 ms)."""

    tau_syn: float = 0.01
    dt: float = 0.005

    def __post_init__(self):
        _check_positive("PSCParameters", tau_syn=self.tau_syn, dt=self.dt)

    @property
    def decay(self) -> float:
        """beta = exp(-dt / tau_s)."""
        return math.exp(-self.dt / self.tau_syn)

    @property
    def gain(self) -> float:
        """Jump of the current per unit input: (1 - beta) / dt (Hz per spike)."""
        return (1.0 - self.decay) / self.dt

    def kernel(self, n_steps: int) -> torch.Tensor:
        """The discrete impulse response h[0..n_steps-1] (float64)."""
        k = torch.arange(n_steps, dtype=torch.float64)
        return torch.exp(-k * self.dt / self.tau_syn) * (1.0 - self.decay) / self.dt


class PSCState(NamedTuple):
    """Filtered current ``i``."""

    i: torch.Tensor


def psc_step(input_value: torch.Tensor, state: PSCState, p: PSCParameters = PSCParameters()):
    """One step of the PSC filter. Returns ``(current, new_state)`` (the current is the new state)."""
    i = state.i * p.decay + input_value * p.gain
    return i, PSCState(i)
