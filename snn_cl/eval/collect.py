"""Collect a Hydra sweep folder into one table (CSV and Markdown) and one PR plot, seeds pooled.

A multirun (``snn-cl-run -m learner.gamma=0,0.5,1,2 'seeds=[0],[1],[2]'``) writes one folder per
run, each holding the run's ``metrics.json`` (with one row per seed it ran) and Hydra's
``.hydra/overrides.yaml``.  :func:`collect_sweep` groups the runs by configuration, i.e. by their
overrides less ``seeds=...`` (a run of several seeds and several runs of one seed each pool alike),
and writes into the sweep folder:

* ``sweep.csv`` and ``sweep.md`` — one row per configuration: the overrides that differ between
  configurations, the seeds, the mean 3-fold peak F1 of the SNN and of its own event-density
  reference with 95 % Student-t intervals over seeds, the paired difference SNN - reference with its
  interval, and the per-fold means;
* ``sweep_pr.png`` — each configuration's seed-mean averaged SNN curve with its band, and each
  configuration's own reference.

The tables' ``snn_*`` columns are the contender's scores, whichever it is (the SNN, a CNN: a run's
``detector``; :func:`snn_cl.eval.registry.contender_key` reads the key prefix of new and old
files alike).  A metric registered beside the peak F1 (:mod:`snn_cl.eval.registry`) that every run
of a configuration holds adds three columns: ``snn_<metric>``, ``density_<metric>`` and
``snn_minus_density_<metric>`` (paired on the seeds).

``sweep.md`` also holds a second table, on the folds' own curves: the mean of each seed's fold peaks
(each fold at its own best threshold) and what the averaged curve's single threshold costs against it
(``averaging_cost``, the mean of the fold peaks minus the 3-fold peak, per seed), because a setting
can raise every acquisition's peak and still not the averaged curve's when the folds peak at
different thresholds (docs/lab/decisions.md, "Tuning split").

A seed that two runs of one configuration both hold is refused (which of the two would count?).
With ``baseline`` (``--baseline "learner.label_rule=centre"``, the overrides as the table shows them,
or ``defaults``) every configuration is also compared with that one: the paired difference of the
3-fold peak F1 over the seeds both ran, with its interval (``snn_minus_baseline``), and
``sweep_vs_baseline.png`` draws those differences, seed by seed, one row per configuration; the
second table then also pairs each fold's own peak (``folds_minus_baseline``) and the mean of the
fold peaks (``fold_mean_minus_baseline``) with the baseline's on the same seeds.

Command line: ``snn-cl collect MULTIRUN_DIR`` (:mod:`snn_cl.cli.collect`).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from snn_cl._atomic import atomic_path
from snn_cl._optional import require
from snn_cl.eval.registry import HEADLINE, contender_key
from snn_cl.eval.stats import interval_text, mean_interval, paired_difference, snn_vs_reference

__all__ = ["SweepRow", "collect_sweep", "override_configuration", "read_sweep", "setting_text"]


class SweepRow(dict):
    """One configuration: ``overrides`` (text), ``seeds``, ``runs`` (folders), the summaries
    ``snn``, ``density``, ``difference``, ``fold_mean`` (the mean of each seed's fold peaks) and
    ``averaging_cost`` (that minus the 3-fold peak; mean, ci_low, ci_high, ...), per-fold means,
    ``_per_seed_snn`` / ``_per_seed_folds`` (seed -> 3-fold peak / fold peaks) and ``_curves``
    (per-seed averaged SNN and reference curves)."""


def _table_view(row: dict, key: str) -> dict:
    """A per-seed row with its contender's scores (``<key>_*``) under the table's names (``snn_*``:
    the tables' columns name the contender's scores so, whichever contender it is)."""
    if key == "snn":
        return row
    view = dict(row)
    view.update({f"snn_{k[len(key) + 1 :]}": v for k, v in row.items() if k.startswith(f"{key}_")})
    return view


def _extra_metrics(rows) -> list[str]:
    """The metrics beside the peak F1 that some configuration holds, in first-seen order."""
    return list(dict.fromkeys(m for r in rows for m in r.get("by_metric", {})))


def _overrides(run_dir: Path) -> list[str]:
    file = run_dir / ".hydra" / "overrides.yaml"
    if not file.is_file():
        return []
    yaml = require("yaml", "snn-cl collect (snn_cl.eval.collect)")

    values = yaml.safe_load(file.read_text()) or []
    return [str(v) for v in values]


def _read_run(metrics_file: Path) -> dict:
    try:
        metrics = json.loads(metrics_file.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{metrics_file}: not valid JSON ({exc})") from exc
    for key in ("per_seed", "runs", "folds"):
        if key not in metrics:
            raise ValueError(
                f"{metrics_file}: not an snn-cl-run metrics file with seeds (no {key!r}); "
                "files written before seeds were part of the protocol cannot be pooled"
            )
    return metrics


def override_configuration(metrics: dict, run_dir: Path) -> dict[str, str]:
    """A run's configuration as its Hydra overrides less ``seeds=...`` (``{key: value}``): runs
    pool when they were launched with the same overrides, in any order and in any spelling of the
    same value (``true`` / ``True``, ``2.25e-5`` / ``2.25e-05``: Hydra's override parser reads each
    value, which is then written as ``result_configuration`` writes a stored setting: :func:`setting_text`)."""
    OverridesParser = require(
        "hydra.core.override_parser.overrides_parser", "snn-cl collect (snn_cl.eval.collect)"
    ).OverridesParser

    items = {}
    for override in OverridesParser.create().parse_overrides(_overrides(run_dir)):
        key = override.get_key_element()
        if key != "seeds":
            items[key] = setting_text(override.value())
    return items


def setting_text(value) -> str:
    """A setting's value as a configuration's text: lists and dicts as sorted JSON, None as ``null``."""
    if isinstance(value, (list, dict, tuple)):
        return json.dumps(value, sort_keys=True)
    return "null" if value is None else str(value)


def read_sweep(folder, configuration=None) -> list[SweepRow]:
    """The configurations of a sweep folder (runs = sub-folders with a ``metrics.json``), seeds pooled.

    ``configuration(metrics, run_dir) -> {key: value}`` says what configuration a run is (default
    :func:`override_configuration`; the command line passes
    :func:`snn_cl.config.result_configuration`, the stored config's values, so that runs launched
    with other overrides but the same settings pool); a row's ``overrides`` are its ``key=value``
    items that not every configuration shares, ``_common`` the shared ones.
    """
    from snn_cl.eval.metrics import PRCurve, average_curves

    folder = Path(folder)
    configuration = configuration or override_configuration
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such sweep folder")
    groups: dict[tuple, dict] = {}
    for metrics_file in sorted(folder.glob("*/metrics.json"), key=lambda p: (len(p.parent.name), p.parent.name)):
        metrics = _read_run(metrics_file)
        # the same settings given in another order are the same configuration
        overrides = tuple(sorted(f"{k}={v}" for k, v in configuration(metrics, metrics_file.parent).items()))
        group = groups.setdefault(overrides, {"runs": [], "seeds": {}, "n_folds": len(metrics["folds"])})
        group["runs"].append(metrics_file.parent.name)
        group.setdefault("metric_names", []).append(metrics.get("metric_names", [HEADLINE]))
        key = contender_key(metrics)  # "snn" for files of every contender before they had their own keys
        by_seed_fold = {(r["seed"], r["fold"]): r for r in metrics["runs"]}
        for row in metrics["per_seed"]:
            row = _table_view(row, key)
            seed = row["seed"]
            if seed in group["seeds"]:
                raise ValueError(
                    f"{folder}: seed {seed} of the configuration {' '.join(overrides) or 'defaults'} "
                    f"is in two runs ({group['seeds'][seed]['run']} and {metrics_file.parent.name})"
                )

            def curves(kind, seed=seed, key=key):
                kind = f"{key}_curve" if kind == "snn_curve" else kind
                return [
                    PRCurve(**{k: np.asarray(v) for k, v in by_seed_fold[(seed, i)][kind].items()})
                    for i in range(len(metrics["folds"]))
                ]

            group["seeds"][seed] = {
                "run": metrics_file.parent.name,
                "row": row,
                "snn_curve": average_curves(curves("snn_curve")),
                "density_curve": average_curves(curves("density_curve")),
            }
    if not groups:
        raise ValueError(f"{folder}: no run folder with a metrics.json (is it a finished snn-cl-run -m sweep?)")
    common = set.intersection(*(set(k) for k in groups))
    # a row's label: its settings whose value varies between the configurations that have them (a
    # setting only some have, with one value, e.g. a CNN's epochs beside SNN runs, says nothing)
    values: dict[str, set] = {}
    for overrides in groups:
        for item in overrides:
            key, _, value = item.partition("=")
            values.setdefault(key, set()).add(value)
    varying = {key for key, seen in values.items() if len(seen) > 1}
    labels = {o: " ".join(i for i in o if i not in common and i.partition("=")[0] in varying) for o in groups}
    if len(set(labels.values())) < len(labels):  # configurations told apart only by a setting's presence
        labels = {o: " ".join(i for i in o if i not in common) for o in groups}
    rows = []
    for overrides, group in groups.items():
        seeds = sorted(group["seeds"])
        per = [group["seeds"][s]["row"] for s in seeds]
        snn, ref = [r["snn_peak_f1"] for r in per], [r["density_peak_f1"] for r in per]
        row = SweepRow(
            overrides=labels[overrides],
            seeds=seeds,
            runs=group["runs"],
            **snn_vs_reference(snn, ref),
        )
        if all("reference_peak_f1" in r for r in per):  # runs scored since the references were added
            strong = [r["reference_peak_f1"] for r in per]
            row["reference"] = mean_interval(strong).as_dict()
            row["reference"]["spec"] = ", ".join(sorted({str(r.get("reference", "?")) for r in per}))
            row["minus_reference"] = paired_difference(snn, strong).as_dict()
        folds = [list(map(float, r["snn_peak_f1_per_fold"])) for r in per]
        for i in range(group["n_folds"]):
            row[f"snn_fold{i}"] = float(np.mean([f[i] for f in folds]))
            row[f"density_fold{i}"] = float(np.mean([r["density_peak_f1_per_fold"][i] for r in per]))
        # the other metrics every run of the configuration holds (snn_cl.eval.registry)
        extra = [m for m in dict.fromkeys(sum(group["metric_names"], [])) if m != HEADLINE]
        for name in (m for m in extra if all(m in names for names in group["metric_names"])):
            own, density = [r[f"snn_{name}"] for r in per], [r[f"density_{name}"] for r in per]
            row.setdefault("by_metric", {})[name] = snn_vs_reference(own, density)
        fold_means = [float(np.mean(f)) for f in folds]
        row["fold_mean"] = mean_interval(fold_means).as_dict()
        row["averaging_cost"] = paired_difference(fold_means, snn).as_dict()
        row["_common"] = sorted(common)
        row["_per_seed_snn"] = dict(zip(seeds, snn))
        row["_per_seed_folds"] = dict(zip(seeds, folds))
        row["_curves"] = (
            [group["seeds"][s]["snn_curve"] for s in seeds],
            [group["seeds"][s]["density_curve"] for s in seeds],
        )
        rows.append(row)
    return rows


def _interval(summary: dict) -> str:
    return interval_text(summary, 4)


def compare_with(rows, baseline: str) -> SweepRow:
    """Add ``snn_minus_baseline``, ``folds_minus_baseline`` (one per fold) and
    ``fold_mean_minus_baseline`` (paired over the seeds both hold) to every row; return the
    baseline's row."""
    names = {r["overrides"] or "defaults": r for r in rows}
    if baseline in names:
        chosen = names[baseline]
    else:
        # "key=value ..." naming settings the baseline has (of its own or shared): the one row holding them all
        wanted = set(baseline.split())
        matches = [r for r in rows if wanted <= set(r["overrides"].split()) | set(r["_common"])]
        if len(matches) != 1:
            raise ValueError(
                f"baseline {baseline!r} is {'none' if not matches else 'more than one'} of the configurations: "
                f"{sorted(r['overrides'] or 'defaults' for r in (matches or rows))}"
            )
        chosen = matches[0]
    base = chosen["_per_seed_snn"]
    for row in rows:
        shared = sorted(set(row["_per_seed_snn"]) & set(base))
        if shared:
            row["snn_minus_baseline"] = paired_difference(
                [row["_per_seed_snn"][s] for s in shared], [base[s] for s in shared]
            ).as_dict()
            row["snn_minus_baseline"]["seeds"] = shared
            mine, theirs = row["_per_seed_folds"], chosen["_per_seed_folds"]
            if len(mine[shared[0]]) == len(theirs[shared[0]]):  # folds pair only on the same protocol
                row["folds_minus_baseline"] = [
                    paired_difference([mine[s][i] for s in shared], [theirs[s][i] for s in shared]).as_dict()
                    for i in range(len(mine[shared[0]]))
                ]
                row["fold_mean_minus_baseline"] = paired_difference(
                    [np.mean(mine[s]) for s in shared], [np.mean(theirs[s]) for s in shared]
                ).as_dict()
    return chosen


def _fold_columns(rows) -> list[str]:
    return [k for k in rows[0] if k.startswith(("snn_fold", "density_fold"))]


def _cells(row: SweepRow) -> dict:
    out = {
        "overrides": row["overrides"] or "defaults",
        "n_seeds": str(len(row["seeds"])),
        "snn_peak_f1": _interval(row["snn"]),
        "density_peak_f1": _interval(row["density"]),
        "snn_minus_density": _interval(row["difference"]),
    }
    if "reference" in row:
        out["reference_peak_f1"] = f"{_interval(row['reference'])} ({row['reference']['spec']})"
        out["snn_minus_reference"] = _interval(row["minus_reference"])
    for name, summary in row.get("by_metric", {}).items():
        out[f"snn_{name}"] = _interval(summary["snn"])
        out[f"density_{name}"] = _interval(summary["density"])
        out[f"snn_minus_density_{name}"] = _interval(summary["difference"])
    out.update({k: f"{v:.4f}" for k, v in row.items() if k.startswith(("snn_fold", "density_fold"))})
    if "snn_minus_baseline" in row:
        out["snn_minus_baseline"] = f"{_interval(row['snn_minus_baseline'])} (n = {row['snn_minus_baseline']['n']})"
    return out


def _n_folds(rows) -> int:
    return max(len(next(iter(r["_per_seed_folds"].values()))) for r in rows)


def curve_name(n_folds: int) -> str:
    """What the sweep's peak F1 is the peak of: ``3-fold averaged curve``, or ``one fold's curve``."""
    return f"{n_folds}-fold averaged curve" if n_folds > 1 else "one fold's curve (a single fold: nothing averaged)"


def _fold_table(rows, baseline: str | None) -> list[str]:
    """The second table of ``sweep.md``: the folds' own peaks, and with a baseline their paired differences."""
    n_folds = _n_folds(rows)
    cols = ["overrides", "n_seeds", "mean_of_fold_peaks", "averaging_cost"]
    if baseline is not None:
        cols += [f"fold{i}_minus_baseline" for i in range(n_folds)] + ["fold_mean_minus_baseline"]
    lines = [
        "",
        "Each fold's own curve (each at its own best threshold): the mean over folds of the fold peaks, "
        "and what the averaged curve's single threshold costs against it (mean of the fold peaks - "
        f"{n_folds}-fold peak, per seed)"
        + (
            "; minus baseline: each fold's peak and their mean, paired on the seeds shared with the baseline"
            if baseline is not None
            else ""
        )
        + ".",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for row in sorted(rows, key=lambda r: -r["fold_mean"]["mean"]):
        cells = {
            "overrides": row["overrides"] or "defaults",
            "n_seeds": str(len(row["seeds"])),
            "mean_of_fold_peaks": _interval(row["fold_mean"]),
            "averaging_cost": _interval(row["averaging_cost"]),
        }
        for i, d in enumerate(row.get("folds_minus_baseline", [])):
            cells[f"fold{i}_minus_baseline"] = _interval(d)
        if "fold_mean_minus_baseline" in row:
            cells["fold_mean_minus_baseline"] = _interval(row["fold_mean_minus_baseline"])
        lines.append("| " + " | ".join(cells.get(k, "") for k in cols) + " |")
    return lines


def collect_sweep(folder, plot: bool = True, baseline: str | None = None, configuration=None) -> dict:
    """Write ``sweep.csv``, ``sweep.md`` and ``sweep_pr.png`` into ``folder``; return their paths and
    the rows (``configuration``: see :func:`read_sweep`)."""
    folder = Path(folder)
    rows = read_sweep(folder, configuration)
    chosen = compare_with(rows, baseline) if baseline is not None else None
    folds = _fold_columns(rows)
    extra = _extra_metrics(rows)
    cols = [
        "overrides",
        "n_seeds",
        "snn_peak_f1",
        "density_peak_f1",
        "snn_minus_density",
        *(["reference_peak_f1", "snn_minus_reference"] if any("reference" in r for r in rows) else []),
        *(["snn_minus_baseline"] if baseline is not None else []),
        *(f"{who}_{name}" for name in extra for who in ("snn", "density", "snn_minus_density")),
        *folds,
    ]
    text = io.StringIO()
    out = csv.writer(text, lineterminator="\n")
    header = ["overrides", "seeds"]
    for key in ("snn", "density", "difference"):
        header += [f"{key}_mean", f"{key}_ci_low", f"{key}_ci_high"]
    with_reference = any("reference" in r for r in rows)
    if with_reference:
        header += ["reference", "reference_mean", "reference_ci_low", "reference_ci_high"]
        header += ["minus_reference_mean", "minus_reference_ci_low", "minus_reference_ci_high"]
    if baseline is not None:
        header += ["minus_baseline_mean", "minus_baseline_ci_low", "minus_baseline_ci_high"]
    for name in extra:
        header += [
            f"{who}_{name}_{k}" for who in ("snn", "density", "difference") for k in ("mean", "ci_low", "ci_high")
        ]
    header += folds
    out.writerow(header)
    for row in rows:
        values = [row["overrides"] or "defaults", " ".join(map(str, row["seeds"]))]
        for key in ("snn", "density", "difference"):
            values += [f"{row[key][k]:.4f}" if row[key][k] is not None else "" for k in ("mean", "ci_low", "ci_high")]
        if with_reference:
            values.append(row["reference"]["spec"] if "reference" in row else "")
            for key in ("reference", "minus_reference"):
                d = row.get(key, {})
                values += [f"{d[k]:.4f}" if d.get(k) is not None else "" for k in ("mean", "ci_low", "ci_high")]
        if baseline is not None:
            d = row.get("snn_minus_baseline", {})
            values += [f"{d[k]:.4f}" if d.get(k) is not None else "" for k in ("mean", "ci_low", "ci_high")]
        for name in extra:
            summary = row.get("by_metric", {}).get(name, {})
            for who in ("snn", "density", "difference"):
                d = summary.get(who, {})
                values += [f"{d[k]:.4f}" if d.get(k) is not None else "" for k in ("mean", "ci_low", "ci_high")]
        values += [f"{row[c]:.4f}" for c in folds]
        out.writerow(values)
    with atomic_path(folder / "sweep.csv") as tmp:
        tmp.write_text(text.getvalue())
    lines = [
        f"Sweep {folder}; overrides shared by every run: {' '.join(rows[0]['_common']) or 'none'}",
        f"Peak F1 of the {curve_name(_n_folds(rows))}: mean over seeds [95 % Student-t interval]; SNN - density is "
        "paired on the same seeds, as is SNN - reference (the strongest no-learning detector, named in its column)"
        + (f"; minus baseline: paired on the seeds shared with {baseline}" if baseline is not None else "")
        + ".",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for row in sorted(rows, key=lambda r: -r["snn"]["mean"]):
        cells = _cells(row)
        lines.append("| " + " | ".join(cells.get(k, "") for k in cols) + " |")
    lines += _fold_table(rows, baseline)
    with atomic_path(folder / "sweep.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    paths = {"csv": folder / "sweep.csv", "markdown": folder / "sweep.md", "rows": rows}
    if plot:
        from snn_cl.eval.plots import plot_seed_pr_curves

        curves, references = {}, []
        for row in rows:
            name = row["overrides"] or "defaults"
            curves[name if "detector=" in name else f"SNN {name}"] = row["_curves"][0]
            # configurations scored on the same frames share one reference: draw it once
            # (it learns nothing: every seed's curve is the same, so its first seed's identifies it)
            first = row["_curves"][1][0]
            reference = (first.precision.tolist(), first.recall.tolist())
            if reference not in references:
                references.append(reference)
                curves[f"event density ({name})"] = row["_curves"][1]
        paths["plot"] = plot_seed_pr_curves(curves, folder / "sweep_pr.png", title=f"sweep {folder.name}")
        differences = {
            row["overrides"] or "defaults": {
                s: row["_per_seed_snn"][s] - chosen["_per_seed_snn"][s] for s in row["snn_minus_baseline"]["seeds"]
            }
            for row in rows
            if chosen is not None and row is not chosen and "snn_minus_baseline" in row
        }
        if differences:
            from snn_cl.eval.plots import plot_paired_differences

            paths["differences_plot"] = plot_paired_differences(
                differences, baseline, folder / "sweep_vs_baseline.png", title=f"sweep {folder.name}: paired on seed"
            )
    return paths
