"""snn_cl: continual people detection from event-camera data with a convolutional SNN trained by STDP.

The whole system as one module is :class:`snn_cl.ContinualDetector` (imported lazily, as is every
subpackage: ``import snn_cl`` loads nothing heavy, ``dir(snn_cl)`` lists the public names).

Rooms, lowest first.  A room imports only rooms below it (function-level imports included), so
the import graph has no circle; ``tests/test_architecture.py`` reads every module's imports and
holds the code to this order:

1. infrastructure, importing nothing of snn_cl: ``_atomic`` (atomic file writes), ``_lazy`` (lazy
   public names), ``_locks`` (one writer per run folder and cache entry), ``_optional`` (optional
   dependencies named by their extra), ``_stored`` (reading stored files back without running
   code), ``_validation`` (value constraints), ``_version`` (the package's version), ``boxes`` (the
   box type: scored ``[k, 5]`` and plain ``[k, 4]`` checks), ``runtime`` (thread settings);
2. ``assets``: finding and fetching the real files;
3. ``events``: the event layout, readers and writers, binning into spikes, the DVS emulator;
4. ``data``: the ``Sequence`` type and its cache, vtest-drone and synthetic builds, previews --
   unlabelled: data never imports labels;
5. ``nn``: neurons, the convolutional DLBP network and its patch grid, plasticity, the readout;
6. ``labels``: person oracles, labelling a ``Sequence`` (cached), label maps on ``nn``'s patch grid;
7. ``eval``: detections, matching, precision-recall, peak F1, plots, the sweep collector;
8. ``baselines``: the offline-trained CNN detectors of the paper's comparison (``events`` for DVS
   frames, ``eval`` for their score-filled maps);
9. ``learn``: the continual learner (``nn`` + ``labels`` maps) and the paper's protocol (``eval``),
   which also runs the ``baselines`` fold by fold;
10. ``pipeline``: from a data choice to labelled sequences, the one place where ``data`` meets
   ``labels`` for every data kind;
11. ``config``: the main job's structured config, one dataclass per config group (the schema of
    ``configs/``), each field bound to the library's own table (``learn``, ``eval``) or the
    app's values (``pipeline``'s data kinds, ``labels``' oracles);
12. ``app``: the main job's config checked and run (``pipeline`` + ``learn``);
13. ``cli``: every command (``snn-cl``, ``snn-cl-run``); library modules have no ``main``;
14. this package's root and ``__main__`` (``python -m snn_cl``).

``eval`` imports neither ``labels`` nor ``nn``, and ``pipeline`` nothing of ``learn``: the order
between them is a convention that keeps the list total, not a dependency.
"""

from __future__ import annotations

import importlib

from snn_cl._version import __version__

# public name -> the module that defines it
_LAZY = {
    "ContinualDetector": "snn_cl.learn.detector",
    "LearnerConfig": "snn_cl.learn.detector",
}
# the subpackages, imported on first attribute access (``snn_cl.events.read_recording``)
_SUBPACKAGES = ("baselines", "data", "eval", "events", "labels", "learn", "nn")

__all__ = ["__version__", *_LAZY, *_SUBPACKAGES]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'snn_cl' has no attribute {name!r}")


def __dir__():  # lazy_loader's convention: the public names, whether imported yet or not
    return sorted(set(__all__) | {n for n in globals() if n.startswith("__")})
