"""The continual learner: :class:`ContinualDetector` (SNN + TD synapse + readout) and the learn/test loop.

Public names are imported lazily so that ``import snn_cl.learn`` stays cheap.
"""
from __future__ import annotations

import importlib

_LAZY = {
    "ContinualDetector": "detector",
    "LearnerConfig": "detector",
    "SequenceInput": "loop",
    "prepare_input": "loop",
    "learn_sequence": "loop",
    "test_sequence": "loop",
    "LearnSummary": "loop",
    "TestResult": "loop",
    "run_protocol": "protocol",
    "EvalSettings": "protocol",
    "PAPER_FOLDS": "protocol",
}

__all__ = list(_LAZY)


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'snn_cl.learn' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
