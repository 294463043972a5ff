"""The SNN-STDP core of snn_cl: neurons, convolutional DLBP network, plasticity rules, TD feedback.

Everything here is autograd-free: weights are ``nn.Parameter(requires_grad=False)`` and change only
through the plasticity rules, under ``torch.no_grad()`` -- except the readout (``readout.py``,
``losses.py``), whose Psi and b are ordinary autograd parameters of the focal loss. Equations cite the labels of the paper
(Safa et al., *Continuously Learning to Detect People on the Fly*; ``docs/equations.md``); the model is in ``docs/model.md``,
the choices in ``docs/lab/decisions.md``.

A room of its own in the layering of :mod:`snn_cl`: it imports nothing of snn_cl but itself.  The
network's output grid (:func:`patch_grid`) is defined here, and ``snn_cl.labels.maps`` builds the
label maps on it (an arrow from labels down to nn, never back).
"""

from .dlbp import ConvDLBP, patch_grid
from .functional import LIFParameters, PSCParameters, STDPParameters
from .lateral import LateralSTDP
from .losses import focal_loss, median_frequency_weights
from .neuron_models import PushPullLIF, PushPullNeuron, build_neuron, register_neuron
from .neurons import LIF, PSC, LIFpp
from .plasticity import PlasticityRule, RateSTDP, TraceSTDP
from .readout import AttentionReadout, OnlineStandardScaler, RateWindow, channel_normalize
from .td_feedback import TDFeedbackSynapse


def conv_dlbp(**overrides) -> ConvDLBP:
    """Builder with the paper's defaults (Tables ``paramsdvstrain1`` / ``paramsdvstrain2``).

    130 x 173 input, 2 polarity channels, 64 kernels of 30 x 30 at stride 5 (D = 21 x 29 patches),
    eta_1 = 0.07, mu = 0.15, tau_m = 0.07 s, tau_s = 0.01 s, dt = 5 ms, Phi ~ N(0, 0.01^2).
    Keyword arguments override any :class:`ConvDLBP` argument.
    """
    return ConvDLBP(**overrides)


__all__ = [
    "ConvDLBP",
    "conv_dlbp",
    "patch_grid",
    "LIF",
    "LIFpp",
    "PSC",
    "PushPullNeuron",
    "PushPullLIF",
    "register_neuron",
    "build_neuron",
    "LIFParameters",
    "PSCParameters",
    "STDPParameters",
    "PlasticityRule",
    "TraceSTDP",
    "RateSTDP",
    "LateralSTDP",
    "TDFeedbackSynapse",
    "RateWindow",
    "channel_normalize",
    "OnlineStandardScaler",
    "AttentionReadout",
    "focal_loss",
    "median_frequency_weights",
]
