"""The continual learner: :class:`ContinualDetector` (SNN + TD synapse + readout) and the learn/test loop.

It composes ``snn_cl.nn`` (the network), ``snn_cl.labels.maps`` (label maps) and ``snn_cl.eval``
(scores); above it only ``snn_cl.app`` and the package root (its lazy ``ContinualDetector``) import it
(layering in :mod:`snn_cl`).  Public names are imported lazily so that ``import snn_cl.learn``
stays cheap.
"""

from __future__ import annotations

from snn_cl._lazy import lazy_dir, lazy_getattr

_LAZY = {
    "ContinualDetector": "detector",
    "LearnerConfig": "detector",
    "InputSettings": "loop",
    "SequenceInput": "loop",
    "prepare_input": "loop",
    "learn_sequence": "loop",
    "run_learning": "loop",
    "LearnRun": "records",
    "StepRecord": "records",
    "Observer": "observers",
    "History": "observers",
    "ProgressBar": "observers",
    "TensorBoardLog": "observers",
    "Checkpoints": "observers",
    "test_sequence": "loop",
    "LearnSummary": "loop",
    "TestResult": "loop",
    "run_protocol": "protocol",
    "run_fold": "protocol",
    "run_contender_fold": "protocol",
    "Contender": "contenders",
    "LearnerContender": "contenders",
    "CNNContender": "contenders",
    "FoldRun": "contenders",
    "score_fold": "protocol",
    "write_report": "protocol",
    "EvalSettings": "protocol",
    "PAPER_FOLDS": "protocol",
    "save_inference": "export",
    "load_inference": "export",
    "INFERENCE_FORMAT": "export",
}

__all__ = list(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY, globals())
__dir__ = lazy_dir(_LAZY, globals())
