"""What a learning pass shows its observers: the pass (:class:`LearnRun`) and each step of the
learner (:class:`StepRecord`, :meth:`snn_cl.learn.ContinualDetector.observables`).

Observers (:mod:`snn_cl.learn.observers`) read these, never the learner's internals, so that a
learner built otherwise (another neuron, another coding layer) keeps every observer working as long
as it gives the same record.  This module imports nothing of the learner: the loop, the observers
and the detector all import it, and nothing here imports them back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

__all__ = ["LearnRun", "StepRecord"]


class StepRecord:
    """One step of the learner as its observers see it: read it during the hook that hands it over
    (the learner's state moves on at the next step; each figure is computed when first read, so an
    observer pays only for what it reads).

    * ``stats`` -- the readout update's figures (``loss``, ``pruned``, ``psi_frozen``; ``{}`` on a
      step without an update), also as :attr:`loss`, :attr:`pruned`, :attr:`psi_frozen`;
    * :attr:`coding_rate`, :attr:`td_rate`, :attr:`error_rate` -- the mean |spike| of the coding
      layer, of the TD synapse (0 without one) and of the error layer (None without one);
    * :attr:`saturated_fraction` -- the share of the coding layer's rates at |r| >= 1;
    * :attr:`phi` (the dictionary, the learner's own tensor: do not modify it), :attr:`phi_norm`,
      :meth:`phi_stats`.
    """

    __slots__ = ("stats", "_network", "_td", "_rates", "_eta1")

    def __init__(self, stats: dict, network, td, rates: torch.Tensor | None, eta1: float):
        self.stats, self._network, self._td, self._rates, self._eta1 = stats, network, td, rates, eta1

    @property
    def loss(self) -> float | None:
        return self.stats.get("loss") if self.stats else None

    @property
    def pruned(self):
        return self.stats.get("pruned") if self.stats else None

    @property
    def psi_frozen(self):
        return self.stats.get("psi_frozen") if self.stats else None

    @property
    def coding_rate(self) -> float:
        return float(self._network.coding_spikes.abs().mean())

    @property
    def td_rate(self) -> float:
        return float(self._td.td_spikes.abs().mean()) if self._td is not None else 0.0

    @property
    def error_rate(self) -> float | None:
        return float(self._network.error_spikes.abs().mean()) if self._network.error_layer else None

    @property
    def saturated_fraction(self) -> float | None:
        return None if self._rates is None else float((self._rates.abs() >= 1.0).float().mean())

    @property
    def phi(self) -> torch.Tensor:
        return self._network.phi

    @property
    def phi_norm(self) -> float:
        return float(self._network.phi.norm())

    def phi_stats(self) -> dict:
        """Phi's Frobenius norm and eta1 * lambda_max(Phi^T Phi) (the unsupervised rule's step size)."""
        phi = self._network.phi
        lam_max = float(torch.linalg.eigvalsh(phi.t() @ phi)[-1])
        return {"phi_norm": float(phi.norm()), "eta1_lambda_max": self._eta1 * lam_max}


@dataclass
class LearnRun:
    """One learning pass as its observers see it (:mod:`snn_cl.learn.observers`): the learner, its
    input (:class:`snn_cl.learn.loop.SequenceInput`), the step counts, the held label and ``record``,
    the last step's :class:`StepRecord`."""

    detector: object  # snn_cl.learn.ContinualDetector
    data: object  # snn_cl.learn.loop.SequenceInput
    n_steps: int  # the pass ends before this step
    start: int = 0  # first step of this run (> 0 when resumed)
    done: int = 0  # steps done, this run's and the resumed ones
    held: int | None = None  # index of the frame whose label is held
    wall_s: float = 0.0  # wall time of this run's steps (set at the end)
    wall_before: float = 0.0  # wall time of the resumed parts (from the checkpoint)
    started_at: float = 0.0  # perf_counter when this run's first step began
    record: StepRecord | None = None  # the last step's record (set before on_step)

    def wall_so_far(self) -> float:
        """The pass's wall time up to now, resumed parts included."""
        return self.wall_before + (time.perf_counter() - self.started_at)
