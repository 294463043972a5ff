"""Scores (paper sec. ``expres``, docs/eval.md): detections vs ground-truth boxes, precision-recall, peak F1.

At each label time of the test sequence the attention map gives clusters {C_k} at threshold d_th
(:mod:`snn_cl.eval.postprocess`).  A ground-truth box is a true positive when a cluster's centroid
lies in it, one cluster per box; unmatched clusters are false alarms, unmatched boxes false
negatives.  Precision and recall come from the totals over the sequence; d_th sweeps [0, 1] (101
values by default); the peak F1 is ``max_i 2 P_i R_i / (P_i + R_i)``; the paper's 3-fold curves are
the mean of the folds' P and R at each d_th.  CNN baselines are scored by the same code with their
predicted boxes filled with ones as the attention map (:func:`box_attention_map`).

Conventions (choices, docs/eval.md):

* boxes are ``x1, y1, x2, y2`` in the map's continuous pixel coordinates (pixel ``(r, c)`` covers
  ``[c, c + 1) x [r, r + 1)``), closed: a centroid on an edge is inside;
* ``P = 1`` when there are no detections (nothing was claimed wrongly), ``R = 1`` when there are no
  boxes (nothing was missed), ``F1 = 0`` when there is no true positive;
* greedy matching (the default, docs/eval.md "Conventions"): clusters by descending score (their maximum attention),
  each to the first unmatched box (in the given order: an oracle's boxes come by descending
  confidence) that holds its centroid.  With overlapping boxes the order can cost true positives:
  ``assignment="optimal"`` takes a maximum bipartite matching instead
  (``scipy.sparse.csgraph.maximum_bipartite_matching``), the most true positives any one-to-one
  assignment gives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from snn_cl.boxes import check_plain_boxes

from .postprocess import (
    Detection,
    DetectionTable,
    _check_params,
    _check_thresholds,
    _sweep_tables,
    _table_from_labels,
    check_attention,
    cluster_points,
    peak_sweep_tables,
    resolve_method,
)

__all__ = [
    "PRCurve",
    "average_curves",
    "box_attention_map",
    "boxes_mask",
    "check_boxes",
    "match",
    "peak_f1",
    "pr_curve",
    "precision_at_recall",
]

MATCH_METHODS = ("centroid", "iou")
ASSIGNMENTS = ("greedy", "optimal")
#: how a thresholded map becomes detections: the paper's DBSCAN clusters, or local maxima
DETECTORS = ("dbscan", "peaks")
DEFAULT_THRESHOLDS = np.linspace(0.0, 1.0, 101)


# the plain box check lives in snn_cl.boxes (shared with data and labels); eval's public name for it
check_boxes = check_plain_boxes


def _check_choice(caller: str, name: str, value, choices) -> str:
    if value not in choices:
        raise ValueError(f"{caller}: expected {name} to be one of {choices}, got {value!r}")
    return value


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise intersection over union of ``[n, 4]`` and ``[m, 4]`` boxes, ``[n, m]``
    (:func:`torchvision.ops.box_iou` in float64; 0 where two empty boxes meet, where it gives 0/0)."""
    import torch
    from torchvision.ops import box_iou

    iou = box_iou(torch.from_numpy(np.asarray(a, np.float64)), torch.from_numpy(np.asarray(b, np.float64))).numpy()
    return np.nan_to_num(iou, nan=0.0)


