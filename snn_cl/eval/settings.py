"""``EvalSettings``: post-processing and scoring of attention maps (sections ``postprocess``,
``expres``), with one constraint per value (:mod:`snn_cl._validation`), shared with the app."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snn_cl._validation import Check, Interval, Options, validate

from .metrics import ASSIGNMENTS, DETECTORS, MATCH_METHODS
from .references import parse_reference
from .refine import REFINEMENTS


def _reference_list(value) -> bool:
    items = list(value)
    return bool(items) and not isinstance(value, (str, bytes)) and all(parse_reference(v) for v in items)


__all__ = ["EvalSettings", "EVAL_CONSTRAINTS"]

#: one constraint per EvalSettings field
EVAL_CONSTRAINTS = {
    "eps": Interval(float, 0.0, None, closed="neither"),
    # any min_samples works: the exact grid path for <= 2 (the paper's 2), scikit-learn's DBSCAN above
    "min_samples": Interval(int, 1, None),
    # every threshold runs the DBSCAN of every test frame: 10,001 already scores ~100x the default's time
    "n_thresholds": Interval(int, 2, 10_001),
    "match_method": Options(MATCH_METHODS),
    "assignment": Options(ASSIGNMENTS),
    "refine": Options(REFINEMENTS),
    "detector": Options(DETECTORS),
    "peak_radius": Interval(float, 0.0, 1000.0, closed="right"),
    "references": Check(
        _reference_list, "a non-empty list of reference specs ('density', 'box:K', 'box:WxH', 'gaussian:S')"
    ),
    "reference": Check(
        parse_reference, "a reference spec ('density', 'box:K', 'box:WxH', 'gaussian:S', 'gaussian:SXxSY')"
    ),
}

#: the no-learning references every run reports (snn_cl.eval.references); the strongest on the
#: tuning split is the one a learner is judged against (``reference``; docs/eval.md)
DEFAULT_REFERENCES = ("density", "box:10", "gaussian:3", "box:5x18")
DEFAULT_REFERENCE = "box:5x18"


@dataclass(frozen=True)
class EvalSettings:
    """Threshold sweep d_th = linspace(0, 1, n_thresholds), DBSCAN(eps, min_samples), matching.

    ``refine``: a second score beside the detector's own, of its maps refined with the events
    (``"events"``), divided by each frame's maximum (``"frame_max"``) or calibrated per test sequence
    on its running logit statistics (``"sequence_logit"``)
    (:func:`snn_cl.eval.refine.refine_maps`; ``"none"``: no second score).  An option beyond the
    paper: the detector's own figure is always the raw maps'.

    ``detector``: ``"dbscan"`` (the paper's clusters) or ``"peaks"`` (local maxima at least
    ``peak_radius`` pixels apart: neighbours stay apart), for every map scored.

    ``references``: the no-learning detectors scored beside every learned map
    (:mod:`snn_cl.eval.references`); ``reference``, one of them (added when missing), is "the
    reference": the strongest on the tuning split, which paired differences are taken against.
    The plain ``"density"`` is always among them.
    """

    eps: float = 5.0
    min_samples: int = 2
    n_thresholds: int = 101
    match_method: str = "centroid"
    assignment: str = "greedy"
    refine: str = "none"
    detector: str = "dbscan"
    peak_radius: float = 4.0
    references: tuple = DEFAULT_REFERENCES
    reference: str = DEFAULT_REFERENCE

    def __post_init__(self):
        validate(self, EVAL_CONSTRAINTS)
        # canonical names, the naive density first, "the reference" included, each once
        names = ["density", *(parse_reference(v).name for v in self.references), parse_reference(self.reference).name]
        object.__setattr__(self, "references", tuple(dict.fromkeys(names)))
        object.__setattr__(self, "reference", parse_reference(self.reference).name)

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
            detector=self.detector,
            peak_radius=self.peak_radius,
        )
