"""snn_cl.eval.metrics and plots: TP / FP / FN, precision-recall and peak F1 by hand; the CNN box map;
figures written as valid images."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image

from snn_cl.eval import (
    Detection,
    PRCurve,
    attention_montage,
    attention_montage_figure,
    average_curves,
    box_attention_map,
    boxes_mask,
    detect,
    match,
    peak_f1,
    plot_pr_curves,
    pr_curve,
    pr_curves_figure,
    precision_at_recall,
)
from snn_cl.events import SensorSize

BOX_A = [4, 4, 10, 10]  # holds blob A
BOX_C = [2, 28, 8, 36]  # holds only the singleton (noise): a miss


def hand_map() -> np.ndarray:
    """40 x 40: blob A (0.9) inside BOX_A, blob B (0.6) in no box, a singleton (0.95) inside BOX_C."""
    values = np.zeros((40, 40))
    values[5:9, 5:9] = 0.9  # blob A, rows / cols 5..8, centroid (7, 7)
    values[25:28, 25:28] = 0.6  # blob B, centroid (26.5, 26.5)
    values[33, 5] = 0.95  # singleton at (5.5, 33.5): DBSCAN noise
    return values


def test_match_on_the_hand_map():
    values = hand_map()
    assert match(detect(values, 0.5), [BOX_A, BOX_C]) == (1, 1, 1)  # A found, B a false alarm, C missed
    assert match(detect(values, 0.7), [BOX_A, BOX_C]) == (1, 0, 1)  # B gone
    assert match(detect(values, 0.93), [BOX_A, BOX_C]) == (0, 0, 2)  # only the singleton: noise
    assert match(detect(values, 0.0), [BOX_A, BOX_C]) == (0, 1, 2)  # one cluster of all 1600 pixels at (20, 20)


def test_pr_curve_on_the_hand_maps():
    empty = np.zeros((40, 40))  # a second label time: nothing detected, one person missed
    curve = pr_curve([hand_map(), empty], [[BOX_A, BOX_C], [[0, 0, 5, 5]]], thresholds=[0.0, 0.5, 0.7, 0.93])
    # threshold 0: map 1 one cluster (FP), map 2 one cluster of all pixels, centroid (20, 20), also FP
    np.testing.assert_array_equal(curve.tp, [0, 1, 1, 0])
    np.testing.assert_array_equal(curve.fp, [2, 1, 0, 0])
    np.testing.assert_array_equal(curve.fn, [3, 2, 2, 3])
    np.testing.assert_allclose(curve.precision, [0.0, 0.5, 1.0, 1.0])  # no detections: P = 1
    np.testing.assert_allclose(curve.recall, [0.0, 1 / 3, 1 / 3, 0.0])
    np.testing.assert_allclose(curve.f1, [0.0, 0.4, 0.5, 0.0])  # 2PR/(P+R): 2*.5*(1/3)/(5/6), 2*(1/3)/(4/3)
    assert peak_f1(curve) == pytest.approx(0.5)
    assert curve.peak_index == 2


def test_conventions_without_detections_boxes_or_true_positives():
    nothing = np.zeros((20, 20))
    # no detections, no boxes: P = 1 and R = 1 by convention, but no TP so F1 = 0
    curve = pr_curve([nothing], [[]], thresholds=[0.5])
    assert (curve.precision[0], curve.recall[0], curve.f1[0]) == (1.0, 1.0, 0.0)
    # detections and no boxes: P = 0, R = 1
    blob = nothing.copy()
    blob[5:8, 5:8] = 1.0
    curve = pr_curve([blob], [np.zeros((0, 4))], thresholds=[0.5])
    assert (curve.tp[0], curve.fp[0], curve.fn[0]) == (0, 1, 0)
    assert (curve.precision[0], curve.recall[0], curve.f1[0]) == (0.0, 1.0, 0.0)
    assert peak_f1(curve) == 0.0
    # boxes and no detections: P = 1, R = 0
    curve = pr_curve([nothing], [[[1, 1, 4, 4]]], thresholds=[0.5])
    assert (curve.precision[0], curve.recall[0], curve.f1[0]) == (1.0, 0.0, 0.0)


def det(x, y, score, box=None):
    box = box if box is not None else (x - 1, y - 1, x + 1, y + 1)
    return Detection(x, y, *box, score=score, mean_score=score, n_pixels=4)


def test_greedy_order_matters_with_overlapping_boxes():
    box_a, box_b = [0, 0, 10, 10], [5, 0, 15, 10]
    high = det(7.0, 5.0, 0.9)  # in both boxes
    low = det(3.0, 5.0, 0.8)  # in box A only
    # greedy by descending score: `high` takes A (the first box holding it), `low` finds A taken
    assert match([low, high], [box_a, box_b]) == (1, 1, 1)
    # with the boxes the other way round `high` takes B and both match
    assert match([low, high], [box_b, box_a]) == (2, 0, 0)
    # a maximum bipartite matching finds both whatever the order
    assert match([low, high], [box_a, box_b], assignment="optimal") == (2, 0, 0)
    # a box matches one cluster only: a second cluster in the same box is a false alarm
    assert match([det(2.0, 2.0, 0.9), det(8.0, 8.0, 0.5)], [box_a]) == (1, 1, 0)


def test_centroid_on_the_box_edge_is_inside():
    assert match([det(10.0, 5.0, 0.9)], [[0, 0, 10, 10]]) == (1, 0, 0)
    assert match([det(10.01, 5.0, 0.9)], [[0, 0, 10, 10]]) == (0, 1, 1)


def test_iou_matching_by_hand():
    cluster = det(5.0, 5.0, 0.9, box=(0, 0, 10, 10))
    # IoU([0,0,10,10], [5,0,15,10]) = 50 / 150 = 1/3: no match, though the centroid is inside
    assert match([cluster], [[5, 0, 15, 10]], method="iou") == (0, 1, 1)
    assert match([cluster], [[5, 0, 15, 10]], method="centroid") == (1, 0, 0)
    # IoU([0,0,10,10], [0,0,10,20]) = 100 / 200 = 0.5: a match (>= 0.5)
    assert match([cluster], [[0, 0, 10, 20]], method="iou") == (1, 0, 0)
    # greedy takes the unmatched box of highest IoU: `cluster` prefers [0,0,11,11] (100/121 > 0.5),
    # which `second` (IoU 100/142 there, 99/222 with the other) needed; a maximum matching gets both
    second = det(6.5, 6.5, 0.5, box=(1, 1, 12, 12))
    boxes = [[0, 0, 10, 20], [0, 0, 11, 11]]
    assert match([cluster, second], boxes, method="iou") == (1, 1, 1)
    assert match([cluster, second], boxes, method="iou", assignment="optimal") == (2, 0, 0)
    assert match([cluster, second], boxes, method="iou", iou_threshold=0.75) == (1, 1, 1)  # 0.83 only
    assert match([cluster, second], boxes, method="iou", iou_threshold=0.9) == (0, 2, 2)


def blob_maps(seed: int, n: int, height: int = 36, width: int = 48):
    """Smooth attention-like maps and boxes around their bright cells."""
    rng = np.random.default_rng(seed)
    maps, boxes = [], []
    for _ in range(n):
        cells = rng.normal(-3.0, 1.2, (6, 8))
        b = []
        for _ in range(2):
            r, c = rng.integers(0, 5), rng.integers(0, 8)
            cells[r : r + 2, c] += 5.0
            b.append([c * width / 8 - 2, r * height / 6, (c + 1) * width / 8 + 2, (r + 2) * height / 6])
        up = F.interpolate(
            torch.sigmoid(torch.tensor(cells))[None, None], size=(height, width), mode="bilinear", align_corners=False
        )
        maps.append(up[0, 0].numpy())
        boxes.append(np.array(b))
    return maps, boxes


@pytest.mark.parametrize(
    "match_method, assignment", [("centroid", "greedy"), ("iou", "greedy"), ("centroid", "optimal")]
)
def test_fast_pr_curve_equals_the_sklearn_reference(match_method, assignment):
    maps, boxes = blob_maps(0, 4)
    kwargs = dict(thresholds=np.linspace(0, 1, 26), match_method=match_method, assignment=assignment)
    fast = pr_curve(maps, boxes, **kwargs)
    ref = pr_curve(maps, boxes, method="sklearn", **kwargs)
    for name in ("tp", "fp", "fn"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name))
    assert fast.tp.max() >= 4 and fast.fp.max() >= 1  # the maps are not trivial


def test_pr_curve_default_grid_and_array_input():
    maps, boxes = blob_maps(1, 3)
    from_list = pr_curve(maps, boxes)
    np.testing.assert_allclose(from_list.thresholds, np.linspace(0, 1, 101))
    from_tensor = pr_curve(torch.tensor(np.stack(maps)), boxes)
    np.testing.assert_array_equal(from_list.tp, from_tensor.tp)
    np.testing.assert_array_equal(from_list.fp, from_tensor.fp)


def curve(p, r, thresholds=(0.0, 0.5, 1.0)):
    n = len(thresholds)
    return PRCurve(np.array(thresholds), np.array(p), np.array(r), np.ones(n), np.zeros(n), np.zeros(n))


def test_average_curves_is_the_mean_of_the_folds():
    a, b, c = (
        curve([0.2, 0.6, 1.0], [0.9, 0.5, 0.0]),
        curve([0.4, 0.8, 1.0], [0.6, 0.4, 0.0]),
        curve([0.3, 0.7, 1.0], [0.9, 0.3, 0.0]),
    )
    mean = average_curves([a, b, c])
    np.testing.assert_allclose(mean.precision, [0.3, 0.7, 1.0])
    np.testing.assert_allclose(mean.recall, [0.8, 0.4, 0.0])
    np.testing.assert_array_equal(mean.tp, [3, 3, 3])
    # the peak F1 of the averaged curve, not the average of the peaks: 2 * .3 * .8 / 1.1
    assert peak_f1(mean) == pytest.approx(max(2 * 0.3 * 0.8 / 1.1, 2 * 0.7 * 0.4 / 1.1))


def test_average_curves_refuses_mismatched_grids():
    with pytest.raises(ValueError, match="thresholds differ"):
        average_curves([curve([1, 1, 1], [0, 0, 0]), curve([1, 1, 1], [0, 0, 0], thresholds=(0.0, 0.4, 1.0))])
    with pytest.raises(ValueError, match="thresholds differ"):
        average_curves([curve([1, 1, 1], [0, 0, 0]), curve([1, 1], [0, 0], thresholds=(0.0, 1.0))])
    with pytest.raises(ValueError, match="at least one"):
        average_curves([])


def test_box_attention_map_fills_pixels_whose_centres_are_inside():
    m = box_attention_map([[3, 4, 12, 20, 0.9], [30.2, 10.7, 35.6, 18.1, 0.8]], (40, 50))
    expected = np.zeros((40, 50), dtype=np.float32)
    expected[4:20, 3:12] = 1.0  # integer corners: pixels 3..11 x 4..19
    expected[11:18, 30:36] = 1.0  # centres 30.5..35.5 in [30.2, 35.6], 11.5..17.5 in [10.7, 18.1]
    np.testing.assert_array_equal(m, expected)
    # a SensorSize is (width, height): the map comes out [height, width]
    assert box_attention_map([[0, 0, 2, 2]], SensorSize(50, 40)).shape == (40, 50)
    # boxes partly or wholly outside the map are clipped
    clipped = box_attention_map([[-5, -5, 2, 2], [60, 0, 70, 10], [-9, 0, -4, 5]], (40, 50))
    assert clipped.sum() == 4 and clipped[:2, :2].all()


def test_boxes_mask_is_the_box_map_per_frame():
    frames = [np.array([[3, 4, 12, 20, 0.9]]), np.zeros((0, 4)), np.array([[30.2, 10.7, 35.6, 18.1]])]
    mask = boxes_mask(frames, (40, 50))
    assert mask.dtype == bool and mask.shape == (3, 40, 50)
    for m, b in zip(mask, frames):
        np.testing.assert_array_equal(m, box_attention_map(b, (40, 50)) > 0)
    assert mask[0].sum() == 9 * 16 and not mask[1].any()
    assert boxes_mask([], SensorSize(50, 40)).shape == (0, 40, 50)


def test_box_attention_map_round_trip():
    boxes = np.array([[3.0, 4.0, 12.0, 20.0], [30.0, 25.0, 41.0, 37.0]])
    thresholds = np.linspace(0.01, 1.0, 100)
    c = pr_curve([box_attention_map(boxes, (40, 50))], [boxes], thresholds=thresholds)
    np.testing.assert_array_equal(c.tp, 2)
    np.testing.assert_array_equal(c.fp, 0)
    # the detections' boxes are the boxes themselves
    assert sorted(d.box for d in detect(box_attention_map(boxes, (40, 50)), 1.0)) == sorted(map(tuple, boxes))


def test_bad_inputs_are_refused_with_the_argument_named():
    good = np.zeros((10, 10))
    with pytest.raises(ValueError, match=r"attention_maps\[1\] must be a 2-D map"):
        pr_curve([good, np.zeros((2, 10, 10))], [[], []])
    with pytest.raises(ValueError, match=r"attention_maps\[0\] must be finite"):
        pr_curve([np.full((4, 4), np.nan)], [[]])
    with pytest.raises(ValueError, match=r"sequence of 2-D maps or a \[T, H, W\] array"):
        pr_curve(good, [[]])
    with pytest.raises(ValueError, match="one box array per map"):
        pr_curve([good, good], [[]])
    with pytest.raises(ValueError, match=r"boxes_per_map\[0\] must have x2 >= x1"):
        pr_curve([good], [[[5, 0, 2, 4]]])
    with pytest.raises(ValueError, match=r"numeric \[k, 4\]"):
        match([], [[0, 0, 1], [0, 0, 1, 1]])
    with pytest.raises(ValueError, match="wrap it in a list"):
        match([], [0, 0, 4, 4])
    with pytest.raises(ValueError, match="match_method to be one of"):
        pr_curve([good], [[]], match_method="giou")
    with pytest.raises(ValueError, match="Detection objects"):
        match([(1.0, 2.0)], [])
    with pytest.raises(ValueError, match="size to be"):
        box_attention_map([], (10.0, 10))


def test_plot_pr_curves_writes_a_png(tmp_path):
    maps, boxes = blob_maps(2, 2)
    curves = {"fold 0": pr_curve(maps[:1], boxes[:1]), "fold 1": pr_curve(maps[1:], boxes[1:])}
    path = plot_pr_curves(curves, tmp_path / "plots" / "pr.png", title="test")
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size == (600, 500)
    assert os.listdir(tmp_path / "plots") == ["pr.png"]  # no temporary sibling left behind
    legend = [t.get_text() for t in pr_curves_figure(curves).axes[0].get_legend().get_texts()]
    assert legend == [
        f"{name} (peak F1 {peak_f1(c):.3f} at d_th {c.thresholds[c.peak_index]:.2f})" for name, c in curves.items()
    ]


def test_attention_montage_writes_a_png_of_the_chosen_maps(tmp_path):
    maps, boxes = blob_maps(3, 20)
    events = np.random.default_rng(0).integers(-2, 3, (20, 36, 48))
    figure = attention_montage_figure(maps, boxes, events=events, detections=0.5, n=5)
    assert [ax.get_title() for ax in figure.axes if ax.axison] == ["map 0", "map 5", "map 10", "map 14", "map 19"]
    path = attention_montage(
        maps, boxes, tmp_path / "montage.png", detections=[detect(m, 0.5) for m in maps], n=5, dpi=50
    )
    width, height = figure.get_size_inches() * 50
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size == (round(width), round(height))
    with pytest.raises(ValueError, match="one box array per map"):
        attention_montage_figure(maps, boxes[:3])
    with pytest.raises(ValueError, match="image suffix"):
        attention_montage(maps, boxes, tmp_path / "montage")


def test_attention_figure_takes_a_polarity_frame_and_refuses_a_mismatched_one():
    from snn_cl.eval import attention_figure

    maps, boxes = blob_maps(4, 1)
    spikes = torch.rand(2, 36, 48) < 0.05  # one step [2, H, W], as snn_cl.learn logs it
    figure = attention_figure(torch.tensor(maps[0]), boxes[0], spikes.float(), detections=0.5)
    ax = figure.axes[0]
    assert len(ax.images) == 2 and len(ax.patches) == len(boxes[0])  # events + attention, one rectangle per box
    centroids = ax.lines[0].get_xydata()
    np.testing.assert_allclose(centroids, [(d.x, d.y) for d in detect(maps[0], 0.5)])
    with pytest.raises(ValueError, match=r"events must be \[H, W\] or \[C, H, W\]"):
        attention_figure(maps[0], boxes[0], np.zeros((36, 47)))


def test_precision_at_recall_is_the_best_precision_at_that_recall_or_beyond():
    # thresholds rising: recall falls, precision first rises then falls (a real curve is not monotone)
    curve = PRCurve(
        thresholds=[0.1, 0.2, 0.3, 0.4],
        precision=[0.2, 0.5, 0.4, 0.9],
        recall=[0.8, 0.6, 0.3, 0.1],
        tp=[8, 6, 3, 1],
        fp=[32, 6, 4, 0],
        fn=[2, 4, 7, 9],
    )
    assert precision_at_recall(curve, 0.7) == 0.2
    assert precision_at_recall(curve, 0.3) == 0.5  # 0.6's 0.5 beats 0.3's own 0.4 (VOC interpolation)
    assert precision_at_recall(curve, 0.05) == 0.9
    assert np.isnan(precision_at_recall(curve, 0.9))  # no threshold finds 90 % of the people
    with pytest.raises(ValueError, match="recall in \\[0, 1\\]"):
        precision_at_recall(curve, 1.5)


def test_paired_differences_figure_draws_each_configurations_seeds_mean_and_interval(tmp_path):
    from snn_cl.eval.plots import paired_differences_figure, plot_paired_differences
    from snn_cl.eval.stats import mean_interval

    differences = {
        "learner.gamma=1": {0: 0.05, 1: 0.07, 2: 0.06},  # interval above zero: a filled marker
        "learner.td_loss=mean": {0: -0.15, 1: 0.02, 2: -0.04},  # straddles zero: an open one
        "learner.v_gain=2": {3: 0.01},  # one seed: no interval
    }
    figure = paired_differences_figure(differences, "defaults")
    ax = figure.axes[0]
    # rows from the largest mean (top) down: y = 0 is the lowest mean
    assert [t.get_text() for t in ax.get_yticklabels()] == [
        "learner.td_loss=mean",
        "learner.v_gain=2",
        "learner.gamma=1",
    ]
    dots = [c.get_offsets() for c in ax.collections]
    assert [sorted(d[:, 0]) for d in dots] == [[-0.15, -0.04, 0.02], [0.01], [0.05, 0.06, 0.07]]
    lines = [line for line in ax.lines if len(line.get_xdata()) == 2 and line.get_ydata()[0] == line.get_ydata()[1]]
    intervals = {round(float(line.get_ydata()[0])): tuple(line.get_xdata()) for line in lines}
    for y, name in ((0, "learner.td_loss=mean"), (2, "learner.gamma=1")):
        s = mean_interval(list(differences[name].values()))
        np.testing.assert_allclose(intervals[y], (s.low, s.high))
    assert 1 not in intervals  # one seed draws no interval
    means = [line for line in ax.lines if line.get_marker() == "o"]
    assert [m.get_markerfacecolor() == "white" for m in means] == [True, True, False]
    path = plot_paired_differences(differences, "defaults", tmp_path / "d.png", dpi=40)
    with Image.open(path) as image:
        assert image.format == "PNG"
    with pytest.raises(ValueError, match="non-empty dict"):
        paired_differences_figure({"a": {}}, "defaults")


def test_the_iou_is_torchvisions_and_equals_the_formula_bit_for_bit():
    """eval's IoU is torchvision.ops.box_iou in float64 with 0 where two empty boxes meet; it gives the
    same bits as the formula it replaced (inter / (area_a + area_b - inter), 0 where the union is 0)."""
    from snn_cl.eval.metrics import _iou

    def formula(a, b):
        w = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
        h = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
        inter = w * h
        area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
        area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
        union = area_a[:, None] + area_b[None, :] - inter
        return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)

    rng = np.random.default_rng(0)
    for _ in range(500):
        n, m = rng.integers(0, 6, 2)

        def boxes(k):
            xy = rng.uniform(0, 50, (k, 2))
            wh = rng.uniform(0, 20, (k, 2)) * (rng.random((k, 1)) > 0.2)  # some empty boxes
            return np.concatenate([xy, xy + wh], 1)

        a, b = boxes(n), boxes(m)
        assert np.array_equal(_iou(a, b), formula(a, b))
