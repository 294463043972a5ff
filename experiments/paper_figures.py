"""The paper's experiment figures from a finished (or partly finished) sweep, with 95 % intervals.

One command per experiment of ``configs/experiment/`` (run first with ``snn-cl-run +experiment=<name>``):

    python experiments/paper_figures.py gamma multirun/gamma          # peak F1 against gamma (Fig. choosegamma)
    python experiments/paper_figures.py lambdas multirun/lambdas      # peak F1 against lambda_u (pairs)
    python experiments/paper_figures.py stdp_sign multirun/stdp_sign  # negative vs positive STDP
    python experiments/paper_figures.py cnn multirun/cnn              # SNN vs CNN-RGB vs CNN-DVS (Fig. comparefin)

Each pools the folder's seeds per configuration by the runs' stored settings
(:func:`snn_cl.eval.collect.collect_sweep` with :func:`snn_cl.config.result_configuration`, so the
runs of the paper's default point that another sweep already made pool in: gather them into one
folder with ``experiments/gather_results.py``; the collector also
writes ``sweep.md`` / ``sweep.csv`` / ``sweep_pr.png`` there) and draws into the sweep folder
``<name>.png``: the seed-mean 3-fold peak F1 of each setting with its 95 % Student-t interval and the
event-density reference's, against the swept value (gamma, lambda_u) or per setting (STDP sign,
detector); the seed-mean PR curves of every setting with their bands are the collector's
``sweep_pr.png`` (for ``cnn``, the paper's ``comparefin``).
It prints the table and the paired differences against the paper's reference setting (gamma = 0.5;
(lambda_u, lambda_s) = (0, 1); negative STDP; the SNN).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXPERIMENTS = {
    # name: (the stored setting that varies, how its value reads as a number or label, the paper's
    # reference, the settings every point of the experiment holds)
    "gamma": (
        "learner.gamma",
        float,
        "learner.gamma=0.5",
        ("learner.lambda_u=0.0", "learner.lambda_s=1.0", "learner.unsupervised=negative", "detector=snn"),
    ),
    "lambdas": (
        "learner.lambda_u",
        float,
        "learner.lambda_u=0.0",
        ("learner.gamma=0.5", "learner.unsupervised=negative", "detector=snn"),
    ),
    "stdp_sign": (
        "learner.unsupervised",
        str,
        "learner.unsupervised=negative",
        ("learner.gamma=0.5", "learner.lambda_u=0.2", "learner.lambda_s=0.8", "detector=snn"),
    ),
    "cnn": ("detector", str, "detector=snn", ()),
}


def _value(overrides: str, key: str) -> str | None:
    for item in overrides.split():
        name, _, value = item.partition("=")
        if name == key:
            return value
    return None


def experiment_points(name: str, rows: list, with_reference: bool = False) -> list:
    """The rows of a collected folder that are points of experiment ``name``, as ``(number or label,
    value, row)`` sorted by the swept value: rows holding every setting the experiment fixes (so the
    paper's default runs, pooled into the same folder, are the (0.2, 0.8) point of ``lambdas`` and
    not a second gamma = 0.5 point of ``gamma``).  ``with_reference``: only the reference setting's."""
    key, reading, reference, fixed = EXPERIMENTS[name]
    points = []
    for row in rows:
        settings = set(row["overrides"].split()) | set(row["_common"])
        if not settings.issuperset(fixed) or (with_reference and reference not in settings):
            continue
        value = _value(" ".join(sorted(settings)), key)
        if value is not None:
            points.append((reading(value), value, row))
    return sorted(points, key=lambda p: p[0])


