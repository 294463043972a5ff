"""Copy the small files of finished runs (``metrics.json``, ``.hydra/overrides.yaml``) into a
committed results folder, one sub-folder per run, and collect it (``snn-cl collect``).

    python experiments/gather_results.py results/2026-12-17-default-vtest-drone multirun/<a> [multirun/<b> ...] [--baseline B]

A run already there (same source folder name and sweep) is replaced; runs of several sweeps get
distinct names ``<sweep>-<job>``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path


def gather(target: Path, sweeps: list[Path]) -> list[Path]:
    target.mkdir(parents=True, exist_ok=True)
    copied = []
    for sweep in sweeps:
        for metrics in sorted(sweep.glob("*/metrics.json")):
            run = metrics.parent
            dest = target / f"{sweep.name}-{run.name}"
            (dest / ".hydra").mkdir(parents=True, exist_ok=True)
            shutil.copy2(metrics, dest / "metrics.json")
            overrides = run / ".hydra" / "overrides.yaml"
            if overrides.is_file():
                shutil.copy2(overrides, dest / ".hydra" / "overrides.yaml")
            copied.append(dest)
    return copied


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("target", type=Path)
    parser.add_argument("sweeps", nargs="+", type=Path)
    parser.add_argument("--baseline", default=None, help="passed to snn-cl collect")
    parser.add_argument("--by", default="config", choices=("config", "overrides"), help="passed to snn-cl collect")
    args = parser.parse_args(argv)
    copied = gather(args.target, args.sweeps)
    print(f"{len(copied)} runs in {args.target}")
    from snn_cl.cli.collect import main as collect

    return collect([str(args.target), "--by", args.by] + (["--baseline", args.baseline] if args.baseline else []))


if __name__ == "__main__":
    sys.exit(main())
