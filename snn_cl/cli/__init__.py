"""``snn-cl``: the command-line front door, and the package holding every command of snn_cl.

This is the top room (see :mod:`snn_cl`): library modules keep their functions and no ``main``; each
command is a module here that parses its options and calls them.  ``snn-cl SUBCOMMAND`` delegates to
``snn_cl.cli.<module>.main(argv)`` (each also runs as ``python -m snn_cl.cli.<module>``):

* ``info`` (here), ``fetch-assets`` (:mod:`.assets`), ``build-vtest-drone`` (:mod:`.vtest_drone`),
  ``preview`` (:mod:`.preview`), ``label`` (:mod:`.label`), ``calibrate-emulator`` (:mod:`.calibrate`),
  ``flow-rhythm`` (:mod:`.flow`), ``collect`` (:mod:`.collect`).

The main job, the Hydra application, is ``snn-cl-run`` / ``python -m snn_cl`` (:mod:`.run`).
"""

from __future__ import annotations

import argparse
import sys


def _info(args) -> int:
    import numpy as np

    from snn_cl.events import EventFileError, read_recording

    status = 0
    for path in args.paths:
        try:
            rec = read_recording(path, sort=args.sort)
        except EventFileError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 1
            continue
        ev = rec.events
        size = rec.sensor_size
        print(f"{path}")
        print(f"  sensor      {size.width}x{size.height}" if size else "  sensor      unknown")
        print(f"  events      {ev.size:,} ({int(ev['p'].sum()):,} ON)")
        if ev.size:
            span_s = (int(ev["t"][-1]) - int(ev["t"][0])) / 1e6
            rate = ev.size / span_s if span_s > 0 else float("nan")
            print(f"  time        {int(ev['t'][0])} .. {int(ev['t'][-1])} µs ({span_s:.3f} s, {rate:,.0f} events/s)")
        if rec.frames is not None:
            ft = np.asarray(rec.frame_times)
            print(
                f"  frames      {rec.frames.shape[0]} of {'x'.join(map(str, rec.frames.shape[1:]))}"
                f", {int(ft[0])} .. {int(ft[-1])} µs"
            )
    return status


DESCRIPTION = """\
snn_cl's tools for event-camera data and the continual people detector: read and summarise
recordings, fetch the real assets, build and label sequences, preview them, calibrate the DVS
emulator, and collect a sweep of the main job into one table.  The main job itself (learn on one
sequence, test on another, the paper's protocol) is snn-cl-run."""

EPILOG = """\
examples:
  snn-cl info recording.aedat4                 # sensor, events, time span, APS frames
  snn-cl label vtest-drone:0                   # an oracle's boxes for a sequence (cached)
  snn-cl collect multirun/2026-01-01/12-00-00  # a sweep of snn-cl-run -> sweep.csv, sweep.md
  snn-cl-run data=synthetic                    # the main job on procedural scenes (snn-cl-run --help)

each command has its own options: snn-cl COMMAND --help"""


def version_line(program: str) -> str:
    """``snn-cl 0.1.0 (torch 2.14.1, Python 3.11.2)``: what a bug report needs."""
    import platform

    from snn_cl._version import __version__

    try:
        from importlib.metadata import version

        torch_version = version("torch")
    except Exception:  # noqa: BLE001 - torch is a dependency; a broken install still prints a version
        torch_version = "?"
    return f"{program} {__version__} (torch {torch_version}, Python {platform.python_version()})"


# subcommand -> (module of this package whose main(argv) does the work, help text); imported only
# when asked for, so that `snn-cl info` does not load OpenCV DNN or matplotlib
DELEGATED = {
    "fetch-assets": ("assets", "locate or fetch the real assets (vtest.avi, DAVIS346 clip, detector)"),
    "build-vtest-drone": ("vtest_drone", "build (or reuse) the three vtest-drone sequences"),
    "preview": ("preview", "render a sequence as an image strip or a video"),
    "label": ("label", "label a sequence or a video with a person oracle (cached)"),
    "calibrate-emulator": ("calibrate", "fit emulator thresholds to a real DAVIS recording"),
    "flow-rhythm": ("flow", "measure the frame-rhythm artefact of upsampled vtest.avi (linear vs DIS)"),
    "collect": ("collect", "collect a snn-cl-run multirun folder into one table and PR plot"),
}


def main(argv=None) -> int:
    import importlib

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in DELEGATED:
        # the module parses its own options (argparse.REMAINDER would reject leading --flags)
        return int(importlib.import_module(f".{DELEGATED[argv[0]][0]}", __name__).main(argv[1:]) or 0)

    parser = argparse.ArgumentParser(
        prog="snn-cl",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=version_line("snn-cl"))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    info = sub.add_parser("info", help="summarise event recordings (any supported format)")
    info.add_argument(
        "paths", nargs="+", help="event files (aedat4, aedat 2.0 / 3.1, raw, dat, h5, npz, npy, csv, txt, ...)"
    )
    info.add_argument("--sort", action="store_true", help="sort events by time instead of refusing")
    info.set_defaults(func=_info)

    for name, (_, text) in DELEGATED.items():
        sub.add_parser(name, help=text)

    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
