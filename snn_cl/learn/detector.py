"""``ContinualDetector``: the paper's whole system as one ``nn.Module`` (Fig. ``figarch2``).

SNN (coding + error layers, shared Phi, negative STDP at lambda_u) -> rate window T (N_s = 20) ->
eq. ``norm`` -> eq. ``norm2`` -> convolutional readout + sigmoid -> attention map; the readout's
gradient v = dL_sup/dT (eq. ``taskdrivcont``) goes back through the TD-feedback synapse
(eqs. ``epsig``, ``firstlololffff``, ``stdprew1``) into Phi, combined with the unsupervised term as
eq. ``taskdriveq``.  The readout (Psi, b) learns by Adam on the focal loss (eqs. ``foc1``, ``foc2``)
with median-frequency balancing; this is the only autograd in the system.

One call of :meth:`ContinualDetector.step` is one simulation step of dt (5 ms).  Continual rules
(section ``wherethresh``), all per step:

* a label map given to ``step`` is **held** until the next one (the label of an RGB frame applies
  from the first step at or after its time);
* while the held label holds no person, Psi and b are frozen (the Adam step is skipped); Phi keeps
  learning (unsupervised term, and the TD term when not pruned);
* the TD term is pruned (the synapse still encodes v, Phi is untouched by it) while the weighted-mean
  loss is below theta_th = 0.2;
* ``readout_every="step"`` computes the loss, v and an Adam step every SNN step with the held label;
  ``"label"`` only at the step a new label arrives (v is then held until the next label).

Learning is on in ``train()`` mode and off in ``eval()`` mode (or with ``learning=False``): no
plasticity, no Adam, scaler statistics frozen unless ``scaler_adapts_in_eval``.

As a torch module, ``det(spikes, labels=None)`` runs a whole time-major sequence, ``[T, C, H, W]``
or ``[T, B, C, H, W]`` for a detector built with ``streams=B``, and returns the attention maps
``[T, (B,) D_x, D_y]``: a loop of :meth:`ContinualDetector.step`, the same numerics
(docs/model.md, "Using the detector as a torch module").
"""

from __future__ import annotations

import copy
import json
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from numbers import Integral

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from snn_cl._validation import Check, Interval, NoneOr, Options, constrained, field_constraints, validate_fields
from snn_cl.labels.maps import LABEL_RULES, GridGeometry
from snn_cl.nn import ConvDLBP, LIFParameters, PSCParameters, STDPParameters, TDFeedbackSynapse, patch_grid
from snn_cl.nn.losses import focal_loss, median_frequency_weights
from snn_cl.nn.neuron_models import build_neuron, known_neuron
from snn_cl.nn.nir_graph import conv_dlbp_from_nir, require_nir, snn_nodes
from snn_cl.nn.readout import AttentionReadout, OnlineStandardScaler, RateWindow, channel_normalize, kernel_shape

from .records import StepRecord

__all__ = ["LearnerConfig", "ContinualDetector", "LEARNER_CONSTRAINTS", "READOUT_INPUTS", "memory_estimate"]

#: what the readout sees: the paper's normalised coding rates T*, or T* with one more channel that
#: gives back the event magnitude eq. norm removes (docs/model.md, "What the readout sees")
READOUT_INPUTS = ("rates", "rates_magnitude", "rates_events")

_RATE = Interval(float, 0.0, 1.0)
_NON_NEGATIVE = Interval(float, 0.0, None)
_POSITIVE = Interval(float, 0.0, None, closed="neither")
_COUNT = Interval(int, 1, None)
_FLAG = Options((True, False))


def _readout_kernel(value) -> bool:
    kernel_shape("readout_kernel", value)  # raises ValueError for anything else
    return True


_INTEGER_DTYPES = (torch.int8, torch.uint8, torch.int16, torch.int32, torch.int64)


