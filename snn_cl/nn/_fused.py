"""The former home of the C++ kernels, kept for its callers (``snn_cl.app`` starts the build with
``_fused.prebuild()``).  The sources are in ``snn_cl/nn/csrc/``; :mod:`snn_cl.nn.backend` builds
them and decides which kernels run."""
from .backend import build_name, kernel_isa, load, prebuild

__all__ = ["build_name", "kernel_isa", "load", "prebuild"]
