"""Seed statistics: means with Student-t confidence intervals, and paired differences.

One learning run's peak F1 moves by about +-0.06 with a rounding-level change (docs/lab/decisions.md,
"Spike-driven kernels"), so anything that learns is reported over seeds: the mean with a 95 %
interval ``mean +- t_{n-1} s / sqrt(n)`` (Student t, ``s`` the sample standard deviation), and a
comparison of two settings as the interval of the per-seed differences on the same seeds (paired),
which removes what the seeds share, or, for two detectors whose seeds share nothing (an SNN's seed and a
CNN's draw different things), Welch's interval of the difference of the two means.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "SeedSummary",
    "mean_interval",
    "paired_difference",
    "welch_difference",
    "snn_vs_reference",
    "interval_text",
]


@dataclass(frozen=True)
class SeedSummary:
    """``mean`` of ``n`` values with the ``confidence`` interval ``[low, high]`` (None for n < 2) and
    the sample standard deviation ``sd`` (None for n < 2)."""

    mean: float
    low: float | None
    high: float | None
    sd: float | None
    n: int
    confidence: float = 0.95

    def as_dict(self) -> dict:
        return {
            "mean": self.mean,
            "ci_low": self.low,
            "ci_high": self.high,
            "sd": self.sd,
            "n": self.n,
            "confidence": self.confidence,
        }

    def text(self, digits: int = 3) -> str:
        """``0.468 [0.431, 0.505]`` (or ``0.468 (n = 1)`` without an interval)."""
        if self.low is None:
            return f"{self.mean:.{digits}f} (n = {self.n})"
        return f"{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def mean_interval(values, confidence: float = 0.95) -> SeedSummary:
    """Mean and two-sided Student-t interval of ``values`` (one per seed)."""
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        raise ValueError("mean_interval: expected at least one value")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"mean_interval: expected finite values, got {x.tolist()}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"mean_interval: expected a confidence in (0, 1), got {confidence!r}")
    mean = float(x.mean())
    if x.size < 2:
        return SeedSummary(mean, None, None, None, int(x.size), confidence)
    from scipy.stats import t

    sd = float(x.std(ddof=1))
    half = float(t.ppf(0.5 + confidence / 2, x.size - 1)) * sd / math.sqrt(x.size)
    return SeedSummary(mean, mean - half, mean + half, sd, int(x.size), confidence)


def paired_difference(a, b, confidence: float = 0.95) -> SeedSummary:
    """Mean of ``a - b`` over the same seeds (paired), with its Student-t interval."""
    a, b = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired_difference: expected one value per seed in both, got {a.size} and {b.size}")
    return mean_interval(a - b, confidence)


def welch_difference(a, b, confidence: float = 0.95) -> SeedSummary:
    """``mean(a) - mean(b)`` of two independent samples with Welch's interval (unequal variances,
    Welch-Satterthwaite degrees of freedom): for two detectors whose seeds are not paired.

    ``sd`` is the standard error of the difference; ``n`` the smaller sample's size.  Each sample
    needs two values or more for an interval (else ``low``/``high``/``sd`` are None); two samples
    without spread give a zero-width interval."""
    a, b = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    if a.size == 0 or b.size == 0:
        raise ValueError(f"welch_difference: expected values in both samples, got {a.size} and {b.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("welch_difference: expected finite values")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"welch_difference: expected a confidence in (0, 1), got {confidence!r}")
    diff, n = float(a.mean() - b.mean()), int(min(a.size, b.size))
    if a.size < 2 or b.size < 2:
        return SeedSummary(diff, None, None, None, n, confidence)
    se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    if se == 0.0:
        return SeedSummary(diff, diff, diff, 0.0, n, confidence)
    from scipy.stats import ttest_ind

    interval = ttest_ind(a, b, equal_var=False).confidence_interval(confidence)
    return SeedSummary(diff, float(interval.low), float(interval.high), se, n, confidence)


def snn_vs_reference(snn, reference, confidence: float = 0.95) -> dict:
    """``{"snn", "density", "difference"}``: the two means with intervals and the paired SNN -
    reference, as dicts (:meth:`SeedSummary.as_dict`), one value per seed in each."""
    return {
        "snn": mean_interval(snn, confidence).as_dict(),
        "density": mean_interval(reference, confidence).as_dict(),
        "difference": paired_difference(snn, reference, confidence).as_dict(),
    }


def interval_text(summary: dict, digits: int = 3) -> str:
    """``mean [low, high]`` of an :meth:`SeedSummary.as_dict` dict (``mean`` alone without an interval)."""
    if summary["ci_low"] is None:
        return f"{summary['mean']:.{digits}f}"
    return f"{summary['mean']:.{digits}f} [{summary['ci_low']:.{digits}f}, {summary['ci_high']:.{digits}f}]"
