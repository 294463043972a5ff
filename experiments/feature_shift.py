"""How far the test sequence moves the readout's input from the statistics the scaler froze at learning.

At test time the scaler of eq. ``norm2`` is frozen (``scaler_adapts_in_eval=false``, the default):
``T* = (T~ - mu_c) / sigma_c`` with the learning sequence's ``mu_c, sigma_c``.  When a channel fires
much more on the test acquisition than it did while learning, its ``T*`` sits above zero on every
cell, and the readout adds ``w_c * T*_c`` to every logit, where ``w_c`` is the sum of that channel's
12 x 12 readout weights: a map that brightens or darkens as a whole.  For every (seed, fold)
checkpoint of finished ``snn-cl-run`` folders this runs the fold's test sequence again with the
run's learned weights (learning off, the scaler frozen, as the run tested) and reports, over the
scored label frames and every cell:

* per channel the shift ``z_c`` = mean ``T*_c`` (in learning standard deviations; 0 = as learned),
  the ratio of the test's mean ``T~_c`` to the learning mean, and ``w_c``;
* the logit shift ``sum_c w_c z_c`` (what the shifts add to an interior cell's logit on average;
  the zero padding scales it down at the borders) and the mean attention;
* the three channels whose ``w_c z_c`` raise the logit most.

    python experiments/feature_shift.py RUN [RUN ...] [--max-steps N] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from snn_cl.cli.arguments import FINISHED_RUNS_HELP, finished_run


def fold_shift(learned, sequence, inputs: dict) -> dict:
    """The row of one (seed, fold), from its learned detector (:func:`snn_cl.app.stored_folds`): shifts,
    readout weights and logit shift on the fold's test sequence."""
    import numpy as np

    from snn_cl.learn.loop import test_sequence

    learned.reset_state()
    detector = learned.export_inference()  # what test_sequence runs, with a scaler we can listen to
    sums = {"normalised": 0.0, "scaled": 0.0, "calls": 0}

    def listen(_module, inputs, output):
        axes = tuple(i for i in range(output.dim()) if i != 1)  # every cell of the frame, per channel
        sums["normalised"] = sums["normalised"] + inputs[0].detach().double().mean(dim=axes)
        sums["scaled"] = sums["scaled"] + output.detach().double().mean(dim=axes)
        sums["calls"] += 1

    handle = detector.scaler.register_forward_hook(listen)
    try:
        result = test_sequence(detector, sequence, inputs, progress=False)
    finally:
        handle.remove()
    calls = max(sums["calls"], 1)
    shift = (sums["scaled"] / calls).numpy()
    ratio = (sums["normalised"] / calls).numpy() / np.maximum(detector.scaler.mean.numpy(), 1e-30)
    weight = detector.readout.weight.detach().double()[0].sum(dim=(1, 2)).numpy()
    contribution = weight * shift
    top = np.argsort(-contribution)[:3]
    return {
        "frames": int(sums["calls"]),
        "logit_shift": float(contribution.sum()),
        "mean_attention": float(np.mean(result.attention)),
        "largest_shift": float(np.abs(shift).max()),
        "top_channels": [
            {"channel": int(c), "shift": float(shift[c]), "ratio": float(ratio[c]), "weight": float(weight[c])}
            for c in top
        ],
        "shift": shift.tolist(),
        "weight": weight.tolist(),
    }


def shifts(run: Path, max_steps: int | None = None) -> list[dict]:
    from snn_cl.app import stored_folds

    metrics = json.loads((run / "metrics.json").read_text())
    peak_of = {(r["seed"], r["fold"]): r.get("snn_peak_f1") for r in metrics["runs"]}
    rows = []
    for stored in stored_folds(run, metrics):
        seed, fold, inputs = stored.seed, stored.fold, stored.inputs
        if max_steps is not None:  # else as far as the run itself tested
            inputs = replace(inputs, max_steps=max_steps)
        row = {"run": str(run), "seed": seed, "fold": fold, **fold_shift(stored.detector, stored.sequence, inputs)}
        row["snn_peak_f1"] = peak_of.get((seed, fold))
        rows.append(row)
        tops = ", ".join(
            f"c{t['channel']} z {t['shift']:+.2f} (x{t['ratio']:.1f} of learning) w {t['weight']:+.2f}"
            for t in row["top_channels"]
        )
        peak = row["snn_peak_f1"]
        print(
            f"{run} seed {seed} fold {fold}: peak F1 {peak if peak is None else round(peak, 3)}, mean attention "
            f"{row['mean_attention']:.3f}, logit shift {row['logit_shift']:+.2f}; raising most: {tops}",
            flush=True,
        )
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=finished_run, help=FINISHED_RUNS_HELP)
    ap.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="test only the first N steps of each sequence (default: as far as the run itself tested, its max_steps)",
    )
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    rows = [row for run in args.runs for row in shifts(run, args.max_steps)]
    if args.json:
        from snn_cl._atomic import write_json

        write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
