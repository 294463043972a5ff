"""``snn-cl collect MULTIRUN_DIR``: a snn-cl-run sweep folder into one table and PR plot (:mod:`snn_cl.eval.collect`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snn_cl.eval.collect import collect_sweep


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="snn-cl collect",
        description="Collect a Hydra sweep folder into one table (CSV and Markdown) and one PR plot, seeds pooled.",
    )
    parser.add_argument("folder", type=Path, help="a multirun sweep folder (multirun/<date>/<time>)")
    parser.add_argument("--no-plot", action="store_true", help="write the tables only, no sweep_pr.png")
    parser.add_argument(
        "--baseline",
        default=None,
        help="compare every configuration with this one (its overrides as in the table, or defaults)",
    )
    parser.add_argument(
        "--by",
        choices=("config", "overrides"),
        default="config",
        help="what makes two runs one configuration: their stored settings (default: runs launched with "
        "other overrides but the same settings pool) or their Hydra overrides",
    )
    args = parser.parse_args(argv)
    from snn_cl.config import result_configuration
    from snn_cl.eval.collect import override_configuration

    configuration = result_configuration if args.by == "config" else override_configuration
    try:
        paths = collect_sweep(args.folder, plot=not args.no_plot, baseline=args.baseline, configuration=configuration)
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
