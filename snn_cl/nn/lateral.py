"""Learning of the lateral weights ``W = eta_1 W~ - I`` so that ``W~`` tracks ``Phi^T Phi`` (eq. ``waytocompute``).

Each coding neuron forms ``f_i = W~_i c - (Phi^T)_i e - (Phi^T)_i s`` which, with the error layer's
input ``Phi c - s`` (eq. ``eerr``), equals ``((W~ - Phi^T Phi) c)_i``. STDP with ``f`` as post and the
coding spikes as pre then moves ``W~`` along ``-(W~ - Phi^T Phi) <c c^T>`` (its rate form, eq.
``approx``), whose fixed point is ``W~ = Phi^T Phi`` in every direction the codes visit.

Implementation choices (docs/model.md, "Lateral weights"): ``f`` is evaluated with the error layer's input current, not
its spikes (the spikes only approximate it through the push-pull dead zone and saturation; the
identity ``Phi^T (Phi c - s) + Phi^T s = Phi^T Phi c`` makes it exact and costs one ``M x M`` product
instead of a ``P x N x M`` one); the update is normalised by the mean code power (a normalised-LMS
step, so its speed does not depend on the firing rate) and symmetrised (``W~`` stays symmetric); no
weight decay acts on ``W~`` (it would bias the fixed point away from ``Phi^T Phi``).
"""

from __future__ import annotations

import torch

from .functional.psc import PSCParameters
from .plasticity import PlasticityRule


class LateralSTDP(PlasticityRule):
    """``W~ <- W~ - strength * eta * sym(F^T X) / (mean_r |x_r|^2 + eps)`` with ``F = X (W~ - Phi^T Phi)``.

    ``X`` are the decoded coding rates ``q * PSC{c}`` (``[R, M]`` rows over patches and batch).
    """

    def __init__(
        self,
        *,
        eta: float = 0.05,
        strength: float = 1.0,
        enabled: bool = True,
        rate_filter: PSCParameters = PSCParameters(),
        eps: float = 1e-12,
    ):
        super().__init__("w_tilde", strength=strength, enabled=enabled)
        if not (eta > 0):
            raise ValueError(f"LateralSTDP: expected eta > 0, got {eta!r}")
        self.eta = float(eta)
        self.rate_filter = rate_filter
        self.eps = float(eps)

    def _init_state(self, module):
        c = module.coding_spikes
        self.register_buffer(
            "code_rate", torch.zeros(c.reshape(-1, c.shape[-1]).shape, dtype=torch.float32, device=c.device)
        )

    def update(self, module):
        f = self.rate_filter
        c = module.coding_spikes.reshape(-1, module.coding_spikes.shape[-1])
        x = self.code_rate
        x.mul_(f.decay).add_(c, alpha=f.gain)
        xq = x * module.spike_charge
        power = float((xq * xq).sum()) / max(xq.shape[0], 1)
        if power <= self.eps:
            return
        w = module.w_tilde
        mismatch = w - module.phi.t() @ module.phi  # W~ - Phi^T Phi, [M, M]
        g = mismatch @ (xq.t() @ xq) / xq.shape[0]  # E[f x^T] = (W~ - Phi^T Phi) <x x^T>
        g = 0.5 * (g + g.t())
        w.sub_(g, alpha=self.strength * self.eta / power)
