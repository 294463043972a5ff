"""The scores every run reports: one registry of metrics, one reader of their keys.

A **metric** is a function of one precision-recall curve (:class:`snn_cl.eval.PRCurve`, the
threshold sweep of one detector on one test sequence, or the folds' averaged curve) to a float.
The protocol (:func:`snn_cl.learn.run_protocol`) computes every registered metric on every curve it
scores -- the contender's (the SNN, a CNN, a detector of your own), every no-learning reference's,
the refined maps' -- per fold and per seed, summarizes them over seeds (means with 95 % Student-t
intervals, paired differences: :mod:`snn_cl.eval.stats`), writes them into ``metrics.json``,
prints them with the run's summary and writes them into the PR plots' legends; ``snn-cl collect``
adds a column for each metric the runs hold.  ``peak_f1`` (the paper's figure) is the headline:
registered first, it cannot be removed.

Adding a metric is one function and one registration::

    from snn_cl.eval import precision_at_recall
    from snn_cl.eval.registry import register_metric

    @register_metric("precision_at_r30", label="precision at recall 0.3")
    def precision_at_r30(curve):
        return precision_at_recall(curve, 0.3)

**Keys.**  A score is stored as ``<prefix>_<metric>``: the prefix is the contender's key
(``snn``, ``cnn_dvs``, ``cnn_rgb``: ``metrics.json``'s ``detector``), ``density``, ``reference``
or ``refined``; per-fold lists add ``_per_fold``.  Files written before contenders had their own
keys (no ``metrics_format``, or ``metrics_format`` 1) hold every contender's scores -- a CNN's
included -- under ``snn_*``: :func:`contender_key` is the one place that reads that alias.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable

from .metrics import PRCurve, peak_f1

__all__ = [
    "HEADLINE",
    "METRICS_FORMAT",
    "Metric",
    "contender_key",
    "metric",
    "metric_names",
    "metrics",
    "register_metric",
    "score_curve",
    "unregister_metric",
]

#: the metric the paper reports and every comparison leads with
HEADLINE = "peak_f1"
#: ``metrics.json``'s ``metrics_format``: 2 since every contender's scores have their own key prefix
METRICS_FORMAT = 2
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
#: names a metric cannot take: they are other entries of a run's row (``snn_curve``) or its suffixes
_RESERVED = ("curve", "per_fold")


@dataclass(frozen=True)
class Metric:
    """A registered metric: ``name`` (its key suffix), ``of_curve(curve) -> float``, ``label`` (how
    tables, logs and plots name it) and a one-line ``description``."""

    name: str
    of_curve: Callable[[PRCurve], float]
    label: str
    description: str = ""

    def __call__(self, curve: PRCurve) -> float:
        value = float(self.of_curve(curve))
        if not math.isfinite(value):
            raise ValueError(f"metric {self.name!r}: expected a finite value, got {value!r}")
        return value


_METRICS: dict[str, Metric] = {}


def register_metric(name: str, of_curve: Callable | None = None, *, label: str | None = None, description: str = ""):
    """Register ``of_curve`` (a ``PRCurve -> float`` function) as the metric ``name``; usable as a
    decorator (``@register_metric("name")``).  Returns the function.

    ``name``: lowercase letters, digits and ``_`` (a key suffix of ``metrics.json``), not yet
    registered and not ``curve`` / ``per_fold``; ``label``: how reports name it (default ``name``).
    The value must be finite on every curve (a recall that a curve never reaches is the caller's to
    map to a number: the seed statistics need finite values).
    """
    if not isinstance(name, str) or not _NAME.match(name) or name in _RESERVED or name.endswith("_per_fold"):
        raise ValueError(
            f"register_metric: name must be lowercase letters, digits and '_' (a metrics.json key suffix), "
            f"not {', '.join(_RESERVED)} nor ending in _per_fold; got {name!r}"
        )
    if name in _METRICS:
        raise ValueError(f"register_metric: a metric {name!r} is already registered (unregister_metric it first)")

    def add(function):
        if not callable(function):
            raise TypeError(
                f"register_metric({name!r}): expected a function of a PRCurve, got {type(function).__name__}"
            )
        _METRICS[name] = Metric(name, function, label or name, description)
        return function

    return add if of_curve is None else add(of_curve)


def unregister_metric(name: str) -> None:
    """Remove a registered metric (the headline ``peak_f1`` stays)."""
    if name == HEADLINE:
        raise ValueError(f"unregister_metric: {HEADLINE!r} is the headline metric every report leads with")
    if name not in _METRICS:
        raise KeyError(f"unregister_metric: no metric {name!r} is registered (registered: {metric_names()})")
    del _METRICS[name]


def metrics() -> tuple[Metric, ...]:
    """The registered metrics, the headline first, then in registration order."""
    return tuple(_METRICS.values())


def metric_names() -> list[str]:
    """The registered metrics' names, the headline first."""
    return list(_METRICS)


def metric(name: str) -> Metric:
    """The registered metric ``name``."""
    try:
        return _METRICS[name]
    except KeyError:
        raise KeyError(f"no metric {name!r} is registered (registered: {metric_names()})") from None


def score_curve(curve: PRCurve, prefix: str, suffix: str = "") -> dict[str, float]:
    """``{f"{prefix}_{name}{suffix}": value}`` of every registered metric on ``curve``."""
    return {f"{prefix}_{m.name}{suffix}": m(curve) for m in metrics()}


def contender_key(metrics_file: dict) -> str:
    """The key prefix of a ``metrics.json``'s contender scores (``snn``, ``cnn_dvs``, ...).

    Its ``detector`` for files of ``metrics_format`` >= 2; ``snn`` for every earlier file, whose
    contender -- a CNN's included -- was stored under ``snn_*`` (the alias old files are read with).
    """
    if int(metrics_file.get("metrics_format", 1)) >= 2:
        return str(metrics_file["detector"])
    return "snn"


register_metric(
    HEADLINE,
    peak_f1,
    label="peak F1",
    description="max over d_th of 2 P R / (P + R) (paper sec. expres)",
)