@dataclass
class LearnerConfig:
    """Hyper-parameters of the continual learner; defaults are the paper's (Tables
    ``paramsdvstrain1`` / ``paramsdvstrain2``, sections ``wherethresh``, ``expres``, ``antistd``)
    except where docs/lab/decisions.md records a measured choice.

    Attributes:
        lambda_u: strength of the unsupervised term (negative STDP, amplitudes A/100): 0.2.
        lambda_s: strength of the supervised TD term and of L_sup for Psi: 0.8.
        unsupervised: ``"negative"`` (the paper), ``"positive"`` (standard STDP at its amplitudes A,
            the paper's worse ablation), ``"positive_a100"`` (standard STDP at the negative rule's
            amplitudes A/100: a control that changes the sign only) or ``"none"``.
        stdp_mode: ``"trace"`` (eq. ``stdppp``) or ``"rate"`` (eq. ``approx``).
        gamma: focal-loss gamma (0.5, Fig. ``choosegamma``).
        theta_th: TD pruning threshold on the weighted-mean loss (0.2).
        prune: how theta_th prunes the TD term: ``"step"`` (the default reading: the whole step's TD
            update is off when the weighted-mean loss is below theta_th) or ``"entry"`` (an option:
            only the cells whose own focal loss, unweighted, is below theta_th drop out of v, so
            the TD term follows the hard cells of every step: "sporadically learning hard
            examples only" read per output; docs/lab/decisions.md).
        lr: Adam learning rate of the readout (5e-6), default betas.
        readout_kernel: r = 12, or ``[height, width]`` in grid cells (a field of a person's shape,
            beyond the paper; stored as a tuple).
        window_steps: N_s = 20.
        td_loss: the loss whose gradient drives the TD synapse: ``"sum"`` (the per-entry loss of
            eq. ``foc1`` summed over the K outputs, weights included; the default, see docs/lab/decisions.md,
            "Summed TD loss") or
            ``"mean"`` (the weighted mean used for theta_th and Adam).
        v_gain: extra factor on v before the TD push-pull LIF.
        readout_every: ``"step"`` or ``"label"`` (see module docstring).
        scaler_momentum: None (cumulative statistics) or the exponential factor of eq. ``norm2``'s
            on-line estimates.
        scaler_adapts_in_eval: keep updating the scaler's statistics at test time.
        norm_eps: epsilon of eq. ``norm`` for silent positions.
        label_geometry: ``"receptive"`` or ``"proportional"`` (snn_cl.labels.maps).
        label_rule: ``"every_box"`` (default: cells whose centre lies in a box, and the nearest
            cells of a box that holds no centre, e.g. people in the border band, so the learner is
            shown every person the scorer counts) or ``"centre"`` (the former only), see
            :func:`snn_cl.labels.maps.label_map` and docs/lab/decisions.md, "Labels for every person";
            ``"core"``: the every_box rule on each box's central part (centre-weighted targets, beyond
            the paper), which leaves a gap between neighbours.
        readout_input: what the readout reads (an option beyond the paper, docs/model.md "What the
            readout sees"): ``"rates"`` (the paper: T*, eqs. ``norm`` / ``norm2`` of the coding
            rates, which removes each cell's activity level), ``"rates_magnitude"`` (T* and one
            channel more, each cell's ``sum_c |T|``: the magnitude eq. ``norm`` divides out,
            differentiable, so it also reaches v) or ``"rates_events"`` (T* and the input events
            per step in each cell's receptive field over the same N_s window: the density the
            no-learning references see, pooled on the cell grid).  The extra channel goes through
            eq. ``norm2``'s scaler with the others and the readout learns its weights on line.
        weight_decay: lambda_2 (0.002) of the per-step decay -eta_2 lambda_2 Phi.
        decay_mode: ``"step"``: ``-eta_2 lambda_2 Phi`` every step (the paper read literally; over a
            2-minute sequence it shrinks Phi to 0.09 of its init and the coding layer falls silent);
            ``"bounded"``: the same decay acts only on the part of each atom's norm above its norm at
            initialisation, ``phi_j -= eta_2 lambda_2 max(0, 1 - n0_j / |phi_j|) phi_j``, so it still
            bounds growth but cannot fade an atom below its init; ``"none"``: no decay. See
            docs/lab/decisions.md, "Decay mode (lambda_2 fade)".
        freeze_phi: Phi frozen (readout-only ablation).
        fused: fused C++ kernels with the eager kernels' bits (where ``sparse_kernels`` is off).
        sparse_kernels: the spike-driven C++ kernels of the SNN, the TD synapse and the readout
            (``ConvDLBP(sparse_kernels=True)``, ``AttentionReadout(direct=True)``; the default): the
            error current, STDP's and the TD term's outer products follow the spikes and the active
            inputs, and the readout's convolution is the direct kernel. Each step is as close to the
            same step in float64 as the BLAS / oneDNN path's (``False``, the earlier default) is;
            the two float32 roundings part after some hundred steps as any rounding-level change
            makes a spiking network's runs part (docs/lab/decisions.md, "Spike-driven kernels").
        readout_direct: the readout's convolution and its gradients by the direct C++ kernel
            (``AttentionReadout(direct=True)``) instead of oneDNN's, the SNN's kernels left as they
            are: oneDNN's convolution is the learner's only operation whose bits depend on the
            CPU's instruction set (AVX-512 or AVX2), the direct kernel's do not (measured:
            ``experiments/isa_dependence.py``); equal to the default to float32 rounding only.
        neuron: the neuron model of the coding and error layers and of the TD synapse's pair, by
            its registered name (:mod:`snn_cl.nn.neuron_models`): ``"lif"``, the paper's push-pull
            LIF pair (eq. ``liff``) with ``tau_mem``, ``v_th`` and ``dt``; a model of your own is one
            :class:`~snn_cl.nn.PushPullNeuron` subclass and one :func:`~snn_cl.nn.register_neuron`
            line (docs/extending.md, "The network's neuron model").
        seed: initialisation seed of Phi and the readout.
    """

    lambda_u: float = constrained(0.2, _RATE, config="learner.lambda_u")
    lambda_s: float = constrained(0.8, _RATE, config="learner.lambda_s")
    unsupervised: str = constrained(
        "negative", Options(("negative", "positive", "positive_a100", "none")), config="learner.unsupervised"
    )
    stdp_mode: str = constrained("trace", Options(("trace", "rate")), config="learner.stdp_mode")
    gamma: float = constrained(0.5, _NON_NEGATIVE, config="learner.gamma")
    theta_th: float = constrained(0.2, _NON_NEGATIVE, config="learner.theta_th")
    prune: str = constrained("step", Options(("step", "entry")), config="learner.prune")
    # Adam's step is about lr per step whatever the gradient's scale: above 1 the readout's weights
    # leave any useful range within a few steps (and 1e300 overflows them to inf)
    lr: float = constrained(5e-6, Interval(float, 0.0, 1.0, closed="right"), config="learner.lr")
    readout_kernel: int | tuple[int, int] = constrained(
        12,
        Check(_readout_kernel, "a positive integer r or [height, width] of positive integers (grid cells)"),
        config="model.readout_kernel",
    )
    window_steps: int = constrained(20, _COUNT, config="model.window_steps")
    td_loss: str = constrained("sum", Options(("sum", "mean")), config="learner.td_loss")
    v_gain: float = constrained(1.0, _NON_NEGATIVE, config="learner.v_gain")
    readout_every: str = constrained("step", Options(("step", "label")), config="learner.readout_every")
    scaler_momentum: float | None = constrained(
        None, NoneOr(Interval(float, 0.0, 1.0, closed="neither")), config="learner.scaler_momentum"
    )
    scaler_adapts_in_eval: bool = constrained(False, _FLAG, config="learner.scaler_adapts_in_eval")
    norm_eps: float = constrained(1e-12, _POSITIVE)
    label_geometry: str = constrained(
        "receptive", Options(("receptive", "proportional")), config="learner.label_geometry"
    )
    label_rule: str = constrained("every_box", Options(LABEL_RULES), config="learner.label_rule")
    readout_input: str = constrained("rates", Options(READOUT_INPUTS), config="model.readout_input")
    weight_decay: float = constrained(0.002, _NON_NEGATIVE, config="learner.weight_decay")
    decay_mode: str = constrained("step", Options(("step", "bounded", "none")), config="learner.decay_mode")
    freeze_phi: bool = constrained(False, _FLAG, config="learner.freeze_phi")
    fused: bool = constrained(True, _FLAG, config="model.fused")
    sparse_kernels: bool = constrained(True, _FLAG, config="model.sparse_kernels")
    readout_direct: bool = constrained(False, _FLAG, config="model.readout_direct")
    neuron: str = constrained(
        "lif",
        Check(known_neuron, "the name of a registered neuron model (snn_cl.nn.register_neuron; built in: lif)"),
        config="model.neuron",
    )
    seed: int = constrained(0, Interval(int, 0, None))
    # SNN (Table paramsdvstrain1/2)
    height: int = constrained(130, _COUNT)
    width: int = constrained(173, _COUNT)
    in_channels: int = constrained(2, _COUNT)
    kernel_size: int = constrained(30, _COUNT, config="model.kernel_size")
    stride: int = constrained(5, _COUNT, config="model.stride")
    n_kernels: int = constrained(64, _COUNT, config="model.n_kernels")
    eta1: float = constrained(0.07, _POSITIVE, config="model.eta1")
    eta2: float = constrained(0.05, _POSITIVE, config="learner.eta2")
    v_th: float = constrained(0.15, _POSITIVE, config="model.lif.v_th")
    tau_mem: float = constrained(0.07, _POSITIVE, config="model.lif.tau_mem")
    tau_syn: float = constrained(0.01, _POSITIVE, config="model.psc.tau_syn")
    a_plus: float = constrained(1.0, _NON_NEGATIVE, config="learner.a_plus")
    a_minus: float = constrained(0.8, _NON_NEGATIVE, config="learner.a_minus")
    tau_plus: float = constrained(0.02, _POSITIVE, config="learner.tau_plus")
    tau_minus: float = constrained(0.008, _POSITIVE, config="learner.tau_minus")
    init_std: float = constrained(0.01, _POSITIVE, config="model.init_std")
    dt: float = constrained(0.005, _POSITIVE)

    def __post_init__(self):
        validate_fields(self)
        if not isinstance(self.readout_kernel, int):  # [h, w] from YAML or JSON: one canonical form
            kh, kw = kernel_shape("LearnerConfig.readout_kernel", self.readout_kernel)
            self.readout_kernel = kh if kh == kw else (kh, kw)
        if self.kernel_size > min(self.height, self.width):
            raise ValueError(
                f"LearnerConfig.kernel_size: expected at most the input's smaller side "
                f"({self.height}x{self.width}), got {self.kernel_size}"
            )

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def grid(self) -> tuple[int, int]:
        """``(D_x, D_y)``: the cells of the attention map (eq. ``dimension``)."""
        from snn_cl.nn.dlbp import patch_grid

        return patch_grid(self.height, self.width, self.kernel_size, self.stride)

    @property
    def grid_geometry(self) -> GridGeometry:
        """Where the cell grid lies on the input (:class:`snn_cl.labels.maps.GridGeometry`): the label
        maps' and the attention's way back to input pixels."""
        return GridGeometry((self.height, self.width), self.kernel_size, self.stride, self.label_geometry)


