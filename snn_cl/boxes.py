"""Person boxes, the one box type shared by data, labels and eval (infrastructure: imports nothing of snn_cl).

A box is ``x1, y1, x2, y2`` in continuous pixel coordinates (pixel ``(i, j)`` covers
``[i, i + 1) x [j, j + 1)``), float64, finite, with ``x2 >= x1`` and ``y2 >= y1``.  Two forms exist and
each has its own check, so which one a caller holds is never a guess:

* **scored** ``[k, 5]`` ``(x1, y1, x2, y2, score)``: what an oracle outputs and what
  ``Sequence.oracle_boxes`` stores (:func:`check_scored_boxes`, :func:`empty_scored_boxes`);
* **plain** ``[k, 4]`` ``(x1, y1, x2, y2)``: what the scorer matches against
  (:func:`check_plain_boxes`, which also takes a scored array and drops its score column).
"""

from __future__ import annotations

import numpy as np

__all__ = ["empty_scored_boxes", "check_scored_boxes", "check_plain_boxes"]


def empty_scored_boxes() -> np.ndarray:
    """A ``[0, 5]`` float64 box array (no person, scored form)."""
    return np.zeros((0, 5), dtype=np.float64)


def _check_finite_and_ordered(b: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(b)):
        raise ValueError(f"{what} must be finite")
    if np.any(b[:, 2] < b[:, 0]) or np.any(b[:, 3] < b[:, 1]):
        raise ValueError(f"{what} must have x2 >= x1 and y2 >= y1")


def check_scored_boxes(boxes, what: str = "boxes") -> np.ndarray:
    """``boxes`` as float64 ``[k, 5]`` (x1, y1, x2, y2, score) with x2 >= x1, y2 >= y1, finite values."""
    b = np.asarray(boxes, dtype=np.float64)
    if b.size == 0:
        return empty_scored_boxes()
    if b.ndim != 2 or b.shape[1] != 5:
        raise ValueError(f"{what} must be [k, 5] (x1, y1, x2, y2, score), got shape {b.shape}")
    _check_finite_and_ordered(b, what)
    return b


def check_plain_boxes(boxes, what: str = "boxes") -> np.ndarray:
    """``boxes`` as float64 ``[k, 4]`` (x1, y1, x2, y2); a ``[k, 5]`` oracle output (a score column
    last) is accepted and its scores dropped.  Finite values with ``x2 >= x1`` and ``y2 >= y1``."""
    try:
        b = np.asarray(boxes, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be a numeric [k, 4] (x1, y1, x2, y2) array: {exc}") from None
    if b.size == 0:
        return np.zeros((0, 4))
    if b.ndim == 1 and b.shape[0] in (4, 5):
        raise ValueError(f"{what} must be [k, 4] (x1, y1, x2, y2), got one box of shape {b.shape}; wrap it in a list")
    if b.ndim != 2 or b.shape[1] not in (4, 5):
        raise ValueError(f"{what} must be [k, 4] (x1, y1, x2, y2) or [k, 5] (with a score), got shape {b.shape}")
    b = b[:, :4]
    _check_finite_and_ordered(b, what)
    return b
