"""``snn-cl preview``: render a sequence as an image strip or a video (:mod:`snn_cl.data.preview`).

``PATH_OR_NAME`` is a saved sequence folder, ``synthetic`` (a seeded synthetic scene; see
``--seed``, ``--people``, ``--duration``) or ``vtest-drone:K`` (K = 0, 1, 2; built, labelled by
``--oracle`` and cached if needed, through :func:`snn_cl.pipeline.load_vtest_drone`).  A missing
folder or a bad name ends with a one-line error and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snn_cl.data.preview import render_strip, render_video
from snn_cl.data.sequence import Sequence, SequenceFileError, load_sequence
from snn_cl.data.synthetic import make_synthetic_sequence
from snn_cl.pipeline import load_vtest_drone


def _resolve(source: str, args, parser: argparse.ArgumentParser) -> Sequence:
    """The sequence ``source`` names: a saved folder, ``synthetic`` or ``vtest-drone:K`` (labelled by ``--oracle``)."""
    # an existing folder is a saved sequence, even when its name starts like a keyword
    # (cache folders are called vtest-drone-K-<hash>)
    if Path(source).is_dir():
        return load_sequence(source)
    if source == "synthetic":
        return make_synthetic_sequence(args.duration, args.people, args.seed, progress=True)
    if source == "vtest-drone" or source.startswith("vtest-drone:"):
        _, _, index = source.partition(":")
        if index not in ("", "0", "1", "2"):
            parser.exit(2, f"error: {source!r}: expected vtest-drone:K with K = 0, 1 or 2\n")
        return load_vtest_drone(int(index or 0), args.cache_dir, oracle=None if args.oracle == "none" else args.oracle)
    if not Path(source).exists():
        parser.exit(
            2,
            f"error: {source}: no such sequence folder (expected a saved sequence folder, "
            "'synthetic' or 'vtest-drone:K')\n",
        )
    return load_sequence(source)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="snn-cl preview", description="Render a sequence preview.")
    parser.add_argument("source", help="sequence folder, 'synthetic' or 'vtest-drone:K'")
    parser.add_argument("--out", type=Path, default=Path("preview.png"), help="image strip (.png) or video (.mp4/.gif)")
    parser.add_argument("--video", type=Path, default=None, help="also write a video here (.mp4/.gif)")
    parser.add_argument("--columns", type=int, default=6, help="panels in the image strip (default 6)")
    parser.add_argument("--window-ms", type=float, default=None, help="event accumulation window (ms)")
    parser.add_argument("--fps", type=float, default=20.0, help="video frame rate")
    parser.add_argument("--seed", type=int, default=0, help="synthetic only: the scene's seed (default 0)")
    parser.add_argument("--people", type=int, default=2, help="synthetic only: walkers in the scene (default 2)")
    parser.add_argument("--duration", type=float, default=2.0, help="synthetic only: seconds (default 2)")
    parser.add_argument(
        "--cache-dir", type=Path, default=None, help="sequence cache (default: snn_cl.data.default_cache_dir())"
    )
    parser.add_argument(
        "--oracle", default="default", help="vtest-drone:K only: the oracle whose boxes are drawn ('none' for none)"
    )
    args = parser.parse_args(argv)
    try:
        sequence = _resolve(args.source, args, parser)
    except SequenceFileError as exc:  # names the file and the problem
        parser.exit(2, f"error: {exc}\n")
    window_us = None if args.window_ms is None else int(round(args.window_ms * 1000))
    targets = [args.out] + ([args.video] if args.video is not None else [])
    for target in targets:
        if target.suffix.lower() in (".mp4", ".gif", ".avi"):
            written = render_video(sequence, target, fps=args.fps, window_us=window_us)
        else:
            written = render_strip(sequence, target, args.columns, window_us)
        print(f"{sequence!r} -> {written}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