#: every LearnerConfig field -> its constraint (read off the fields; the app checks its config keys
#: against the same objects)
LEARNER_CONSTRAINTS = field_constraints(LearnerConfig)


def _kernel_cells(kernel) -> int:
    kh, kw = kernel_shape("readout_kernel", kernel)
    return kh * kw


def memory_estimate(config: LearnerConfig) -> dict[str, int]:
    """Bytes of memory a learner of ``config`` holds while it learns and tests, by the field that
    sizes each part (the largest share of each part): ``n_kernels`` (Phi, W~, the per-patch
    coding and TD states), ``window_steps`` (the rate window and the test's event window),
    ``kernel_size`` (the error layer's per-patch inputs), ``readout_kernel`` (Psi with its gradient
    and Adam's moments).  An upper estimate within a small factor (the temporaries of a step
    included), for refusing a configuration the machine cannot hold before it is built."""
    grid = config.grid
    P = grid[0] * grid[1]
    N, M = config.in_channels * config.kernel_size**2, config.n_kernels
    floats = {
        "n_kernels": 3 * N * M + 2 * M * M + 16 * P * M,  # Phi (and its update), W~, per-patch states
        "window_steps": (config.window_steps + 2) * P * M,  # the rate window's ring and total
        "kernel_size": 8 * P * N,  # error-layer currents, membranes, traces and the step's products
        "readout_kernel": 4 * M * _kernel_cells(config.readout_kernel),  # Psi, its gradient, Adam's two moments
    }
    out = {key: 4 * n for key, n in floats.items()}
    # the test's event-density window: int16 spikes per pixel and step of the window
    out["window_steps"] += 2 * config.window_steps * config.in_channels * config.height * config.width
    return out


