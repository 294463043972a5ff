"""Seed statistics: Student-t intervals and paired differences, against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from snn_cl.eval import mean_interval, paired_difference


def test_mean_interval_by_hand():
    # values 0.40, 0.45, 0.50: mean 0.45, s = 0.05, t_{0.975, 2} = 4.302653
    s = mean_interval([0.40, 0.45, 0.50])
    half = 4.302653 * 0.05 / math.sqrt(3)
    assert s.mean == pytest.approx(0.45) and s.sd == pytest.approx(0.05) and s.n == 3
    assert (s.low, s.high) == pytest.approx((0.45 - half, 0.45 + half), abs=1e-6)
    assert s.text() == f"0.450 [{0.45 - half:.3f}, {0.45 + half:.3f}]"
    # a 90 % interval is narrower: t_{0.95, 2} = 2.919986
    n90 = mean_interval([0.40, 0.45, 0.50], confidence=0.90)
    assert n90.high - n90.mean == pytest.approx(2.919986 * 0.05 / math.sqrt(3), abs=1e-6)


def test_one_seed_has_no_interval():
    s = mean_interval([0.47])
    assert (s.mean, s.low, s.high, s.sd, s.n) == (0.47, None, None, None, 1)
    assert s.text() == "0.470 (n = 1)"


def test_paired_difference_removes_what_the_seeds_share():
    a = [0.50, 0.60, 0.40, 0.55]
    b = [0.45, 0.56, 0.34, 0.50]  # a - b = 0.05, 0.04, 0.06, 0.05: tight, although a and b spread widely
    d = paired_difference(a, b)
    assert d.mean == pytest.approx(0.05)
    assert d.low > 0.03 and d.high < 0.07
    unpaired_half = mean_interval(a).high - mean_interval(a).mean
    assert d.high - d.mean < unpaired_half / 5


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="at least one value"):
        mean_interval([])
    with pytest.raises(ValueError, match="finite"):
        mean_interval([0.1, float("nan")])
    with pytest.raises(ValueError, match="one value per seed in both"):
        paired_difference([0.1, 0.2], [0.1])
    with pytest.raises(ValueError, match="confidence"):
        mean_interval([0.1, 0.2], confidence=1.5)


def test_the_interval_agrees_with_scipys_t_interval():
    """The half-width is t.ppf(0.5 + c/2) * s / sqrt(n) with scipy's quantile; scipy.stats.t.interval gives
    the same interval up to rounding (it is not used: it rounds the last bit differently in about one case
    in eight, and the stored results keep their bits)."""
    from scipy.stats import t

    rng = np.random.default_rng(1)
    for _ in range(200):
        n = int(rng.integers(2, 12))
        x = rng.normal(0.4, 0.1, n)
        summary = mean_interval(x)
        low, high = t.interval(0.95, n - 1, loc=x.mean(), scale=x.std(ddof=1) / math.sqrt(n))
        assert summary.low == pytest.approx(low, rel=1e-12, abs=1e-15)
        assert summary.high == pytest.approx(high, rel=1e-12, abs=1e-15)
