"""Evaluation: attention maps -> detections (threshold + DBSCAN) -> scores (precision-recall, peak F1) -> plots.

Paper sections ``postprocess`` and ``expres`` (docs/equations.md); conventions in docs/eval.md.
It imports only the infrastructure (boxes are checked by :func:`snn_cl.boxes.check_plain_boxes`,
public here as ``check_boxes``); see the layering in :mod:`snn_cl`.  The plotting functions
(:mod:`snn_cl.eval.plots`, matplotlib) are imported on first use.
"""

from __future__ import annotations

import importlib

from .metrics import (
    PRCurve,
    average_curves,
    box_attention_map,
    boxes_mask,
    check_boxes,
    match,
    peak_f1,
    pr_curve,
    precision_at_recall,
)
from .postprocess import Detection, DetectionTable, check_attention, cluster_points, detect, detect_sweep, grid_offsets
from .registry import Metric, register_metric, unregister_metric
from .settings import EVAL_CONSTRAINTS, EvalSettings
from .stats import SeedSummary, mean_interval, paired_difference, welch_difference

_PLOTS = (
    "attention_figure",
    "attention_montage",
    "attention_montage_figure",
    "dictionary_figure",
    "plot_pr_curves",
    "plot_seed_pr_curves",
    "pr_curves_figure",
    "seed_pr_curves_figure",
)


def __getattr__(name):
    if name in _PLOTS:
        return getattr(importlib.import_module(".plots", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():  # the public names, the lazy plots included
    return sorted(set(__all__) | {n for n in globals() if n.startswith("__")})


__all__ = [
    "Detection",
    "DetectionTable",
    "PRCurve",
    "average_curves",
    "box_attention_map",
    "boxes_mask",
    "check_attention",
    "check_boxes",
    "cluster_points",
    "detect",
    "detect_sweep",
    "grid_offsets",
    "match",
    "peak_f1",
    "precision_at_recall",
    "pr_curve",
    "SeedSummary",
    "mean_interval",
    "paired_difference",
    "welch_difference",
    "EvalSettings",
    "EVAL_CONSTRAINTS",
    "Metric",
    "register_metric",
    "unregister_metric",
    *_PLOTS,
]