class ContinualDetector(nn.Module):
    """SNN + TD synapse + readout; ``step(spikes, label=None)`` returns the attention map.

    ``det(spikes, labels=None)`` (:meth:`forward`) runs a time-major sequence ``[T, C, H, W]``
    (``[T, B, C, H, W]`` with ``streams=B``) and returns the maps ``[T, (B,) D_x, D_y]``.

    Args:
        config: :class:`LearnerConfig` (paper defaults), or keyword overrides of it.
        learning_state: build the learning machinery (error layer, STDP, TD synapse, Adam). With
            ``False`` it is an inference-only network (coding layer + readout), see
            :meth:`export_inference`.
        streams: B independent input streams (default 1).  A learner of B streams is B learners,
            each with its own state, Phi, W~, readout, scaler and Adam, all starting from this
            config (the same seed: B copies of one detector), stepped one after the other
            (:meth:`stream` returns one of them).  An inference network of B streams shares its
            weights and carries the B streams in the batch dimension of its tensors (the state and
            the scaler's statistics per stream).  Either way stream ``b`` gives the maps a
            single-stream detector gives on stream ``b`` alone, bit for bit (tested).

    State (all in buffers or the optimiser, saved by :meth:`checkpoint_state`): the SNN's
    membranes, currents and traces, the TD synapse, the rate window, the scaler's statistics, the
    readout, Adam's moments, the held label and the held v.

    dtype and device: float32 (the default, the C++ kernels) or float64 (``.double()``: the eager
    kernels, for checking against references); float16 and bfloat16 are refused at the first step
    (their resolution is coarser than a step's STDP update).  On a CUDA device the eager kernels
    run; the meta device and others are refused at the first step.
    """

    def __init__(
        self,
        config: LearnerConfig | None = None,
        *,
        learning_state: bool = True,
        streams: int = 1,
        **overrides,
    ):
        super().__init__()
        cfg = config if config is not None else LearnerConfig(**overrides)
        if config is not None and overrides:
            cfg = LearnerConfig(**{**config.to_dict(), **overrides})
        if isinstance(streams, bool) or not isinstance(streams, int) or streams < 1:
            raise ValueError(f"ContinualDetector: expected streams to be a positive int, got {streams!r}")
        self.config = cfg
        self.has_learning_state = bool(learning_state)
        self.n_streams = streams
        self.learning = self.has_learning_state  # an inference network never learns (train() keeps it so)
        self.last_stats: dict | list = {}
        self.last_rates: torch.Tensor | None = None
        if self.has_learning_state and streams > 1:
            # independent learners (their own Phi, W~, readout and Adam): one single-stream learner each
            self.stream_learners = nn.ModuleList(ContinualDetector(cfg) for _ in range(streams))
            self.last_stats = [{} for _ in range(streams)]
            return
        self.stream_learners = None
        generator = torch.Generator().manual_seed(int(cfg.seed))
        lif = LIFParameters(tau_mem=cfg.tau_mem, v_th=cfg.v_th, dt=cfg.dt)
        # one neuron model for the coding and error layers and the TD synapse's pair
        self.neuron = build_neuron(cfg.neuron, lif)
        self.snn = ConvDLBP(
            cfg.height,
            cfg.width,
            cfg.in_channels,
            cfg.kernel_size,
            cfg.stride,
            cfg.n_kernels,
            eta1=cfg.eta1,
            lif=lif,
            psc=PSCParameters(tau_syn=cfg.tau_syn, dt=cfg.dt),
            init_std=cfg.init_std,
            batch_size=streams,
            error_layer=self.has_learning_state,
            generator=generator,
            fused=cfg.fused,
            sparse_kernels=cfg.sparse_kernels,
            neuron=self.neuron,
        )
        grid = self.snn.grid
        self.window = RateWindow(cfg.n_kernels, grid, n_steps=cfg.window_steps, batch_size=streams)
        channels = cfg.n_kernels + (cfg.readout_input != "rates")
        # the input events per step in each cell's receptive field, over the same N_s steps
        self.event_window = (
            RateWindow(1, grid, n_steps=cfg.window_steps, batch_size=streams)
            if cfg.readout_input == "rates_events"
            else None
        )
        self.scaler = OnlineStandardScaler(
            channels, momentum=cfg.scaler_momentum, streams=None if streams == 1 else streams, fused=cfg.fused
        )
        self.readout = AttentionReadout(
            channels, cfg.readout_kernel, generator=generator, direct=cfg.sparse_kernels or cfg.readout_direct
        )
        label_shape = grid if streams == 1 else (streams, *grid)
        self.register_buffer("held_label", torch.zeros(label_shape), persistent=True)
        self.register_buffer("has_label", torch.zeros((), dtype=torch.bool))
        self.register_buffer("new_label", torch.zeros((), dtype=torch.bool))
        self.register_buffer("steps", torch.zeros((), dtype=torch.int64))
        self.stdp_rule = None
        self.td = None
        self.optimizer = None
        if self.has_learning_state:
            self._build_learning()

    # ------------------------------------------------------------------ construction
    def _build_learning(self):
        cfg = self.config
        stdp = STDPParameters(
            a_plus=cfg.a_plus,
            a_minus=cfg.a_minus,
            tau_plus=cfg.tau_plus,
            tau_minus=cfg.tau_minus,
            eta=cfg.eta2,
            weight_decay=cfg.weight_decay,
            dt=cfg.dt,
        )
        decay = cfg.weight_decay if cfg.decay_mode == "step" else 0.0
        if cfg.unsupervised != "none" and not cfg.freeze_phi:
            self.stdp_rule = self.snn.add_phi_stdp(
                cfg.stdp_mode,
                negative=cfg.unsupervised == "negative",
                strength=cfg.lambda_u,
                # the sign-only control: standard STDP with the amplitudes A/100 negative STDP uses
                params=stdp.negative() if cfg.unsupervised == "positive_a100" else stdp,
                weight_decay=decay,
            )
        td_decay = decay if (self.stdp_rule is None and not cfg.freeze_phi) else 0.0
        # the TD synapse applies the lambda_2 decay itself only when no unsupervised rule does
        self.td = TDFeedbackSynapse(
            self.snn,
            strength=cfg.lambda_s,
            lif=LIFParameters(tau_mem=cfg.tau_mem, v_th=cfg.v_th, dt=cfg.dt),
            v_gain=cfg.v_gain,
            params=stdp,
            weight_decay=td_decay,
            neuron=self.neuron,
            enabled=not cfg.freeze_phi,
        )
        self.register_buffer("held_v", torch.zeros(1, self.snn.n_patches, cfg.n_kernels))
        # atom norms at initialisation: the floor of the bounded decay
        self.register_buffer("phi_init_norms", self.snn.phi.detach().norm(dim=0).clone())
        self.optimizer = torch.optim.Adam(self.readout.parameters(), lr=cfg.lr)

    # ------------------------------------------------------------------ modes
    def train(self, mode: bool = True):
        super().train(mode)  # the stream learners' own train() too
        self.learning = bool(mode) and self.has_learning_state
        if self.stream_learners is not None:
            return self
        self.scaler.adapting = bool(mode) or self.config.scaler_adapts_in_eval
        if self.stdp_rule is not None:
            self.stdp_rule.enabled = self.learning
        return self

    @property
    def grid(self) -> tuple[int, int]:
        """``(D_x, D_y)``: the attention map's rows and columns (eq. ``dimension``)."""
        cfg = self.config
        return patch_grid(cfg.height, cfg.width, cfg.kernel_size, cfg.stride)

    def stream(self, index: int) -> "ContinualDetector":
        """The single-stream learner of stream ``index`` (a learner of one stream: itself).

        An inference network of several streams carries them in its tensors' batch dimension, not
        as modules: it has no per-stream detector to return.
        """
        if self.stream_learners is not None:
            if not (isinstance(index, int) and 0 <= index < self.n_streams):
                raise ValueError(f"ContinualDetector.stream: expected an index in [0, {self.n_streams}), got {index!r}")
            return self.stream_learners[index]
        if self.n_streams == 1 and index == 0:
            return self
        if self.n_streams == 1:
            raise ValueError(f"ContinualDetector.stream: expected index 0 (one stream), got {index!r}")
        raise ValueError(
            "ContinualDetector.stream: an inference network of several streams shares its weights and "
            "holds its streams in the batch dimension of its tensors; it has no per-stream module"
        )

    def parameter_count(self) -> int:
        """Phi + W~ + Psi + b: 128,513 values at the paper configuration (Tables ``paramsdvstrain1/2``: the paper's "514 KB"); B times that for a learner of B streams."""
        if self.stream_learners is not None:
            return sum(learner.parameter_count() for learner in self.stream_learners)
        return self.snn.parameter_count() + sum(p.numel() for p in self.readout.parameters())

    def parameter_bytes(self) -> int:
        """Parameter memory in bytes (fp32): 514,052 at the paper configuration (the paper's "514 KB")."""
        return 4 * self.parameter_count()

    def reset_state(self) -> None:
        """Dynamics back to rest (membranes, traces, window, held label and v); weights, scaler and Adam kept."""
        if self.stream_learners is not None:
            for learner in self.stream_learners:
                learner.reset_state()
            return
        self.snn.reset_state()
        self.window.reset_state()
        if self.event_window is not None:
            self.event_window.reset_state()
        if self.td is not None:
            self.td.reset_state()
            self.held_v.zero_()
        self.held_label.zero_()
        self.has_label.zero_()
        self.new_label.zero_()

    def _apply(self, fn, recurse=True):
        # .double(), .to(device), ...: Adam's moments follow the parameters they belong to (the
        # parameters stay the same objects, their data is converted); its step count stays as it is
        super()._apply(fn, recurse)
        optimizer = getattr(self, "optimizer", None)  # a learner of several streams has one per stream learner
        if optimizer is not None:
            for state in optimizer.state.values():
                for key, value in state.items():
                    if key != "step" and isinstance(value, torch.Tensor):
                        state[key] = fn(value)
        return self

    def _check_runnable(self, where: str) -> None:
        """One line for a dtype or device the step cannot run on, before any work."""
        weight = (self if self.stream_learners is None else self.stream_learners[0]).readout.weight
        if weight.dtype not in (torch.float32, torch.float64):
            raise TypeError(
                f"ContinualDetector.{where}: expected float32 or float64 weights and state, got {weight.dtype} "
                "(in half precision the per-step weight decay, a factor 0.9999, rounds to 1): use .float() or .double()"
            )
        if weight.device.type not in ("cpu", "cuda"):
            raise ValueError(
                f"ContinualDetector.{where}: expected the detector on the CPU or a CUDA device, got {weight.device}"
                + (" (meta tensors hold no values to step)" if weight.device.type == "meta" else "")
            )

    # ------------------------------------------------------------------ labels
    def label_from_boxes(self, boxes) -> torch.Tensor:
        """Label map ``[D_x, D_y]`` from ``[k, 4+]`` boxes in network-input pixels (x1, y1, x2, y2)."""
        return self.config.grid_geometry.label_map(boxes, rule=self.config.label_rule)

    def attention_to_input(self, attention: torch.Tensor) -> torch.Tensor:
        """Attention ``[..., D_x, D_y]`` interpolated back to ``[..., H, W]`` with the labels' geometry."""
        return self.config.grid_geometry.to_input(attention)

    # ------------------------------------------------------------------ one step
    def _readout_input(self, rates: torch.Tensor) -> torch.Tensor:
        normalised = channel_normalize(rates, eps=self.config.norm_eps)
        if self.config.readout_input == "rates_magnitude":
            normalised = torch.cat([normalised, rates.abs().sum(dim=1, keepdim=True)], dim=1)
        elif self.event_window is not None:
            normalised = torch.cat([normalised, self._event_rates], dim=1)
        return self.scaler(normalised)

    @torch.no_grad()
    def _push_events(self, spikes: torch.Tensor) -> None:
        """Add this step's input events, counted per cell over its receptive field (a sum pool with
        the coding layer's kernel and stride: integers, so the window's mean is exact)."""
        cfg = self.config
        counts = F.avg_pool2d(
            spikes.sum(dim=1, keepdim=True, dtype=torch.float32), cfg.kernel_size, cfg.stride, divisor_override=1
        )
        self._event_rates = self.event_window(counts)

    def step(
        self, spikes: torch.Tensor, label: torch.Tensor | None = None, readout: bool = True
    ) -> torch.Tensor | None:
        """Advance one dt on ``[C, H, W]`` (or ``[1, C, H, W]``) binary spikes; return the attention ``[D_x, D_y]``.

        ``label``: a new label map ``[D_x, D_y]`` (ones inside person boxes) that is held from this
        step on, or None to keep the held one. Labels are used only while learning.

        A detector of B streams takes ``[B, C, H, W]`` (one frame per stream) and returns
        ``[B, D_x, D_y]``; its ``label`` is None, ``[B, D_x, D_y]`` (a map of NaN: no new label for
        that stream) or a sequence of B maps or Nones.

        ``readout=False`` skips the readout when nothing needs this step's map and nothing depends
        on computing it: learning off and the scaler frozen (``scaler_adapts_in_eval=False``), where
        the map is a pure function of the rate window; the step then returns None and every state
        is what ``readout=True`` leaves (tested).  A test scores 1 step in 20 (the label frames),
        and the readout is about half an inference step.  Otherwise the flag is ignored.

        The step leaves the process's threads alone: a loop of your own that should follow the
        machine's load calls :func:`snn_cl.runtime.adapt_threads` before each step (what
        :func:`~snn_cl.learn.learn_sequence` and :func:`~snn_cl.learn.test_sequence` do), or fixes
        them once with :func:`snn_cl.runtime.set_threads`.
        """
        self._check_runnable("step")
        if self.stream_learners is not None:
            return self._step_streams(spikes, label, readout)
        cfg = self.config
        # every input is checked before any state changes: a refused step leaves the detector as it was
        if not isinstance(spikes, torch.Tensor):
            raise TypeError(
                f"ContinualDetector.step: expected the spikes as a torch.Tensor [C, H, W] or [1, C, H, W], got "
                f"{type(spikes).__name__}" + (" (torch.from_numpy converts it)" if hasattr(spikes, "__array__") else "")
            )
        if spikes.dim() == 3 and self.n_streams == 1:
            spikes = spikes.unsqueeze(0)
        spikes = self.snn._check_input(spikes)  # shape, binary values, a device with data
        if label is not None:
            label = self._checked_label(label)
            self.held_label.copy_(label)
            self.has_label.fill_(True)
            self.new_label.fill_(True)
        if self.event_window is not None:
            self._push_events(spikes)
        coding = self.snn(spikes)  # STDP hook (unsupervised term) runs inside
        if self.learning and cfg.decay_mode == "bounded" and not cfg.freeze_phi:
            self._bounded_decay()
        rates = self.window(coding)  # T, signed mean over N_s steps
        self.last_rates = rates
        stats = {}
        supervise = self.learning and bool(self.has_label) and (cfg.readout_every == "step" or bool(self.new_label))
        if supervise:
            attention, stats = self._supervised_step(rates)
        elif not readout and not self.learning and not self.scaler.adapting:
            attention = None  # the map of this step is not wanted and computing it changes nothing
        else:
            with torch.no_grad():
                logits = self.readout(self._readout_input(rates))
                if self.n_streams == 1:
                    attention = torch.sigmoid(logits)[0, 0]
                else:
                    # a stream's map at a time: the vectorised sigmoid rounds the tail of a tensor
                    # differently, so one call over the batch would not give each stream's own bits
                    attention = torch.empty_like(logits[:, 0])
                    for b in range(self.n_streams):
                        torch.sigmoid(logits[b, 0], out=attention[b])
        if self.learning and self.td is not None:
            self.td(self.held_v)
        self.new_label.fill_(False)
        self.steps.add_(1)  # in place (an augmented assignment goes through Module.__setattr__)
        self.last_stats = stats
        return attention

    def observables(self) -> StepRecord:
        """The last step as observers see it (:class:`~snn_cl.learn.records.StepRecord`: the readout
        update's loss and flags, the layers' spike rates, Phi), read during the hook that gets it."""
        if self.stream_learners is not None:
            raise ValueError("observables: a learner of several streams; ask each one (detector.stream(i))")
        return StepRecord(self.last_stats, self.snn, self.td, self.last_rates, self.config.eta1)

    def compile_step(self, **options) -> "ContinualDetector":
        """Compile the per-step function with ``torch.compile(**options)``; :meth:`forward` runs it.

        Meant for an inference network (``export_inference``) or a learner in ``eval()`` mode:
        their step traces into one graph without a break (tested), the C++ kernels entering it as
        the operators ``torch.ops.snn_cl.*``.  The count of active inputs depends on the data, so
        the calls run with ``torch._dynamo.config.capture_dynamic_output_shape_ops`` on (for these
        calls only).  Compiled maps agree with the eager ones to float32 rounding (the compiler
        fuses and reorders the elementwise arithmetic), not bit for bit; ``backend="aot_eager"``
        keeps the bits.  ``del det.step`` goes back to the eager step.  Returns the detector.
        """
        compiled = torch.compile(ContinualDetector.step.__get__(self), **options)

        def step(spikes, label=None, readout=True):
            with torch._dynamo.config.patch(capture_dynamic_output_shape_ops=True):
                return compiled(spikes, label, readout)

        self.step = step  # an instance attribute: forward's self.step(...) finds it first
        return self

    def _step_streams(self, spikes, label, readout):
        """One step of each stream's learner, in stream order."""
        B = self.n_streams
        if not isinstance(spikes, torch.Tensor) or spikes.dim() != 4 or spikes.shape[0] != B:
            got = list(spikes.shape) if isinstance(spikes, torch.Tensor) else type(spikes).__name__
            raise ValueError(
                f"ContinualDetector.step: expected spikes [B = {B}, C, H, W] (a frame per stream), got {got}"
            )
        if label is None:
            labels = [None] * B
        elif isinstance(label, (list, tuple)):
            if len(label) != B:
                raise ValueError(
                    f"ContinualDetector.step: expected {B} labels (a map or None per stream), got {len(label)}"
                )
            labels = list(label)
        else:
            labels = self._stream_maps(torch.as_tensor(label, dtype=torch.float32), "ContinualDetector.step", "")
        # every stream's inputs are checked before any stream steps: a refused step changes no stream
        checked = []
        for b, learner in enumerate(self.stream_learners):
            learner.snn._check_input(spikes[b].unsqueeze(0))
            checked.append(None if labels[b] is None else learner._checked_label(labels[b]))
        maps = [learner.step(spikes[b], checked[b], readout) for b, learner in enumerate(self.stream_learners)]
        self.last_stats = [learner.last_stats for learner in self.stream_learners]
        return None if maps[0] is None else torch.stack(maps)

    # ------------------------------------------------------------------ a whole sequence
    def forward(
        self, spikes: torch.Tensor, labels: torch.Tensor | Mapping[int, torch.Tensor] | None = None
    ) -> torch.Tensor:
        """Run a time-major sequence of binary spike frames; return the attention maps.

        Args:
            spikes: ``[T, C, H, W]`` (one stream) or ``[T, B, C, H, W]`` (B = ``streams``), bool or
                0/1 of any numeric dtype, on any device (moved to the detector's).  Checked once,
                before the first step.
            labels: None (no supervision), or the label maps (ones inside person boxes) that
                arrive during the sequence, each held from its step on until the next (as
                :meth:`step`'s ``label``):

                * a tensor ``[T, D_x, D_y]`` (``[T, B, D_x, D_y]``): a map per step, where a map of
                  NaN means "no new label at this step" (for that stream);
                * a mapping ``{step: map}`` with maps ``[D_x, D_y]`` (``[B, D_x, D_y]``, NaN maps
                  for the streams without a label then): the sparse form, e.g. one label frame in
                  ten steps.

                Labels drive learning in ``train()`` mode only; in ``eval()`` mode (or given to an
                inference network) they are ignored, with a warning.

        Returns:
            ``[T, D_x, D_y]`` (``[T, B, D_x, D_y]`` for batched input) in the detector's dtype and
            device, outside autograd.

        The state carries over from one call to the next (a sequence may come in chunks);
        :meth:`reset_state` starts again.  The numerics are those of :meth:`step` called T times.
        """
        self._check_runnable("forward")
        frames, batched = self._check_frames(spikes)
        T, B = frames.shape[0], frames.shape[1]
        schedule = self._label_schedule(labels, T, batched)
        if schedule and not self.learning:
            warnings.warn(
                "ContinualDetector.forward: labels are ignored in eval() mode and by an inference network",
                stacklevel=2,
            )
        weight = (self if self.stream_learners is None else self.stream_learners[0]).readout.weight
        out = torch.empty(T, B, *self.grid, dtype=weight.dtype, device=weight.device)
        if self.stream_learners is not None:
            # one stream after the other: each learner's state stays in cache for its T steps
            for b, learner in enumerate(self.stream_learners):
                for t in range(T):
                    out[t, b] = learner.step(frames[t, b], schedule[t][b] if t in schedule else None)
            self.last_stats = [learner.last_stats for learner in self.stream_learners]
        elif self.n_streams == 1:
            for t in range(T):
                out[t, 0] = self.step(frames[t, 0], schedule[t][0] if t in schedule else None)
        else:  # an inference network: B streams in one batch, labels have no use
            for t in range(T):
                out[t] = self.step(frames[t])
        return out if batched else out[:, 0]

    def _check_frames(self, spikes):
        """``spikes`` as bool ``[T, B, C, H, W]`` on the detector's device, and whether it came batched."""
        cfg = self.config
        B, frame = self.n_streams, (cfg.in_channels, cfg.height, cfg.width)
        where = "ContinualDetector.forward"
        if not isinstance(spikes, torch.Tensor):
            raise ValueError(
                f"{where}: expected spikes as a torch.Tensor [T, (B,) C, H, W], got {type(spikes).__name__}"
            )
        shape = tuple(spikes.shape)
        if len(shape) == 5 and shape[1:] == (B, *frame):
            batched = True
        elif len(shape) == 4 and B == 1 and shape[1:] == frame:
            spikes, batched = spikes.unsqueeze(1), False
        else:
            expected = f"[T, B, C, H, W] = [T, {B}, {', '.join(map(str, frame))}]"
            if B == 1:
                expected += f" or [T, C, H, W] = [T, {', '.join(map(str, frame))}]"
            hint = ""
            if len(shape) == 5 and shape[2:] == frame:
                hint = f" (this detector runs {B} stream{'s' if B > 1 else ''}; build one with streams={shape[1]})"
            elif len(shape) == 3:
                hint = " (one frame: use step(), or add the time dimension)"
            raise ValueError(f"{where}: expected time-major spikes {expected}, got {list(shape)}{hint}")
        if spikes.dtype != torch.bool:
            if spikes.is_complex() or not (spikes.is_floating_point() or spikes.dtype in _INTEGER_DTYPES):
                raise ValueError(f"{where}: expected bool or numeric spikes, got dtype {spikes.dtype}")
            bad = (spikes != 0) & (spikes != 1)
            if bool(bad.any()):
                raise ValueError(
                    f"{where}: expected binary spikes (bool or 0/1), got other values (e.g. {spikes[bad][0].item()}); "
                    "event counts per bin become spikes with counts > 0"
                )
            spikes = spikes != 0
        weight = (self if self.stream_learners is None else self.stream_learners[0]).readout.weight
        return spikes.to(weight.device), batched

    def _stream_maps(self, maps: torch.Tensor, where: str, at: str) -> list:
        """``[B, D_x, D_y]`` -> B maps or None (a map of NaN: no new label for that stream)."""
        B, grid = self.n_streams, tuple(self.grid)
        if tuple(maps.shape) != (B, *grid):
            raise ValueError(f"{where}: expected label maps of shape {[B, *grid]}{at}, got {list(maps.shape)}")
        out = []
        for b, m in enumerate(maps):
            nan = torch.isnan(m)
            stream = f" (stream {b})" if B > 1 else ""
            if bool(nan.all()):
                out.append(None)
                continue
            if bool(nan.any()):
                raise ValueError(
                    f"{where}: expected a label map of 0 and 1, or all NaN for no new label, got a partly NaN map{at}{stream}"
                )
            bad = (m != 0) & (m != 1)
            if bool(bad.any()):
                raise ValueError(
                    f"{where}: expected label maps of 0 and 1 (NaN: no new label), got {m[bad][0].item()}{at}{stream}"
                )
            out.append(m)
        return out

    def _label_schedule(self, labels, T: int, batched: bool) -> dict:
        """``{step: [map or None per stream]}`` for the steps where some stream receives a new label."""
        if labels is None:
            return {}
        where = "ContinualDetector.forward"
        B, grid = self.n_streams, tuple(self.grid)
        per_step = (B, *grid) if batched else grid
        if isinstance(labels, Mapping):
            items = []
            for t, maps in labels.items():
                if isinstance(t, bool) or not isinstance(t, Integral) or not 0 <= t < T:
                    raise ValueError(f"{where}: expected label steps as ints in [0, {T}), got {t!r}")
                items.append((int(t), maps))
        else:
            dense = torch.as_tensor(labels, dtype=torch.float32)
            if tuple(dense.shape) != (T, *per_step):
                raise ValueError(
                    f"{where}: expected labels [T, {'B, ' if batched else ''}D_x, D_y] = {[T, *per_step]} "
                    f"(or a mapping {{step: map}}), got {list(dense.shape)}"
                )
            items = list(enumerate(dense))
        schedule = {}
        for t, maps in sorted(items, key=lambda item: item[0]):
            maps = torch.as_tensor(maps, dtype=torch.float32)
            if tuple(maps.shape) != per_step:
                raise ValueError(
                    f"{where}: expected label maps of shape {list(per_step)} at step {t}, got {list(maps.shape)}"
                )
            entries = self._stream_maps(maps if batched else maps[None], where, f" at step {t}")
            if any(entry is not None for entry in entries):
                schedule[t] = entries
        return schedule

    def _checked_label(self, label) -> torch.Tensor:
        """``label`` as a float32 map of the held label's shape (``[D_x, D_y]``, ``[B, D_x, D_y]`` for streams) of 0 and 1, or ValueError / TypeError saying what it is."""
        where = "ContinualDetector.step"
        if isinstance(label, torch.Tensor) and label.device.type == "meta":
            raise ValueError(f"{where}: expected a label map with values, got a tensor on the meta device (no data)")
        try:
            label = torch.as_tensor(label, dtype=torch.float32, device=self.held_label.device)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise TypeError(f"{where}: expected a label map (a tensor of 0 and 1), got {type(label).__name__}: {exc}")
        if tuple(label.shape) != tuple(self.held_label.shape):
            raise ValueError(
                f"{where}: expected a label map of shape {tuple(self.held_label.shape)}, got {tuple(label.shape)}"
            )
        bad = (label != 0) & (label != 1)  # NaN included
        if bool(bad.any()):
            raise ValueError(
                f"{where}: expected a label map of 0 and 1, got other values (e.g. {label[bad][0].item()})"
            )
        return label

    @torch.no_grad()
    def _bounded_decay(self) -> None:
        phi = self.snn.phi
        norms = phi.norm(dim=0)
        excess = (1.0 - self.phi_init_norms / norms.clamp_min(1e-30)).clamp_min(0.0)
        if bool(excess.any()):
            phi.mul_(1.0 - self.config.eta2 * self.config.weight_decay * excess)

    def _label_weights(self) -> torch.Tensor:
        """The held label's median-frequency class weights, computed again only when it changed.

        Keyed by the buffer's version counter (every in-place write to it: a new label, a reset, a
        checkpoint load), as ``ConvDLBP`` keys W~ on Phi's; a new label comes every 20th step.
        """
        key = (self.held_label._version, self.held_label.data_ptr())
        cached = self.__dict__.get("_label_weights_cache")
        if cached is None or cached[0] != key:
            cached = (key, median_frequency_weights(self.held_label[None, None]))
            self.__dict__["_label_weights_cache"] = cached  # not through Module.__setattr__ (~20 us)
        return cached[1]

    def _supervised_step(self, rates: torch.Tensor):
        cfg = self.config
        target = self.held_label[None, None]
        leaf = rates.detach().requires_grad_(True)
        logits = self.readout(self._readout_input(leaf))
        weights = self._label_weights()
        per_entry = focal_loss(logits, target, gamma=cfg.gamma, weights=weights, reduction="none")
        loss_sum = per_entry.sum()
        loss_mean = loss_sum / weights.sum()
        has_person = bool(target.any())
        self.optimizer.zero_grad(set_to_none=True)
        # one backward of the weighted mean: Psi's gradient (Adam is invariant to a constant factor
        # such as lambda_s, so lambda_s acts on the TD term only) and dL_mean/dT on the detached leaf
        loss_mean.backward()
        v_grad = leaf.grad
        if cfg.td_loss == "sum":
            v_grad = v_grad * weights.sum()  # d(sum_i w_i L_i)/dT: the weights do not depend on T
        if has_person:
            self.optimizer.step()
        if cfg.prune == "entry":
            # the cells whose own (unweighted) focal loss is below theta_th leave v; pruned is their share
            hard = (per_entry.detach() / weights) >= cfg.theta_th
            v_grad = v_grad * hard
            pruned_share = 1.0 - float(hard.float().mean())
            pruned = not bool(hard.any())
        else:
            pruned = float(loss_mean.detach()) < cfg.theta_th
            pruned_share = float(pruned)
        if self.td is not None:
            # v = dL/dT per (patch, kernel), the TD synapse's [B, P, M] layout
            self.held_v.copy_(v_grad.detach().permute(0, 2, 3, 1).reshape_as(self.held_v))
            self.td.enabled = not (pruned or cfg.freeze_phi)
        attention = torch.sigmoid(logits.detach())[0, 0]
        return attention, {
            "loss": float(loss_mean.detach()),
            "pruned": pruned_share,
            "psi_frozen": not has_person,
            "v_abs_max": float(v_grad.abs().max()),
        }

    # ------------------------------------------------------------------ state
    def checkpoint_state(self) -> dict:
        """Everything needed to resume bit for bit: module state, Adam, flags, RNG (per stream learner)."""
        if self.stream_learners is not None:
            return {
                "module": self.state_dict(),
                "optimizer": [learner.optimizer.state_dict() for learner in self.stream_learners],
                "td_enabled": [learner.td.enabled for learner in self.stream_learners],
                "learning": self.learning,
                "config": self.config.to_dict(),
                "streams": self.n_streams,
            }
        return {
            "module": self.state_dict(),
            "optimizer": None if self.optimizer is None else self.optimizer.state_dict(),
            "td_enabled": None if self.td is None else self.td.enabled,
            "learning": self.learning,
            "config": self.config.to_dict(),
            "streams": self.n_streams,
        }

    def load_checkpoint_state(self, state: dict) -> None:
        streams = int(state.get("streams", 1))
        if streams != self.n_streams:
            raise ValueError(
                f"ContinualDetector.load_checkpoint_state: the checkpoint holds {streams} stream(s), this "
                f"detector runs {self.n_streams}: build it with streams={streams}"
            )
        self.load_state_dict(state["module"])  # copies into this detector's own tensors
        # Adam's load_state_dict keeps the given tensors as its moments and step count when their dtype
        # and device already fit: a state taken from a live detector would be shared with it, and
        # each detector's steps would move the other's moments
        if self.stream_learners is not None:
            for learner, optimizer, td_enabled in zip(self.stream_learners, state["optimizer"], state["td_enabled"]):
                learner.optimizer.load_state_dict(copy.deepcopy(optimizer))
                learner.td.enabled = bool(td_enabled)
        else:
            if self.optimizer is not None and state.get("optimizer") is not None:
                self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
            if self.td is not None and state.get("td_enabled") is not None:
                self.td.enabled = bool(state["td_enabled"])
        self.train(bool(state.get("learning", True)))

    def inference_state_dict(self) -> dict:
        """The learned weights and the scaler's statistics, for an inference-only network."""
        self._one_weight_set("inference_state_dict")
        keep = ("snn.phi", "snn.w_tilde", "readout.", "scaler.")
        return {k: v.clone() for k, v in self.state_dict().items() if k.startswith(keep)}

    def export_inference(self, streams: int = 1) -> "ContinualDetector":
        """An inference-only copy (coding layer + readout, ``error_layer=False``) with the learned weights.

        ``streams``: B, the streams the copy runs at once (sharing these weights, each stream
        starting from this detector's scaler statistics).
        """
        self._one_weight_set("export_inference")
        net = ContinualDetector(self.config, learning_state=False, streams=streams)
        state = self.inference_state_dict()
        if self.n_streams == 1 and streams > 1:  # one scaler's statistics for each stream
            for name in ("scaler.mean", "scaler.var", "scaler.count"):
                state[name] = state[name].expand(streams, *state[name].shape).clone()
        elif self.n_streams != streams:
            raise ValueError(
                f"ContinualDetector.export_inference: an inference network of {self.n_streams} streams "
                f"exports {self.n_streams} streams, got streams={streams}"
            )
        weight = self.readout.weight
        if weight.dtype != torch.float32 or weight.device.type != "cpu":
            net.to(dtype=weight.dtype, device=weight.device)
        missing, unexpected = net.load_state_dict(state, strict=False)
        bad = [k for k in missing if k.startswith(("snn.phi", "snn.w_tilde", "readout.", "scaler."))]
        if bad or unexpected:
            raise RuntimeError(f"export_inference: state mismatch (missing {bad}, unexpected {unexpected})")
        return net.eval()

    # ------------------------------------------------------------------ NIR
    def to_nir(self):
        """The inference network (coding layer and readout) as a ``nir.NIRGraph``.

        Two parts, as far as NIR can express the network (docs/model.md, "NIR export"): the
        coding layer, ``input`` ``[C, H, W]`` -> ``output`` ``[M, D_x, D_y]`` (the push-pull pairs
        as two CubaLIF populations with the lateral recurrence, :mod:`snn_cl.nn.nir_graph`), and
        the readout, ``readout_input`` ``[M, D_x, D_y]`` (T*) -> ``readout`` (Conv2d, Psi and b,
        "same" padding) -> ``readout_output`` (the logits).  What joins them, the rate window,
        eq. ``norm`` and eq. ``norm2`` with the scaler's statistics, and the sigmoid after them
        have no NIR node: the graph's metadata holds them (``readout_link`` says how), with the
        config, so that :meth:`from_nir` rebuilds this inference network bit for bit.  The error
        layer, the plasticity rules, the TD synapse and Adam are not exported (not inference).
        """
        self._one_weight_set("to_nir")
        nir = require_nir()
        nodes, edges, metadata = snn_nodes(self.snn)
        cfg, (Dx, Dy) = self.config, self.grid
        nodes["readout_input"] = nir.Input(input_type=np.array([cfg.n_kernels, Dx, Dy]))
        nodes["readout"] = nir.Conv2d(
            input_shape=(Dx, Dy),
            weight=self.readout.weight.detach().to("cpu", torch.float64).numpy().copy(),
            stride=1,
            padding="same",  # PyTorch's split for an even kernel: (r - 1) // 2 before, the rest after
            dilation=1,
            groups=1,
            bias=self.readout.bias.detach().to("cpu", torch.float64).numpy().copy(),
        )
        nodes["readout_output"] = nir.Output(output_type=np.array([1, Dx, Dy]))
        edges += [("readout_input", "readout"), ("readout", "readout_output")]
        scaler = self.scaler
        metadata.update(
            {
                "config": json.dumps(cfg.to_dict()),
                "streams": self.n_streams,
                "window_steps": cfg.window_steps,
                "norm_eps": cfg.norm_eps,
                "scaler_mean": scaler.mean.detach().cpu().numpy().copy(),
                "scaler_var": scaler.var.detach().cpu().numpy().copy(),
                "scaler_count": np.atleast_1d(scaler.count.detach().cpu().numpy()).copy(),  # HDF5: no 0-d arrays
                "scaler_eps": scaler.eps,
                "readout_link": (
                    "readout_input = T* from output c: T = mean of c over the last window_steps steps; "
                    "T~ = |T| / max(sum over channels of |T|, norm_eps) (eq. norm); "
                    "T* = (T~ - scaler_mean) / sqrt(scaler_var + scaler_eps) per channel (eq. norm2); "
                    "attention = sigmoid(readout_output)"
                ),
                "not_expressed": (
                    metadata["not_expressed"]
                    + "; rate window, eq. norm, eq. norm2 (the scaler), sigmoid (in readout_link)"
                ),
            }
        )
        return nir.NIRGraph(nodes=nodes, edges=edges, metadata=metadata)

    @classmethod
    def from_nir(cls, graph) -> "ContinualDetector":
        """The inference network a graph of :meth:`to_nir` describes (``eval()`` mode).

        The weights come from the graph's nodes, the hyper-parameters, the window and the scaler
        from its metadata; the two must agree (a graph edited by hand gets one ValueError naming
        what differs).
        """
        where = "ContinualDetector.from_nir"
        require_nir()
        meta = dict(getattr(graph, "metadata", None) or {})
        for key in ("config", "scaler_mean", "scaler_var", "scaler_count"):
            if key not in meta:
                raise ValueError(
                    f"{where}: expected a graph written by ContinualDetector.to_nir (no {key!r} in its metadata)"
                )
        config = meta["config"]
        cfg = LearnerConfig(**json.loads(config.decode() if isinstance(config, bytes) else str(config)))
        snn = conv_dlbp_from_nir(graph)
        mean = torch.as_tensor(np.asarray(meta["scaler_mean"]), dtype=torch.float64)
        streams = 1 if mean.dim() == 1 else int(mean.shape[0])
        det = cls(cfg, learning_state=False, streams=streams)
        if snn.lateral != "exact":
            raise ValueError(
                f"{where}: the graph's lateral weights are not -q (eta_1 Phi^T Phi - I) of its input weights"
            )
        ours = det.snn
        for name, a, b in (
            ("the input", (ours.in_channels, ours.height, ours.width), (snn.in_channels, snn.height, snn.width)),
            (
                "kernel_size, stride, n_kernels",
                (ours.kernel_size, ours.stride, ours.n_kernels),
                (snn.kernel_size, snn.stride, snn.n_kernels),
            ),
            ("eta1, spike_charge, dt", (ours.eta1, ours.spike_charge, ours.dt), (snn.eta1, snn.spike_charge, snn.dt)),
            (
                "tau_mem, v_th",
                (float(ours.lif_params.tau_mem), float(ours.lif_params.v_th)),
                (float(snn.lif_params.tau_mem), float(snn.lif_params.v_th)),
            ),
            ("tau_syn", ours.psc_params.tau_syn, snn.psc_params.tau_syn),
        ):
            if a != b:
                raise ValueError(f"{where}: the graph's nodes and its config differ in {name}: {b} against {a}")
        readout = graph.nodes.get("readout")
        weight = torch.as_tensor(np.asarray(getattr(readout, "weight", np.zeros(0))), dtype=torch.float32)
        if tuple(weight.shape) != tuple(det.readout.weight.shape):
            raise ValueError(
                f"{where}: expected a readout Conv2d of weight {list(det.readout.weight.shape)}, got {list(weight.shape)}"
            )
        with torch.no_grad():
            ours.phi.copy_(snn.phi)
            ours.w_tilde.copy_(snn.w_tilde)
            det.readout.weight.copy_(weight)
            det.readout.bias.copy_(torch.as_tensor(np.asarray(readout.bias), dtype=torch.float32).reshape(1))
            det.scaler.mean.copy_(mean)
            det.scaler.var.copy_(torch.as_tensor(np.asarray(meta["scaler_var"]), dtype=torch.float64))
            count = torch.as_tensor(np.asarray(meta["scaler_count"]), dtype=torch.int64)
            det.scaler.count.copy_(count.reshape(det.scaler.count.shape))
        ours._refresh()
        return det.eval()

    def _one_weight_set(self, where: str) -> None:
        if self.stream_learners is not None:
            raise ValueError(
                f"ContinualDetector.{where}: a learner of {self.n_streams} streams holds {self.n_streams} sets of "
                "weights; take one stream's with det.stream(b)"
            )
