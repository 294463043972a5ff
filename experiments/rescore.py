"""Rescore finished runs from their stored test maps with another post-processing, paired on their seeds.

A scoring option (``refine=events``: the attention multiplied by the event density of the same
window; ``refine=frame_max``: each frame's attention divided by its maximum; :mod:`snn_cl.eval.refine`)
needs neither learning nor testing again: every (seed, fold) of a
finished ``snn-cl-run`` folder has its ``test.npz``.  This rescores each with the run's own eval
settings and the option, and prints, per seed, the 3-fold peak F1 of the raw SNN, of the refined
maps and of the reference, with the paired differences over seeds (mean and 95 % Student-t
interval): refined - raw and refined - reference.  The raw SNN is always printed beside the option.

    python experiments/rescore.py RUN [RUN ...] --refine events [--json out.json]
    python experiments/rescore.py RUN [RUN ...] --refine none --detector peaks --peak-radius 10 --reference box:7x22
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from snn_cl.cli.arguments import FINISHED_RUNS_HELP, finished_run


def rescore(run: Path, refine: str, changes: dict | None = None) -> list[dict]:
    """Each seed of ``run`` rescored with ``refine`` and the eval ``changes`` (e.g. ``detector``,
    ``peak_radius``, ``reference``): the SNN's maps so scored, and the reference under the same rule."""
    from dataclasses import replace

    from snn_cl.config import build_eval_settings
    from snn_cl.eval import average_curves, peak_f1
    from snn_cl.learn.protocol import load_test, reference_curves, refined_curve

    metrics = json.loads((run / "metrics.json").read_text())
    cfg = metrics["config"]
    settings = replace(build_eval_settings(cfg["eval"]), refine=refine, **(changes or {}))
    only_reference = replace(settings, references=(settings.reference,))
    rows, references = [], {}
    for seed_row in metrics["per_seed"]:
        seed = seed_row["seed"]
        curves, strong = [], []
        for i in range(len(cfg["data"]["folds"])):
            result = load_test(run / f"seed{seed}" / f"fold{i}" / "test.npz")
            curves.append(refined_curve(result, settings))
            if i not in references:  # it learns nothing: the same for every seed of the run
                references[i] = reference_curves(result, only_reference)[settings.reference]
            strong.append(references[i])
        rows.append(
            {
                "run": str(run),
                "seed": seed,
                "refined": peak_f1(average_curves(curves)),
                "refined_per_fold": [peak_f1(c) for c in curves],
                "raw": seed_row["snn_peak_f1"],
                "density": seed_row["density_peak_f1"],
                "reference": settings.reference,
                "reference_peak_f1": peak_f1(average_curves(strong)),
            }
        )
        print(
            f"{run} seed {seed}: refine={refine} {rows[-1]['refined']:.3f} "
            f"({' / '.join(f'{f:.3f}' for f in rows[-1]['refined_per_fold'])}), stored SNN {rows[-1]['raw']:.3f}, "
            f"reference {settings.reference} {rows[-1]['reference_peak_f1']:.3f} (same scoring)",
            flush=True,
        )
    return rows


def main(argv=None) -> int:
    from snn_cl.eval.refine import REFINEMENTS
    from snn_cl.eval.stats import interval_text, paired_difference

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=finished_run, help=FINISHED_RUNS_HELP)
    ap.add_argument(
        "--refine", default="events", choices=REFINEMENTS, help="the refinement (none: the maps as they are)"
    )
    ap.add_argument(
        "--detector", default=None, choices=("dbscan", "peaks"), help="post-processing (default: the run's)"
    )
    ap.add_argument("--peak-radius", type=float, default=None, help="with --detector peaks: the radius in pixels")
    ap.add_argument("--reference", default=None, help="the reference spec scored beside it (default: the run's)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows and differences here")
    args = ap.parse_args(argv)
    changes = {
        k: v
        for k, v in (("detector", args.detector), ("peak_radius", args.peak_radius), ("reference", args.reference))
        if v is not None
    }
    rows = [row for run in args.runs for row in rescore(run, args.refine, changes)]
    seeds = [r["seed"] for r in rows]
    if len(set(seeds)) != len(seeds):
        print("rescore: a seed appears in two runs; pass runs of distinct seeds", file=sys.stderr)
        return 2
    vs_raw = paired_difference([r["refined"] for r in rows], [r["raw"] for r in rows]).as_dict()
    vs_ref = paired_difference([r["refined"] for r in rows], [r["density"] for r in rows]).as_dict()
    vs_strong = paired_difference([r["refined"] for r in rows], [r["reference_peak_f1"] for r in rows]).as_dict()
    print(f"rescored - stored SNN over {len(rows)} seeds: {interval_text(vs_raw)}")
    print(f"rescored - event density (stored scoring) over {len(rows)} seeds: {interval_text(vs_ref)}")
    print(
        f"rescored - reference {rows[0]['reference']} (same scoring) over {len(rows)} seeds: {interval_text(vs_strong)}"
    )
    if args.json:
        from snn_cl._atomic import atomic_path

        with atomic_path(args.json) as tmp:
            tmp.write_text(
                json.dumps(
                    {
                        "refine": args.refine,
                        "changes": changes,
                        "rows": rows,
                        "refined_minus_raw": vs_raw,
                        "refined_minus_density": vs_ref,
                        "refined_minus_reference": vs_strong,
                    },
                    indent=1,
                )
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
