"""Convolutional DLBP network (Fig. ``fig1``): coding layer, error layer, shared dictionary Phi.

The network of Fig. ``fig1`` is swept over the ``P = D_x * D_y`` patches (eq. ``dimension``) of a
``[B, C, H, W]`` binary input with one shared ``Phi`` (``N x M``, ``N = C * l * l``) and one lateral
matrix ``W = eta_1 W~ - I`` (``M x M``). Per patch ``p`` and step ``k`` (the ISTA reading of eq. ``infer``,
docs/equations.md; all currents are PSC-filtered, eq. ``inee``)::

    coding layer (eq. infer):  J_c = PSC{eta_1 Phi^T s}  +  PSC{-q W c_{k-1}}      c_k = LIF_pp{J_c}
    error layer  (eq. eerr):   J_e = PSC{q Phi c_k - s}                             e_k = LIF_pp{J_e}

Input rates are in Hz (unit-area PSC). ``q`` (``spike_charge``) is the value a network spike carries
(the unit convention, docs/lab/decisions.md): ``"charge"`` (default, q = tau_m * mu: the current that makes a
non-leaky LIF fire at that rate; the push-pull LIF is then a unit-slope soft threshold and the rate
fixed point is the Lasso of eq. ``lassodefdivc`` with lambda_1 ~ mu / (2 eta_1)), ``"step"``
(q = dt: coding rates counted per step; an elastic net with a large ridge, kept for comparison) or a
float.

Only the coding layer is needed for inference; the error layer exists for learning (STDP on Phi).

Performance (docs/model.md, "Performance"): the input is ~97 % zeros, so ``Phi^T s`` follows the
active pixels (a precomputed pixel -> (patch, offset) table, a C++ counting sort and ``embedding_bag``),
the filters act after the weights on the small side, ``Phi c`` enters the error current
incrementally, and the big error-layer state is updated in place with no per-step allocation of
``[P, N]`` temporaries.  By default the push-pull updates run as fused C++ passes bit-identical to
the eager kernels (``fused=True``); ``sparse_kernels=True`` (opt-in) makes the learning path follow
the spikes, equal to the default only to rounding.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import backend
from .functional.lif import LIFParameters
from .functional.numerics import FLUSH_EVERY, flush_tiny_, flush_tiny_due_, single_threaded
from .functional.psc import PSCParameters
from .functional.stdp import STDPParameters
from .neuron_models import PushPullLIF, PushPullNeuron
from .plasticity import PlasticityRule, RateSTDP, TraceSTDP


def _positive_int(name, value):
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"ConvDLBP: expected {name} to be a positive int, got {value!r}")
    return value


def patch_grid(height: int, width: int, kernel_size: int, stride: int) -> tuple[int, int]:
    """Eq. ``dimension``: ``(D_x, D_y) = ((H - l) // d + 1, (W - l) // d + 1)`` (floor; 130x173 -> 21x29)."""
    return (height - kernel_size) // stride + 1, (width - kernel_size) // stride + 1


def _refresh_after_load(module, incompatible_keys) -> None:
    module._refresh()


class ConvDLBP(nn.Module):
    """Convolutional SNN-STDP dictionary-learning / basis-pursuit network (eqs. ``infer``, ``eerr``).

    ``net(spikes)`` advances one step of ``dt`` on a ``[B, C, H, W]`` binary input (bool or 0/1) and
    returns this step's signed coding spikes as ``[B, M, D_x, D_y]`` (a view of ``coding_spikes``,
    ``[B, P, M]``, patch index ``p = i_x * D_y + i_y``). The state (membranes, PSC currents, step
    count, the traces of attached rules) lives in buffers: :meth:`reset_state` sets it to rest and
    ``state_dict`` / ``load_state_dict`` stop and resume a run bit for bit. ``phi`` and ``w_tilde`` are
    ``nn.Parameter`` with ``requires_grad=False``: nothing here builds an autograd graph.

    Args (defaults: Tables ``paramsdvstrain1`` / ``paramsdvstrain2``):
        height, width, in_channels: input size (130 x 173, 2 polarities).
        kernel_size, stride: patch size l = 30 and stride d = 5.
        n_kernels: M = 64 coding neuron pairs per patch.
        eta1: output convergence rate eta_1 = 0.07 (eq. ``infer``).
        lif: LIF parameters (mu = 0.15, tau_m = 0.07 s, dt = 5 ms).
        neuron: the layers' neuron model (:mod:`snn_cl.nn.neuron_models`); default the paper's
            push-pull LIF pair with ``lif``'s parameters. Another model runs the eager kernels for its
            own update (the fused C++ updates are the LIF's); ``dt`` is still ``lif.dt``.
        psc: PSC parameters (tau_s = 0.01 s).
        spike_charge: ``"charge"`` (default), ``"step"`` or a float (see module docstring).
        lateral: ``"exact"`` (W~ = Phi^T Phi, recomputed whenever Phi changes) or ``"learned"``
            (W~ changes only through a rule, e.g. :meth:`add_lateral_stdp`; starts at Phi^T Phi).
        init_std: Phi ~ N(0, init_std^2) (0.01).
        batch_size: B independent input streams (the state is per stream, the weights are shared and
            learn from all streams; see docs/model.md, "Batch").
        error_layer: simulate the error layer (needed by STDP on Phi; inference does not need it).
        dictionary: optional initial Phi ``[N, M]`` (overrides ``init_std``).
        generator: torch.Generator for the initialisation.
        fused: run the error layer's push-pull update as one fused C++ kernel (``snn_cl/nn/csrc``,
            bit-identical to the eager kernels, ~3x faster; the default; built once per machine on
            first use, ~40 s, with a notice; CPU only; falls back to eager with a warning if it cannot
            be built). ``False`` runs the eager kernels (the reference the fused one is tested against).
        sparse_kernels: spike-driven C++ kernels for the learning path (``snn_cl/nn/csrc``; off by
            default here, on in :class:`~snn_cl.learn.ContinualDetector`'s default configuration):
            the error current's ``Phi c`` over each patch's coding spikes fused with the push-pull
            update, and, through the rules that follow this flag (:class:`TraceSTDP` on the error
            layer, :class:`TDFeedbackSynapse`), their outer products over the spikes. The same sums
            in another order than the BLAS/oneDNN calls of the default path: results agree with it to
            float32 rounding, not bit for bit (docs/lab/decisions.md, "Spike-driven kernels", for the
            measured effect).
            Both flags are this module's choice; :func:`snn_cl.nn.backend.use` (or ``SNN_CL_KERNELS``)
            can turn every C++ kernel off, and :func:`snn_cl.nn.backend.kernels` decides.
    """

    def __init__(
        self,
        height: int = 130,
        width: int = 173,
        in_channels: int = 2,
        kernel_size: int = 30,
        stride: int = 5,
        n_kernels: int = 64,
        *,
        eta1: float = 0.07,
        lif: LIFParameters = LIFParameters(),
        psc: PSCParameters = PSCParameters(),
        spike_charge: str | float = "charge",
        lateral: str = "exact",
        init_std: float = 0.01,
        batch_size: int = 1,
        error_layer: bool = True,
        dictionary: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        fused: bool = True,
        sparse_kernels: bool = False,
        neuron: PushPullNeuron | None = None,
    ):
        super().__init__()
        self.height = _positive_int("height", height)
        self.width = _positive_int("width", width)
        self.in_channels = _positive_int("in_channels", in_channels)
        self.kernel_size = _positive_int("kernel_size", kernel_size)
        self.stride = _positive_int("stride", stride)
        self.n_kernels = _positive_int("n_kernels", n_kernels)
        self.batch_size = _positive_int("batch_size", batch_size)
        if kernel_size > min(height, width):
            raise ValueError(
                f"ConvDLBP: expected kernel_size <= min(height, width) = {min(height, width)}, got {kernel_size}"
            )
        if not (isinstance(eta1, (int, float)) and math.isfinite(eta1) and eta1 > 0):
            raise ValueError(f"ConvDLBP: expected a finite eta1 > 0, got {eta1!r}")
        if abs(lif.dt - psc.dt) > 1e-12:
            raise ValueError(f"ConvDLBP: expected the LIF and PSC to share dt, got {lif.dt} and {psc.dt}")
        if neuron is None:
            neuron = PushPullLIF(lif, owner="ConvDLBP")  # checks: scalar parameters, reset to 0
        elif not isinstance(neuron, PushPullNeuron):
            raise ValueError(f"ConvDLBP: expected neuron to be a PushPullNeuron, got {type(neuron).__name__}")
        self.neuron = neuron
        if lateral not in ("exact", "learned"):
            raise ValueError(f"ConvDLBP: expected lateral 'exact' or 'learned', got {lateral!r}")
        self.eta1 = float(eta1)
        self.lif_params, self.psc_params = lif, psc
        self.dt = float(lif.dt)
        if spike_charge == "step":
            q = self.dt
        elif spike_charge == "charge":
            q = neuron.charge
        elif isinstance(spike_charge, (int, float)) and not isinstance(spike_charge, bool) and spike_charge > 0:
            q = float(spike_charge)
        else:
            raise ValueError(f"ConvDLBP: expected spike_charge 'step', 'charge' or a float > 0, got {spike_charge!r}")
        self.spike_charge_mode = spike_charge
        self.spike_charge = q
        self.lateral = lateral
        self.error_layer = bool(error_layer)
        self.fused = bool(fused)
        self.sparse_kernels = bool(sparse_kernels)

        self.grid = patch_grid(height, width, kernel_size, stride)
        self.n_patches = self.grid[0] * self.grid[1]
        self.n_inputs = in_channels * kernel_size * kernel_size
        N, M = self.n_inputs, self.n_kernels
        if dictionary is not None:
            dictionary = torch.as_tensor(dictionary, dtype=torch.float32)
            if dictionary.shape != (N, M):
                raise ValueError(
                    f"ConvDLBP: expected dictionary of shape {(N, M)} (N = C*l*l, M), got {tuple(dictionary.shape)}"
                )
            phi = dictionary.clone(memory_format=torch.contiguous_format)  # a transposed one too
        else:
            if not (init_std > 0):
                raise ValueError(f"ConvDLBP: expected init_std > 0, got {init_std!r}")
            phi = torch.randn(N, M, generator=generator) * init_std
        self.phi = nn.Parameter(phi, requires_grad=False)
        with single_threaded():
            self.w_tilde = nn.Parameter(phi.t() @ phi, requires_grad=False)
        self.plasticity = nn.ModuleDict()

        self._build_pixel_table()
        self._allocate_state()
        self._cache_key = None
        # the caches a traced step reads as they are (forward, "traced"): set now, after a load
        # and after a cast; an eager step refreshes them itself whenever Phi or W~ changed
        self._refresh()
        self.register_load_state_dict_post_hook(_refresh_after_load)

    # ------------------------------------------------------------------ construction helpers
    def _build_pixel_table(self):
        C, H, W, l, d = self.in_channels, self.height, self.width, self.kernel_size, self.stride
        Dx, Dy = self.grid
        N = self.n_inputs
        P_N = self.n_patches * N * self.batch_size
        p = torch.arange(self.n_patches)
        py, px = p // Dy, p % Dy
        n = torch.arange(N)
        ch, ky, kx = n // (l * l), (n // l) % l, n % l
        pix = ch[None, :] * (H * W) + (py[:, None] * d + ky[None, :]) * W + (px[:, None] * d + kx[None, :])
        flat_pair = (p[:, None] * N + n[None, :]).reshape(-1)
        pix = pix.reshape(-1)
        order = torch.argsort(pix, stable=True)
        pix_sorted, pair_sorted = pix[order], flat_pair[order]
        counts = torch.bincount(pix_sorted, minlength=C * H * W)
        k_max = int(counts.max())
        starts = torch.cumsum(counts, 0) - counts
        slot = torch.arange(pix_sorted.numel()) - starts[pix_sorted]
        table = torch.full((C * H * W, k_max), -1, dtype=torch.int32 if P_N < 2**31 else torch.int64)
        table[pix_sorted, slot] = pair_sorted.to(table.dtype)
        # pixel -> flat (patch * N + offset) pairs, -1 padded; up to ceil(l/d)^2 = 36 per pixel
        self.register_buffer("_pair_table", table, persistent=False)

    def _allocate_state(self):
        B, P, M, N = self.batch_size, self.n_patches, self.n_kernels, self.n_inputs
        z = lambda *shape: torch.zeros(*shape, dtype=torch.float32, device=self.phi.device)
        self.register_buffer("step", torch.zeros((), dtype=torch.int64, device=self.phi.device))
        self.register_buffer("input_current", z(B, P, M))  # PSC{eta_1 Phi^T s}
        self.register_buffer("lateral_current", z(B, P, M))  # PSC{-q W c}
        # the neuron model's state per coding neuron pair: coding_v_pos, coding_v_neg_negated for the LIF
        for name in self.neuron.state_names:
            self.register_buffer(f"coding_{name}", z(B, P, M))
        self.register_buffer("coding_spikes", z(B, P, M), persistent=False)
        self.register_buffer("_coding_current", z(B, P, M), persistent=False)
        NE = N if self.error_layer else 0
        self.register_buffer("error_current", z(B, P, NE))  # PSC{q Phi c - s}
        for name in self.neuron.state_names:
            self.register_buffer(f"error_{name}", z(B, P, NE))
        self.register_buffer("_error_spikes", z(B, P, NE), persistent=False)  # this step's signed error spikes
        self.register_buffer(
            "input_spikes",
            torch.zeros(B, self.in_channels, self.height, self.width, dtype=torch.bool),
            persistent=False,
        )
        self.register_buffer("input_pairs", torch.zeros(0, dtype=torch.int64), persistent=False)

    def reset_state(self) -> None:
        """Set membranes, currents, the step count and all attached rules' traces back to rest."""
        for name in ("step", "input_current", "lateral_current", "coding_spikes", "error_current", "_error_spikes"):
            getattr(self, name).zero_()
        for t in (*self._neuron_state("coding"), *self._neuron_state("error")):
            t.zero_()
        self.input_spikes.zero_()
        self.input_pairs = self.input_pairs[:0]
        for rule in self.plasticity.values():
            rule.reset_state()

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        self._cache_key = None  # the cached products follow the new dtype or device
        self._refresh()
        return self

    # ------------------------------------------------------------------ derived quantities
    @property
    def lateral_weights(self) -> torch.Tensor:
        """``W = eta_1 W~ - I_M`` (eq. ``infer``)."""
        return self.eta1 * self.w_tilde - torch.eye(
            self.n_kernels, dtype=self.w_tilde.dtype, device=self.w_tilde.device
        )

    def parameter_count(self) -> int:
        """Number of learned values (Phi and W~): 64*1800 + 64*64 = 119,296 at the paper size."""
        return self.phi.numel() + self.w_tilde.numel()

    @property
    def coding_spike_map(self) -> torch.Tensor:
        """This step's coding spikes as ``[B, M, D_x, D_y]`` (a view of ``coding_spikes``)."""
        B, (Dx, Dy), M = self.batch_size, self.grid, self.n_kernels
        return self.coding_spikes.view(B, Dx, Dy, M).permute(0, 3, 1, 2)

    def spike_count(self, name: str) -> int | None:
        """The number of nonzero entries of this step's spikes ``name`` where the step counted them
        (``"coding_spikes"`` on the fused kernels), else None: the rules' shortcut past counting."""
        return self.__dict__.get("_coding_spike_count") if name == "coding_spikes" else None

    @property
    def error_spikes(self) -> torch.Tensor:
        """This step's signed error spikes ``[B, P, N]`` (float)."""
        if not self.error_layer:
            raise RuntimeError("ConvDLBP: error_spikes needs error_layer=True")
        return self._error_spikes

    def _neuron_state(self, layer: str, rows: int | None = None) -> tuple[torch.Tensor, ...]:
        """The neuron model's state tensors of ``layer`` (``"coding"`` or ``"error"``), as ``[rows, -1]``
        views when ``rows`` is given."""
        state = tuple(self._buffers[f"{layer}_{name}"] for name in self.neuron.state_names)
        return state if rows is None else tuple(t.view(rows, -1) for t in state)

    def patch_input(self) -> torch.Tensor:
        """This step's input unfolded per patch, ``[B, P, N]`` float 0/1 (the ``s`` each patch sees)."""
        out = torch.zeros(
            self.batch_size * self.n_patches * self.n_inputs, dtype=self.phi.dtype, device=self.phi.device
        )
        out[self.input_pairs] = 1.0
        return out.view(self.batch_size, self.n_patches, self.n_inputs)

    def _refresh(self) -> None:
        key = (
            self.phi._version,
            self.w_tilde._version,
            self.phi.data_ptr(),
            self.w_tilde.data_ptr(),
            self.sparse_kernels,
        )
        if key == self._cache_key:
            return
        with torch.no_grad():
            if self.lateral == "exact":
                with single_threaded():  # the same bits for any thread count (functional/numerics.py)
                    torch.mm(self.phi.t(), self.phi, out=self.w_tilde.data)
            g, q = self.psc_params.gain, self.spike_charge
            self._lat_mat = (-(g * q) * self.lateral_weights.t()).contiguous()  # -q W c into the coding current
            # the spike-driven error layer reads Phi's columns as contiguous rows
            self._phi_t = self.phi.t().contiguous() if self.sparse_kernels else None
        self._cache_key = key  # writing through .data above leaves w_tilde's version as it was

    # ------------------------------------------------------------------ dynamics
    def _check_input(self, spikes: torch.Tensor) -> torch.Tensor:
        expected = (self.batch_size, self.in_channels, self.height, self.width)
        if not isinstance(spikes, torch.Tensor):
            raise ValueError(f"ConvDLBP: expected a torch.Tensor of shape {expected}, got {type(spikes).__name__}")
        if spikes.device.type == "meta":
            raise ValueError("ConvDLBP: expected input spikes with values, got a tensor on the meta device (no data)")
        if tuple(spikes.shape) != expected:
            raise ValueError(
                f"ConvDLBP: expected input spikes of shape [B, C, H, W] = {list(expected)}, got {list(spikes.shape)}"
            )
        if spikes.dtype != torch.bool:
            if spikes.is_floating_point() or spikes.dtype in (
                torch.int8,
                torch.uint8,
                torch.int16,
                torch.int32,
                torch.int64,
            ):
                bad = (spikes != 0) & (spikes != 1)
                if bool(bad.any()):
                    raise ValueError(
                        "ConvDLBP: expected binary input spikes (bool or 0/1), got values other "
                        f"than 0 and 1 (e.g. {spikes[bad][0].item()})"
                    )
                spikes = spikes != 0
            else:
                raise ValueError(f"ConvDLBP: expected bool or numeric input spikes, got dtype {spikes.dtype}")
        return spikes.to(self.phi.device)

    def _active_pairs(self, s: torch.Tensor, kernels=None):
        """Sorted flat pair indices of this step's active inputs, with their rows, offsets and the first
        pair of each row (rows without active inputs start where the next one does)."""
        P, N = self.n_patches, self.n_inputs
        CHW = self.in_channels * self.height * self.width
        if s.is_cuda or (kernels is None and torch.compiler.is_compiling()):  # torch's ops (numpy is not traced)
            active = s.reshape(-1).nonzero().squeeze(1)
            b, pix = active // CHW, active % CHW
            pairs = self._pair_table[pix].to(torch.int64)
            flat = torch.sort((pairs + (b * (P * N))[:, None])[pairs >= 0]).values
            bp = flat // N
            return flat, bp, flat - bp * N, torch.searchsorted(bp, torch.arange(self.batch_size * P, device=bp.device))
        if kernels is not None:
            # a counting sort by row in C++, the patches of each pixel by arithmetic: the same integers
            # as the numpy path below (tested), without its gathers from the 6.5 MB pixel table
            return tuple(kernels.active_pairs(s.contiguous(), self.kernel_size, self.stride, *self.grid))
        # on the CPU numpy's small-array kernels (nonzero, masking, sort, division) are 2-4x torch's
        active = np.flatnonzero(s.numpy().reshape(-1))
        if active.size == 0:
            empty = torch.zeros(0, dtype=torch.int64)
            return empty, empty, empty, torch.zeros(self.batch_size * P, dtype=torch.int64)
        b, pix = np.divmod(active, CHW)
        pairs = self._pair_table.numpy()[pix].astype(np.int64)
        valid = pairs >= 0
        flat = np.sort((pairs + (b * (P * N))[:, None])[valid])
        bp, n = np.divmod(flat, N)
        bp = torch.from_numpy(bp)
        return (
            torch.from_numpy(flat),
            bp,
            torch.from_numpy(n),
            torch.searchsorted(bp, torch.arange(self.batch_size * P)),
        )

    @torch.no_grad()
    def forward(self, spikes: torch.Tensor) -> torch.Tensor:
        s = self._check_input(spikes)
        # traced by torch.compile (docs/model.md, "Compiling"): the same arithmetic without the
        # branches on data (the spike counts, the step count), which a graph cannot hold, and with
        # the cached lateral product as the last eager step, construction, load or cast left it
        traced = torch.compiler.is_compiling()
        if not traced:
            self._refresh()
        B, P, M = self.batch_size, self.n_patches, self.n_kernels
        beta = self.psc_params.decay

        # fused or sparse_kernels, on CPU float32 state (backend.py)
        kernels = backend.kernels(self, "exact", s, self.input_current)
        # active pixels -> flat (b * P + patch) * N + offset pairs, sorted; bp = row, n = offset
        flat, bp, n, offsets = self._active_pairs(s, kernels)
        # per-step buffers set through _buffers: Module.__setattr__ costs ~20 us a call here
        self._buffers["input_spikes"] = s
        self._buffers["input_pairs"] = flat

        # coding layer: J_c = PSC{eta_1 Phi^T s} + PSC{-q W c_prev}
        a_in = self.input_current.view(B * P, M)
        a_in.mul_(beta)
        if traced or flat.numel():  # a sum over no pair adds zeros
            a_in.add_(F.embedding_bag(n, self.phi, offsets, mode="sum"), alpha=self.psc_params.gain * self.eta1)
        j_c = torch.add(a_in, self.lateral_current.view(B * P, M), out=self._coding_current.view(B * P, M))
        c = self.coding_spikes.view(B * P, M)
        self.__dict__["_coding_spike_count"] = None  # not through Module.__setattr__ (~20 us a call)
        # the neuron model's update and c = z_pos - z_neg (the LIF's: one fused pass where the kernels run)
        neuron_kernels = kernels if self.neuron.fused_lif else None
        n_coding = self.neuron.step_(j_c, self._neuron_state("coding", B * P), c, neuron_kernels, True)
        if n_coding is not None:
            any_c = n_coding > 0
            if not traced:  # traced, the fused update returns 1, not a count
                self.__dict__["_coding_spike_count"] = n_coding
        else:
            any_c = traced or bool(c.any())
        lat = self.lateral_current.view(B * P, M)
        if any_c:
            with contextlib.nullcontext() if traced else single_threaded():  # MKL's two-thread rounding differs
                lat.addmm_(c, self._lat_mat, beta=beta)  # beta * PSC + gain * (-q W c), one pass
        else:
            lat.mul_(beta)

        if self.error_layer:
            self._error_layer_step(c, flat, offsets, any_c, kernels)
        self.step.add_(1)  # in place: "self.step += 1" would go through Module.__setattr__
        if traced:
            flush_tiny_due_(self.step, *self._decaying_state())
        elif int(self.step) % FLUSH_EVERY == 0:  # keep subnormals out of the hot loop (functional/numerics.py)
            flush_tiny_(*self._decaying_state())
        return self.coding_spike_map

    def _decaying_state(self) -> tuple[torch.Tensor, ...]:
        """The state that only decays between inputs (flushed below float32's normal range)."""
        return (
            self.input_current,
            self.lateral_current,
            *self.neuron.flush_state(self._neuron_state("coding")),
            self.error_current,
            *self.neuron.flush_state(self._neuron_state("error")),
        )

    def _error_layer_step(self, c, flat, offsets, any_c, kernels):
        """Error layer (eq. ``eerr``): ``J_e = PSC{q Phi c - s}``, ``e = LIF_pp{J_e}``."""
        B, P, N = self.batch_size, self.n_patches, self.n_inputs
        beta, gain = self.psc_params.decay, self.psc_params.gain
        j_e = self.error_current.view(B * P, N)
        state = self._neuron_state("error", B * P)
        spikes = self._error_spikes.view(B * P, N)
        fused = kernels is not None and self.neuron.fused_lif
        if fused and backend.kernels(self, "spike", j_e) is not None:
            # J_e <- beta J_e + g q Phi c - g s over each patch's coding spikes, then the push-pull
            # LIF update, in one pass (the LIF's kernel: another neuron model takes the path below)
            kernels.error_layer_sparse_(
                j_e,
                *state,
                spikes,
                c,
                self._phi_t,
                flat,
                offsets,
                beta,
                gain * self.spike_charge,
                gain,
                self.neuron.alpha,
                self.neuron.v_th,
            )
            return
        if any_c:
            # BLAS reads Phi^T as a transposed view: no per-step copy of the changing Phi
            j_e.addmm_(c, self.phi.t(), beta=beta, alpha=gain * self.spike_charge)
        else:
            j_e.mul_(beta)
        if torch.compiler.is_compiling() or flat.numel():
            j_e.view(-1).index_add_(0, flat, torch.full((flat.numel(),), -gain, dtype=j_e.dtype, device=j_e.device))
        self.neuron.step_(j_e, state, spikes, kernels if fused else None)

    def run(self, spike_steps, *, progress: bool = False):
        """Feed ``[T, B, C, H, W]`` (or an iterable of steps) and return the coding spikes ``[T, B, P, M]`` (int8)."""
        from tqdm.auto import tqdm

        steps = list(spike_steps) if not isinstance(spike_steps, torch.Tensor) else spike_steps
        out = torch.zeros(len(steps), self.batch_size, self.n_patches, self.n_kernels, dtype=torch.int8)
        for k, s in enumerate(tqdm(steps, disable=not progress, desc="ConvDLBP", unit="step")):
            self(s)
            out[k] = self.coding_spikes.to(torch.int8)
        return out

    # ------------------------------------------------------------------ learning helpers
    def add_phi_stdp(
        self,
        mode: str = "trace",
        *,
        negative: bool = False,
        strength: float = 1.0,
        params: STDPParameters = STDPParameters(),
        weight_decay: float | None = None,
        name: str | None = None,
    ) -> PlasticityRule:
        """Attach STDP on Phi with the coding spikes as pre and the error spikes as post (eq. ``eerr``).

        Standard STDP (``negative=False``) descends the reconstruction error,
        ``E[dPhi] ~ -eta_2 (Phi c - s) c^T - eta_2 lambda_2 Phi``; negative STDP (amplitudes A/100)
        ascends it (eq. ``negativeopt``). ``mode``: ``"trace"`` (eq. ``stdppp``) or ``"rate"`` (eq. ``approx``).
        """
        if not self.error_layer:
            raise ValueError("ConvDLBP.add_phi_stdp: STDP on Phi needs error_layer=True")
        cls = {"trace": TraceSTDP, "rate": RateSTDP}.get(mode)
        if cls is None:
            raise ValueError(f"ConvDLBP.add_phi_stdp: expected mode 'trace' or 'rate', got {mode!r}")
        if abs(params.dt - self.dt) > 1e-12:
            raise ValueError(
                f"ConvDLBP.add_phi_stdp: expected STDP parameters at the network's time step, got "
                f"dt = {params.dt} for a network with dt = {self.dt}"
            )
        # the rate rule's PSC rate estimate must run at the network's dt to be in Hz
        extra = {"rate_filter": PSCParameters(dt=self.dt)} if mode == "rate" else {}
        rule = cls(
            "phi",
            "coding_spikes",
            "error_spikes",
            params,
            negative=negative,
            direction=-1.0,
            strength=strength,
            weight_decay=weight_decay,
            **extra,
        )
        return rule.attach(self, name or ("phi_negative_stdp" if negative else "phi_stdp"))

    def add_lateral_stdp(self, *, eta: float | None = None, strength: float = 1.0) -> PlasticityRule:
        """Attach the lateral rule that makes W~ track Phi^T Phi (eq. ``waytocompute``); needs ``lateral='learned'``."""
        if self.lateral != "learned":
            raise ValueError("ConvDLBP.add_lateral_stdp: expected lateral='learned' (with 'exact' W~ is set directly)")
        from .lateral import LateralSTDP

        rule = LateralSTDP(
            eta=STDPParameters().eta if eta is None else eta, strength=strength, rate_filter=PSCParameters(dt=self.dt)
        )
        return rule.attach(self, "lateral_stdp")