def _count_true_positives(
    table: DetectionTable, boxes: np.ndarray, method: str, assignment: str, iou_threshold: float
) -> int:
    """Matched (cluster, box) pairs; ``table`` is in descending score (the greedy order)."""
    if len(table) == 0 or boxes.shape[0] == 0:
        return 0
    if method == "centroid":
        x, y = table.x[:, None], table.y[:, None]
        eligible = (x >= boxes[:, 0]) & (x <= boxes[:, 2]) & (y >= boxes[:, 1]) & (y <= boxes[:, 3])
        preference = None  # the first eligible box, in the given order
    else:
        preference = _iou(table.boxes, boxes)
        eligible = preference >= iou_threshold
    candidates = np.flatnonzero(eligible.any(axis=1))
    if candidates.size == 0:
        return 0
    if assignment == "optimal":
        matched = maximum_bipartite_matching(csr_matrix(eligible[candidates]), perm_type="column")
        return int(np.count_nonzero(matched >= 0))
    free = np.ones(boxes.shape[0], dtype=bool)
    tp = 0
    for i in candidates:
        open_boxes = eligible[i] & free
        if open_boxes.any():
            j = np.argmax(open_boxes) if preference is None else np.argmax(np.where(open_boxes, preference[i], -1.0))
            free[j] = False
            tp += 1
    return tp


def _as_table(detections) -> DetectionTable:
    if isinstance(detections, DetectionTable):
        return detections
    detections = list(detections)
    for i, d in enumerate(detections):
        if not isinstance(d, Detection):
            raise ValueError(
                f"match: expected detections to be snn_cl.eval.Detection objects, got {type(d).__name__} at index {i}"
            )
    x = np.array([d.x for d in detections], dtype=np.float64)
    y = np.array([d.y for d in detections], dtype=np.float64)
    boxes = np.array([d.box for d in detections], dtype=np.float64).reshape(-1, 4)
    score = np.array([d.score for d in detections], dtype=np.float64)
    mean_score = np.array([d.mean_score for d in detections], dtype=np.float64)
    n_pixels = np.array([d.n_pixels for d in detections], dtype=np.int64)
    order = np.argsort(-score, kind="stable")
    return DetectionTable(x[order], y[order], boxes[order], score[order], mean_score[order], n_pixels[order])


def _check_iou_threshold(caller: str, iou_threshold) -> float:
    if isinstance(iou_threshold, bool) or not isinstance(iou_threshold, Real) or not (0 < iou_threshold <= 1):
        raise ValueError(f"{caller}: expected iou_threshold in (0, 1], got {iou_threshold!r}")
    return float(iou_threshold)


def match(
    detections, boxes, method: str = "centroid", *, assignment: str = "greedy", iou_threshold: float = 0.5
) -> tuple[int, int, int]:
    """``(tp, fp, fn)`` of one map's detections against its ground-truth boxes (docs/eval.md, "Conventions").

    Args:
        detections: a list of :class:`~snn_cl.eval.Detection` (any order: they are taken by
            descending ``score``, ties in the given order).
        boxes: ``[k, 4]`` (x1, y1, x2, y2) or ``[k, 5]`` ground-truth boxes, map pixels.
        method: ``"centroid"`` (the paper: a box is found when a cluster centroid lies in it) or
            ``"iou"`` (the cluster's box overlaps the box with IoU >= ``iou_threshold``; greedy takes
            the unmatched box of highest IoU).
        assignment: ``"greedy"`` (each cluster in turn to the first unmatched eligible box) or
            ``"optimal"`` (maximum bipartite matching: the most true positives possible).

    Returns:
        ``tp`` matched boxes, ``fp`` unmatched clusters (false alarms), ``fn`` unmatched boxes.
    """
    _check_choice("match", "method", method, MATCH_METHODS)
    _check_choice("match", "assignment", assignment, ASSIGNMENTS)
    iou_threshold = _check_iou_threshold("match", iou_threshold)
    table = _as_table(detections)
    boxes = check_boxes(boxes, "match: boxes")
    tp = _count_true_positives(table, boxes, method, assignment, iou_threshold)
    return tp, len(table) - tp, boxes.shape[0] - tp


def _precision_recall(tp, fp, fn):
    tp, fp, fn = (np.asarray(a, dtype=np.float64) for a in (tp, fp, fn))
    precision = np.divide(tp, tp + fp, out=np.ones_like(tp), where=(tp + fp) > 0)
    recall = np.divide(tp, tp + fn, out=np.ones_like(tp), where=(tp + fn) > 0)
    return precision, recall


