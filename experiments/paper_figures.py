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

import numpy as np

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
    learning = learning_figures(folder, points)
    for value, line in learning["lines"]:
        print(f"{key}={value}: {line}")
    print(f"figure: {out}")
    return {
        "figure": out,
        "points": [(value, row) for _, value, row in points],
        "false_alarms": false_alarms,
        "learning": learning,
    }


#: what a learning pass ends with (``metrics.json``'s ``runs[*].learn_stats``), per seed the mean over folds
LEARNING_FIGURES = ("phi_norm_end", "coding_rate", "td_spike_rate", "pruned_fraction")


def learning_figures(folder: Path, points) -> dict:
    """Per point, over its seeds: the learning passes' end figures (|Φ| at the end of the pass — it
    starts at the initialisation's norm —, the coding layer's spike rate, the TD synapse's, the share
    of steps θ_th pruned), each the mean over a seed's folds (a CNN point has none), and the point's
    wall time (``metrics.json``'s ``wall_s``, summed over its runs: what the point cost)."""
    import json

    from snn_cl.eval.stats import interval_text, mean_interval

    figures, lines, wall = {}, [], {}
    for _, value, row in points:
        per_seed: dict[int, dict[str, list]] = {}
        wall[value] = 0.0
        for run in row["runs"]:
            metrics = json.loads((Path(folder) / run / "metrics.json").read_text())
            wall[value] += float(metrics.get("wall_s") or 0.0)
            for fold_run in metrics["runs"]:
                stats = fold_run.get("learn_stats") or {}
                for name in LEARNING_FIGURES:
                    if isinstance(stats.get(name), (int, float)):
                        per_seed.setdefault(fold_run["seed"], {}).setdefault(name, []).append(float(stats[name]))
        if not per_seed:
            continue
        figures[value] = {s: {k: float(np.mean(v)) for k, v in f.items()} for s, f in per_seed.items()}
        parts = []
        for name in LEARNING_FIGURES:
            values = [f[name] for f in figures[value].values() if name in f]
            if len(values) > 1:
                parts.append(f"{name} {interval_text(mean_interval(values).as_dict())}")
        lines.append((value, "learning passes: " + ", ".join(parts)))
    for _, value, row in points:
        n = len(row["seeds"])
        lines.append(
            (value, f"wall time: {wall[value] / 3600:.2f} h for {n} seeds ({wall[value] / 60 / n:.1f} min per seed)")
        )
    return {"per_seed": figures, "lines": lines, "wall_s": wall}


#: the recalls at which precisions are compared: below the default's peak (recall 0.29-0.40 on its
#: seeds' 3-fold curves, which is also nearly the most it reaches at any threshold: 0.29-0.42) and at
#: it (the paper says negative STDP gives "less false alarms at higher recalls")
RECALLS_FOR_PRECISION = (0.25, 0.35)


def false_alarm_figures(points, reference: str, recalls=RECALLS_FOR_PRECISION) -> dict:
    """Per point, over its seeds (mean [95 % interval]): the false alarms of the 3-fold averaged curve at
    its peak-F1 threshold (detections matching no box, summed over the three test sequences) and the
    interpolated precision at each of ``recalls`` (false alarms at an equal share of people found), and
    the recall ceiling (the highest recall at any threshold);
    with the paired differences against the reference point's seeds (the paper: positive STDP gives
    lower performance "due to an increase in false alarms")."""
    from snn_cl.eval.metrics import precision_at_recall
    from snn_cl.eval.stats import interval_text, mean_interval, paired_difference

    names = ["false alarms at the peak", "recall ceiling", *(f"precision at recall {r}" for r in recalls)]

    def per_seed(row):
        curves = dict(zip(row["seeds"], row["_curves"][0]))
        figures = {
            names[0]: {s: float(c.fp[c.peak_index]) for s, c in curves.items()},
            # the most people any threshold finds: a peak F1 at it is bounded by 2R / (1 + R)
            names[1]: {s: float(c.recall.max()) for s, c in curves.items()},
        }
        for name, r in zip(names[2:], recalls):
            figures[name] = {s: precision_at_recall(c, r) for s, c in curves.items()}
        return figures

    def text(values, digits):
        finite = [v for v in values if np.isfinite(v)]
        if len(finite) < 2:
            return f"not reached ({len(finite)} of {len(values)} seeds)"
        out = interval_text(mean_interval(finite).as_dict(), digits)
        return out if len(finite) == len(values) else f"{out} ({len(finite)} of {len(values)} seeds reach it)"

    figures = {value: per_seed(row) for _, value, row in points}
    reference_value = reference.partition("=")[2]
    base = figures.get(reference_value)
    digits = {names[0]: 1}
    lines = []
    for value, per in figures.items():
        line = ", ".join(f"{n} {text(list(per[n].values()), digits.get(n, 3))}" for n in names)
        if value != reference_value and base is not None:
            differences = []
            for n in names:
                shared = [s for s in sorted(set(per[n]) & set(base[n])) if np.isfinite(per[n][s] + base[n][s])]
                if len(shared) > 1:
                    d = paired_difference([per[n][s] for s in shared], [base[n][s] for s in shared]).as_dict()
                    differences.append(f"{n} {interval_text(d, digits.get(n, 3))} (n = {len(shared)})")
            if differences:
                line += f"; minus {reference}, paired: " + ", ".join(differences)
        lines.append((value, line))
    return {"per_seed": figures, "lines": lines, "recalls": tuple(recalls)}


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
