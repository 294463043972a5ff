"""``snn-cl calibrate-emulator``: fit the DVS emulator to a real DAVIS recording (:mod:`snn_cl.events.calibration`)."""

from __future__ import annotations

import argparse
import json
import sys

from snn_cl._atomic import atomic_path
from snn_cl.assets import asset_path
from snn_cl.events import read_recording
from snn_cl.events.calibration import DEFAULT_GRID, calibrate_thresholds, format_report
from snn_cl.events.emulator import EmulatorParams


def main(argv=None) -> int:
    """CLI: fit the emulator to a DAVIS recording with frames and print the report."""
    parser = argparse.ArgumentParser(
        prog="snn-cl calibrate-emulator",
        description="Fit the DVS emulator's thresholds to a real DAVIS recording (APS frames + events).",
    )
    parser.add_argument(
        "recording", nargs="?", help="aedat4 file with frames and events (default: the davis346_street.aedat4 asset)"
    )
    parser.add_argument("--upsample", type=int, default=4, help="DIS-flow steps per APS frame interval (default 4)")
    parser.add_argument("--frames", type=int, default=None, help="use only the first N frames")
    parser.add_argument("--c", type=float, default=0.2, help="starting (naive) threshold C+ = C- (default 0.2)")
    parser.add_argument(
        "--log-eps", type=float, nargs="+", default=list(DEFAULT_GRID["log_eps"]), help="log_eps values to try"
    )
    parser.add_argument(
        "--noise", type=float, nargs="+", default=None, help="also try these background-noise rates (Hz per pixel)"
    )
    parser.add_argument(
        "--refractory", type=int, nargs="+", default=None, help="also try these refractory periods (us)"
    )
    parser.add_argument("--json", default=None, help="also write the full report to this JSON file")
    args = parser.parse_args(argv)

    if args.recording is None:
        args.recording = asset_path("davis346_street.aedat4")
    try:
        recording = read_recording(args.recording)
    except (OSError, ValueError) as exc:  # EventFileError names the file and the problem
        parser.exit(2, f"error: {exc}\n")
    if recording.frames is None or len(recording.frames) < 2:
        raise SystemExit(f"{args.recording}: the recording holds no APS frames to emulate from")
    frames, times = recording.frames, recording.frame_times
    if args.frames:
        frames, times = frames[: args.frames], times[: args.frames]
    start = EmulatorParams(c_pos=args.c, c_neg=args.c)
    grid = {"log_eps": args.log_eps}
    if args.noise:
        grid["noise_rate_hz"] = args.noise
    if args.refractory:
        grid["refractory_us"] = args.refractory
    _, report = calibrate_thresholds(frames, times, recording.events, start, grid=grid, upsample=args.upsample)
    print(format_report(report))
    if args.json:
        with atomic_path(args.json) as tmp, open(tmp, "x") as handle:
            json.dump(report, handle, indent=2, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
