"""Collect a Hydra sweep folder into one table (CSV and Markdown) and one overlaid PR plot.

A multirun (``snn-cl-run -m learner.gamma=0,0.5,1,2``) writes one folder per run, each holding the
run's ``metrics.json`` and Hydra's ``.hydra/overrides.yaml``. :func:`collect_sweep` reads them all
and writes, into the sweep folder:

* ``sweep.csv`` and ``sweep.md`` — one row per run: its folder, the overrides that differ between runs, the peak F1 of the
  averaged curve (SNN and event-density reference) and per fold;
* ``sweep_pr.png`` — the averaged SNN PR curve of every run, overlaid (labelled by its overrides),
  with the first run's event-density reference.

Command line: ``snn-cl collect MULTIRUN_DIR`` (or ``python -m snn_cl.eval.collect``).
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

import numpy as np

from snn_cl._atomic import atomic_path

__all__ = ["SweepRow", "read_sweep", "collect_sweep", "main"]


class SweepRow(dict):
    """One run: ``folder``, ``overrides`` (text), ``snn_peak_f1``, ``density_peak_f1``, per-fold values."""


def _overrides(run_dir: Path) -> list[str]:
    file = run_dir / ".hydra" / "overrides.yaml"
    if not file.is_file():
        return []
    import yaml

    values = yaml.safe_load(file.read_text()) or []
    return [str(v) for v in values]


def read_sweep(folder) -> list[SweepRow]:
    """The runs of a sweep folder (every sub-folder with a ``metrics.json``), in folder order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such sweep folder")
    rows = []
    for metrics_file in sorted(folder.glob("*/metrics.json"), key=lambda p: (len(p.parent.name), p.parent.name)):
        try:
            metrics = json.loads(metrics_file.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{metrics_file}: not valid JSON ({exc})") from exc
        for key in ("snn_peak_f1", "density_peak_f1", "snn_curve"):
            if key not in metrics:
                raise ValueError(f"{metrics_file}: not an snn-cl-run metrics file (no {key!r})")
        row = SweepRow(folder=metrics_file.parent.name, overrides=_overrides(metrics_file.parent),
                       snn_peak_f1=float(metrics["snn_peak_f1"]), density_peak_f1=float(metrics["density_peak_f1"]))
        for i, value in enumerate(metrics.get("snn_peak_f1_per_fold", [])):
            row[f"snn_peak_f1_fold{i}"] = float(value)
        for i, value in enumerate(metrics.get("density_peak_f1_per_fold", [])):
            row[f"density_peak_f1_fold{i}"] = float(value)
        row["_curves"] = (metrics["snn_curve"], metrics["density_curve"])
        rows.append(row)
    if not rows:
        raise ValueError(f"{folder}: no run folder with a metrics.json (is it a finished snn-cl-run -m sweep?)")
    # a row shows the overrides that differ between runs; those shared by all are the sweep's setting
    common = set.intersection(*(set(r["overrides"]) for r in rows))
    for row in rows:
        row["_common"] = sorted(common)
        row["overrides"] = " ".join(o for o in row["overrides"] if o not in common)
    return rows


def _columns(rows) -> list[str]:
    cols = ["folder", "overrides", "snn_peak_f1", "density_peak_f1"]
    for row in rows:
        cols += [k for k in row if k not in cols and not k.startswith("_")]
    return cols


def _fmt(value) -> str:
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def collect_sweep(folder, plot: bool = True) -> dict:
    """Write ``sweep.csv``, ``sweep.md`` and ``sweep_pr.png`` into ``folder``; return their paths and the rows."""
    from snn_cl.eval.metrics import PRCurve

    folder = Path(folder)
    rows = read_sweep(folder)
    cols = _columns(rows)
    text = io.StringIO()
    out = csv.DictWriter(text, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    out.writeheader()
    for row in rows:
        out.writerow({k: _fmt(row[k]) if k in row else "" for k in cols})
    with atomic_path(folder / "sweep.csv") as tmp:
        tmp.write_text(text.getvalue())
    lines = [f"Sweep {folder}; overrides shared by every run: {' '.join(rows[0]['_common']) or 'none'}", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in sorted(rows, key=lambda r: -r["snn_peak_f1"]):
        lines.append("| " + " | ".join(_fmt(row.get(k, "")) for k in cols) + " |")
    with atomic_path(folder / "sweep.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    paths = {"csv": folder / "sweep.csv", "markdown": folder / "sweep.md", "rows": rows}
    if plot:
        from snn_cl.eval.plots import plot_pr_curves

        def curve(d):
            return PRCurve(np.asarray(d["thresholds"]), np.asarray(d["precision"]), np.asarray(d["recall"]),
                           np.asarray(d["tp"]), np.asarray(d["fp"]), np.asarray(d["fn"]))

        curves = {f"{r['folder']}: {r['overrides'] or 'defaults'}": curve(r["_curves"][0]) for r in rows}
        curves["event density (run 0)"] = curve(rows[0]["_curves"][1])
        paths["plot"] = plot_pr_curves(curves, folder / "sweep_pr.png", title=f"sweep {folder.name}")
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="snn-cl collect", description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="a multirun sweep folder (multirun/<date>/<time>)")
    parser.add_argument("--no-plot", action="store_true")
    args = parser.parse_args(argv)
    try:
        paths = collect_sweep(args.folder, plot=not args.no_plot)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(paths["markdown"].read_text(), end="")
    for key in ("csv", "markdown", "plot"):
        if key in paths:
            print(f"{key}: {paths[key]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
