"""Post-processing (paper sec. ``postprocess``): attention map -> threshold d_th -> DBSCAN -> detections.

The attention map A (``H x W``) is thresholded at ``d_th``; the pixels with ``A >= d_th`` form a point
cloud, pixel ``(r, c)`` at its centre ``(x, y) = (c + 0.5, r + 0.5)`` in the continuous coordinates of
:class:`snn_cl.data.Sequence` (pixel ``(r, c)`` covers ``[c, c + 1) x [r, r + 1)``, x = column,
y = row).  DBSCAN with ``eps = 5`` and ``min_samples = 2`` (the paper's values) groups the cloud into
clusters {C_k}; each cluster becomes a :class:`Detection`.  scikit-learn's ``DBSCAN`` is the
reference (``method="sklearn"``).

The exact fast path (``method="fast"``).  scikit-learn's DBSCAN links two points when their distance
is ``<= eps`` (its radius query keeps ``d^2 <= eps^2``).  With ``min_samples <= 2`` every point that
has one neighbour is a core point, so the clusters are exactly the connected components of size
``>= min_samples`` of the "distance <= eps" graph, and the points of the smaller components are noise
(label -1).  On a pixel grid that graph is fixed: pixel ``p`` is linked to ``p + (dy, dx)`` for
every integer offset with ``dy^2 + dx^2 <= eps^2`` (81 offsets for eps = 5, half of them enough for
an undirected graph).  A 3 x 3 ``scipy.ndimage.label`` would miss links up to eps apart; the fast
path instead builds the edges of that stencil and takes
``scipy.sparse.csgraph.connected_components``.  An edge that two shorter present edges replace (via
a pixel one step from either end) is left out, which changes no component (:func:`_stencil_edges`).
Clusters are numbered by their first pixel in row-major order, as scikit-learn numbers them by their
first point, so both give the same labels.

Sweeps (:func:`detect_sweep`, used by :func:`snn_cl.eval.pr_curve`).  The point set at a higher
threshold is a subset of the set at a lower one, so the sweep adds pixels from the highest threshold
down and merges components: each edge ``(p, q)`` of the stencil exists from the threshold level
``min(level(p), level(q))`` downwards, so every edge is handled once per map: a union-find whose
unions are batched per threshold (the components the new edges touch are merged by min-label
propagation on that small graph; ``_find_roots`` walks the forest with path compression).  Per-component sums, extremes and
counts are merged along, which gives every threshold's detections without relabelling the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = [
    "Detection",
    "DetectionTable",
    "check_attention",
    "cluster_points",
    "detect",
    "detect_sweep",
    "grid_offsets",
]

METHODS = ("auto", "fast", "sklearn")


@dataclass(frozen=True)
class Detection:
    """One DBSCAN cluster C_k of an attention map, in continuous pixel coordinates.

    Attributes:
        x, y: the centroid (mean of the cluster's pixel centres; x = column, y = row); it is what
            the evaluation protocol matches against ground-truth boxes (docs/eval.md).
        x1, y1, x2, y2: the box covering the cluster's pixels (a cluster holding pixel columns
            ``a..b`` has ``x1 = a, x2 = b + 1``: the box convention of :class:`snn_cl.data.Sequence`).
        score: the maximum attention in the cluster (what orders detections when matching).
        mean_score: the mean attention in the cluster.
        n_pixels: the number of pixels in the cluster.
    """

    x: float
    y: float
    x1: float
    y1: float
    x2: float
    y2: float
    score: float
    mean_score: float
    n_pixels: int

    @property
    def centroid(self) -> tuple[float, float]:
        return (self.x, self.y)

    @property
    def box(self) -> tuple[float, float, float, float]:
        return (self.x1, self.y1, self.x2, self.y2)


@dataclass(frozen=True)
class DetectionTable:
    """The detections of one map at one threshold as columns (what the sweeps and the metrics pass
    around instead of lists of :class:`Detection`), sorted by descending score."""

    x: np.ndarray
    y: np.ndarray
    boxes: np.ndarray  # [k, 4] float64 x1, y1, x2, y2
    score: np.ndarray
    mean_score: np.ndarray
    n_pixels: np.ndarray

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def to_detections(self) -> list[Detection]:
        return [
            Detection(
                float(self.x[i]),
                float(self.y[i]),
                *map(float, self.boxes[i]),
                float(self.score[i]),
                float(self.mean_score[i]),
                int(self.n_pixels[i]),
            )
            for i in range(len(self))
        ]


def check_attention(attention, what: str = "attention") -> np.ndarray:
    """``attention`` (numpy array or torch tensor) as a float64 ``[H, W]`` array with finite values.

    Raises ``ValueError`` naming ``what`` when it is not 2-D, empty or has NaN / inf.
    """
    if hasattr(attention, "detach"):  # a torch tensor, possibly on an accelerator or requiring grad
        attention = attention.detach().cpu().numpy()
    try:
        values = np.asarray(attention, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be a numeric 2-D map [H, W], got {type(attention).__name__}: {exc}") from None
    if values.ndim != 2:
        raise ValueError(f"{what} must be a 2-D map [H, W], got shape {values.shape}")
    if values.size == 0:
        raise ValueError(f"{what} must not be empty, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{what} must be finite, got {int(np.count_nonzero(~np.isfinite(values)))} NaN/inf values")
    return values


def resolve_method(method: str, min_samples: int) -> str:
    """``"auto"`` -> ``"fast"`` where the grid path is exact (min_samples <= 2), else ``"sklearn"``."""
    if method == "auto":
        return "fast" if min_samples <= 2 else "sklearn"
    return method


def _check_params(caller: str, eps, min_samples, method=None) -> tuple[float, int]:
    if isinstance(eps, bool) or not isinstance(eps, Real) or not (math.isfinite(eps) and eps > 0):
        raise ValueError(f"{caller}: expected eps to be a finite number > 0, got {eps!r}")
    if isinstance(min_samples, bool) or not isinstance(min_samples, (int, np.integer)) or min_samples < 1:
        raise ValueError(f"{caller}: expected min_samples to be an int >= 1, got {min_samples!r}")
    if method is not None:
        if method not in METHODS:
            raise ValueError(f"{caller}: expected method to be one of {METHODS}, got {method!r}")
        if method == "fast" and min_samples > 2:
            # with min_samples > 2 DBSCAN has border points whose cluster depends on the visiting order
            raise ValueError(
                f"{caller}: method='fast' is exact only for min_samples <= 2 (every clustered "
                f"point a core point), got min_samples={min_samples}; use method='sklearn'"
            )
    return float(eps), int(min_samples)


def _check_threshold(caller: str, threshold) -> float:
    if isinstance(threshold, bool) or not isinstance(threshold, Real) or not math.isfinite(threshold):
        raise ValueError(f"{caller}: expected threshold to be a finite number, got {threshold!r}")
    return float(threshold)


def grid_offsets(eps: float, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Half of the pixel-grid stencil of radius ``eps``: the ``(dy, dx)`` int offsets with
    ``dy^2 + dx^2 <= eps^2`` and ``(dy, dx) > (0, 0)`` lexicographically, ``[k, 2]``.

    Each undirected link ``p -- p + o`` of the "distance <= eps" graph appears once.  ``shape``
    (``H, W``) drops offsets that cannot fit in such a map.  The comparison is the one of
    scikit-learn's radius query (squared distance against ``eps * eps``, float64).
    """
    reach = int(math.floor(eps))
    dy, dx = np.mgrid[0 : reach + 1, -reach : reach + 1]
    keep = (dy * dy + dx * dx <= eps * eps) & ((dy > 0) | (dx > 0))
    if shape is not None:
        keep &= (dy < shape[0]) & (np.abs(dx) < shape[1])
    return np.stack([dy[keep], dx[keep]], axis=1)


