"""Plasticity rules as objects attached to the modules they train (hook-based, autograd-free).

A rule is an ``nn.Module`` (so its traces are buffers that ``state_dict`` saves) that
:meth:`PlasticityRule.attach` registers as a *forward hook* on the trained module and as a child in
``module.plasticity`` (a ``ModuleDict``). After every forward step the hook reads the module's spike
attributes (names given to the rule), and updates the module's weight in place under
``torch.no_grad()``. Hooks run in the order they were attached.

Update applied per step by an STDP rule (eqs. ``stdppp``, ``approx``, ``negativeopt``)::

    w <- (1 - eta * lambda_2) * w + direction * polarity * strength * eta * dW / R

with ``dW`` the raw window sum over the ``R`` rows that share the weight (patches x batch; the mean
over rows, see docs/model.md, "Combining patches"), ``polarity = +1`` for standard STDP and ``-1`` for negative STDP whose
amplitudes are A/100 (Table ``paramsdvstrain1``), and ``direction`` the orientation of the weight with
respect to the objective. For the DLBP error layer ``e = LIF_pp{Phi c - s}`` the raw rule
correlates ``e`` with ``c`` positively, so standard STDP is applied with ``direction = -1`` to descend
the reconstruction error (``E[dPhi] ~ -e c^T - lambda_2 Phi``) and negative STDP ascends it; the
helpers on :class:`~snn_cl.nn.dlbp.ConvDLBP` set this for you.
"""

from __future__ import annotations

import torch
from torch import nn

from . import backend
from .functional.numerics import FLUSH_EVERY, flush_tiny_
from .functional.psc import PSCParameters
from .functional.stdp import STDPParameters, spike_outer_sum, stdp_rate_update


class PlasticityRule(nn.Module):
    """Base class: enable flag, strength, attach/detach as a forward hook."""

    def __init__(self, weight: str, *, strength: float = 1.0, enabled: bool = True):
        super().__init__()
        if not isinstance(weight, str) or not weight:
            raise ValueError(f"weight: expected the name of the trained weight attribute, got {weight!r}")
        self.weight_name = weight
        self.strength = float(strength)
        self.enabled = bool(enabled)
        self._handle = None
        self.register_buffer("updates", torch.zeros((), dtype=torch.int64))  # schedules flush_tiny_

    def attach(self, module: nn.Module, name: str | None = None) -> "PlasticityRule":
        """Register this rule as a forward hook of ``module`` and as ``module.plasticity[name]``."""
        w = getattr(module, self.weight_name, None)
        if not isinstance(w, torch.Tensor):
            raise ValueError(
                f"{type(self).__name__}: module {type(module).__name__} has no tensor attribute "
                f"{self.weight_name!r} to train"
            )
        if not hasattr(module, "plasticity"):
            module.plasticity = nn.ModuleDict()
        name = name or f"{self.weight_name}_{type(self).__name__.lower()}"
        if name in module.plasticity:
            raise ValueError(f"{type(self).__name__}: a rule named {name!r} is already attached")
        self._init_state(module)
        module.plasticity[name] = self
        self._handle = module.register_forward_hook(self._hook)
        return self

    def detach(self, module: nn.Module) -> None:
        if self._handle is not None:
            self._handle.remove()
            self._handle = None
        for key, rule in list(module.plasticity.items()):
            if rule is self:
                del module.plasticity[key]

    def _hook(self, module, inputs, output):
        if self.enabled:
            with torch.no_grad():
                self.update(module)
                self.updates.add_(1)  # in place (an augmented assignment goes through Module.__setattr__)
                if int(self.updates) % FLUSH_EVERY == 0:
                    flush_tiny_(*(b for name, b in self.named_buffers() if name != "updates"))

    def _init_state(self, module: nn.Module) -> None:  # pragma: no cover - overridden
        pass

    def reset_state(self) -> None:
        for buf in self.buffers():
            buf.zero_()

    def update(self, module: nn.Module) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


def _rows(t: torch.Tensor) -> torch.Tensor:
    return t.reshape(-1, t.shape[-1])


def spike_kernels(module: nn.Module, tensor: torch.Tensor):
    """The spike-driven C++ kernels when ``module`` asks for them with its ``sparse_kernels`` flag
    (opt-in, see :class:`~snn_cl.nn.dlbp.ConvDLBP`) and ``tensor`` is a CPU float32 tensor; None
    otherwise (and where they cannot be built): :func:`snn_cl.nn.backend.kernels`, family ``"spike"``."""
    return backend.kernels(module, "spike", tensor)


