"""Does the continual learner learn?  Learn on one sequence, test on another, against references.

For each variant (the paper's setting and the issue's ablations) the script learns once over the
learning sequence, runs the test sequence with learning off, and reports on the test label frames:

* mean attention inside vs outside the test boxes (pixels of the 130 x 173 input),
* peak F1 of the paper's post-processing (threshold + DBSCAN(eps=5, min_samples=2), centroid in box),
* the same two figures for the **event-density reference** (events per pixel in the same 20-step
  window, normalised; no learning) on the same test maps,
* learning statistics: loss at the start and end, pruned fraction, TD (u) spike rate, ||Phi||, speed.

Examples::

    python experiments/learner_study.py --data synthetic --duration 30 --out /tmp/syn.json
    python experiments/learner_study.py --data vtest --learn 0 --test 1 --variants paper,phi_frozen
    python experiments/learner_study.py --data vtest --set readout_every=label --variants paper

``--set key=value`` overrides any :class:`snn_cl.learn.LearnerConfig` field for every variant
(``--set seed=S``, ``--set sparse_kernels=true``); ``--opt-in snn|readout`` turns on one part of the
opt-in kernels only, ``--perturb-phi 1e-6`` starts from a Phi perturbed at the rounding scale (the
spread of runs that differ only by rounding; docs/lab/decisions.md, "Opt-in spike-driven kernels").
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from snn_cl._atomic import write_json

VARIANTS = {
    "paper": {},
    "lambda_s0": {"lambda_s": 0.0},  # no TD term: Phi learns by negative STDP only
    "lambda_u0": {"lambda_u": 0.0, "lambda_s": 1.0},  # no unsupervised term (paper's gamma study setting)
    "positive": {"unsupervised": "positive"},  # standard instead of negative STDP
    "phi_frozen": {"freeze_phi": True},  # readout only
    "readout_label": {"readout_every": "label"},  # readout / v updated once per label frame
    "td_mean": {"td_loss": "mean"},  # v from the weighted-mean loss (the review's setting)
    "bounded_decay": {"decay_mode": "bounded"},  # lambda_2 decay only above the init norms
}


def _parse_value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False, "none": None, "null": None}.get(text.lower(), text)


def inside_outside(maps: np.ndarray, boxes_per_map) -> tuple[float, float]:
    """Mean map value over pixels inside any box and outside all boxes (frames with boxes only)."""
    inside, outside = [], []
    H, W = maps.shape[1:]
    ys, xs = np.mgrid[0:H, 0:W] + 0.5
    for m, boxes in zip(maps, boxes_per_map):
        if len(boxes) == 0:
            continue
        mask = np.zeros((H, W), bool)
        for x1, y1, x2, y2 in np.asarray(boxes)[:, :4]:
            mask |= (xs >= x1) & (xs < x2) & (ys >= y1) & (ys < y2)
        inside.append(m[mask].mean() if mask.any() else np.nan)
        outside.append(m[~mask].mean())
    return float(np.nanmean(inside)) if inside else float("nan"), float(np.mean(outside)) if outside else float("nan")


def score(result, eps=5.0, min_samples=2) -> dict:
    from snn_cl.eval import peak_f1, pr_curve

    snn_curve = pr_curve(list(result.attention), result.boxes, eps=eps, min_samples=min_samples)
    ref_curve = pr_curve(list(result.density), result.boxes, eps=eps, min_samples=min_samples)
    a_in, a_out = inside_outside(result.attention, result.boxes)
    d_in, d_out = inside_outside(result.density, result.boxes)
    return {
        "snn_peak_f1": peak_f1(snn_curve),
        "density_peak_f1": peak_f1(ref_curve),
        "snn_inside": a_in,
        "snn_outside": a_out,
        "density_inside": d_in,
        "density_outside": d_out,
        "curves": {"snn": snn_curve, "density": ref_curve},
    }


def load_pair(args, progress=True):
    if args.data == "synthetic":
        from snn_cl.data import make_synthetic_sequence

        learn = make_synthetic_sequence(args.duration, args.people, args.learn, progress=progress)
        test = make_synthetic_sequence(args.test_duration or args.duration, args.people, args.test, progress=progress)
        return learn, test, "ground_truth"
    from snn_cl.pipeline import load_vtest_drone

    seqs = {i: load_vtest_drone(i, progress=progress) for i in sorted({args.learn, args.test})}
    return seqs[args.learn], seqs[args.test], "oracle"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", choices=("synthetic", "vtest"), default="synthetic")
    parser.add_argument("--learn", type=int, default=0, help="learning sequence (vtest index or synthetic seed)")
    parser.add_argument("--test", type=int, default=1, help="test sequence (vtest index or synthetic seed)")
    parser.add_argument("--duration", type=float, default=30.0, help="synthetic learning duration, s")
    parser.add_argument("--test-duration", type=float, default=None, help="synthetic test duration, s")
    parser.add_argument("--people", type=int, default=2)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument(
        "--repeat", type=int, default=1, help="learn the learning sequence this many times back to back"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument(
        "--opt-in",
        choices=("snn", "readout"),
        default=None,
        help="one part of the opt-in kernels only: the SNN's spike-driven kernels, or the direct "
        "readout (--set sparse_kernels=true sets both)",
    )
    parser.add_argument(
        "--perturb-phi",
        type=float,
        default=0.0,
        metavar="REL",
        help="multiply Phi at initialisation by 1 + REL * N(0, 1) (drawn from seed 1000 + the "
        "learner's seed): how far runs that differ at the rounding scale part",
    )
    parser.add_argument("--out", type=Path, default=None, help="JSON results (and montage PNGs beside it)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    from snn_cl.learn import ContinualDetector, InputSettings, learn_sequence, test_sequence

    learn, test, source = load_pair(args, not args.quiet)
    inputs = InputSettings(label_source=source, max_steps=args.max_steps)
    overrides = dict(kv.split("=", 1) for kv in args.set)
    overrides = {k: _parse_value(v) for k, v in overrides.items()}
    results = {"args": vars(args) | {"out": str(args.out)}, "variants": {}}
    for name in args.variants.split(","):
        cfg = {**VARIANTS[name], **overrides}
        det = ContinualDetector(**cfg)
        if args.opt_in == "snn":
            det.snn.sparse_kernels = True
        elif args.opt_in == "readout":
            det.readout.direct = True
        if args.perturb_phi:
            with torch.no_grad():
                g = torch.Generator().manual_seed(1000 + det.config.seed)
                det.snn.phi.mul_(1 + args.perturb_phi * torch.randn(det.snn.phi.shape, generator=g))
        t0 = time.perf_counter()
        summaries = []
        for _ in range(args.repeat):
            summaries.append(learn_sequence(det, learn, inputs, progress=not args.quiet))
        learned = det.checkpoint_state()
        res = test_sequence(det, test, inputs, progress=not args.quiet)
        figures = score(res)
        curves = figures.pop("curves")
        # the same learned weights tested with eq. norm2's statistics still adapting (issue: decide by measurement)
        det.load_checkpoint_state(learned)
        det.config.scaler_adapts_in_eval = True
        adapting = score(test_sequence(det, test, inputs, progress=False))
        det.config.scaler_adapts_in_eval = False
        figures["snn_peak_f1_scaler_adapting"] = adapting["snn_peak_f1"]
        figures["snn_inside_scaler_adapting"] = adapting["snn_inside"]
        figures["snn_outside_scaler_adapting"] = adapting["snn_outside"]
        s = summaries[-1]
        losses = [x for sm in summaries for x in sm.history["loss"]]
        n = max(1, len(losses) // 10)
        row = {
            "config": cfg,
            **figures,
            "loss_first_10pct": float(np.mean(losses[:n])) if losses else None,
            "loss_last_10pct": float(np.mean(losses[-n:])) if losses else None,
            "pruned_fraction": s.pruned_fraction,
            "psi_frozen_fraction": s.psi_frozen_fraction,
            "td_spike_rate": s.td_spike_rate,
            "coding_rate": s.coding_rate,
            "coding_rate_last_10pct": float(np.mean(s.history["coding"][-max(1, len(s.history["coding"]) // 10) :])),
            "phi_norm_start": summaries[0].phi_norm_start,
            "phi_norm_end": s.phi_norm_end,
            "learn_real_time_factor": float(np.mean([sm.real_time_factor for sm in summaries])),
            "test_real_time_factor": res.real_time_factor,
            "wall_s": time.perf_counter() - t0,
            "phi_norm_history": [float(x) for x in s.history.get("phi_norm", [])],
            "coding_rate_per_second": [
                float(np.mean(s.history["coding"][i : i + 200])) for i in range(0, len(s.history["coding"]), 200)
            ],
            "test_frames": len(res.boxes),
            "test_boxes": int(sum(len(b) for b in res.boxes)),
        }
        results["variants"][name] = row
        print(
            f"{name}: peak F1 SNN {row['snn_peak_f1']:.3f} vs density {row['density_peak_f1']:.3f}; attention in/out "
            f"{row['snn_inside']:.3f}/{row['snn_outside']:.3f} (density {row['density_inside']:.3f}/"
            f"{row['density_outside']:.3f}); adapting-scaler test F1 {row['snn_peak_f1_scaler_adapting']:.3f}; loss {row['loss_first_10pct']:.3f}->{row['loss_last_10pct']:.3f}; "
            f"pruned {row['pruned_fraction']:.2f}; u rate {row['td_spike_rate']:.4f}; |Phi| "
            f"{row['phi_norm_start']:.2f}->{row['phi_norm_end']:.2f}; coding {row['coding_rate']:.3f} "
            f"(last 10% {row['coding_rate_last_10pct']:.3f}); learn RTF {row['learn_real_time_factor']:.2f}",
            flush=True,
        )
        if args.out is not None:
            from snn_cl.eval.plots import attention_montage, plot_pr_curves

            args.out.parent.mkdir(parents=True, exist_ok=True)
            stem = args.out.with_suffix("")
            attention_montage(res.attention, res.boxes, Path(f"{stem}-{name}-montage.png"), events=res.event_frames)
            plot_pr_curves(
                curves, Path(f"{stem}-{name}-pr.png"), title=f"{name}: learn {args.learn} -> test {args.test}"
            )
            write_json(args.out, results, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
