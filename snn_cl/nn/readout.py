"""The readout side (section ``Proposed bio-inspired SNN-STDP architecture``): rate window, eqs. ``norm``
and ``norm2``, and the convolutional readout with its sigmoid attention map.

Per step the coding spikes ``c`` (``[B, M, D_x, D_y]``, signed, from :class:`~snn_cl.nn.ConvDLBP`) go
through::

    T  = RateWindow(c)                 mean of c over the last N_s = 20 steps (signed)
    T~ = channel_normalize(T)          eq. norm:  |T| / sum_c |T|
    T* = OnlineStandardScaler(T~)      eq. norm2: (T~ - mu_c) / sigma_c, statistics estimated on line
    A  = AttentionReadout.attention(T*)  sigmoid(Psi * T* + b), Psi: M -> 1, 12 x 12, "same" zero padding

The state of the window and of the scaler lives in buffers (``state_dict`` resumes a run bit for
bit); the readout's Psi and b are the only autograd parameters of the system (trained by Adam on the
focal loss, :mod:`snn_cl.nn.losses`), and gradients reach T through ``channel_normalize`` and the
scaler (the scaler's statistics are constants for autograd), giving the learner's
``v = dL/dT`` (eq. ``taskdrivcont``; ``dT/dc_k = 1/N_s`` for the current step's spikes).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from . import backend


def _positive_int(where, name, value):
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{where}: expected {name} to be a positive int, got {value!r}")
    return value


class RateWindow(nn.Module):
    """Signed spike rate over a rolling window of ``N_s`` steps (``N_s = 20``, section ``Proposed ...``).

    ``T = window(c)`` pushes this step's coding spikes ``c`` ``[B, M, D_x, D_y]`` and returns
    ``T = (1/N_s) sum_{k = t - N_s + 1}^{t} c_k``, the signed mean of the last ``N_s`` steps (a new
    float32 tensor outside autograd: call ``requires_grad_()`` on it to get ``v = dL/dT``).  The denominator is always ``N_s``: during the first ``N_s - 1`` steps after
    construction or :meth:`reset_state` the steps not yet seen count as silent, so ``T`` ramps up
    (after one step with a spike, ``T = 1/N_s`` there).

    The window is a ring buffer of the last ``N_s`` maps plus their running sum (one subtraction and
    one addition per step instead of summing the ring).  For spike-valued input (integers, |sum| <
    2^24) every partial sum is an integer, so the running sum is exact in float32 and ``T`` is the
    correctly rounded quotient, bit for bit the brute-force mean; once per lap the sum is recomputed
    from the ring, so non-integer input cannot accumulate rounding drift.

    Args:
        n_kernels: M, the coding channels (64).
        grid: ``(D_x, D_y)`` (``ConvDLBP.grid``, 21 x 29).
        n_steps: N_s (20).
        batch_size: B independent streams.
    """

    def __init__(self, n_kernels: int, grid, n_steps: int = 20, batch_size: int = 1):
        super().__init__()
        where = "RateWindow"
        self.n_kernels = _positive_int(where, "n_kernels", n_kernels)
        self.n_steps = _positive_int(where, "n_steps", n_steps)
        self.batch_size = _positive_int(where, "batch_size", batch_size)
        try:
            rows, cols = grid
        except (TypeError, ValueError):
            raise ValueError(f"{where}: expected grid to be a (D_x, D_y) pair, got {grid!r}") from None
        self.grid = (_positive_int(where, "grid D_x", rows), _positive_int(where, "grid D_y", cols))
        shape = (self.batch_size, self.n_kernels, *self.grid)
        self.register_buffer("history", torch.zeros(self.n_steps, *shape))  # slot k % N_s holds step k
        self.register_buffer("total", torch.zeros(shape))  # sum of the ring
        self.register_buffer("steps", torch.zeros((), dtype=torch.int64))

    def reset_state(self) -> None:
        """Forget every step: the window is silent again and the step count is 0."""
        self.history.zero_()
        self.total.zero_()
        self.steps.zero_()

    @torch.no_grad()
    def forward(self, spikes: torch.Tensor) -> torch.Tensor:
        expected = [self.batch_size, self.n_kernels, *self.grid]
        if not isinstance(spikes, torch.Tensor) or list(spikes.shape) != expected:
            got = list(spikes.shape) if isinstance(spikes, torch.Tensor) else type(spikes).__name__
            raise ValueError(f"RateWindow: expected coding spikes of shape [B, M, D_x, D_y] = {expected}, got {got}")
        if torch.compiler.is_compiling():
            return self._push_traced(spikes)
        slot = int(self.steps) % self.n_steps
        self.total.sub_(self.history[slot])
        self.history[slot].copy_(spikes)
        self.total.add_(self.history[slot])
        self.steps.add_(1)  # in place (an augmented assignment goes through Module.__setattr__)
        if slot == self.n_steps - 1:  # a full lap: resynchronise (a no-op for integer-valued spikes)
            torch.sum(self.history, dim=0, out=self.total)
        return self.total / self.n_steps

    def _push_traced(self, spikes: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` as ``torch.compile`` traces it: the slot as a tensor and the lap's
        resynchronisation selected, not branched on (the same values)."""
        slot = (self.steps % self.n_steps).view(1)
        self.total.sub_(self.history.index_select(0, slot)[0])
        self.history.index_copy_(0, slot, spikes.unsqueeze(0).to(self.history.dtype))
        self.total.add_(self.history.index_select(0, slot)[0])
        self.steps.add_(1)
        lap_done = slot[0] == self.n_steps - 1
        self.total.copy_(torch.where(lap_done, self.history.sum(dim=0), self.total))
        return self.total / self.n_steps

    def extra_repr(self) -> str:
        return f"n_kernels={self.n_kernels}, grid={self.grid}, n_steps={self.n_steps}, batch_size={self.batch_size}"


