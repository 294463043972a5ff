"""Argument types shared by the commands and by the experiment scripts (``experiments/``).

Each is an ``argparse`` ``type=``: a bad value is refused at the boundary, before any work, with a
message that names the value and what was expected (argparse prints it and exits with status 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def finished_run(text: str) -> Path:
    """A folder that holds a finished ``snn-cl-run`` (its ``metrics.json``, written last and atomically
    by :func:`snn_cl.learn.protocol.write_report`, so its presence means every (seed, fold) ended)."""
    folder = Path(text)
    if not (folder / "metrics.json").is_file():
        raise argparse.ArgumentTypeError(f"{folder}: no metrics.json (not a finished snn-cl-run folder)")
    return folder


FINISHED_RUNS_HELP = "finished snn-cl-run folders (each with its metrics.json)"
