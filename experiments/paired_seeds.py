"""Candidates against a baseline, paired by learner seed, from finished runs' ``metrics.json``.

``snn-cl collect`` pools runs by their stored settings; runs made by different versions of the
package can differ in settings that do not touch the learner (the reference they were scored
beside, say), so here each group is named on the command line instead::

    python experiments/paired_seeds.py --baseline 'results/2026-12-24-people-scale/*' \\
        --candidate 'lr 5e-5=results/2026-12-24-people-tuning-candidates/tune_people_lr5e-5_10*' \\
        [--reference 0.652] [--json out.json]

Each run contributes its seeds' 3-fold averaged peak F1 (``per_seed``); a candidate's seeds are
paired with the baseline's same seeds (seeds the baseline lacks are left out of the difference).
A run folder may also be given with a ``:k`` suffix that keeps only its runs whose overrides
contain ``k`` (e.g. ``...tune_people_lr5e-5/*:readout_input=rates_events``).
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

import numpy as np

from snn_cl.eval.stats import interval_text, mean_interval, paired_difference


def _overrides(run: Path) -> str:
    path = run / ".hydra" / "overrides.yaml"
    return path.read_text() if path.is_file() else ""


def seed_scores(pattern: str) -> dict[int, float]:
    """``{seed: 3-fold averaged peak F1}`` over the run folders ``pattern`` matches."""
    pattern, _, must = pattern.partition(":")
    runs = [Path(p) for p in sorted(glob.glob(pattern)) if (Path(p) / "metrics.json").is_file()]
    if not runs:
        raise SystemExit(f"error: no finished run (metrics.json) matches {pattern!r}")
    scores: dict[int, float] = {}
    for run in runs:
        if must and must not in _overrides(run):
            continue
        metrics = json.loads((run / "metrics.json").read_text())
        for row in metrics["per_seed"]:
            seed = int(row["seed"])
            if seed in scores:
                raise SystemExit(f"error: seed {seed} appears twice under {pattern!r} (second in {run})")
            scores[seed] = float(row["snn_peak_f1"])
    return scores


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", required=True, help="glob of the baseline's run folders")
    parser.add_argument(
        "--candidate", action="append", default=[], help="NAME=GLOB[,GLOB...] (repeatable)", metavar="NAME=GLOB"
    )
    parser.add_argument("--reference", type=float, default=None, help="the reference's score, subtracted too")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(argv)

    base = seed_scores(args.baseline)
    rows = [("baseline", base, None)]
    for spec in args.candidate:
        name, sep, globs = spec.partition("=")
        if not sep:
            raise SystemExit(f"error: --candidate {spec!r}: expected NAME=GLOB")
        scores: dict[int, float] = {}
        for pattern in globs.split(","):
            for seed, value in seed_scores(pattern).items():
                if seed in scores:
                    raise SystemExit(f"error: candidate {name!r}: seed {seed} appears twice")
                scores[seed] = value
        rows.append((name, scores, base))

    print("| configuration | seeds | 3-fold peak F1 | minus the baseline (paired) | minus the reference |")
    print("|---|---|---|---|---|")
    out = []
    for name, scores, against in rows:
        seeds = sorted(scores)
        values = np.array([scores[s] for s in seeds])
        row = {
            "name": name,
            "seeds": seeds,
            "values": values.round(4).tolist(),
            "mean": mean_interval(values).as_dict(),
        }
        diff_text = ""
        if against is not None:
            common = [s for s in seeds if s in against]
            if common:
                diff = paired_difference([scores[s] for s in common], [against[s] for s in common])
                row["minus_baseline"] = diff.as_dict()
                diff_text = interval_text(row["minus_baseline"]) + (
                    f" (n = {len(common)})" if len(common) != len(seeds) else ""
                )
        ref_text = ""
        if args.reference is not None:
            row["minus_reference"] = mean_interval(values - args.reference).as_dict()
            ref_text = interval_text(row["minus_reference"])
        if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[-1] + 1)):
            seed_text = f"{seeds[0]}-{seeds[-1]}"
        else:
            seed_text = ",".join(map(str, seeds))
        print(f"| {name} | {seed_text} | {interval_text(row['mean'])} | {diff_text} | {ref_text} |")
        out.append(row)
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