def _frozen(a, dtype) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PRCurve:
    """A precision-recall curve over thresholds d_th (all fields 1-D numpy arrays, read-only).

    ``precision`` and ``recall`` come from the totals ``tp``, ``fp``, ``fn`` over a sequence's maps
    (``P = 1`` with no detections, ``R = 1`` with no boxes).  For a curve made by
    :func:`average_curves` they are the folds' means and the counts are the folds' sums.
    """

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray

    def __post_init__(self):
        n = np.shape(self.thresholds)
        for name, dtype in (
            ("thresholds", np.float64),
            ("precision", np.float64),
            ("recall", np.float64),
            ("tp", np.int64),
            ("fp", np.int64),
            ("fn", np.int64),
        ):
            value = _frozen(getattr(self, name), dtype)
            if value.shape != n or value.ndim != 1:
                raise ValueError(
                    f"PRCurve: expected {name} to be 1-D with the thresholds' shape {n}, got {value.shape}"
                )
            object.__setattr__(self, name, value)

    @property
    def f1(self) -> np.ndarray:
        """``2 P R / (P + R)`` per threshold, 0 where there is no true positive."""
        p, r = self.precision, self.recall
        positive = (self.tp > 0) & (p + r > 0)
        return np.divide(2 * p * r, p + r, out=np.zeros_like(p), where=positive)

    @property
    def peak_index(self) -> int:
        """Index of the peak F1 (the first one on ties)."""
        return int(np.argmax(self.f1))

    def __len__(self) -> int:
        return int(self.thresholds.shape[0])


def peak_f1(curve: PRCurve) -> float:
    """The peak F1 score ``max_i 2 P_i R_i / (P_i + R_i)`` along a curve (paper sec. ``expres``)."""
    if not isinstance(curve, PRCurve):
        raise ValueError(f"peak_f1: expected a PRCurve, got {type(curve).__name__}")
    return float(curve.f1[curve.peak_index])


def precision_at_recall(curve: PRCurve, recall: float) -> float:
    """Interpolated precision at ``recall``: the highest precision of the thresholds whose recall is at
    least ``recall`` (PASCAL VOC's ``p_interp(r) = max_{r' >= r} p(r')``), ``nan`` where no threshold
    reaches it.  Compares the false alarms of two detectors at the same share of people found, which
    the peak F1 (each at its own threshold) does not.
    """
    if not isinstance(curve, PRCurve):
        raise ValueError(f"precision_at_recall: expected a PRCurve, got {type(curve).__name__}")
    if not 0.0 <= float(recall) <= 1.0:
        raise ValueError(f"precision_at_recall: expected a recall in [0, 1], got {recall!r}")
    reached = curve.recall >= float(recall)
    return float(curve.precision[reached].max()) if reached.any() else float("nan")


def average_curves(curves) -> PRCurve:
    """The paper's 3-fold average: the mean of the folds' P and R at each d_th.

    Every curve must have the same threshold grid (the same values in the same order); the counts
    of the result are the folds' sums.
    """
    curves = list(curves)
    if not curves:
        raise ValueError("average_curves: expected at least one PRCurve, got none")
    for i, c in enumerate(curves):
        if not isinstance(c, PRCurve):
            raise ValueError(f"average_curves: expected PRCurve objects, got {type(c).__name__} at index {i}")
        if not np.array_equal(c.thresholds, curves[0].thresholds):
            raise ValueError(
                f"average_curves: curve {i}'s thresholds differ from curve 0's "
                f"({len(c)} vs {len(curves[0])} values); score every fold on the same grid"
            )
    return PRCurve(
        curves[0].thresholds,
        np.mean([c.precision for c in curves], axis=0),
        np.mean([c.recall for c in curves], axis=0),
        np.sum([c.tp for c in curves], axis=0),
        np.sum([c.fp for c in curves], axis=0),
        np.sum([c.fn for c in curves], axis=0),
    )


def _iter_maps(caller: str, attention_maps):
    if hasattr(attention_maps, "ndim") and attention_maps.ndim != 3:
        raise ValueError(
            f"{caller}: expected attention_maps to be a sequence of 2-D maps or a [T, H, W] array, "
            f"got an array of shape {tuple(attention_maps.shape)}"
        )
    return [check_attention(a, f"{caller}: attention_maps[{i}]") for i, a in enumerate(attention_maps)]


