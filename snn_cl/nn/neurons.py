"""Thin ``nn.Module`` wrappers over the step functions of :mod:`snn_cl.nn.functional`.

Each module holds its state as buffers (so ``state_dict`` saves it and a run can resume bit for
bit), advances one step per call, and is reset with :meth:`reset_state`. The state is created on the
first call from the input's shape (any leading batch dimensions) and re-created if the shape changes.
"""

from __future__ import annotations

import torch
from torch import nn

from .functional.lif import LIFParameters, LIFppState, LIFState, lif_pp_step, lif_step
from .functional.psc import PSCParameters, PSCState, psc_step


class _Stateful(nn.Module):
    _state_names: tuple = ()

    def __init__(self):
        super().__init__()
        for name in self._state_names:
            self.register_buffer(name, torch.zeros(0))

    def _ensure_state(self, like: torch.Tensor) -> None:
        for name in self._state_names:
            buf = getattr(self, name)
            if buf.shape != like.shape or buf.dtype != like.dtype or buf.device != like.device:
                setattr(self, name, torch.zeros_like(like))

    def reset_state(self) -> None:
        """Set every state variable back to rest (zeros)."""
        for name in self._state_names:
            getattr(self, name).zero_()

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # state buffers are shaped by the data: adopt the saved shapes before loading
        for name in self._state_names:
            key = prefix + name
            if key in state_dict:
                setattr(self, name, torch.empty_like(state_dict[key]))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


class LIF(_Stateful):
    """LIF neurons (eq. ``liff``): ``spikes = LIF(input_current)``, one Euler step per call."""

    _state_names = ("v",)

    def __init__(self, p: LIFParameters = LIFParameters()):
        super().__init__()
        self.p = p

    def forward(self, input_current: torch.Tensor) -> torch.Tensor:
        self._ensure_state(input_current)
        z, s = lif_step(input_current, LIFState(self.v), self.p)
        self.v = s.v
        return z


class LIFpp(_Stateful):
    """Push-pull LIF pair (Fig. ``fig1`` c): signed spikes in {-1, 0, +1} from ``+J`` and ``-J``."""

    _state_names = ("v_pos", "v_neg")

    def __init__(self, p: LIFParameters = LIFParameters()):
        super().__init__()
        self.p = p

    def forward(self, input_current: torch.Tensor) -> torch.Tensor:
        self._ensure_state(input_current)
        z, s = lif_pp_step(input_current, LIFppState(self.v_pos, self.v_neg), self.p)
        self.v_pos, self.v_neg = s.v_pos, s.v_neg
        return z


class PSC(_Stateful):
    """Post-synaptic current filter (eq. ``inee``): returns the filtered current, a rate in Hz per unit input."""

    _state_names = ("i",)

    def __init__(self, p: PSCParameters = PSCParameters()):
        super().__init__()
        self.p = p

    def forward(self, input_value: torch.Tensor) -> torch.Tensor:
        self._ensure_state(input_value)
        i, s = psc_step(input_value, PSCState(self.i), self.p)
        self.i = s.i
        return i
