"""``snn-cl label``: label a sequence or a video with a person oracle (:mod:`snn_cl.labels.labelling`)::

    snn-cl label vtest-drone:K | SEQUENCE_FOLDER | VIDEO --oracle NAME [--tile [C R]] [--out PATH]

Sequence labels are cached (a rerun never runs the oracle again); a video's boxes are written to
``--out`` (``.npz`` or ``.json``), nothing cached.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from snn_cl.data.sequence import SequenceFileError, load_sequence
from snn_cl.data.vtest_drone import load_unlabelled_vtest_drone

# through the module, not its names: a test (or a caller) that swaps labelling.resolve_oracle is obeyed
from snn_cl.labels import labelling
from snn_cl.labels.labelling import VIDEO_OUTPUTS


def _people_summary(boxes: list) -> str:
    counts = np.array([len(b) for b in boxes])
    if counts.size == 0:
        return "no frames"
    return f"people per frame mean {counts.mean():.2f}, min {counts.min()}, max {counts.max()}"


def _oracle_params(args) -> dict:
    params = {}
    for item in args.set or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        try:
            params[name] = json.loads(value)
        except json.JSONDecodeError:
            params[name] = value  # a plain string
    if args.tile is not None:  # --tile alone: the oracle's default tiling; --tile C R: that grid
        params["tile"] = tuple(args.tile) if args.tile else True
    return params


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="snn-cl label",
        description="Label a sequence (vtest-drone:K or a sequence folder) or a video with a person oracle; "
        "sequence labels are cached, a rerun never runs the oracle again.",
    )
    parser.add_argument("source", help="vtest-drone:K (K = 0, 1, 2), a sequence folder, or a video file")
    parser.add_argument("--oracle", default="default", help="oracle name (snn_cl.labels.registry; default: 'default')")
    parser.add_argument(
        "--tile",
        type=int,
        nargs="*",
        default=None,
        metavar="N",
        help="run the oracle on overlapping tiles (snn_cl.labels.tiling): '--tile' alone for the "
        "default grid, '--tile COLUMNS ROWS' for another",
    )
    parser.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="another oracle parameter (VALUE read as JSON when it parses), repeatable",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="sequence: save the labelled sequence to this folder; video: write the boxes to this .npz or .json file",
    )
    parser.add_argument(
        "--frames",
        type=int,
        nargs=2,
        default=None,
        metavar=("START", "STOP"),
        help="video only: label frames START .. STOP-1",
    )
    parser.add_argument("--cache-dir", type=Path, default=None, help="label cache (default: <cache>/labels)")
    parser.add_argument("--refresh", action="store_true", help="run the oracle even when its boxes are cached")
    parser.add_argument("--per-frame", action="store_true", help="also print the number of people in each frame")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.tile is not None and len(args.tile) not in (0, 2):
        parser.error(f"--tile takes no value (the default grid) or COLUMNS ROWS, got {args.tile}")

    source = args.source
    vtest_index = None
    if source.startswith("vtest-drone:"):
        vtest_index = source.partition(":")[2]
        if vtest_index not in ("0", "1", "2"):
            parser.exit(2, f"error: {source!r}: expected vtest-drone:K with K = 0, 1 or 2\n")
    elif not Path(source).exists():
        parser.exit(
            2,
            f"error: {source}: no such sequence folder or video file "
            "(expected vtest-drone:K, a sequence folder or a video file)\n",
        )
    if args.out is not None and Path(source).is_file() and args.out.suffix.lower() not in VIDEO_OUTPUTS:
        parser.exit(2, f"error: {args.out}: a video's boxes are written to a .npz or .json file\n")
    try:
        oracle = labelling.resolve_oracle(args.oracle, **_oracle_params(args))
    except (ValueError, TypeError, KeyError, OSError, RuntimeError) as exc:  # unknown name, bad parameter, no weights
        parser.exit(2, f"error: oracle {args.oracle!r}: {exc}\n")
    progress = not args.no_progress
    if vtest_index is None and Path(source).is_file():
        labels = labelling.label_video(source, oracle, args.out, progress, args.frames)
        boxes, what = labels.boxes, f"{source}: {len(labels.boxes)} frames"
        note = f"; boxes (frame pixels) -> {args.out}" if args.out is not None else ""
        ms, where = labels.ms_per_frame, ""
    else:
        try:
            if vtest_index is not None:
                sequence = load_unlabelled_vtest_drone(int(vtest_index), progress=progress)
            else:
                sequence = load_sequence(source)
        except SequenceFileError as exc:
            parser.exit(2, f"error: {exc}\n")
        labelled, cache_file, from_cache = labelling.label_sequence_with_cache_file(
            sequence, oracle, args.cache_dir, progress, args.refresh
        )
        boxes, what = labelled.oracle_boxes, f"{labelled.name}: {labelled.n_frames} frames"
        ms = labelled.metadata["oracle"]["ms_per_frame"]
        where = " (read from the cache; measured when computed)" if from_cache else ""
        note = f"; cache {cache_file}"
        if args.out is not None:
            note += f"; labelled sequence -> {labelled.save(args.out)}"
    print(f"{what} labelled by {oracle.name}: {_people_summary(boxes)}; oracle {ms:.1f} ms per frame{where}{note}")
    if args.per_frame:
        print("people per frame: " + " ".join(str(len(b)) for b in boxes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
