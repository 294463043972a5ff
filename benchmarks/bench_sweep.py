"""Throughput of an experiment sweep: fold-runs per hour, parallel single-threaded jobs against one
multi-threaded job at a time.

A sweep (configurations x seeds x folds) is many independent fold-runs.  Two ways to spend the
machine's cores on it:

- ``parallel``: ``snn-cl-run -m hydra/launcher=joblib hydra.launcher.n_jobs=<jobs> threads=1 ...``,
  one single-threaded process per core, each running its own seeds (what ``configs/experiment/*``
  do);
- ``serial``: ``snn-cl-run -m threads=<jobs> ...``, Hydra's basic launcher running the same jobs one
  after another, each using every core.

Both run the real app (vtest-drone, the default oracle's cached labels, paper configuration) on
the same seeds, each sequence capped at ``--max-steps`` steps (learning and testing) so that the
measurement takes minutes; the caps shrink every fold-run alike, and the per-run overheads (start,
loading the cached sequences, scoring) stay in, as they would in a sweep.  Printed per mode: wall
seconds, fold-runs, fold-runs per hour, and the ratio parallel / serial; the 1-minute load average
before and after each mode (run it on a quiet machine).  The sequences must be cached (run
``snn-cl-run`` once first).

    SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/bench_sweep.py --seeds 4 --max-steps 1000 \\
        [--jobs 2] [-- model.sparse_kernels=true ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _load() -> float:
    return os.getloadavg()[0]


def _run(mode: str, jobs: int, seeds: int, max_steps: int, extra: list[str], out: Path) -> dict:
    common = [
        sys.executable,
        "-m",
        "snn_cl",
        "-m",
        f"hydra.sweep.dir={out}",
        "tensorboard=false",
        "progress=false",
        f"max_steps={max_steps}",
        "seeds=" + ",".join(f"[{s}]" for s in range(seeds)),
        *extra,
    ]
    if mode == "parallel":
        cmd = common + ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={jobs}", "threads=1"]
    else:
        cmd = common + [f"threads={jobs}"]
    load_before = _load()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
        raise SystemExit(f"bench_sweep: the {mode} sweep failed (exit {proc.returncode}): {' '.join(cmd)}")
    folds = 0
    for metrics in out.glob("*/metrics.json"):
        folds += len(json.loads(metrics.read_text())["runs"])
    if folds == 0:
        raise SystemExit(f"bench_sweep: the {mode} sweep wrote no metrics.json under {out}")
    return {
        "mode": mode,
        "jobs": jobs,
        "wall_s": wall,
        "fold_runs": folds,
        "fold_runs_per_hour": folds * 3600.0 / wall,
        "load_before": load_before,
        "load_after": _load(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=4, help="jobs of the sweep (one seed each, all folds)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2, help="cores to use (default: all)")
    ap.add_argument("--max-steps", type=int, default=1000, help="steps per sequence (learning and testing)")
    ap.add_argument("--modes", nargs="+", default=["serial", "parallel"], choices=["serial", "parallel"])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("overrides", nargs="*", help="further snn-cl-run overrides (after --)")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        for mode in args.modes:
            row = _run(mode, args.jobs, args.seeds, args.max_steps, args.overrides, Path(tmp) / mode)
            rows.append(row)
            print(
                f"{mode:>8}: {row['jobs']} {'single-threaded jobs at once' if mode == 'parallel' else 'threads, one job at a time'}"
                f": {row['fold_runs']} fold-runs in {row['wall_s']:.0f} s = {row['fold_runs_per_hour']:.1f} fold-runs/h "
                f"(load {row['load_before']:.2f} -> {row['load_after']:.2f})",
                flush=True,
            )
    by_mode = {r["mode"]: r for r in rows}
    if {"serial", "parallel"} <= by_mode.keys():
        ratio = by_mode["parallel"]["fold_runs_per_hour"] / by_mode["serial"]["fold_runs_per_hour"]
        print(f"parallel / serial throughput: x{ratio:.2f}")
    if args.json:
        args.json.write_text(
            json.dumps({"max_steps": args.max_steps, "overrides": args.overrides, "rows": rows}, indent=1)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