def pr_curve(
    attention_maps,
    boxes_per_map,
    thresholds=None,
    eps: float = 5.0,
    min_samples: int = 2,
    match_method: str = "centroid",
    *,
    assignment: str = "greedy",
    iou_threshold: float = 0.5,
    method: str = "auto",
    detector: str = "dbscan",
    peak_radius: float = 4.0,
) -> PRCurve:
    """Precision-recall over thresholds d_th for a sequence of attention maps (paper sec. ``expres``).

    Args:
        attention_maps: ``[T, H, W]`` array / tensor or a sequence of ``[H, W]`` maps (one per label
            time), finite.
        boxes_per_map: one ground-truth ``[k, 4]`` (or ``[k, 5]``) box array per map, in the map's
            pixel coordinates (scale sensor boxes to the map size first).
        thresholds: the d_th values, any order; default ``np.linspace(0, 1, 101)``.
        eps: DBSCAN's neighbourhood radius in pixels (the paper's 5).
        min_samples: DBSCAN's points per core neighbourhood (the paper's 2).
        match_method: :func:`match`'s ``method`` (``"centroid"`` or ``"iou"``).
        assignment: as in :func:`match`.
        iou_threshold: as in :func:`match`.
        method: ``"auto"`` (``"fast"`` for min_samples <= 2, else ``"sklearn"``), ``"fast"``
            (incremental exact sweep, :func:`~snn_cl.eval.detect_sweep`) or
            ``"sklearn"`` (scikit-learn's DBSCAN at every threshold: the reference, slow).
        detector: ``"dbscan"`` (the paper: threshold + DBSCAN clusters) or ``"peaks"`` (an option
            beyond the paper: the map's local maxima above d_th, at least ``peak_radius`` pixels
            apart, :func:`snn_cl.eval.postprocess.peak_sweep_tables`), which separates neighbours.

    Returns:
        A :class:`PRCurve` with P and R from the totals over all maps at each threshold.
    """
    eps, min_samples = _check_params("pr_curve", eps, min_samples, method)
    method = resolve_method(method, min_samples)
    _check_choice("pr_curve", "match_method", match_method, MATCH_METHODS)
    _check_choice("pr_curve", "assignment", assignment, ASSIGNMENTS)
    iou_threshold = _check_iou_threshold("pr_curve", iou_threshold)
    thresholds = DEFAULT_THRESHOLDS if thresholds is None else _check_thresholds("pr_curve", thresholds)
    _check_choice("pr_curve", "detector", detector, DETECTORS)
    if isinstance(peak_radius, bool) or not isinstance(peak_radius, Real) or not (0 < peak_radius < math.inf):
        raise ValueError(f"pr_curve: expected peak_radius to be a positive number of pixels, got {peak_radius!r}")
    maps = _iter_maps("pr_curve", attention_maps)
    boxes_per_map = list(boxes_per_map)
    if len(boxes_per_map) != len(maps):
        raise ValueError(f"pr_curve: expected one box array per map, got {len(boxes_per_map)} for {len(maps)} maps")
    tp = np.zeros(thresholds.shape[0], dtype=np.int64)
    fp, fn = tp.copy(), tp.copy()
    for i, (values, boxes) in enumerate(zip(maps, boxes_per_map)):
        boxes = check_boxes(boxes, f"pr_curve: boxes_per_map[{i}]")
        if detector == "peaks":
            tables = peak_sweep_tables(values, thresholds, float(peak_radius))
        elif method == "fast":
            tables = _sweep_tables(values, thresholds, eps, min_samples)
        else:
            tables = [
                _table_from_labels(values, *cluster_points(values, t, eps, min_samples, "sklearn")) for t in thresholds
            ]
        for k, table in enumerate(tables):
            found = _count_true_positives(table, boxes, match_method, assignment, iou_threshold)
            tp[k] += found
            fp[k] += len(table) - found
            fn[k] += boxes.shape[0] - found
    precision, recall = _precision_recall(tp, fp, fn)
    return PRCurve(thresholds, precision, recall, tp, fp, fn)