#: eq. ``norm``'s floor on the denominator: far below the smallest non-zero ``sum_c |T|`` of a rate
#: window (one spike in N_s steps gives 1/N_s = 0.05), so every position with a spike is normalised
#: exactly, and a silent position (all channels 0) gives 0 instead of 0/0.
NORM_EPS = 1e-6


def channel_normalize(rates: torch.Tensor, eps: float = NORM_EPS) -> torch.Tensor:
    """Eq. ``norm``: ``T~ = |T| / max(sum_c |T|, eps)`` over the channel dimension 1 of ``[B, M, ...]``.

    The channels of a position with any activity sum to 1 (invariance to event density); a silent
    position stays 0 (its gradient is 0 too: ``|T|`` has the subgradient 0 at 0).  With ``eps``
    below the smallest non-zero ``sum_c |T|`` (``NORM_EPS = 1e-6`` against 1/N_s = 0.05) the floor
    never changes an active position, in any dtype: a position with one spike comes out exactly 1 in
    that channel.  Differentiable (the learner's v = dL/dT passes through it).
    """
    if not isinstance(rates, torch.Tensor) or rates.ndim < 2:
        raise ValueError(
            f"channel_normalize: expected a tensor [B, M, ...] (channels in dimension 1), got "
            f"{list(rates.shape) if isinstance(rates, torch.Tensor) else type(rates).__name__}"
        )
    if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
        raise ValueError(f"channel_normalize: expected a finite eps > 0, got {eps!r}")
    magnitude = rates.abs()
    return magnitude / magnitude.sum(dim=1, keepdim=True).clamp_min(eps)


