"""snn_cl.eval.postprocess: the exact grid DBSCAN path and the incremental sweep against scikit-learn."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from sklearn.cluster import DBSCAN

from snn_cl.eval import Detection, cluster_points, detect, detect_sweep, grid_offsets


def smooth_map(seed: int, height: int = 40, width: int = 52) -> np.ndarray:
    """An attention-like map: a coarse readout grid with a few bright cells, sigmoid, bilinearly
    upsampled (as the readout's map is)."""
    rng = np.random.default_rng(seed)
    cells = rng.normal(-3.0, 1.2, (8, 10))
    for _ in range(3):
        r, c = rng.integers(0, 7), rng.integers(0, 9)
        cells[r : r + 2, c : c + 1] += 5.0
    up = F.interpolate(
        torch.sigmoid(torch.tensor(cells))[None, None], size=(height, width), mode="bilinear", align_corners=False
    )
    return up[0, 0].numpy()


def sklearn_labels(mask: np.ndarray, eps: float, min_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference, independent of snn_cl: DBSCAN on the pixel centres, row-major order."""
    rows, cols = np.nonzero(mask)
    points = np.stack([cols + 0.5, rows + 0.5], axis=1)
    if points.shape[0] == 0:
        return points, np.zeros(0, dtype=np.int64)
    return points, DBSCAN(eps=eps, min_samples=min_samples).fit_predict(points)


def same_detections(ours: list[Detection], reference: list[Detection]) -> None:
    assert len(ours) == len(reference)
    for a, b in zip(ours, reference):
        assert (a.x1, a.y1, a.x2, a.y2, a.n_pixels) == (b.x1, b.y1, b.x2, b.y2, b.n_pixels)
        # sums taken in another order: equal to rounding
        np.testing.assert_allclose([a.x, a.y, a.score, a.mean_score], [b.x, b.y, b.score, b.mean_score], rtol=1e-12)


@pytest.mark.parametrize("eps", [1.5, 3.0, 5.0, 7.0])
@pytest.mark.parametrize("density", [0.03, 0.15, 0.4])
def test_fast_labels_equal_sklearn_on_random_maps(eps, density):
    rng = np.random.default_rng(int(eps * 10) + int(density * 100))
    values = rng.random((30, 41))
    threshold = 1.0 - density
    points, labels = cluster_points(values, threshold, eps=eps)
    ref_points, ref_labels = sklearn_labels(values >= threshold, eps, 2)
    np.testing.assert_array_equal(points, ref_points)
    # same partition, same noise, even the same cluster numbers (by first point)
    np.testing.assert_array_equal(labels, ref_labels)


@pytest.mark.parametrize("eps", [1.5, 5.0])
def test_fast_labels_equal_sklearn_with_min_samples_1(eps):
    values = np.random.default_rng(3).random((25, 30))
    _, labels = cluster_points(values, 0.9, eps=eps, min_samples=1)
    _, ref = sklearn_labels(values >= 0.9, eps, 1)
    np.testing.assert_array_equal(labels, ref)
    assert (labels >= 0).all()  # min_samples = 1: no noise, singletons are clusters
    thresholds = [0.8, 0.9, 0.97]
    for t, from_sweep in zip(thresholds, detect_sweep(values, thresholds, eps=eps, min_samples=1)):
        same_detections(from_sweep, detect(values, t, eps=eps, min_samples=1, method="sklearn"))


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("eps", [3.0, 5.0])
def test_smooth_map_fast_and_sweep_equal_sklearn_across_thresholds(seed, eps):
    values = smooth_map(seed)
    thresholds = np.linspace(0.0, 1.0, 21)
    swept = detect_sweep(values, thresholds, eps=eps)
    n_clusters = []
    for t, from_sweep in zip(thresholds, swept):
        _, labels = cluster_points(values, t, eps=eps)
        _, ref = sklearn_labels(values >= t, eps, 2)
        np.testing.assert_array_equal(labels, ref)
        reference = detect(values, t, eps=eps, method="sklearn")
        same_detections(detect(values, t, eps=eps), reference)
        same_detections(from_sweep, reference)
        n_clusters.append(len(reference))
    assert max(n_clusters) >= 2 and n_clusters[0] == 1 and n_clusters[-1] == 0


def test_sweep_equals_sklearn_on_random_map_with_many_clusters():
    values = np.random.default_rng(7).random((24, 31))
    thresholds = np.linspace(0.5, 1.0, 11)
    for t, from_sweep in zip(thresholds, detect_sweep(values, thresholds)):
        same_detections(from_sweep, detect(values, t, method="sklearn"))


def test_sweep_takes_thresholds_in_any_order_with_repeats():
    values = smooth_map(4)
    thresholds = [0.7, 0.2, 0.7, 0.45, 0.0]
    for t, from_sweep in zip(thresholds, detect_sweep(values, thresholds)):
        same_detections(from_sweep, detect(values, t))


@pytest.mark.parametrize("offset", [(3, 4), (0, 5), (5, 0), (4, 3)])
@pytest.mark.parametrize("method", ["fast", "sklearn"])
def test_eps_is_inclusive_at_exact_distance(offset, method):
    values = np.zeros((12, 12))
    values[2, 2] = values[2 + offset[0], 2 + offset[1]] = 1.0  # exactly 5 apart
    _, together = cluster_points(values, 0.5, eps=5.0, method=method)
    np.testing.assert_array_equal(together, [0, 0])
    _, apart = cluster_points(values, 0.5, eps=4.999, method=method)
    np.testing.assert_array_equal(apart, [-1, -1])


def test_links_beyond_the_3x3_neighbourhood():
    # pixels 3 apart are not 8-connected (scipy.ndimage.label would keep them apart) but DBSCAN links them
    values = np.zeros((10, 10))
    values[4, 1] = values[4, 4] = values[4, 7] = 1.0
    (d,) = detect(values, 0.5, eps=3.0)
    assert d.n_pixels == 3 and (d.x1, d.x2) == (1.0, 8.0)
    assert detect(values, 0.5, eps=2.9) == []


def test_detection_fields_by_hand():
    values = np.zeros((20, 20))
    values[3:5, 6:9] = [[0.5, 0.6, 0.7], [0.8, 0.9, 0.6]]  # rows 3-4, cols 6-8
    values[15, 15] = 0.99  # a singleton: noise
    (d,) = detect(values, 0.5)
    assert d.n_pixels == 6
    assert (d.x, d.y) == pytest.approx((7.5, 4.0))  # centres x 6.5, 7.5, 8.5 / y 3.5, 4.5
    assert d.box == (6.0, 3.0, 9.0, 5.0)  # the box covering the pixels
    assert d.score == pytest.approx(0.9)
    assert d.mean_score == pytest.approx(4.1 / 6)
    # below the singleton's value only it remains, and it is noise
    assert detect(values, 0.95) == []
    assert detect(values, 0.95, min_samples=1)[0].n_pixels == 1


def test_detections_sorted_by_descending_score():
    values = np.zeros((20, 30))
    values[2:4, 2:4] = 0.6
    values[10:12, 20:22] = 0.9
    values[15:17, 5:7] = 0.75
    scores = [d.score for d in detect(values, 0.5)]
    assert scores == pytest.approx([0.9, 0.75, 0.6])


def test_torch_input_equals_numpy():
    values = smooth_map(2)
    assert detect(torch.tensor(values, dtype=torch.float64), 0.4) == detect(values, 0.4)


def test_min_samples_above_2_runs_on_sklearn():
    values = smooth_map(5)
    # the fast path is exact only for min_samples <= 2: asked for by name it refuses, "auto" (the
    # default) hands the job to scikit-learn
    with pytest.raises(ValueError, match="min_samples <= 2.*method='sklearn'"):
        detect(values, 0.5, min_samples=3, method="fast")
    with pytest.raises(ValueError, match="min_samples <= 2"):
        detect_sweep(values, [0.5], min_samples=3)
    assert detect(values, 0.5, min_samples=3) == detect(values, 0.5, min_samples=3, method="sklearn")
    points, labels = cluster_points(values, 0.5, min_samples=4)
    np.testing.assert_array_equal(labels, sklearn_labels(values >= 0.5, 5.0, 4)[1])


def test_grid_offsets_by_hand():
    assert {tuple(o) for o in grid_offsets(1.0)} == {(0, 1), (1, 0)}
    assert {tuple(o) for o in grid_offsets(1.5)} == {(0, 1), (1, -1), (1, 0), (1, 1)}
    # Gauss's circle problem: 81 lattice points within radius 5, the centre excluded, halved
    assert len(grid_offsets(5.0)) == 40
    assert len(grid_offsets(5.0, shape=(3, 100))) == len([o for o in grid_offsets(5.0) if o[0] < 3])


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((2, 3, 4)), "2-D map"),
        (np.zeros((0, 5)), "must not be empty"),
        (np.array([[0.0, np.nan]]), "must be finite"),
        ("not a map", "numeric 2-D map"),
    ],
)
def test_bad_attention_is_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        detect(bad, 0.5)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"eps": 0.0}, "eps to be a finite number > 0"),
        ({"eps": float("inf")}, "eps to be a finite number > 0"),
        ({"min_samples": 0}, "min_samples to be an int >= 1"),
        ({"min_samples": 2.0}, "min_samples to be an int >= 1"),
        ({"method": "hdbscan"}, "method to be one of"),
        ({"threshold": float("nan")}, "threshold to be a finite number"),
    ],
)
def test_bad_parameters_are_refused(kwargs, message):
    args = {"threshold": 0.5, **kwargs}
    with pytest.raises(ValueError, match=message):
        detect(np.zeros((5, 5)), **args)


def test_bad_thresholds_are_refused():
    with pytest.raises(ValueError, match="non-empty 1-D"):
        detect_sweep(np.zeros((5, 5)), [])
    with pytest.raises(ValueError, match="finite thresholds"):
        detect_sweep(np.zeros((5, 5)), [0.1, np.inf])
