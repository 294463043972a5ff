"""``EvalSettings``: post-processing and scoring of attention maps (sections ``postprocess``,
``expres``), each value's constraint and config key declared with it (:mod:`snn_cl._validation`), shared with the app."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snn_cl._validation import Check, Interval, Options, constrained, field_constraints, validate_fields

from .metrics import ASSIGNMENTS, DETECTORS, MATCH_METHODS
from .references import parse_reference
from .refine import REFINEMENTS


def _reference_list(value) -> bool:
    items = list(value)
    return bool(items) and not isinstance(value, (str, bytes)) and all(parse_reference(v) for v in items)


__all__ = ["EvalSettings", "EVAL_CONSTRAINTS"]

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

    eps: float = constrained(5.0, Interval(float, 0.0, None, closed="neither"), config="eval.eps")
    # any min_samples works: the exact grid path for <= 2 (the paper's 2), scikit-learn's DBSCAN above
    min_samples: int = constrained(2, Interval(int, 1, None), config="eval.min_samples")
    # every threshold runs the DBSCAN of every test frame: 10,001 already scores ~100x the default's time
    n_thresholds: int = constrained(101, Interval(int, 2, 10_001), config="eval.n_thresholds")
    match_method: str = constrained("centroid", Options(MATCH_METHODS), config="eval.match_method")
    assignment: str = constrained("greedy", Options(ASSIGNMENTS), config="eval.assignment")
    refine: str = constrained("none", Options(REFINEMENTS), config="eval.refine")
    detector: str = constrained("dbscan", Options(DETECTORS), config="eval.detector")
    peak_radius: float = constrained(4.0, Interval(float, 0.0, 1000.0, closed="right"), config="eval.peak_radius")
    references: tuple = constrained(
        DEFAULT_REFERENCES,
        Check(_reference_list, "a non-empty list of reference specs ('density', 'box:K', 'box:WxH', 'gaussian:S')"),
        config="eval.references",
    )
    reference: str = constrained(
        DEFAULT_REFERENCE,
        Check(parse_reference, "a reference spec ('density', 'box:K', 'box:WxH', 'gaussian:S', 'gaussian:SXxSY')"),
        config="eval.reference",
    )

    def __post_init__(self):
        validate_fields(self)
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


#: every EvalSettings field -> its constraint (read off the fields; shared with the app)
EVAL_CONSTRAINTS = field_constraints(EvalSettings)
