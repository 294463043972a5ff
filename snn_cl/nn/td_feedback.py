"""Task-driven feedback synapse (eqs. ``epsig``, ``firstlololffff``, ``stdprew1``).

The readout (a later module) computes ``v = dL_sup / dc`` (eq. ``taskdrivcont``), ``M`` values per
patch position. This module turns it into push-pull spike trains ``u = LIF_pp{v}`` (eq. ``epsig``)
and applies the extra STDP terms to the shared dictionary:

* error layer (eq. ``firstlololffff``): ``Phi_j,i -= lambda_s dw_STDP{post s_j, pre u_i}``;
* coding layer (eq. ``stdprew1``): ``Phi^T_i,j -= lambda_s dw_STDP{post u_i, pre s_j}``.

``Phi`` and ``Phi^T`` are one tensor here, so the two terms are averaged (each layer's copy would take
its own step; their mean keeps the expected step of one copy): in expectation
``dPhi = -lambda_s eta_2 K s v^T`` (the TD term descends L_sup: ``E[dPhi] ~ -s v^T``, docs/equations.md, ``finalparts``). ``u`` is used for learning only; it
does not enter the coding or error currents.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from . import backend
from .functional.lif import LIFParameters
from .functional.numerics import FLUSH_EVERY, flush_tiny_
from .functional.stdp import STDPParameters
from .neuron_models import PushPullLIF, PushPullNeuron


class TDFeedbackSynapse(nn.Module):
    """Carries the task-driven signal into STDP on ``net.phi`` (a :class:`~snn_cl.nn.dlbp.ConvDLBP`).

    Call ``td(v)`` once per network step, after ``net(spikes)``: ``v`` is ``[B, M, D_x, D_y]`` (the
    readout's layout) or ``[B, P, M]``; returns the signed TD spikes ``u`` ``[B, P, M]``.

    Args:
        net: the network whose ``phi`` learns; its current input spikes are the ``s`` of the rules.
        strength: lambda_s (0.8, section ``antistd``).
        lif: LIF parameters of the push-pull pair that encodes v (paper defaults).
        v_gain: v is multiplied by this before the LIF (the scale of dL/dc is arbitrary).
        params: STDP parameters (standard amplitudes; eta_2 = 0.05).
        weight_decay: lambda_2 applied by this rule (default 0: the unsupervised rule already applies
            ``-eta_2 lambda_2 Phi`` once per step, eq. ``taskdriveq``).
        enabled: when False (e.g. pruned because L_sup < theta_th) u is still produced, Phi is untouched.
        neuron: the pair's neuron model (:mod:`snn_cl.nn.neuron_models`); default the push-pull LIF
            with ``lif``'s parameters (the network's own model is for its layers; pass it here too
            for one model throughout, as :class:`~snn_cl.learn.ContinualDetector` does).

    Kernels follow the network's flags (:func:`snn_cl.nn.backend.kernels`): with ``net.fused`` (the
    default) or ``net.sparse_kernels`` the push-pull step and the four trace steps run as C++ passes
    with the eager arithmetic (bit-identical, tested), as the network's own push-pull updates do;
    with the opt-in ``net.sparse_kernels`` the update of Phi follows the active inputs and the TD
    spikes.
    """

    def __init__(
        self,
        net,
        *,
        strength: float = 0.8,
        lif: LIFParameters = LIFParameters(),
        v_gain: float = 1.0,
        params: STDPParameters = STDPParameters(),
        weight_decay: float = 0.0,
        enabled: bool = True,
        neuron: PushPullNeuron | None = None,
    ):
        super().__init__()
        for what, dt in (("LIF", lif.dt), ("STDP", params.dt)):
            if abs(dt - net.dt) > 1e-12:
                raise ValueError(
                    f"TDFeedbackSynapse: expected {what} parameters at the network's time step, got "
                    f"dt = {dt} for a network with dt = {net.dt}"
                )
        if neuron is None:
            neuron = PushPullLIF(lif, owner="TDFeedbackSynapse")  # checks: scalar parameters, reset to 0
        elif not isinstance(neuron, PushPullNeuron):
            raise ValueError(f"TDFeedbackSynapse: expected neuron to be a PushPullNeuron, got {type(neuron).__name__}")
        self.neuron = neuron
        self.net = [net]  # not a child: the network's state_dict stays its own
        self.strength, self.lif_params, self.v_gain = float(strength), lif, float(v_gain)
        self.params, self.weight_decay, self.enabled = params, float(weight_decay), bool(enabled)
        B, P, M = net.batch_size, net.n_patches, net.n_kernels
        C, H, W = net.in_channels, net.height, net.width
        z = lambda *s: torch.zeros(*s, dtype=torch.float32, device=net.phi.device)
        for name in neuron.state_names:  # v_pos, v_neg_negated for the LIF
            self.register_buffer(name, z(B, P, M))
        self.register_buffer("u_pre_trace", z(B, P, M))  # tau+
        self.register_buffer("u_post_trace", z(B, P, M))  # tau-
        self.register_buffer("s_pre_trace", z(B, C, H, W))  # tau+, per pixel (patches share pixels)
        self.register_buffer("s_post_trace", z(B, C, H, W))  # tau-
        self.register_buffer("td_spikes", z(B, P, M), persistent=False)
        # per-step work space, allocated once: the input as float, the Z terms, and the stacked
        # operands of the update's convolution (see _conv_update)
        self.register_buffer("_s", z(B, C, H, W), persistent=False)
        self.register_buffer("_z_u", z(B, P, M), persistent=False)
        self.register_buffer("_z_s", z(B, C, H, W), persistent=False)
        self.register_buffer("_images", z(C, 2 * B, H, W), persistent=False)
        self.register_buffer("_maps", z(M, 2 * B, *net.grid), persistent=False)
        self.register_buffer("steps", torch.zeros((), dtype=torch.int64, device=net.phi.device))

    def reset_state(self) -> None:
        for buf in self.buffers():
            buf.zero_()

    def _neuron_state(self) -> tuple[torch.Tensor, ...]:
        return tuple(self._buffers[name] for name in self.neuron.state_names)

    def _as_rows(self, v: torch.Tensor) -> torch.Tensor:
        net = self.net[0]
        B, P, M, (Dx, Dy) = net.batch_size, net.n_patches, net.n_kernels, net.grid
        if tuple(v.shape) == (B, M, Dx, Dy):
            return v.permute(0, 2, 3, 1).reshape(B, P, M)
        if tuple(v.shape) == (B, P, M):
            return v
        raise ValueError(
            f"TDFeedbackSynapse: expected v of shape [B, M, D_x, D_y] = {[B, M, Dx, Dy]} or "
            f"[B, P, M] = {[B, P, M]}, got {list(v.shape)}"
        )

    @torch.no_grad()
    def forward(self, v: torch.Tensor) -> torch.Tensor:
        net = self.net[0]
        v = self._as_rows(v.detach()).to(self.v_pos.dtype)  # the state's dtype: float32, or float64 after .double()
        if self.v_gain != 1.0:  # v * 1 is v: skip the copy
            v = v * self.v_gain
        sp = self.params
        learn = self.enabled and self.strength != 0.0
        kernels = backend.kernels(net, "exact", v)  # the network's fused or sparse_kernels (backend.py)
        if kernels is not None:
            # the same arithmetic as the eager branch, in three passes instead of ~20 kernels (bit-identical)
            s = self._s.copy_(net.input_spikes)  # 0/1 as float, into the buffer
            u = self.td_spikes
            self.neuron.step_(v.contiguous(), self._neuron_state(), u, kernels if self.neuron.fused_lif else None)
            z_u = self._z_u if learn else None
            z_s = self._z_s if learn else None
            kernels.trace_step_(
                u, self.u_pre_trace, self.u_post_trace, z_u, sp.decay_plus, sp.decay_minus, sp.a_plus, sp.a_minus
            )
            kernels.trace_step_(
                s, self.s_pre_trace, self.s_post_trace, z_s, sp.decay_plus, sp.decay_minus, sp.a_plus, sp.a_minus
            )
            if learn:
                self._learn(net, u, s, z_u, z_s)
        else:
            s = net.input_spikes.to(self.v_pos.dtype)
            u = self.td_spikes
            self.neuron.step_(v.contiguous(), self._neuron_state(), u)
            self.u_pre_trace.mul_(sp.decay_plus).add_(u)  # includes this step (tau = 0 potentiates)
            self.s_pre_trace.mul_(sp.decay_plus).add_(s)
            self.u_post_trace.mul_(sp.decay_minus)  # strictly earlier spikes, decayed to now
            self.s_post_trace.mul_(sp.decay_minus)
            if learn:
                z_u = sp.a_plus * self.u_pre_trace - sp.a_minus * self.u_post_trace
                z_s = sp.a_plus * self.s_pre_trace - sp.a_minus * self.s_post_trace
                self._learn(net, u, s, z_u, z_s)
            self.u_post_trace.add_(u)
            self.s_post_trace.add_(s)
        self.steps.add_(1)  # in place (an augmented assignment goes through Module.__setattr__)
        if int(self.steps) % FLUSH_EVERY == 0:
            flush_tiny_(
                *self.neuron.flush_state(self._neuron_state()),
                self.u_pre_trace,
                self.u_post_trace,
                self.s_pre_trace,
                self.s_post_trace,
            )
        return u

    def _learn(self, net, u, s, z_u, z_s):
        """``dPhi[(c, ky, kx), m] = sum_{b, i, j} s[b, c, d i + ky, d j + kx] Z_u[b, m, i, j]
        + Z_s[b, c, d i + ky, d j + kx] u[b, m, i, j]`` with ``Z_u = A+ x_u - A- y_u`` (post s, pre u)
        and ``Z_s = A+ x_s - A- y_s`` (post u, pre s), applied as ``Phi -= lambda_s eta_2 / (2 R) dPhi``.

        Default: one dilated convolution (:meth:`_conv_update`). With the network's opt-in
        ``sparse_kernels`` the same two sums run over the active inputs (``net.input_pairs``) and
        the TD spikes (C++ ``td_sparse_update``): equal to rounding, not bit for bit.
        """
        sp = self.params
        B, P, M = net.batch_size, net.n_patches, net.n_kernels
        l, d, Dy = net.kernel_size, net.stride, net.grid[1]
        kernels = backend.kernels(net, "spike", z_u)
        if kernels is not None:
            dw = kernels.td_sparse_update(net.input_pairs, z_u.view(B * P, M), u.view(B * P, M), z_s, Dy, l, d)
        else:
            dw = self._conv_update(net, u, s, z_u, z_s)
        phi = net.phi
        if self.weight_decay:
            phi.mul_(1.0 - sp.eta * self.weight_decay)
        phi.sub_(dw, alpha=0.5 * self.strength * sp.eta / (B * P))

    def _conv_update(self, net, u, s, z_u, z_s):
        """Both TD terms as one ``conv2d`` (sum over patches = correlation over positions): the
        ``[C, 2B, H, W]`` stack (s, Z_s) with the ``[M, 2B, D_x, D_y]`` stack (Z_u, u) at dilation d,
        cropped to l x l. It reads the per-pixel traces directly (no ``[P, N]`` unfold); 3x faster
        than unfold + GEMM here."""
        B, M, N = net.batch_size, net.n_kernels, net.n_inputs
        C, l, d, (Dx, Dy) = net.in_channels, net.kernel_size, net.stride, net.grid
        H, W, P = net.height, net.width, net.n_patches
        images, maps = self._images, self._maps
        if images.dtype != s.dtype or torch.compiler.is_compiling():  # the buffers are the state's dtype
            images = torch.empty(C, 2 * B, H, W, dtype=s.dtype, device=s.device)
            maps = torch.empty(M, 2 * B, Dx, Dy, dtype=s.dtype, device=s.device)
        # channel 2 b + k of both operands: (s, Z_u) for k = 0, (Z_s, u) for k = 1, written in place
        image_slots, map_slots = images.view(C, B, 2, H, W), maps.view(M, B, 2, P)
        image_slots[:, :, 0].copy_(s.transpose(0, 1))
        image_slots[:, :, 1].copy_(z_s.transpose(0, 1))
        map_slots[:, :, 0].copy_(z_u.view(B, P, M).permute(2, 0, 1))
        map_slots[:, :, 1].copy_(u.view(B, P, M).permute(2, 0, 1))
        out = F.conv2d(images, maps, dilation=d)  # [C, M, >= l, >= l]
        return out[:, :, :l, :l].permute(0, 2, 3, 1).reshape(N, M)  # [C, l, l, M], n = (c, ky, kx)