class _STDPBase(PlasticityRule):
    def __init__(
        self,
        weight: str,
        pre: str,
        post: str,
        params: STDPParameters = STDPParameters(),
        *,
        negative: bool = False,
        direction: float = 1.0,
        strength: float = 1.0,
        weight_decay: float | None = None,
        enabled: bool = True,
    ):
        super().__init__(weight, strength=strength, enabled=enabled)
        if direction not in (1, -1, 1.0, -1.0):
            raise ValueError(f"direction: expected +1 or -1, got {direction!r}")
        self.pre_name, self.post_name = pre, post
        self.base_params = params
        self.negative = bool(negative)
        self.direction = float(direction)
        self.weight_decay = params.weight_decay if weight_decay is None else float(weight_decay)

    @property
    def params(self) -> STDPParameters:
        """Effective parameters: amplitudes A/100 for negative STDP."""
        return self.base_params.negative() if self.negative else self.base_params

    @property
    def polarity(self) -> float:
        return -1.0 if self.negative else 1.0

    def _spikes(self, module):
        pre = getattr(module, self.pre_name)
        post = getattr(module, self.post_name)
        return _rows(pre), _rows(post)

    def _apply_update(self, module, dw: torch.Tensor, n_rows: int) -> None:
        w = getattr(module, self.weight_name)
        p = self.base_params
        if self.weight_decay:
            w.mul_(1.0 - p.eta * self.weight_decay)
        scale = self.direction * self.polarity * self.strength * p.eta / max(n_rows, 1)
        w.add_(dw.to(w.dtype), alpha=scale)

    def extra_repr(self) -> str:
        return (
            f"weight={self.weight_name!r}, pre={self.pre_name!r}, post={self.post_name!r}, "
            f"negative={self.negative}, direction={self.direction:+.0f}, strength={self.strength}, "
            f"weight_decay={self.weight_decay}, enabled={self.enabled}"
        )


class TraceSTDP(_STDPBase):
    """Pair-based double-exponential STDP with pre/post traces (eq. ``stdppp``), exact on the dt grid.

    ``pre`` / ``post`` name the module attributes holding this step's spikes, shaped ``[..., n_pre]``
    and ``[..., n_post]`` with the same leading (row) dimensions; the weight is ``[n_post, n_pre]``.
    Signed spikes are allowed (a pair counts with the product of its signs).

    With the module's ``sparse_kernels`` flag on (opt-in) both outer products and the post-trace
    update run as one C++ pass over the spikes (``trace_stdp_sparse_``: the depression term over
    the pre spikes, the potentiation term over the post spikes, rows summed in order, so the same
    result for any thread count); the default is two GEMMs, the reference it is tested against.
    """

    def _init_state(self, module):
        pre, post = self._spikes(module)
        self.register_buffer("pre_trace", torch.zeros(pre.shape, dtype=torch.float32, device=pre.device))
        self.register_buffer("post_trace", torch.zeros(post.shape, dtype=torch.float32, device=post.device))

    def update(self, module):
        pre, post = self._spikes(module)
        p = self.params
        x, y = self.pre_trace, self.post_trace
        x.mul_(p.decay_plus).add_(pre)  # includes this step: tau = 0 potentiates
        kernels = spike_kernels(module, x)
        if kernels is not None and pre.is_contiguous() and post.is_contiguous():
            dw = kernels.trace_stdp_sparse_(
                pre.float(), post.float(), x, y, p.a_plus, p.a_minus * p.decay_minus, p.decay_minus
            )  # also y <- g- y + post
            self._apply_update(module, dw, pre.shape[0])
            return
        dw = spike_outer_sum(post, x).mul_(p.a_plus)  # a fresh tensor: scaled in place
        # strictly earlier posts, decayed to now: (g- y)^T pre = g- (y^T pre), the decay on the small side;
        # the fused kernels' spike count and column sort where the module has them (the same sums)
        exact = backend.kernels(module, "exact", x) if not torch.compiler.is_compiling() else None
        counted = getattr(module, "spike_count", None)
        nnz = counted(self.pre_name) if exact is not None and counted is not None else None
        dw.sub_(spike_outer_sum(pre, y, nnz=nnz, kernels=exact).t(), alpha=p.a_minus * p.decay_minus)
        torch.add(post, y, alpha=p.decay_minus, out=y)  # y <- g- y + post in one pass
        self._apply_update(module, dw, pre.shape[0])


class RateSTDP(_STDPBase):
    """Rate approximation of STDP (eq. ``approx``): ``dW = K dt sum_r r_post (x) r_pre`` each step.

    Rates are estimated online with the PSC filter (unit area, Hz). ``window="discrete"`` (default)
    uses the window sum on the dt grid so that this rule is the mean of :class:`TraceSTDP`;
    ``"continuous"`` uses the paper's ``A+ tau+ - A- tau-``.
    """

    def __init__(self, *args, rate_filter: PSCParameters = PSCParameters(), window: str = "discrete", **kwargs):
        super().__init__(*args, **kwargs)
        self.rate_filter = rate_filter
        self.window = window
        self.params.window_integral(window)  # validates

    def _init_state(self, module):
        pre, post = self._spikes(module)
        self.register_buffer("pre_rate", torch.zeros(pre.shape, dtype=torch.float32, device=pre.device))
        self.register_buffer("post_rate", torch.zeros(post.shape, dtype=torch.float32, device=post.device))

    def update(self, module):
        pre, post = self._spikes(module)
        f = self.rate_filter
        self.pre_rate.mul_(f.decay).add_(pre, alpha=f.gain)
        self.post_rate.mul_(f.decay).add_(post, alpha=f.gain)
        dw = stdp_rate_update(self.post_rate, self.pre_rate, self.params, self.window)
        self._apply_update(module, dw, pre.shape[0])