def _stencil_edges(level: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The links of the "distance <= eps" graph among the pixels with ``level > 0``.

    ``level`` (``[H, W]`` non-negative ints) says down to which threshold a pixel is in the point
    cloud; a link between ``p`` and ``q`` exists at the levels ``< min(level[p], level[q])``, its
    ``edge level``.  Returns ``(heads, tails, edge_levels)``: flat pixel indices and edge levels.

    A link is left out when a path of two strictly shorter links replaces it at every level: via
    a pixel ``r`` one unit step from ``p`` or from ``q`` towards the other with ``level[r] >=`` the
    link's level (the links ``p-r`` and ``r-q`` then exist wherever ``p-q`` does).  By induction on
    the link length the components at every level are unchanged, and on smooth maps ~95 % of the
    ~40 links per pixel go (measured on attention-like 130 x 173 maps, benchmarks/bench_eval.py).
    """
    height, width = level.shape
    index_dtype = np.int32 if level.size < 2**31 else np.int64  # halves the memory traffic of the gathers
    flat_index = np.arange(level.size, dtype=index_dtype).reshape(height, width)
    heads, tails, edge_levels = [], [], []
    for dy, dx in grid_offsets(eps, level.shape):
        c0, c1 = max(0, -dx), width - max(0, dx)  # the columns of p for which q = p + (dy, dx) is inside
        rows, cols = slice(0, height - dy), slice(c0, c1)
        edge_level = np.minimum(level[rows, cols], level[dy:, c0 + dx : c1 + dx])
        keep = edge_level > 0
        if dy * dy + dx * dx > 1:
            sy, sx = int(np.sign(dy)), int(np.sign(dx))
            # unit steps from p towards q, and from q towards p (as offsets from p): all inside the map
            steps = ([(sy, 0), (dy - sy, dx)] if sy else []) + ([(0, sx), (dy, dx - sx)] if sx else [])
            via = np.zeros_like(edge_level)
            for oy, ox in steps:
                np.maximum(via, level[oy : height - dy + oy, c0 + ox : c1 + ox], out=via)
            keep &= via < edge_level
        head = flat_index[rows, cols][keep]
        heads.append(head)
        tails.append(head + (dy * width + dx))
        edge_levels.append(edge_level[keep])
    if not heads:  # eps < 1: no two pixels are linked
        return np.zeros(0, index_dtype), np.zeros(0, index_dtype), np.zeros(0, level.dtype)
    return np.concatenate(heads), np.concatenate(tails), np.concatenate(edge_levels)


def _fast_labels(mask: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """DBSCAN labels (min_samples <= 2) of the pixels of ``mask`` in row-major order."""
    flat = np.flatnonzero(mask)
    n = flat.shape[0]
    point_of_pixel = np.full(mask.size, -1, dtype=np.int64)
    point_of_pixel[flat] = np.arange(n)
    heads, tails, _ = _stencil_edges(mask.astype(np.uint8), eps)
    graph = coo_matrix((np.ones(heads.shape[0]), (point_of_pixel[heads], point_of_pixel[tails])), shape=(n, n))
    _, component = connected_components(graph, directed=False)
    sizes = np.bincount(component)
    clustered = sizes[component] >= min_samples
    # number the clusters by their first point (row-major), as scikit-learn's DBSCAN does
    first = np.full(sizes.shape[0], n, dtype=np.int64)
    np.minimum.at(first, component, np.arange(n))
    order = np.argsort(np.where(sizes >= min_samples, first, n), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return np.where(clustered, rank[component], -1)


def cluster_points(
    attention, threshold: float, eps: float = 5.0, min_samples: int = 2, method: str = "auto"
) -> tuple[np.ndarray, np.ndarray]:
    """The point cloud of ``attention >= threshold`` and its DBSCAN labels.

    Returns ``(points, labels)``: ``points`` float64 ``[n, 2]`` pixel centres ``(x, y)`` of the
    pixels at or above ``threshold`` in row-major order, ``labels`` int64 ``[n]``, ``-1`` for noise,
    clusters numbered ``0, 1, ...`` by their first point, exactly as
    ``sklearn.cluster.DBSCAN(eps, min_samples=min_samples).fit_predict(points)`` (``method="sklearn"``
    runs it; ``method="fast"`` is the exact grid path of the module docstring, min_samples <= 2;
    ``"auto"``, the default, takes the fast path where it is exact and scikit-learn elsewhere).
    """
    eps, min_samples = _check_params("cluster_points", eps, min_samples, method)
    method = resolve_method(method, min_samples)
    values = check_attention(attention)
    mask = values >= _check_threshold("cluster_points", threshold)
    rows, cols = np.nonzero(mask)
    points = np.stack([cols + 0.5, rows + 0.5], axis=1)
    if points.shape[0] == 0:
        return points, np.zeros(0, dtype=np.int64)
    if method == "sklearn":
        from sklearn.cluster import DBSCAN

        labels = DBSCAN(eps=eps, min_samples=min_samples).fit_predict(points).astype(np.int64)
    else:
        labels = _fast_labels(mask, eps, min_samples)
    return points, labels


def _table_from_labels(values: np.ndarray, points: np.ndarray, labels: np.ndarray) -> DetectionTable:
    keep = labels >= 0
    labels, points = labels[keep], points[keep]
    scores = values[(points[:, 1] - 0.5).astype(np.int64), (points[:, 0] - 0.5).astype(np.int64)]
    k = int(labels.max()) + 1 if labels.size else 0
    count = np.bincount(labels, minlength=k)
    x = np.bincount(labels, points[:, 0], minlength=k) / np.maximum(count, 1)
    y = np.bincount(labels, points[:, 1], minlength=k) / np.maximum(count, 1)
    lo = np.full((k, 2), np.inf)
    hi = np.full((k, 2), -np.inf)
    np.minimum.at(lo, labels, points)
    np.maximum.at(hi, labels, points)
    best = np.full(k, -np.inf)
    np.maximum.at(best, labels, scores)
    mean = np.bincount(labels, scores, minlength=k) / np.maximum(count, 1)
    # pixel centres -> the box covering the pixels (centre +- 0.5)
    boxes = np.concatenate([lo - 0.5, hi + 0.5], axis=1)
    return _sorted_table(x, y, boxes, best, mean, count)


def _sorted_table(x, y, boxes, score, mean_score, n_pixels) -> DetectionTable:
    """A table in descending score; ties keep the cluster order (first pixel, row-major)."""
    order = np.argsort(-score, kind="stable")
    return DetectionTable(
        x[order], y[order], boxes[order], score[order], mean_score[order], n_pixels[order].astype(np.int64)
    )


def detect(
    attention, threshold: float, eps: float = 5.0, min_samples: int = 2, method: str = "auto"
) -> list[Detection]:
    """Detections of one attention map at threshold ``d_th`` (paper sec. ``postprocess``).

    Args:
        attention: the attention map ``[H, W]`` (numpy or torch), finite.
        threshold: d_th; pixels with ``attention >= threshold`` form the point cloud.
        eps: DBSCAN's neighbourhood radius in pixels (the paper's 5).
        min_samples: DBSCAN's points per core neighbourhood (the paper's 2).
        method: ``"auto"`` (the default: fast where exact), ``"fast"`` (exact grid path,
            min_samples <= 2) or ``"sklearn"`` (the reference).

    Returns:
        One :class:`Detection` per cluster (noise points dropped), by descending ``score`` (the
        cluster's maximum attention), ties in order of the clusters' first pixel (row-major).
    """
    points, labels = cluster_points(attention, threshold, eps, min_samples, method)
    return _table_from_labels(check_attention(attention), points, labels).to_detections()


def _check_thresholds(caller: str, thresholds) -> np.ndarray:
    t = np.asarray(thresholds, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"{caller}: expected thresholds to be a non-empty 1-D sequence, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{caller}: expected finite thresholds")
    return t


def _find_roots(parent: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """The roots of ``nodes`` in the union-find forest ``parent``; the chains walked are shortened."""
    roots = parent[nodes]
    while True:
        up = parent[roots]
        if np.array_equal(up, roots):
            break
        roots = up
    parent[nodes] = roots  # path compression for the nodes asked about
    return roots


def _smallest_in_component(a: np.ndarray, b: np.ndarray, n_nodes: int) -> np.ndarray:
    """For each node ``0..n_nodes-1`` of the graph with edges ``a -- b``, the smallest node of its component.

    Min-label propagation with pointer jumping: ``label[i]`` is always a node of ``i``'s component
    not larger than ``i``; at the fixed point the label is equal across every edge and points to
    itself, i.e. it is the component's minimum.  The graphs here are the few components one
    threshold's new edges touch, where this beats building a sparse matrix for csgraph (measured on
    vtest-drone attention maps, also on the few large graphs of event-density maps).
    """
    label = np.arange(n_nodes, dtype=a.dtype)
    while True:
        low = np.minimum(label[a], label[b])
        lowered = label.copy()
        np.minimum.at(lowered, a, low)
        np.minimum.at(lowered, b, low)
        lowered = lowered[lowered]
        if np.array_equal(lowered, label):
            return label
        label = lowered


def _sweep_tables(values: np.ndarray, thresholds: np.ndarray, eps: float, min_samples: int) -> list[DetectionTable]:
    """The detections of ``values`` at every threshold, incrementally (module docstring; min_samples <= 2)."""
    width = values.shape[1]
    n = values.size
    order = np.argsort(thresholds, kind="stable")
    ascending = thresholds[order]
    n_levels = ascending.shape[0]
    # level(p) = how many thresholds p reaches: p is in the point cloud of ascending[k] iff k < level(p)
    level = np.searchsorted(ascending, values, side="right")
    level = level.astype(np.uint8 if n_levels < 256 else np.int32)
    heads, tails, edge_levels = _stencil_edges(level, eps)
    index_dtype = heads.dtype
    by_level = np.argsort(edge_levels, kind="stable")  # radix sort for small integer levels
    heads, tails = heads[by_level], tails[by_level]
    edge_bounds = np.concatenate([[0], np.cumsum(np.bincount(edge_levels, minlength=n_levels + 1))])
    level = level.ravel()
    if min_samples <= 1:  # single pixels are clusters too: they enter at their level
        by_pixel_level = np.argsort(level, kind="stable").astype(index_dtype)
        pixel_bounds = np.concatenate([[0], np.cumsum(np.bincount(level, minlength=n_levels + 1))])

    rows, cols = np.divmod(np.arange(n, dtype=np.float64), width)
    # per-component aggregates, valid at each component's root (its smallest flat index), as 1-D
    # columns (ufunc.at is several times slower on the rows of a 2-D array):
    # sums (pixels, x, y, attention), lows (x, y), highs (x, y, attention)
    sums = (np.ones(n), cols + 0.5, rows + 0.5, values.ravel().copy())
    lows = (cols.copy(), rows.copy())
    highs = (cols.copy(), rows.copy(), values.ravel().copy())
    parent = np.arange(n, dtype=index_dtype)  # union-find forest; a root is its component's smallest index
    # roots of the components that are clusters at the current level (in the cloud, >= min_samples)
    active = np.zeros(n, dtype=bool)
    touched = np.zeros(n, dtype=bool)
    position = np.zeros(n, dtype=index_dtype)

    tables: list[DetectionTable | None] = [None] * n_levels
    for k in range(n_levels - 1, -1, -1):
        if min_samples <= 1:
            active[by_pixel_level[pixel_bounds[k + 1] : pixel_bounds[k + 2]]] = True
        # edges whose both ends reach ascending[k] but not ascending[k + 1]
        lo, hi = edge_bounds[k + 1], edge_bounds[k + 2]
        if hi > lo:
            ru, rv = _find_roots(parent, heads[lo:hi]), _find_roots(parent, tails[lo:hi])
            new = ru != rv
            if np.any(new):
                ends = np.concatenate([ru[new], rv[new]])
                # the roots these edges touch, ascending (a mark array: cheaper than np.unique here)
                touched[ends] = True
                nodes = np.flatnonzero(touched).astype(index_dtype)
                touched[nodes] = False
                position[nodes] = np.arange(nodes.shape[0], dtype=index_dtype)
                local = position[ends]
                m = ends.shape[0] // 2
                # the new root of a component: its smallest root (nodes are ascending)
                target = nodes[_smallest_in_component(local[:m], local[m:], nodes.shape[0])]
                moved = nodes != target
                src, dst = nodes[moved], target[moved]
                for column in sums:
                    np.add.at(column, dst, column[src])
                for column in lows:
                    np.minimum.at(column, dst, column[src])
                for column in highs:
                    np.maximum.at(column, dst, column[src])
                parent[src] = dst
                active[src] = False
                active[dst] = sums[0][dst] >= min_samples
        roots = np.flatnonzero(active)
        c, sum_x, sum_y, sum_v = (column[roots] for column in sums)
        # the box covering the pixels
        boxes = np.stack([lows[0][roots], lows[1][roots], highs[0][roots] + 1.0, highs[1][roots] + 1.0], axis=1)
        tables[order[k]] = _sorted_table(sum_x / c, sum_y / c, boxes, highs[2][roots], sum_v / c, c)
    return tables


def detect_sweep(attention, thresholds, eps: float = 5.0, min_samples: int = 2) -> list[list[Detection]]:
    """``[detect(attention, t, eps, min_samples) for t in thresholds]``, computed incrementally.

    The pixels are added from the highest threshold down and components merged (module
    docstring), so a sweep of 101 thresholds costs about as much as a few single thresholds.
    Thresholds may come in any order (and repeat); the result follows their order.
    """
    eps, min_samples = _check_params("detect_sweep", eps, min_samples, "fast")
    values = check_attention(attention)
    tables = _sweep_tables(values, _check_thresholds("detect_sweep", thresholds), eps, min_samples)
    return [table.to_detections() for table in tables]


# ------------------------------------------------------------------ local maxima (an option beyond the paper)
def _peak_points(values: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The map's peaks: ``(y, x, values)`` (pixel-centre coordinates) in descending value.

    A peak is a positive local maximum of its ``(2r + 1)``-wide square window (``r = floor(radius)``);
    a plateau of such pixels (they touch only where their values are equal) is one peak, at its
    pixels' centroid; peaks within ``radius`` (Euclidean) of a higher-ranked peak are dropped
    (greedy non-maximum suppression, ties in row-major order of the plateaus' first pixels)."""
    from scipy.ndimage import label, maximum_filter

    size = 2 * int(math.floor(radius)) + 1
    local = maximum_filter(values, size=size, mode="constant", cval=-np.inf)
    plateaus, n = label((values == local) & (values > 0), structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    flat = plateaus.ravel()
    pixels = np.flatnonzero(flat)
    ids = flat[pixels] - 1
    rows, cols = np.divmod(pixels, values.shape[1])
    count = np.bincount(ids, minlength=n)
    y = np.bincount(ids, rows, minlength=n) / count + 0.5
    x = np.bincount(ids, cols, minlength=n) / count + 0.5
    score = np.full(n, -np.inf)
    np.maximum.at(score, ids, values.ravel()[pixels])
    order = np.argsort(-score, kind="stable")  # plateaus are numbered by their first pixel (row-major)
    y, x, score = y[order], x[order], score[order]
    keep = np.ones(n, dtype=bool)
    r2 = radius * radius
    for i in range(n):
        if keep[i]:
            keep[i + 1 :] &= (y[i + 1 :] - y[i]) ** 2 + (x[i + 1 :] - x[i]) ** 2 > r2
    return y[keep], x[keep], score[keep]


def peak_sweep_tables(values: np.ndarray, thresholds: np.ndarray, radius: float) -> list[DetectionTable]:
    """Detections as local maxima: at each threshold d_th, every peak of ``values`` (:func:`_peak_points`)
    with value ``>= d_th`` is one detection at its pixel's centre.

    Two people a few pixels apart make one DBSCAN cluster (their pixels touch above d_th) but two
    peaks when their maxima are more than ``radius`` apart: the rule that separates neighbours.  A
    detection's box is the ``(2 radius + 1)`` square around its peak (for IoU matching), its score and
    mean score the peak's value.  The peaks do not depend on d_th, so the sweep is one pass.
    """
    y, x, score = _peak_points(np.asarray(values, np.float64), float(radius))
    boxes = np.stack([x - radius - 0.5, y - radius - 0.5, x + radius + 0.5, y + radius + 0.5], axis=1)
    tables = []
    for t in np.asarray(thresholds, np.float64):
        n = int(np.searchsorted(-score, -t, side="right"))  # score is descending: the first n reach t
        tables.append(DetectionTable(x[:n], y[:n], boxes[:n], score[:n], score[:n], np.ones(n, np.int64)))
    return tables