def figure(name: str, folder: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from snn_cl._atomic import atomic_path
    from snn_cl.config import result_configuration
    from snn_cl.eval.collect import collect_sweep
    from snn_cl.eval.stats import interval_text

    key, reading, reference, fixed = EXPERIMENTS[name]
    rows = collect_sweep(folder, configuration=result_configuration)["rows"]
    baseline = " ".join((reference, *fixed))
    if len(experiment_points(name, rows, with_reference=True)) == 1:
        rows = collect_sweep(folder, baseline=baseline, configuration=result_configuration)["rows"]
    points = experiment_points(name, rows)
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    xs = list(range(len(points))) if reading is str else [p[0] for p in points]
    for what, colour, offset in (("snn", "C0", 0.0), ("density", "C7", 0.02 if reading is not str else 0.1)):
        means = [p[2][what]["mean"] for p in points]
        low = [
            p[2][what]["mean"] - (p[2][what]["ci_low"] if p[2][what]["ci_low"] is not None else p[2][what]["mean"])
            for p in points
        ]
        high = [
            (p[2][what]["ci_high"] if p[2][what]["ci_high"] is not None else p[2][what]["mean"]) - p[2][what]["mean"]
            for p in points
        ]
        label = "detector under test" if what == "snn" else "event-density reference"
        ax.errorbar(
            [x + offset for x in xs],
            means,
            yerr=[low, high],
            fmt="o-" if reading is not str else "o",
            color=colour,
            capsize=3,
            label=label,
        )
    if reading is str:
        ax.set_xticks(xs, [p[1] for p in points])
    ax.set_xlabel(key)
    ax.set_ylabel("3-fold peak F1 (seed mean, 95 % CI)")
    ax.set_title(f"{name}: {folder}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = folder / f"{name}.png"
    with atomic_path(out, ".tmp.png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
    for _, value, row in points:
        extra = (
            f", minus {reference} (paired, n = {row['snn_minus_baseline'].get('n', '?')}): "
            f"{interval_text(row['snn_minus_baseline'])}"
            if "snn_minus_baseline" in row
            else ""
        )
        print(
            f"{key}={value}: {interval_text(row['snn'])} over seeds {row['seeds']}; reference "
            f"{interval_text(row['density'])}; minus reference {interval_text(row['difference'])}{extra}"
        )
    false_alarms = false_alarm_figures(points, reference)
    for value, line in false_alarms["lines"]:
        print(f"{key}={value}: {line}")
    print(f"figure: {out}")
    return {"figure": out, "points": [(value, row) for _, value, row in points], "false_alarms": false_alarms}


#: the recall at which precisions are compared: one that every SNN setting measured so far reaches
#: (the default's 3-fold curve peaks near recall 0.35)
RECALL_FOR_PRECISION = 0.25


def false_alarm_figures(points, reference: str, recall: float = RECALL_FOR_PRECISION) -> dict:
    """Per point, over its seeds (mean [95 % interval]): the false alarms of the 3-fold averaged curve at
    its peak-F1 threshold (detections matching no box, summed over the three test sequences) and the
    interpolated precision at ``recall`` (false alarms at an equal share of people found); with the
    paired differences against the reference point's seeds (the paper: positive STDP gives "more
    false alarms")."""
    from snn_cl.eval.metrics import precision_at_recall
    from snn_cl.eval.stats import interval_text, mean_interval, paired_difference

    def per_seed(row):
        curves = dict(zip(row["seeds"], row["_curves"][0]))
        return (
            {s: float(c.fp[c.peak_index]) for s, c in curves.items()},
            {s: precision_at_recall(c, recall) for s, c in curves.items()},
        )

    figures = {value: per_seed(row) for _, value, row in points}
    reference_value = reference.partition("=")[2]
    base = next((figures[value] for _, value, _ in points if value == reference_value), None)
    lines = []
    for value, (fp, precision) in figures.items():
        line = (
            f"false alarms at the peak {interval_text(mean_interval(list(fp.values())).as_dict(), 1)}, "
            f"precision at recall {recall} {interval_text(mean_interval(list(precision.values())).as_dict())}"
        )
        if base is not None and value != reference_value:
            shared = sorted(set(fp) & set(base[0]))
            if len(shared) > 1:
                d_fp = paired_difference([fp[s] for s in shared], [base[0][s] for s in shared]).as_dict()
                d_p = paired_difference([precision[s] for s in shared], [base[1][s] for s in shared]).as_dict()
                line += (
                    f"; minus {reference} (paired, n = {len(shared)}): false alarms {interval_text(d_fp, 1)}, "
                    f"precision {interval_text(d_p)}"
                )
        lines.append((value, line))
    return {"per_seed": figures, "lines": lines, "recall": recall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("experiment", choices=sorted(EXPERIMENTS))
    ap.add_argument("folder", type=Path)
    args = ap.parse_args(argv)
    try:
        figure(args.experiment, args.folder)
    except (FileNotFoundError, ValueError) as exc:
        print(f"paper_figures: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
