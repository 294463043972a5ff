"""Throughput of ``snn_cl.eval.pr_curve``: the incremental exact sweep vs per-threshold paths.

A test sequence of vtest-drone has ~264 label frames; the evaluation scores each frame's attention
map (130 x 173, the network input size) at 101 thresholds d_th.  The maps here are synthetic and
attention-like (``--kind smooth``): a 21 x 29 readout grid of logits N(-3, 1.2) with a few people
(bright 3 x 1-cell columns, one box each, moving slowly from frame to frame), sigmoid, bilinearly
upsampled to 130 x 173 as the readout's map is; ``--kind uniform`` takes i.i.d.
uniform maps instead (a worst case for the sweep: no smoothness, so fewer links are pruned).

Printed first: how many stencil links of map 0 the sweep keeps (links that two shorter ones replace
at every threshold are pruned, ``snn_cl.eval.postprocess._stencil_edges``).  Timed, each on the
same maps and boxes (centroid matching, greedy):

* ``sweep``: ``pr_curve(method="fast")``, the incremental union over nested thresholds, all maps;
* ``per-threshold``: ``detect(map, t)`` (the exact grid path) + ``match`` at each threshold, on the
  first ``--per-threshold-maps`` maps, extrapolated to all maps;
* ``sklearn``: ``pr_curve(method="sklearn")`` (scikit-learn's DBSCAN at each threshold), on the
  first ``--sklearn-maps`` maps, extrapolated to all maps.

The subsets' TP / FP / FN are checked equal to the sweep's (outside the timing).  Printed: seconds,
maps x thresholds per second, and each path's time relative to the sweep.  Run:

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_eval.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F

from snn_cl.eval import detect, grid_offsets, match, pr_curve
from snn_cl.eval.postprocess import _stencil_edges


def attention_maps(n_maps: int, height: int, width: int, kind: str, seed: int):
    """``[n, H, W]`` float64 maps and one box array per map (map pixels)."""
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        boxes = [np.array([[20.0, 20.0, 50.0, 80.0]]) for _ in range(n_maps)]
        return rng.random((n_maps, height, width)), boxes
    grid_h, grid_w = 21, 29
    people = rng.uniform([1, 1], [grid_h - 4, grid_w - 2], size=(4, 2))
    velocity = rng.normal(0, 0.05, size=(4, 2))
    logits, boxes = [], []
    for _ in range(n_maps):
        cells = rng.normal(-3.0, 1.2, (grid_h, grid_w))
        frame_boxes = []
        for person in range(people.shape[0]):
            r, c = np.clip(people[person], [0, 0], [grid_h - 3, grid_w - 1]).astype(int)
            cells[r : r + 3, c] += 5.0
            sy, sx = height / grid_h, width / grid_w
            frame_boxes.append([c * sx - 2, r * sy - 2, (c + 1) * sx + 2, (r + 3) * sy + 2])
        people += velocity
        logits.append(cells)
        boxes.append(np.array(frame_boxes))
    maps = F.interpolate(
        torch.sigmoid(torch.tensor(np.stack(logits)))[:, None],
        size=(height, width),
        mode="bilinear",
        align_corners=False,
    )[:, 0]
    return maps.numpy(), boxes


def per_threshold_counts(maps, boxes, thresholds):
    tp = np.zeros(thresholds.shape[0], dtype=np.int64)
    fp, fn = tp.copy(), tp.copy()
    for values, b in zip(maps, boxes):
        for k, t in enumerate(thresholds):
            found = match(detect(values, float(t)), b)
            tp[k] += found[0]
            fp[k] += found[1]
            fn[k] += found[2]
    return tp, fp, fn


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--maps", type=int, default=264)
    parser.add_argument("--height", type=int, default=130)
    parser.add_argument("--width", type=int, default=173)
    parser.add_argument("--thresholds", type=int, default=101)
    parser.add_argument("--per-threshold-maps", type=int, default=8)
    parser.add_argument("--sklearn-maps", type=int, default=2)
    parser.add_argument("--kind", choices=("smooth", "uniform"), default="smooth")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    maps, boxes = attention_maps(args.maps, args.height, args.width, args.kind, args.seed)
    thresholds = np.linspace(0.0, 1.0, args.thresholds)
    total = args.maps * args.thresholds
    print(
        f"{args.maps} {args.kind} maps of {args.height}x{args.width}, {args.thresholds} thresholds, "
        f"torch threads {torch.get_num_threads()}"
    )
    level = np.searchsorted(thresholds, maps[0], side="right").astype(np.uint8)
    kept = _stencil_edges(level, 5.0)[0].shape[0]
    full = sum((args.height - dy) * (args.width - abs(dx)) for dy, dx in grid_offsets(5.0))
    print(
        f"  links of map 0 (eps 5): {kept} kept of {full} in the full stencil ({100 * (1 - kept / full):.1f} % pruned)"
    )

    start = time.perf_counter()
    sweep = pr_curve(maps, boxes, thresholds)
    sweep_s = time.perf_counter() - start
    print(f"  sweep          {sweep_s:8.2f} s for all {args.maps} maps   {total / sweep_s:9.0f} map-thresholds/s")

    rows = []
    for name, n in (("per-threshold", args.per_threshold_maps), ("sklearn", args.sklearn_maps)):
        n = min(n, args.maps)
        if n <= 0:
            continue
        start = time.perf_counter()
        if name == "sklearn":
            ref = pr_curve(maps[:n], boxes[:n], thresholds, method="sklearn")
            counts = (ref.tp, ref.fp, ref.fn)
        else:
            counts = per_threshold_counts(maps[:n], boxes[:n], thresholds)
        wall = time.perf_counter() - start
        check = pr_curve(maps[:n], boxes[:n], thresholds)
        same = all(np.array_equal(a, b) for a, b in zip(counts, (check.tp, check.fp, check.fn)))
        estimate = wall / n * args.maps
        rows.append((name, n, wall, estimate, same))
        print(
            f"  {name:14s} {wall:8.2f} s for {n} maps -> {estimate:8.1f} s extrapolated to {args.maps} "
            f"{n * args.thresholds / wall:9.0f} map-thresholds/s   {estimate / sweep_s:6.1f}x the sweep's time   "
            f"counts equal to the sweep's: {same}"
        )
    print(
        f"  peak F1 {float(np.max(sweep.f1)):.3f}, clusters per map at d_th 0.5: "
        f"{(sweep.tp[50] + sweep.fp[50]) / args.maps if args.thresholds == 101 else float('nan'):.2f}"
    )
    if not all(row[4] for row in rows):
        raise SystemExit("a path's counts differ from the sweep's")


if __name__ == "__main__":
    main()
