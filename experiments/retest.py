"""Re-test the learned weights of finished runs with other *test-time* settings, paired on their seeds.

A test-time choice (``scaler_adapts_in_eval``: do the scaler's statistics keep adapting on the test
sequence?) needs no new learning: each (seed, fold) of a finished ``snn-cl-run`` folder already has
its final ``checkpoint.pt``.  This loads every one, runs the fold's test sequence again with the
override, scores it with the run's own post-processing, and prints each seed's 3-fold peak F1 beside
the run's own, with the paired difference over seeds (mean and 95 % Student-t interval).

    python experiments/retest.py RUN [RUN ...] --set scaler_adapts_in_eval=true [--json out.json]

Only learner fields that act at test time may be set (``scaler_adapts_in_eval``); anything else
would need the learning run again.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from snn_cl._atomic import write_json
from snn_cl.cli.arguments import FINISHED_RUNS_HELP, finished_run

TEST_TIME_FIELDS = ("scaler_adapts_in_eval",)


def _parse(pairs) -> dict:
    out = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        if key not in TEST_TIME_FIELDS:
            raise SystemExit(f"--set {pair}: only test-time fields can be re-tested ({', '.join(TEST_TIME_FIELDS)})")
        out[key] = {"true": True, "false": False}.get(value.lower(), value)
    return out


def retest(run: Path, overrides: dict) -> list[dict]:
    from itertools import groupby

    from snn_cl.app import stored_folds
    from snn_cl.config import build_eval_settings
    from snn_cl.eval import average_curves, peak_f1, pr_curve
    from snn_cl.learn.loop import test_sequence

    metrics = json.loads((run / "metrics.json").read_text())
    settings = build_eval_settings(metrics["config"]["eval"])
    stored = {seed_row["seed"]: seed_row for seed_row in metrics["per_seed"]}
    rows = []
    for seed, rebuilt_folds in groupby(stored_folds(run, metrics, **overrides), key=lambda rebuilt: rebuilt.seed):
        curves = []
        for rebuilt in rebuilt_folds:
            result = test_sequence(rebuilt.detector, rebuilt.sequence, rebuilt.inputs, progress=False)
            curves.append(pr_curve(list(result.attention), result.boxes, **settings.pr_kwargs()))
        rows.append(
            {
                "run": str(run),
                "seed": seed,
                "stored": stored[seed]["snn_peak_f1"],
                "retested": peak_f1(average_curves(curves)),
                "retested_per_fold": [peak_f1(c) for c in curves],
                "stored_per_fold": stored[seed]["snn_peak_f1_per_fold"],
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=finished_run, help=FINISHED_RUNS_HELP)
    parser.add_argument("--set", dest="pairs", action="append", default=[], help="field=value (test-time fields)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    overrides = _parse(args.pairs)
    if not overrides:
        parser.error("give at least one --set field=value")
    from snn_cl.eval.stats import paired_difference

    rows = [row for run in args.runs for row in retest(run, overrides)]
    diff = paired_difference([r["retested"] for r in rows], [r["stored"] for r in rows])
    print(f"re-tested with {overrides} minus as run, over {diff.n} seeds: {diff.text()}")
    if args.json:
        write_json(args.json, {"overrides": overrides, "rows": rows, "difference": diff.as_dict()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
