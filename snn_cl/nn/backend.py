"""Which kernels run: the C++ kernels of ``snn_cl/nn/csrc/`` or the eager (PyTorch) ones.

The layers ask one question, :func:`kernels`, and this module alone answers it.

**The switch.** :func:`use` (process-wide; also a context manager that restores the previous
choice on exit) or the environment variable ``SNN_CL_KERNELS``, read when no :func:`use` call has
been made:

* ``"auto"`` (the default): each module's own flags choose (below); the C++ kernels are built on
  first use and, where they cannot be built (no compiler, no ninja, no headers), a warning is
  issued once and everything runs on the eager kernels;
* ``"eager"``: the eager kernels everywhere, whatever the flags; nothing is built.

::

    from snn_cl.nn import backend
    backend.use("eager")              # from now on
    with backend.use("eager"):        # or for a block
        det.step(frame)
    SNN_CL_KERNELS=eager snn-cl-run   # or for a process

**The per-module flags** (user-facing, unchanged): each kernel family runs in C++ where the module
that owns the step asks for it with one of its flags (and the backend is ``"auto"``, the kernels
built, the tensors CPU float32 ones; elsewhere, e.g. in float64 or on a GPU, the eager kernels):

=========  =================================================  ========================================
family     kernels                                            flags (any of them)
=========  =================================================  ========================================
exact      ``lif_pp_fused_``, ``trace_step_``,                ``ConvDLBP(fused=True)`` (the default)
           ``active_pairs``, ``spikes_by_column``,            or ``sparse_kernels=True``; the TD
           ``welford_var``: bit-identical to eager            synapse and STDP follow their network's
                                                              flags; ``OnlineStandardScaler(fused=True)``
spike      ``error_layer_sparse_``, ``trace_stdp_sparse_``,   ``ConvDLBP(sparse_kernels=True)``
           ``td_sparse_update``: equal to rounding            (opt-in), for the rules on it too
readout    ``readout_forward`` / ``readout_backward``         ``AttentionReadout(direct=True)``
           equal to rounding                                  (opt-in)
=========  =================================================  ========================================

The learner's ``fused`` / ``sparse_kernels`` (``LearnerConfig``, the app's ``model.*`` keys) set
these flags.

**The build.** ``torch.utils.cpp_extension.load`` of ``csrc/extension.cpp``, which includes the
kernels' sources (``csrc/*.cpp``, split by what they do) as one translation unit (``-O3
-march=native -fopenmp -ffp-contract=off``, less AVX-512 for :func:`kernel_isa` ``"avx2"``), once
per machine (~1 min, a one-line notice on stderr), cached by torch in its extension directory
(``TORCH_EXTENSIONS_DIR``, default ``~/.cache/torch_extensions``) under :func:`build_name`, which
names the CPU, the instruction set, the torch installation and the sources' content, so an edit
of a source builds a new extension beside the old one.  torch's builder needs ``ninja`` (a
dependency of the package; its binary is found on ``PATH`` or in the ``ninja`` package).

**Under torch.compile.** The extension also registers each kernel as a torch operator
(``torch.ops.snn_cl.*``, :data:`OPS`; their fake implementations in :mod:`snn_cl.nn.custom_ops`).
While ``torch.compile`` traces a layer, :func:`kernels` returns the operators instead of the
extension's functions, so the kernels enter the graph; eager calls are unchanged.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import shutil
import sys
import threading
import warnings

import torch

MODES = ("auto", "eager")
ENV = "SNN_CL_KERNELS"

_CSRC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "csrc")
# the kernels, in files by what they do (kernels.h declares them for bindings.cpp); extension.cpp
# includes them all: one translation unit, since the torch headers are most of each file's compile time
SOURCES = (
    "push_pull.cpp",
    "active_pairs.cpp",
    "reductions.cpp",
    "td_synapse.cpp",
    "error_layer.cpp",
    "stdp.cpp",
    "readout.cpp",
    "bindings.cpp",
)
HEADERS = ("kernels.h",)
UNIT = "extension.cpp"

_FLAGS = {"exact": ("fused", "sparse_kernels"), "spike": ("sparse_kernels",), "readout": ("direct",)}

#: the kernels as torch operators (registered by the extension, their fakes in custom_ops.py)
OPS = torch.ops.snn_cl

_mode: str | None = None  # None: SNN_CL_KERNELS decides
_MODULE = None
_FAILED = False
# one build at a time: prebuild()'s thread and a first kernel call must not compile twice
_LOCK = threading.Lock()


# ------------------------------------------------------------------ the switch
def _check_mode(value, where: str) -> str:
    text = str(value).strip().lower()
    if text not in MODES:
        raise ValueError(f"{where}: expected one of {', '.join(MODES)}, got {value!r}")
    return text


def mode() -> str:
    """The backend in force: ``"auto"`` or ``"eager"`` (:func:`use`, else ``SNN_CL_KERNELS``, else auto)."""
    if _mode is not None:
        return _mode
    value = os.environ.get(ENV, "")
    return _check_mode(value, ENV) if value.strip() else "auto"


class use(contextlib.AbstractContextManager):
    """Choose the kernels process-wide: ``use("auto")`` or ``use("eager")`` (see the module's docstring).

    Takes effect at once; used as a context manager (``with use("eager"): ...``) it restores the
    previous choice on exit.  ``use(None)`` hands the choice back to ``SNN_CL_KERNELS``.
    """

    def __init__(self, choice: str | None):
        global _mode
        self._previous = _mode
        _mode = None if choice is None else _check_mode(choice, "snn_cl.nn.backend.use")

    def __exit__(self, *exc) -> None:
        global _mode
        _mode = self._previous


def kernels(module, family: str, *tensors: torch.Tensor):
    """The compiled kernels for one step of ``module``, or None to run the eager ones.

    ``family``: ``"exact"``, ``"spike"`` or ``"readout"`` (the module's docstring says which flags
    of ``module`` ask for each); ``tensors``: the step's tensors, which must be on the CPU and
    float32 (bool spikes for the exact family).  None also where the backend is ``"eager"`` or the kernels
    cannot be built (then after one warning).
    """
    flags = _FLAGS.get(family)
    if flags is None:
        raise ValueError(f"snn_cl.nn.backend.kernels: expected a family in {sorted(_FLAGS)}, got {family!r}")
    if not any(getattr(module, flag, False) for flag in flags):
        return None
    for t in tensors:
        # the kernels take float32 state (and bool spikes): another dtype (float64) or device runs eager
        if t.device.type != "cpu" or ((family != "exact" or t.is_floating_point()) and t.dtype != torch.float32):
            return None
    if torch.compiler.is_compiling():
        # traced by torch.compile: the same kernels as registered operators (custom_ops.py), which
        # enter the graph instead of breaking it
        return OPS if load() is not None else None
    return load()


def push_pull(kernels, j, v_pos, v_neg_negated, e, alpha: float, v_th: float, count_spikes: bool) -> int:
    """``kernels.lif_pp_fused_``: the push-pull update, and the number of spikes when asked for.

    Traced by ``torch.compile`` (``kernels`` is then :data:`OPS`) the operator returns no count:
    this returns 1, so that the layers take the branch that is right whatever the spikes (a
    product with zero spikes adds zeros).
    """
    if torch.compiler.is_compiling():
        kernels.lif_pp_fused_(j, v_pos, v_neg_negated, e, alpha, v_th)
        return 1
    return kernels.lif_pp_fused_(j, v_pos, v_neg_negated, e, alpha, v_th, count_spikes)


def available() -> bool:
    """Whether the compiled kernels run here (builds them on first call; False under ``"eager"``)."""
    return load() is not None


# ------------------------------------------------------------------ the build
def kernel_isa() -> str:
    """The instruction set the kernels are built for: ``"native"`` (``-march=native``) or ``"avx2"``
    (``-march=native -mno-avx512f``: no AVX-512, as on AMD EPYC and older Intel CPUs).

    ``SNN_CL_KERNEL_ISA=native|avx2`` chooses; unset, ``ATEN_CPU_CAPABILITY=avx2`` (or ``default``),
    which makes torch's own kernels behave like an AVX2 machine's, builds ours without AVX-512 too,
    so that one variable reproduces an AVX2 machine on an AVX-512 one.
    """
    isa = os.environ.get("SNN_CL_KERNEL_ISA", "").strip().lower()
    if isa:
        if isa not in ("native", "avx2"):
            raise ValueError(f"SNN_CL_KERNEL_ISA: expected native or avx2, got {isa!r}")
        return isa
    return "avx2" if os.environ.get("ATEN_CPU_CAPABILITY", "").strip().lower() in ("avx2", "default") else "native"


def _cflags() -> list[str]:
    # -fopenmp: at::parallel_for is OpenMP in torch's CPU build and runs serially without it (the
    # extension then shares torch's libgomp, already loaded under the same soname).
    # -ffp-contract=off: no product and sum fused into one rounding beyond the explicit std::fma.
    return [
        "-O3",
        "-march=native",
        *(["-mno-avx512f"] if kernel_isa() == "avx2" else []),
        "-fopenmp",
        "-ffp-contract=off",
    ]


def source_paths() -> list[str]:
    """The C++ sources the extension is built from (shipped with the package): ``extension.cpp``,
    which includes the others."""
    return [os.path.join(_CSRC, UNIT)]


def build_name(csrc: str | None = None) -> str:
    """The extension's name: ``snn_cl_kernels_`` and a short hash of this CPU's model and
    instruction-set flags, :func:`kernel_isa`, the compiler flags, the torch installation and the
    content of the sources.

    The kernels are built with ``-march=native``; naming the extension after the CPU keeps a torch
    extension cache shared between different machines (a network home, a container image) from
    loading a binary built for instructions this CPU lacks.  The torch installation's path is in
    the name too: torch writes its include paths into the build file, so two virtual environments
    sharing one name would rebuild the extension in turn (~1 min each time) and could replace the
    library under a running process.  The sources' content, so that an edited kernel is a new
    extension, built beside the one a running process may be using.

    ``csrc``: the folder of the sources (default: the package's ``csrc/``).
    """
    import platform

    info = (
        platform.machine()
        + platform.processor()
        + os.path.dirname(os.path.abspath(torch.__file__))
        + kernel_isa()
        + " ".join(_cflags())
    )
    try:
        with open("/proc/cpuinfo") as f:
            info += "".join(line for line in f if line.startswith(("model name", "flags")))
    except OSError:
        pass
    digest = hashlib.sha1(info.encode())
    for name in (UNIT, *SOURCES, *HEADERS):
        with open(os.path.join(csrc or _CSRC, name), "rb") as f:
            digest.update(name.encode() + b"\0" + f.read() + b"\0")
    return f"snn_cl_kernels_{digest.hexdigest()[:10]}"


def _find_ninja() -> None:
    """torch's builder runs ``ninja`` from PATH; a virtual environment that is not activated has
    the ``ninja`` package's binary beside its Python but not on PATH: add its folder."""
    if shutil.which("ninja") is not None:
        return
    try:
        import ninja
    except ImportError:
        return
    if getattr(ninja, "BIN_DIR", "") and os.path.isdir(ninja.BIN_DIR):
        os.environ["PATH"] = ninja.BIN_DIR + os.pathsep + os.environ.get("PATH", "")


def prebuild() -> threading.Thread:
    """Start building (or loading) the extension in a background thread; returns the thread.

    The compiler runs as a subprocess, so the build overlaps with whatever the caller does next
    (the main job builds its first sequence meanwhile); the first :func:`load` waits for it.
    Under ``"eager"`` the thread builds nothing.
    """
    thread = threading.Thread(target=load, name="snn_cl-kernel-build", daemon=True)
    thread.start()
    return thread


def load():
    """The compiled extension module (built on first call), or None under ``"eager"`` or if it
    cannot be built (then with one warning)."""
    if mode() == "eager":
        return None
    if _MODULE is not None or _FAILED:
        return _MODULE
    return _load_once()


@torch.compiler.disable  # a build under torch.compile's tracing runs eagerly (then the trace goes on)
def _load_once():
    with _LOCK:
        return _load_locked()


def _load_locked():
    global _MODULE, _FAILED
    if _MODULE is not None or _FAILED:
        return _MODULE
    # torch logs a CUDA_HOME line when the CUDA build of torch imports cpp_extension on a machine
    # without CUDA; it says nothing about these CPU kernels
    ext_log = logging.getLogger("torch.utils.cpp_extension")
    level = ext_log.level
    ext_log.setLevel(logging.ERROR)
    try:
        from torch.utils.cpp_extension import _get_build_directory
        from torch.utils.cpp_extension import load as load_extension

        name = build_name()
        _find_ninja()
        if not os.path.exists(os.path.join(_get_build_directory(name, False), f"{name}.so")):
            print(
                "snn_cl.nn: building the C++ kernels (once per machine, ~1 min; cached by torch)",
                file=sys.stderr,
                flush=True,
            )
        module = load_extension(
            name, sources=source_paths(), extra_cflags=_cflags(), extra_ldflags=["-fopenmp"], verbose=False
        )
        from .custom_ops import register_fakes

        register_fakes()  # the operators' fake implementations, for torch.compile

        _MODULE = module
    except Exception as exc:  # no compiler, no ninja, no headers, ...: fall back to the eager kernels
        _FAILED = True
        warnings.warn(f"snn_cl.nn: the C++ kernels could not be built ({exc}); using the eager kernels", RuntimeWarning)
    finally:
        ext_log.setLevel(level)
    return _MODULE