class OnlineStandardScaler(nn.Module):
    """Eq. ``norm2``: ``T* = (T~ - mu_c) / sqrt(sigma_c^2 + eps)`` with per-channel statistics estimated on line.

    ``scaler(x)`` takes ``[B, C, ...]`` (channels in dimension 1).  While ``adapting`` (the default),
    it first adds every entry of ``x`` (every stream and position of this step) to the statistics of
    its channel, then scales ``x`` with them; with ``adapting = False`` the statistics are frozen and
    the buffers are left untouched.  (Whether statistics keep adapting at test time is the learner's
    choice; both work.)  The statistics are treated as constants by autograd.

    Statistics (float64 buffers ``mean``, ``var``, ``count``, which stay float64 when the module is
    cast to another dtype; ``var`` is the population variance, ``ddof = 0``, like scikit-learn's
    ``StandardScaler``):

    * ``momentum=None``: cumulative, the mean and variance of everything seen so far (Chan et al.'s
      parallel form of Welford's update, one combination per step: exact up to float64 rounding).
    * ``momentum=alpha`` (a float in (0, 1]): exponential; the first step sets the statistics, each
      later step mixes them with that step's statistics, past weighted ``1 - alpha`` and the step
      ``alpha``: ``mean <- (1 - a) mean + a m``, ``var <- (1 - a) var + a v + a (1 - a) (m - mean)^2``
      (the exact mean and variance of the mixture, i.e. of all samples weighted by ``a (1 - a)^age``).

    Before any statistics exist (``count == 0``), ``mean = 0`` and ``var = 1``.

    Args:
        num_channels: C (M = 64).
        momentum: None (cumulative) or alpha in (0, 1] (exponential).
        eps: added to the variance (a constant channel gives ``(x - mu) / sqrt(eps)``, i.e. 0).
        adapting: initial value of the ``adapting`` flag.
        streams: None (the default): one set of statistics pooled over the batch dimension; an int
            S: statistics per stream, ``x`` is ``[S, C, ...]`` and stream ``s`` is scaled by its
            own (buffers ``[S, C]`` and ``[S]``), exactly as S scalers fed one stream each (tested).
        fused: each step's variance by the C++ kernel ``welford_var`` (the default: the Welford
            update torch's ``var`` runs, rounding by rounding, several channels at a time; bit-identical,
            tested), on float32 input on the CPU; ``False``, or elsewhere: ``torch.var``.
    """

    def __init__(
        self,
        num_channels: int,
        momentum: float | None = None,
        eps: float = 1e-5,
        adapting: bool = True,
        streams: int | None = None,
        fused: bool = True,
    ):
        super().__init__()
        where = "OnlineStandardScaler"
        self.fused = bool(fused)
        self.num_channels = _positive_int(where, "num_channels", num_channels)
        if momentum is not None and not (
            isinstance(momentum, (int, float)) and not isinstance(momentum, bool) and 0.0 < momentum <= 1.0
        ):
            raise ValueError(f"{where}: expected momentum None (cumulative) or a float in (0, 1], got {momentum!r}")
        if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps >= 0):
            raise ValueError(f"{where}: expected a finite eps >= 0, got {eps!r}")
        self.momentum = None if momentum is None else float(momentum)
        self.eps = float(eps)
        self.adapting = bool(adapting)
        self.streams = None if streams is None else _positive_int(where, "streams", streams)
        lead = () if self.streams is None else (self.streams,)
        self.register_buffer("mean", torch.zeros(*lead, self.num_channels, dtype=torch.float64))
        self.register_buffer("var", torch.ones(*lead, self.num_channels, dtype=torch.float64))
        self.register_buffer("count", torch.zeros(lead, dtype=torch.int64))  # samples per channel seen

    def reset_state(self) -> None:
        """Forget the statistics (``mean = 0``, ``var = 1``, ``count = 0``)."""
        self.mean.zero_()
        self.var.fill_(1.0)
        self.count.zero_()

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Add every entry of ``x`` ``[B, C, ...]`` to the statistics of its channel (of its stream)."""
        x = self._check(x).detach()
        # the exact Welford kernel (fused), not while traced: torch.compile keeps torch.var
        kernels = None if torch.compiler.is_compiling() else backend.kernels(self, "exact", x)
        if self.streams is None:
            self._update(x, self.mean, self.var, self.count, kernels)
        else:
            for s in range(self.streams):  # each stream's statistics as a scaler of its own computes them
                self._update(x[s : s + 1], self.mean[s], self.var[s], self.count[s], kernels)

    def _update(self, x, mean, var, count, kernels=None) -> None:
        samples = x.transpose(0, 1).reshape(self.num_channels, -1).to(torch.float64)
        n = samples.shape[1]
        if n == 0:
            return
        step_mean = samples.mean(dim=1)
        if kernels is not None and samples.is_contiguous():
            step_var = kernels.welford_var(samples)  # torch.var's Welford update, bit for bit
        else:
            step_var = samples.var(dim=1, correction=0)
        seen = int(count)
        if seen == 0:
            mean.copy_(step_mean)
            var.copy_(step_var)
        elif self.momentum is None:
            total = seen + n
            delta = step_mean - mean
            # Chan et al.: M2 = M2_a + M2_b + delta^2 n_a n_b / n, with var = M2 / n
            var.mul_(seen / total).add_(step_var, alpha=n / total).add_(delta.square(), alpha=seen * n / total**2)
            mean.add_(delta, alpha=n / total)
        else:
            a = self.momentum
            delta = step_mean - mean
            var.mul_(1.0 - a).add_(step_var, alpha=a).add_(delta.square(), alpha=a * (1.0 - a))
            mean.add_(delta, alpha=a)
        count.add_(n)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self._check(x)
        if self.adapting:
            self.update(x)
        lead = 1 if self.streams is None else self.streams
        shape = (lead, self.num_channels) + (1,) * (x.ndim - 2)
        mean = self.mean.to(x.dtype).view(shape)
        scale = torch.rsqrt(self.var + self.eps).to(x.dtype).view(shape)
        return (x - mean) * scale

    def _apply(self, fn, recurse=True):
        # the statistics stay float64 whatever the module is cast to (.float(), .double(), .to(dtype)):
        # only their device follows
        kept = {name: self._buffers[name] for name in ("mean", "var")}
        super()._apply(fn, recurse)
        for name, before in kept.items():
            after = self._buffers[name]
            if after.dtype != torch.float64:
                self._buffers[name] = before.to(device=after.device)
        return self

    def _check(self, x):
        if self.streams is None:
            ok = isinstance(x, torch.Tensor) and x.ndim >= 2 and x.shape[1] == self.num_channels
            expected = f"[B, C = {self.num_channels}, ...]"
        else:
            ok = isinstance(x, torch.Tensor) and x.ndim >= 2 and tuple(x.shape[:2]) == (self.streams, self.num_channels)
            expected = f"[S = {self.streams}, C = {self.num_channels}, ...] (one entry per stream)"
        if not ok:
            got = list(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"OnlineStandardScaler: expected a tensor {expected}, got {got}")
        return x

    def extra_repr(self) -> str:
        streams = "" if self.streams is None else f", streams={self.streams}"
        return (
            f"num_channels={self.num_channels}, momentum={self.momentum}, eps={self.eps}, "
            f"adapting={self.adapting}{streams}, fused={self.fused}"
        )


def same_padding(kernel_size: int) -> tuple[int, int]:
    """``(before, after)`` zero padding that keeps the size under a stride-1 convolution: PyTorch's
    ``padding="same"`` split, ``(k - 1) // 2`` before and the rest after (5 and 6 for k = 12)."""
    return (kernel_size - 1) // 2, kernel_size - 1 - (kernel_size - 1) // 2