def box_attention_map(boxes, size, fill: str = "ones") -> np.ndarray:
    """The CNN-baseline attention map (paper sec. ``expres``): the boxes filled in, zeros elsewhere.

    Args:
        boxes: ``[k, 4]`` (or ``[k, 5]``) predicted boxes in the map's continuous pixel coordinates.
        size: the map's ``(height, width)`` (numpy order), or a :class:`snn_cl.events.SensorSize`.
        fill: ``"ones"``: every box filled with 1 (the paper's convention: one operating point, so a
            d_th sweep gives one precision-recall point); ``"score"``: each box filled with its
            score (the fifth column, required), the per-pixel maximum where boxes overlap, so that
            sweeping d_th keeps the boxes scoring at least d_th and traces a curve.

    Returns:
        float32 ``[height, width]``: a pixel is 1 when its centre ``(c + 0.5, r + 0.5)`` lies in a box
        (closed), so a box with integer corners is filled exactly and scoring the map against the
        same box finds it at every d_th in (0, 1] (unless it covers a single pixel: DBSCAN noise).
        Boxes that overlap or come within eps of each other merge into one cluster, as the paper's
        convention implies.
    """
    if hasattr(size, "shape") and hasattr(size, "width"):  # a SensorSize (width, height)
        size = size.shape
    if (
        not isinstance(size, (tuple, list))
        or len(size) != 2
        or not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s > 0 for s in size)
    ):
        raise ValueError(f"box_attention_map: expected size to be (height, width) positive ints, got {size!r}")
    height, width = int(size[0]), int(size[1])
    _check_choice("box_attention_map", "fill", fill, ("ones", "score"))
    if fill == "score":
        raw = np.asarray(boxes, dtype=np.float64)
        if raw.size and (raw.ndim != 2 or raw.shape[1] != 5):
            raise ValueError(
                f"box_attention_map: fill='score' needs [k, 5] boxes (x1, y1, x2, y2, score), got shape {raw.shape}"
            )
        scores = raw[:, 4] if raw.size else np.zeros(0)
        if not np.all(np.isfinite(scores)):
            raise ValueError("box_attention_map: the scores (fifth column) must be finite")
    boxes = check_boxes(boxes, "box_attention_map: boxes")
    values = scores if fill == "score" else np.ones(boxes.shape[0])
    out = np.zeros((height, width), dtype=np.float32)
    for (x1, y1, x2, y2), value in zip(boxes, values):
        # the columns c with x1 <= c + 0.5 <= x2, clipped to the map (an empty range outside it)
        c0, c1 = max(0, math.ceil(x1 - 0.5)), min(width, math.floor(x2 - 0.5) + 1)
        r0, r1 = max(0, math.ceil(y1 - 0.5)), min(height, math.floor(y2 - 0.5) + 1)
        if c1 > c0 and r1 > r0:
            np.maximum(out[r0:r1, c0:c1], np.float32(value), out=out[r0:r1, c0:c1])
    return out


def boxes_mask(boxes_per_frame, size) -> np.ndarray:
    """Boolean ``[F, height, width]``: the pixels whose centre lies in one of each frame's boxes.

    The rule of :func:`box_attention_map` (closed boxes, pixel centres ``(c + 0.5, r + 0.5)``), one
    frame per entry of ``boxes_per_frame`` (each ``[k, 4]`` or ``[k, 5]``); ``size`` as there.  The
    "inside the people" region of the per-pixel diagnostics (experiments/background_response.py).
    """
    frames = [box_attention_map(boxes, size) > 0 for boxes in boxes_per_frame]
    # no frames: the shape from box_attention_map itself, which also checks ``size``
    return np.stack(frames) if frames else np.zeros((0, *box_attention_map(np.zeros((0, 4)), size).shape), dtype=bool)
