"""The neuron model of the network's layers: a push-pull pair (Fig. ``fig1`` c) as a parameter.

The coding layer, the error layer (eqs. ``infer``, ``eerr``) and the TD feedback synapse
(eq. ``epsig``) all turn a current ``J`` into signed spikes ``z_pos - z_neg`` in {-1, 0, +1} with one
neuron fed ``+J`` and one fed ``-J``. How one such pair steps is this module's business; the layers
only hold its state, as buffers named ``<layer prefix><state name>``, and call :meth:`PushPullNeuron.step_`
(Norse's pattern: a module takes its step function, here with its parameters bound).

:class:`PushPullLIF` is the paper's pair (eq. ``liff``, docs/equations.md), with the fused C++ update
(``snn_cl/nn/csrc/push_pull.cpp``, bit-identical to the eager kernels) where the layers run their
fused kernels. A new neuron model is one subclass of :class:`PushPullNeuron` with its state names and
an eager :meth:`~PushPullNeuron.step_` (docs/extending.md, "The network's neuron model"), registered with
:func:`register_neuron` so that a configuration can name it (``LearnerConfig.neuron``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from . import backend
from .functional.lif import LIFParameters, lif_pp_step_


class PushPullNeuron:
    """Interface of a layer's neuron model: a pair fed ``+J`` and ``-J``, signed spikes out.

    Subclasses set :attr:`state_names` (the per-neuron state tensors a layer allocates, zeros at
    rest, shaped like the current) and implement :meth:`step_`. :attr:`charge` is the value
    ``q = tau_m * mu`` a spike carries under ``spike_charge="charge"`` (docs/model.md, "Units"):
    the current that makes the neuron fire at one spike per unit time; a model without such a
    scale raises and then needs an explicit ``spike_charge``.
    """

    #: names of the per-neuron state tensors, in the order :meth:`step_` takes them
    state_names: tuple[str, ...] = ()
    #: the fused C++ push-pull LIF update applies (only the paper's LIF has one)
    fused_lif: bool = False

    @property
    def charge(self) -> float:
        raise ValueError(f"{type(self).__name__}: no charge unit; give the network an explicit spike_charge")

    def step_(
        self,
        current: torch.Tensor,
        state: tuple[torch.Tensor, ...],
        spikes: torch.Tensor,
        kernels=None,
        count_spikes: bool = False,
    ) -> int | None:
        """One step in place: update ``state`` (tensors of :attr:`state_names`) from ``current`` and
        write the signed spikes into ``spikes`` (float, ``current``'s shape).  ``kernels``: the layer's
        compiled kernels (:func:`snn_cl.nn.backend.kernels`) or None for the eager ones.  Returns the
        number of spikes where ``count_spikes`` asks and the step counted them, else None."""
        raise NotImplementedError

    def flush_state(self, state: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
        """The state tensors that only decay between inputs (flushed below float32's normal range)."""
        return state


class PushPullLIF(PushPullNeuron):
    """The paper's push-pull LIF pair (eq. ``liff``): Euler membranes, spike at ``v >= mu``, reset to 0.

    State: ``v_pos`` and ``v_neg_negated`` (``-v_neg``, so both membranes move towards ``J`` with one
    ``lerp``: :func:`~snn_cl.nn.functional.lif.lif_pp_step_`). With ``kernels`` the fused C++ pass
    does the same arithmetic (bit-identical, ``tests/test_speed_paths.py``).
    """

    state_names = ("v_pos", "v_neg_negated")
    fused_lif = True

    def __init__(self, params: LIFParameters = LIFParameters(), *, owner: str = "PushPullLIF"):
        if not isinstance(params, LIFParameters):
            raise ValueError(f"{owner}: expected LIFParameters, got {type(params).__name__}")
        if isinstance(params.v_th, torch.Tensor) or isinstance(params.tau_mem, torch.Tensor):
            raise ValueError(f"{owner}: expected scalar LIF parameters (use the functional API for per-neuron ones)")
        if isinstance(params.v_reset, torch.Tensor) or float(params.v_reset) != 0.0:
            # the in-place kernels (lif_pp_step_, lif_pp_fused_) reset to 0, as eq. liff does
            raise ValueError(
                f"{owner}: expected LIF v_reset = 0 (eq. liff; the layer kernels reset to 0), got {params.v_reset!r}"
            )
        self.params = params
        self.alpha, self.v_th = float(params.alpha), float(params.v_th)
        self._scratch: dict = {}

    @property
    def charge(self) -> float:
        return float(self.params.tau_mem) * float(self.params.v_th)

    def _indicators(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # the float 0/1 spike indicators of the eager step, allocated once per shape, dtype and device
        if torch.compiler.is_compiling():  # a traced graph allocates its own temporaries
            return torch.empty_like(like), torch.empty_like(like)
        key = (tuple(like.shape), like.dtype, like.device)
        pair = self._scratch.get(key)
        if pair is None:
            pair = self._scratch[key] = (torch.empty_like(like), torch.empty_like(like))
        return pair

    def step_(self, current, state, spikes, kernels=None, count_spikes=False):
        v_pos, v_neg_negated = state
        if kernels is not None:
            n = backend.push_pull(kernels, current, v_pos, v_neg_negated, spikes, self.alpha, self.v_th, count_spikes)
            return n if count_spikes else None
        z_pos, z_neg = lif_pp_step_(current, v_pos, v_neg_negated, self.alpha, self.v_th, *self._indicators(v_pos))
        torch.sub(z_pos, z_neg, out=spikes)
        return None

    def __repr__(self) -> str:
        p = self.params
        return f"PushPullLIF(tau_mem={p.tau_mem}, v_th={p.v_th}, dt={p.dt})"


NEURONS: dict[str, Callable[[LIFParameters], PushPullNeuron]] = {}


def register_neuron(name: str, build: Callable[[LIFParameters], PushPullNeuron] | None = None):
    """Register a neuron model under ``name`` (``LearnerConfig.neuron``): ``build(lif)`` returns it
    from the learner's LIF parameters (tau_m, mu, dt). Usable as a class decorator."""

    def add(builder):
        if not isinstance(name, str) or not name:
            raise ValueError(f"register_neuron: expected a non-empty name, got {name!r}")
        NEURONS[name] = builder
        return builder

    return add(build) if build is not None else add


#: the entry-point group of installed packages' neuron models (pyproject: [project.entry-points."snn_cl.neurons"])
ENTRY_POINT_GROUP = "snn_cl.neurons"


def _builder(name) -> Callable[[LIFParameters], PushPullNeuron] | None:
    """The builder registered as ``name``, else one an installed package offers under the entry-point
    group (so that ``snn-cl-run model.neuron=NAME`` finds it without an import; registered on first
    use), else None."""
    if not isinstance(name, str):
        return None
    if name not in NEURONS:
        from importlib.metadata import entry_points

        for point in entry_points(group=ENTRY_POINT_GROUP):
            if point.name == name:
                NEURONS[name] = point.load()
                break
    return NEURONS.get(name)


def known_neuron(name) -> bool:
    """Whether ``name`` is a registered (or installed, by entry point) neuron model."""
    return _builder(name) is not None


def build_neuron(name: str, lif: LIFParameters) -> PushPullNeuron:
    """The registered neuron model ``name`` built from ``lif``; one line naming the choices otherwise."""
    builder = _builder(name)
    if builder is None:
        raise ValueError(f"expected a neuron model in {sorted(NEURONS)}, got {name!r}")
    neuron = builder(lif)
    if not isinstance(neuron, PushPullNeuron):
        raise ValueError(f"neuron model {name!r}: expected a PushPullNeuron, got {type(neuron).__name__}")
    return neuron


register_neuron("lif", PushPullLIF)