def kernel_shape(where: str, kernel_size) -> tuple[int, int]:
    """``(height, width)`` of a readout kernel given as ``r`` (square) or ``(height, width)`` in grid
    cells (torch's ``Conv2d`` order); one line naming ``where`` for anything else."""
    if isinstance(kernel_size, (tuple, list)) or (
        hasattr(kernel_size, "__len__") and not isinstance(kernel_size, (str, bytes, torch.Tensor))
    ):
        items = list(kernel_size)
        if len(items) == 2 and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in items):
            return int(items[0]), int(items[1])
    elif isinstance(kernel_size, int) and not isinstance(kernel_size, bool) and kernel_size > 0:
        return int(kernel_size), int(kernel_size)
    raise ValueError(
        f"{where}: expected kernel_size to be a positive int r or [height, width] of positive ints, got {kernel_size!r}"
    )


class AttentionReadout(nn.Module):
    """The convolutional readout: ``logits = Psi * T* + b``, ``A = sigmoid(logits)`` (eqs. ``foc1``, ``foc2``).

    ``Conv2d(M -> 1, r x r, stride 1)`` with zero padding that keeps ``D_x x D_y`` (Table
    ``paramsdvstrain2``: r = 12).  An even kernel cannot be centred: the padding is
    :func:`same_padding`, 5 cells before and 6 after in both dimensions, the split of PyTorch's
    ``F.conv2d(..., padding="same")`` (tested equal), so output cell ``(i, j)`` sees input cells
    ``i - 5 .. i + 6`` and ``j - 5 .. j + 6``.

    ``forward(T_star)`` takes ``[B, M, D_x, D_y]`` and returns the logits ``[B, 1, D_x, D_y]``;
    :meth:`attention` the sigmoid.  ``weight`` (Psi, ``[1, M, r, r]``) and ``bias`` (b, ``[1]``) are
    ordinary autograd parameters: 64 * 12 * 12 + 1 = 9,217 values at the paper size.

    ``kernel_size`` may also be ``(height, width)`` (torch's order, in grid cells): a field taller
    than it is wide, like a standing person (beyond the paper; docs/model.md, "A network sized to the
    people").  Each dimension is padded by :func:`same_padding` of its own size.

    Initialisation (the paper is silent): PyTorch's default for ``nn.Conv2d``, Psi and b uniform in
    ``+-1/sqrt(M r^2)`` (``kaiming_uniform_(a=sqrt(5))``; +-0.0104 at the paper size), drawn from
    ``generator`` so that it is seedable.  Why not zeros: with Psi = 0 the gradient reaching T (the
    learner's v, eq. ``taskdrivcont``) is exactly 0 until Adam has moved Psi, so the TD feedback would
    start silent; with the default and unit-variance, independent T*, the logits start with a
    standard deviation of about 0.58 away from the border (less near it, where the padding removes
    terms): attention near 0.5, the sigmoid unsaturated.

    Gradient for T* (the learner's v): computed as a *forward* convolution (:class:`_Convolution`),
    not by oneDNN's backward-data kernel, whose result depends on the thread count on AVX2 CPUs (it
    differed in the last bits between 1 and 2 threads on an AMD EPYC, so a learner's run depended on
    the machine's load) and which took 4.9 ms per step there against 0.3 ms for the forward form.

    Speed: oneDNN computes this one-output convolution with the output channel padded to a block
    of 16 (measured 1.5 ms forward per step at the paper size, 1 thread, on an Intel Xeon), the
    largest cost of inference.  ``direct=True`` (opt-in) runs it as a direct C++ loop instead
    (``snn_cl/nn/csrc/readout.cpp``: forward, and the gradients for T* and Psi), the same sums in another
    order: equal to rounding, not bit for bit; float32 on the CPU only, elsewhere it is oneDNN.

    Args:
        n_kernels: M (64).
        kernel_size: r (12), or ``(height, width)``.
        generator: torch.Generator for the initialisation (None: torch's global generator).
        direct: the direct C++ convolution (see above); an attribute, may be changed later.
    """

    def __init__(
        self,
        n_kernels: int = 64,
        kernel_size: int | tuple[int, int] = 12,
        *,
        generator: torch.Generator | None = None,
        direct: bool = False,
    ):
        super().__init__()
        self.direct = bool(direct)
        self.n_kernels = _positive_int("AttentionReadout", "n_kernels", n_kernels)
        kh, kw = kernel_shape("AttentionReadout", kernel_size)
        self.kernel_shape = (kh, kw)
        #: r for a square kernel (the paper's), else (height, width)
        self.kernel_size = kh if kh == kw else (kh, kw)
        # (before, after) for a square kernel; per dimension ((top, bottom), (left, right)) otherwise
        self.padding = same_padding(kh) if kh == kw else (same_padding(kh), same_padding(kw))
        self._pad = (*same_padding(kw), *same_padding(kh))  # F.pad's (left, right, top, bottom)
        self.weight = nn.Parameter(torch.empty(1, self.n_kernels, kh, kw))
        self.bias = nn.Parameter(torch.empty(1))
        self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """PyTorch's ``nn.Conv2d`` initialisation, from ``generator``."""
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5), generator=generator)
        bound = 1.0 / math.sqrt(self.n_kernels * self.kernel_shape[0] * self.kernel_shape[1])
        nn.init.uniform_(self.bias, -bound, bound, generator=generator)

    def parameter_count(self) -> int:
        """Number of learned values: ``M r^2 + 1`` (9,217 at the paper size)."""
        return self.weight.numel() + self.bias.numel()

    def forward(self, scaled_rates: torch.Tensor) -> torch.Tensor:
        if (
            not isinstance(scaled_rates, torch.Tensor)
            or scaled_rates.ndim != 4
            or scaled_rates.shape[1] != self.n_kernels
        ):
            got = list(scaled_rates.shape) if isinstance(scaled_rates, torch.Tensor) else type(scaled_rates).__name__
            raise ValueError(f"AttentionReadout: expected T* of shape [B, M = {self.n_kernels}, D_x, D_y], got {got}")
        padded = F.pad(scaled_rates, self._pad)  # (left, right, top, bottom): zeros
        # direct, CPU float32 (backend.py); the C++ loop assumes a square kernel
        kernels = (
            backend.kernels(self, "readout", padded, self.weight)
            if self.kernel_shape[0] == self.kernel_shape[1]
            else None
        )
        if kernels is not None:
            return _DirectConvolution.apply(padded, self.weight, self.bias, kernels)
        return _Convolution.apply(padded, self.weight, self.bias)

    def attention(self, scaled_rates: torch.Tensor) -> torch.Tensor:
        """The attention map ``A = sigmoid(logits)``, ``[B, 1, D_x, D_y]`` in (0, 1)."""
        return torch.sigmoid(self(scaled_rates))

    def extra_repr(self) -> str:
        return (
            f"n_kernels={self.n_kernels}, kernel_size={self.kernel_size}, padding={self.padding}, direct={self.direct}"
        )


