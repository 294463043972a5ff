"""The events pooled on the network's grid, then box-filtered over readout-sized windows of cells:
what a readout of each kernel shape would score if it only summed the events (nothing learned).

Reads a finished run (``metrics.json`` and one seed's ``seed<s>/fold<i>/test.npz``: the event
density is the same for every seed), pools each frame's density over the coding layer's l x l
fields at stride d (the cells the SNN codes), averages the cells over a ``height x width`` window
(zero padded "same", as the readout is), divides each frame by its maximum, interpolates back to
pixels like the attention map (``snn_cl.labels.maps.attention_to_input``) and scores it with the
run's own post-processing::

    python experiments/grid_pooling.py RUN [--seed S] [--shapes 1x1 5x5 5x1 7x1] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F


def _shape(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH in cells (e.g. 5x1), got {text!r}") from None
    if h < 1 or w < 1:
        raise argparse.ArgumentTypeError(f"expected positive sizes, got {text!r}")
    return h, w


def pooled_maps(density, kernel_size: int, stride: int, shape: tuple[int, int], geometry: str = "receptive"):
    """``density`` ``[F, H, W]`` -> the maps described in the module docstring, ``[F, H, W]`` float32."""
    from snn_cl.labels.maps import attention_to_input
    from snn_cl.nn.readout import same_padding

    den = torch.from_numpy(np.asarray(density, np.float32))
    height, width = den.shape[-2:]
    cells = F.avg_pool2d(den[:, None], kernel_size, stride)
    kh, kw = shape
    box = torch.full((1, 1, kh, kw), 1.0 / (kh * kw))
    cells = F.conv2d(F.pad(cells, (*same_padding(kw), *same_padding(kh))), box)[:, 0]
    cells = cells / cells.amax(dim=(1, 2), keepdim=True).clamp_min(torch.finfo(cells.dtype).tiny)
    return attention_to_input(cells, (height, width), kernel_size, stride, geometry=geometry).numpy()


def main(argv=None) -> int:
    from snn_cl.cli.arguments import finished_run

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=finished_run, help="a finished snn-cl-run folder (with its metrics.json)")
    parser.add_argument("--seed", type=int, default=None, help="whose test maps (default: the run's first seed)")
    parser.add_argument("--shapes", type=_shape, nargs="+", default=[(1, 1), (3, 3), (5, 5), (3, 1), (5, 1), (7, 1)])
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args(argv)

    from snn_cl.config import build_eval_settings
    from snn_cl.eval import average_curves, peak_f1, pr_curve
    from snn_cl.learn.protocol import load_test

    metrics = json.loads((args.run / "metrics.json").read_text())
    cfg = metrics["config"]
    seed = metrics["seeds"][0] if args.seed is None else args.seed
    kw = build_eval_settings(cfg["eval"]).pr_kwargs()
    network = metrics["runs"][0].get("network") or cfg["model"]  # older runs: the config's sizes
    l, d = int(network["kernel_size"]), int(network["stride"])
    geometry = cfg.get("learner", {}).get("label_geometry", "receptive")
    curves = {shape: [] for shape in args.shapes}
    for i in range(len(cfg["data"]["folds"])):
        result = load_test(args.run / f"seed{seed}" / f"fold{i}" / "test.npz")
        for shape in args.shapes:
            maps = pooled_maps(result.density, l, d, shape, geometry)
            curves[shape].append(pr_curve(list(maps), result.boxes, **kw))
        print(
            f"fold {i}: " + ", ".join(f"{h}x{w} {peak_f1(curves[(h, w)][-1]):.3f}" for h, w in args.shapes), flush=True
        )
    averaged = {f"{h}x{w}": peak_f1(average_curves(curves[(h, w)])) for h, w in args.shapes}
    print("3-fold averaged curve: " + ", ".join(f"{k} {v:.3f}" for k, v in averaged.items()))
    if args.json is not None:
        per_fold = {f"{h}x{w}": [peak_f1(c) for c in curves[(h, w)]] for h, w in args.shapes}
        args.json.write_text(
            json.dumps(
                {"run": str(args.run), "seed": seed, "l": l, "d": d, "averaged": averaged, "per_fold": per_fold},
                indent=1,
            )
            + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
