"""Seed statistics: means with Student-t confidence intervals, and paired differences.

One learning run's peak F1 moves by about +-0.06 with a rounding-level change (docs/lab/decisions.md,
"Spike-driven kernels"), so anything that learns is reported over seeds: the mean with a 95 %
interval ``mean +- t_{n-1} s / sqrt(n)`` (Student t, ``s`` the sample standard deviation), and a
comparison of two settings as the interval of the per-seed differences on the same seeds (paired),
which removes what the seeds share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SeedSummary", "mean_interval", "paired_difference", "snn_vs_reference", "interval_text"]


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
