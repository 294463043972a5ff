"""Rescore finished runs from their stored test maps with another post-processing, paired on their seeds.

A scoring option (``refine=events``: the attention multiplied by the event density of the same
window; ``refine=frame_max``: each frame's attention divided by its maximum; :mod:`snn_cl.eval.refine`)
needs neither learning nor testing again: every (seed, fold) of a
finished ``snn-cl-run`` folder has its ``test.npz``.  This rescores each with the run's own eval
settings and the option, and prints, per seed, the 3-fold peak F1 of the raw SNN, of the refined
maps and of the reference, with the paired differences over seeds (mean and 95 % Student-t
interval): refined - raw and refined - reference.  The raw SNN is always printed beside the option.

    python experiments/rescore.py RUN [RUN ...] --refine events [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from snn_cl.cli.arguments import FINISHED_RUNS_HELP, finished_run


def rescore(run: Path, refine: str) -> list[dict]:
    from dataclasses import replace

    from snn_cl.config import build_eval_settings
    from snn_cl.eval import average_curves, peak_f1
    from snn_cl.learn.protocol import load_test, refined_curve

    metrics = json.loads((run / "metrics.json").read_text())
    cfg = metrics["config"]
    settings = replace(build_eval_settings(cfg["eval"]), refine=refine)
    rows = []
    for seed_row in metrics["per_seed"]:
        seed = seed_row["seed"]
        curves = []
        for i in range(len(cfg["data"]["folds"])):
            result = load_test(run / f"seed{seed}" / f"fold{i}" / "test.npz")
            curves.append(refined_curve(result, settings))
        rows.append(
            {
                "run": str(run),
                "seed": seed,
                "refined": peak_f1(average_curves(curves)),
                "refined_per_fold": [peak_f1(c) for c in curves],
                "raw": seed_row["snn_peak_f1"],
                "density": seed_row["density_peak_f1"],
            }
        )
        print(
            f"{run} seed {seed}: refine={refine} {rows[-1]['refined']:.3f} "
            f"({' / '.join(f'{f:.3f}' for f in rows[-1]['refined_per_fold'])}), raw SNN {rows[-1]['raw']:.3f}, "
            f"reference {rows[-1]['density']:.3f}",
            flush=True,
        )
    return rows


def main(argv=None) -> int:
    from snn_cl.eval.refine import REFINEMENTS
    from snn_cl.eval.stats import interval_text, paired_difference

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=finished_run, help=FINISHED_RUNS_HELP)
    ap.add_argument("--refine", default="events", choices=REFINEMENTS)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    rows = [row for run in args.runs for row in rescore(run, args.refine)]
    seeds = [r["seed"] for r in rows]
    if len(set(seeds)) != len(seeds):
        print("rescore: a seed appears in two runs; pass runs of distinct seeds", file=sys.stderr)
        return 2
    vs_raw = paired_difference([r["refined"] for r in rows], [r["raw"] for r in rows]).as_dict()
    vs_ref = paired_difference([r["refined"] for r in rows], [r["density"] for r in rows]).as_dict()
    print(f"refined - raw SNN over {len(rows)} seeds: {interval_text(vs_raw)}")
    print(f"refined - reference over {len(rows)} seeds: {interval_text(vs_ref)}")
    if args.json:
        from snn_cl._atomic import atomic_path

        with atomic_path(args.json) as tmp:
            tmp.write_text(
                json.dumps(
                    {"refine": args.refine, "rows": rows, "refined_minus_raw": vs_raw, "refined_minus_density": vs_ref},
                    indent=1,
                )
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