class _Convolution(torch.autograd.Function):
    """``F.conv2d(padded, weight, bias)`` (one output channel) whose input gradient is a forward
    convolution: the full correlation of the output gradient with the flipped kernel,
    ``conv2d(pad(g, r - 1), flip(Psi)^T)``, which gives the same bits for any thread count (tested)
    and agrees with oneDNN's backward-data kernel to float32 rounding.  Psi's and b's gradients are the
    call autograd makes for them (bit-identical to it, and thread-independent)."""

    @staticmethod
    def forward(ctx, padded, weight, bias):
        ctx.save_for_backward(padded, weight)
        return F.conv2d(padded, weight, bias)

    @staticmethod
    def backward(ctx, grad):
        padded, weight = ctx.saved_tensors
        need_input, need_weight, need_bias = ctx.needs_input_grad
        grad_input = grad_weight = grad_bias = None
        if need_input:
            kh, kw = weight.shape[-2] - 1, weight.shape[-1] - 1
            grad_input = F.conv2d(F.pad(grad, (kw, kw, kh, kh)), weight.flip(-1, -2).transpose(0, 1))
        if need_weight or need_bias:  # the call autograd makes, for Psi and b only (thread-independent, tested)
            _, grad_weight, grad_bias = torch.ops.aten.convolution_backward(
                grad,
                padded,
                weight,
                [weight.shape[0]],
                [1, 1],
                [0, 0],
                [1, 1],
                False,
                [0, 0],
                1,
                [False, bool(need_weight), bool(need_bias)],
            )
        return grad_input, grad_weight, grad_bias


class _DirectConvolution(torch.autograd.Function):
    """The readout's convolution (padded input, one output channel) with the C++ kernels of
    ``snn_cl/nn/csrc/readout.cpp``; first-order gradients for the input, Psi and b."""

    @staticmethod
    def forward(ctx, padded, weight, bias, kernels):
        padded, weight = padded.contiguous(), weight.contiguous()
        ctx.save_for_backward(padded, weight)
        ctx.kernels = kernels  # the extension's functions, or torch.ops.snn_cl when traced
        return kernels.readout_forward(padded, weight, bias.contiguous())

    @staticmethod
    def backward(ctx, grad):
        padded, weight = ctx.saved_tensors
        need_input, need_weight, need_bias = ctx.needs_input_grad[:3]
        grad_input, grad_weight = ctx.kernels.readout_backward(
            grad.contiguous(), padded, weight, need_input, need_weight
        )
        grad_bias = grad.sum().reshape(1) if need_bias else None
        return (grad_input if need_input else None, grad_weight if need_weight else None, grad_bias, None)
