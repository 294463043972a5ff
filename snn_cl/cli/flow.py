"""``snn-cl flow-rhythm``: the 10 Hz frame-rhythm artefact of upsampled vtest.avi, linear vs DIS interpolation (:mod:`snn_cl.events.flow`)."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from snn_cl._optional import require
from snn_cl.assets import asset_path
from snn_cl.events.emulator import EmulatorParams
from snn_cl.events.flow import frame_rhythm_profile, measure_frame_rhythm

cv2 = require("cv2", "snn_cl.cli.flow")


def main(argv=None) -> int:
    """CLI: the 10 Hz rhythm artefact on a vtest.avi clip, linear vs DIS interpolation."""
    from tqdm.auto import tqdm

    parser = argparse.ArgumentParser(
        prog="snn-cl flow-rhythm",
        description="Frame-rhythm ratio of events emulated from vtest.avi upsampled 10 -> 200 fps.",
    )
    parser.add_argument("--frames", type=int, default=100, help="source frames (default 100)")
    parser.add_argument("--scale", type=float, default=0.5, help="resize factor (default 0.5: 384x288)")
    parser.add_argument("--factor", type=int, default=20, help="upsampling factor (default 20)")
    parser.add_argument(
        "--pan",
        type=float,
        default=None,
        metavar="PX",
        help="instead of resizing, take a 346x260 window panning PX pixels per source "
        "frame (ego-motion like a drone camera; sub-pixel shifts by cv2.warpAffine)",
    )
    parser.add_argument("--c-pos", type=float, default=None, help="ON threshold (default: EmulatorParams)")
    parser.add_argument("--c-neg", type=float, default=None, help="OFF threshold (default: EmulatorParams)")
    parser.add_argument("--log-eps", type=float, default=None, help="log offset (default: EmulatorParams)")
    parser.add_argument("--cutoff", type=float, default=None, help="low-pass cutoff in Hz (default: off)")
    args = parser.parse_args(argv)
    changes = {"c_pos": args.c_pos, "c_neg": args.c_neg, "log_eps": args.log_eps, "cutoff_hz": args.cutoff}
    params = EmulatorParams(**{k: v for k, v in changes.items() if v is not None})
    capture = cv2.VideoCapture(str(asset_path("vtest.avi")))
    frames = []
    for _ in tqdm(range(args.frames), desc="reading vtest.avi", unit="frame"):
        ok, frame = capture.read()
        if not ok:
            break
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if args.pan is None:
            frames.append(cv2.resize(grey, None, fx=args.scale, fy=args.scale, interpolation=cv2.INTER_AREA))
        else:
            shift = np.float32([[1, 0, -(100 + args.pan * len(frames))], [0, 1, -150]])
            frames.append(cv2.warpAffine(grey, shift, (346, 260), flags=cv2.INTER_LINEAR))
    capture.release()
    times = np.arange(len(frames), dtype=np.int64) * 100_000  # vtest.avi is 10 fps
    print(
        f"vtest.avi: {len(frames)} frames at {frames[0].shape[1]}x{frames[0].shape[0]}, 10 fps -> "
        f"{10 * args.factor} fps, 5 ms steps, C+={params.c_pos} C-={params.c_neg} log_eps={params.log_eps} "
        f"cutoff_hz={params.cutoff_hz}"
    )
    for method in ("linear", "dis"):
        ratio, events = measure_frame_rhythm(frames, times, args.factor, method, params)
        counts, _ = frame_rhythm_profile(events, times, 5000)
        per_interval = 100_000 // 5000
        usable = (counts.size // per_interval) * per_interval
        phase = counts[:usable].reshape(-1, per_interval).mean(axis=0) / counts.mean()
        print(
            f"  method={method:<6}  frame-rhythm ratio {ratio:.3f}  ({len(events)} events); rate per 5 ms "
            f"slot after a source frame / mean: {np.array2string(phase, precision=2, max_line_width=200)}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
