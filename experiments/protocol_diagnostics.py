"""Why does a fold score what it scores?  Diagnostics of a finished main-job run (``snn-cl-run``).

Reads a run folder (``metrics.json``, ``seed<s>/fold<i>/test.npz`` and ``checkpoint.pt`` of one seed) and scores,
with the run's own post-processing settings, on each fold's test label frames:

* ``snn`` / ``density``: the run's two maps (the figures the main job printed);
* ``snn_max_norm``: the SNN's map divided by its per-frame maximum, as the density reference is
  (does the fixed threshold fail across frames, i.e. calibration rather than ranking?);
* ``density_on_grid``: the density reference at the SNN's resolution, events averaged over each
  cell's receptive field (l x l at stride d), normalised per frame and interpolated back to pixels
  like the attention map (``snn_cl.labels.maps.through_grid``)
  (what the reference scores at the resolution the SNN works with);
* ``label_grid``: the readout's own target, the oracle boxes' label map on the grid, interpolated
  back the same way (the best any readout on that grid can score: a ceiling, not an estimate);
* mean attention inside / outside the boxes, and of the boxes the SNN misses at its peak
  threshold, how many lie under a detection whose centroid fell elsewhere (merged with a
  neighbour) and how many under no detection at all.

``--cross`` also tests each fold's learned weights (the final checkpoint) on every sequence of the
run, its own learning sequence included: is a weak fold the learner's or the test sequence's?

    python experiments/protocol_diagnostics.py outputs/2026-12-16/15-59-03 [--cross] [--out D.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from snn_cl.cli.arguments import finished_run


def _peak(curve) -> dict:
    k = curve.peak_index
    return {
        "peak_f1": round(float(curve.f1[k]), 3),
        "threshold": round(float(curve.thresholds[k]), 3),
        "precision": round(float(curve.precision[k]), 3),
        "recall": round(float(curve.recall[k]), 3),
    }


def _missed_boxes(attention, boxes_per_frame, threshold, eps, min_samples) -> dict:
    from snn_cl.eval import detect

    merged = dark = 0
    for att, boxes in zip(attention, boxes_per_frame):
        dets = detect(att, threshold, eps, min_samples)
        cx = np.array([d.x for d in dets])
        cy = np.array([d.y for d in dets])
        for x1, y1, x2, y2 in np.asarray(boxes, dtype=np.float64).reshape(-1, 4):
            if np.any((cx >= x1) & (cx < x2) & (cy >= y1) & (cy < y2)):
                continue  # a centroid lies in the box (greedy matching may still give it to another box)
            mx, my = (x1 + x2) / 2, (y1 + y2) / 2
            if any(d.x1 <= mx <= d.x2 and d.y1 <= my <= d.y2 for d in dets):
                merged += 1
            else:
                dark += 1
    return {"missed_under_a_detection": merged, "missed_under_none": dark}


def fold_diagnostics(run: Path, fold: int, config: dict, seed: int = 0) -> dict:
    from snn_cl.config import build_eval_settings
    from snn_cl.eval import boxes_mask, pr_curve
    from snn_cl.labels.maps import attention_to_input, label_map, through_grid
    from snn_cl.learn.protocol import load_test

    model = config["model"]
    kw = build_eval_settings(config["eval"]).pr_kwargs()
    test = load_test(run / f"seed{seed}" / f"fold{fold}" / "test.npz")
    boxes, att, den = test.boxes, test.attention, test.density
    box_counts = np.array([len(b) for b in boxes])
    H, W = att.shape[1:]
    l, d = int(model["kernel_size"]), int(model["stride"])
    geometry = str(config["learner"].get("label_geometry", "receptive"))
    rule = str(config["learner"].get("label_rule", "centre"))
    maps = {
        "snn": att,
        "snn_max_norm": att / np.maximum(att.max(axis=(1, 2), keepdims=True), 1e-12),
        "density": den,
    }
    maps["density_on_grid"] = through_grid(den, l, d, geometry, normalise=True)
    labels = torch.stack([label_map(b, (H, W), l, d, geometry=geometry, rule=rule) for b in boxes])
    maps["label_grid"] = attention_to_input(labels[:, None], (H, W), l, d, geometry=geometry)[:, 0].numpy()
    inside = boxes_mask(boxes, (H, W))
    row = {
        "test_frames": len(boxes),
        "boxes": int(box_counts.sum()),
        "boxes_per_frame": round(float(box_counts.mean()), 2),
        "box_area_fraction": round(float(inside.mean()), 4),
    }
    for name, m in maps.items():
        row[name] = _peak(pr_curve(list(m), boxes, **kw))
        row[name]["inside"] = round(float(m[inside].mean()), 3)
        row[name]["outside"] = round(float(m[~inside].mean()), 3)
    row["snn"].update(_missed_boxes(att, boxes, row["snn"]["threshold"], kw["eps"], kw["min_samples"]))
    return row


def cross_matrix(run: Path, metrics: dict, seed: int) -> list[dict]:
    """Each fold's final weights of ``seed`` tested on every sequence of the run, scored with the run's
    own test-time arguments and post-processing settings."""
    from snn_cl.app import stored_folds
    from snn_cl.config import build_eval_settings
    from snn_cl.eval import boxes_mask, peak_f1, pr_curve
    from snn_cl.learn.loop import test_sequence

    pr_kwargs = build_eval_settings(metrics["config"]["eval"]).pr_kwargs()
    rows = []
    for stored in stored_folds(run, metrics, seeds=[seed], every_sequence=True):
        r = test_sequence(stored.detector, stored.sequence, stored.inputs, progress=False)
        inside = boxes_mask(r.boxes, tuple(r.attention.shape[1:]))
        rows.append(
            {
                "seed": seed,
                "fold": stored.fold,
                "learned_on": stored.learned_on,
                "tested_on": stored.tested_on,
                "snn_peak_f1": round(peak_f1(pr_curve(list(r.attention), r.boxes, **pr_kwargs)), 3),
                "density_peak_f1": round(peak_f1(pr_curve(list(r.density), r.boxes, **pr_kwargs)), 3),
                "snn_inside": round(float(r.attention[inside].mean()), 3),
                "snn_outside": round(float(r.attention[~inside].mean()), 3),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=finished_run, help="a finished snn-cl-run folder (with its metrics.json)")
    parser.add_argument("--cross", action="store_true", help="test every fold's weights on every sequence")
    parser.add_argument("--seed", type=int, default=None, help="which of the run's seeds (default: its first)")
    parser.add_argument("--out", type=Path, help="write the figures as JSON")
    args = parser.parse_args(argv)
    metrics = json.loads((args.run / "metrics.json").read_text())
    config = metrics["config"]
    seed = metrics["seeds"][0] if args.seed is None else args.seed
    if seed not in metrics["seeds"]:
        print(f"{args.run}: the run has seeds {metrics['seeds']}, not {seed}", file=sys.stderr)
        return 2
    result = {"run": str(args.run), "seed": seed, "folds": []}
    for i in range(len(config["data"]["folds"])):
        row = fold_diagnostics(args.run, i, config, seed)
        result["folds"].append(row)
        print(f"fold {i}: " + json.dumps(row), flush=True)
    if args.cross:
        result["cross"] = cross_matrix(args.run, metrics, seed)
    if args.out:
        from snn_cl._atomic import write_json

        write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
