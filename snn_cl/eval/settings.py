"""``EvalSettings``: post-processing and scoring of attention maps (sections ``postprocess``,
``expres``), with one constraint per value (:mod:`snn_cl._validation`), shared with the app."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snn_cl._validation import Interval, Options, validate

from .metrics import ASSIGNMENTS, MATCH_METHODS
from .refine import REFINEMENTS

__all__ = ["EvalSettings", "EVAL_CONSTRAINTS"]

#: one constraint per EvalSettings field
EVAL_CONSTRAINTS = {
    "eps": Interval(float, 0.0, None, closed="neither"),
    # any min_samples works: the exact grid path for <= 2 (the paper's 2), scikit-learn's DBSCAN above
    "min_samples": Interval(int, 1, None),
    "n_thresholds": Interval(int, 2, None),
    "match_method": Options(MATCH_METHODS),
    "assignment": Options(ASSIGNMENTS),
    "refine": Options(REFINEMENTS),
}


@dataclass(frozen=True)
class EvalSettings:
    """Threshold sweep d_th = linspace(0, 1, n_thresholds), DBSCAN(eps, min_samples), matching.

    ``refine``: a second score beside the detector's own, of its maps refined with the events
    (``"events"``), divided by each frame's maximum (``"frame_max"``) or calibrated per test sequence
    on its running logit statistics (``"sequence_logit"``)
    (:func:`snn_cl.eval.refine.refine_maps`; ``"none"``: no second score).  An option beyond the
    paper: the detector's own figure is always the raw maps'.
    """

    eps: float = 5.0
    min_samples: int = 2
    n_thresholds: int = 101
    match_method: str = "centroid"
    assignment: str = "greedy"
    refine: str = "none"

    def __post_init__(self):
        validate(self, EVAL_CONSTRAINTS)

    @property
    def thresholds(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.n_thresholds)

    def pr_kwargs(self) -> dict:
        """Keyword arguments of :func:`snn_cl.eval.pr_curve` for these settings."""
        return dict(
            thresholds=self.thresholds,
            eps=self.eps,
            min_samples=self.min_samples,
            match_method=self.match_method,
            assignment=self.assignment,
        )
