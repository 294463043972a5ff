"""Pure step functions over explicit state (Norse style): LIF, push-pull LIF, PSC, STDP."""

from .lif import (
    LIFParameters,
    LIFppState,
    LIFState,
    lif_initial_state,
    lif_interspike_steps,
    lif_pp_initial_state,
    lif_pp_step,
    lif_pp_step_,
    lif_rate,
    lif_step,
)
from .psc import PSCParameters, PSCState, psc_step
from .stdp import STDPParameters, STDPTraceState, spike_outer_sum, stdp_pair_window, stdp_rate_update, stdp_trace_step

__all__ = [
    "LIFParameters",
    "LIFState",
    "LIFppState",
    "lif_initial_state",
    "lif_pp_initial_state",
    "lif_step",
    "lif_pp_step",
    "lif_pp_step_",
    "lif_interspike_steps",
    "lif_rate",
    "PSCParameters",
    "PSCState",
    "psc_step",
    "STDPParameters",
    "STDPTraceState",
    "stdp_pair_window",
    "stdp_trace_step",
    "stdp_rate_update",
    "spike_outer_sum",
]
