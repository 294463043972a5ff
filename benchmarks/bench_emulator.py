"""Throughput of the DVS emulator and of optical-flow frame upsampling at 346x260.

Prints ratios, not timings to assert: frames/s, events/s and the real-time factor
(simulated seconds / wall seconds), best of ``--repeat`` runs.  Figures on a shared 2-core
machine are noisy.

    SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/bench_emulator.py [--frames 40]
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np

from snn_cl.assets import asset_path
from snn_cl.events.emulator import DVSEmulator, EmulatorParams
from snn_cl.events.flow import upsample_frames

WIDTH, HEIGHT = 346, 260


def vtest_crops(n_frames: int) -> np.ndarray:
    """The first frames of vtest.avi, a 346x260 grey window panning 2 px per source frame."""
    capture = cv2.VideoCapture(str(asset_path("vtest.avi")))
    frames = []
    for i in range(n_frames):
        ok, frame = capture.read()
        if not ok:
            break
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        x0 = 100 + 2 * i
        frames.append(np.ascontiguousarray(grey[150 : 150 + HEIGHT, x0 : x0 + WIDTH]))
    capture.release()
    return np.stack(frames)


def bench(label, make_frames, n_frames, simulated_s, params, repeat):
    """Best of ``repeat`` runs (the least disturbed by other jobs on a shared machine)."""
    wall = math.inf
    for _ in range(repeat):
        emulator = DVSEmulator(HEIGHT, WIDTH, params)
        n_events = 0
        start = time.perf_counter()
        for frame, t in make_frames():
            n_events += len(emulator.feed(frame, t))
        wall = min(wall, time.perf_counter() - start)
    print(
        f"{label:<44} {n_frames / wall:8.1f} frames/s  {n_events / wall / 1e6:6.2f} M events/s  "
        f"{n_events / simulated_s / 1e6:5.2f} M events per simulated s  real-time factor {simulated_s / wall:6.2f}"
    )


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=40, help="source frames of vtest.avi (10 fps)")
    parser.add_argument("--factor", type=int, default=20, help="upsampling factor (20: 10 -> 200 fps)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement; the best is shown")
    args = parser.parse_args()
    source = vtest_crops(args.frames)
    source_times = np.arange(len(source), dtype=np.int64) * 100_000
    simulated_s = (len(source) - 1) * 0.1
    print(
        f"{len(source)} source frames 346x260 at 10 fps ({simulated_s:.1f} s), upsampled x{args.factor}; "
        f"OpenCV threads {cv2.getNumThreads()}"
    )

    # flow upsampling alone
    for method in ("linear", "dis"):
        wall = math.inf
        for _ in range(args.repeat):
            start = time.perf_counter()
            upsampled = list(upsample_frames(source, source_times, factor=args.factor, method=method))
            wall = min(wall, time.perf_counter() - start)
        print(
            f"upsample_frames method={method:<7} {len(upsampled) / wall:8.1f} output frames/s  "
            f"{(len(source) - 1) / wall:6.1f} source pairs/s  real-time factor {simulated_s / wall:6.2f}"
        )
    frames = np.stack([f for f, _ in upsampled])
    times = np.array([t for _, t in upsampled])

    # emulator alone on the pre-computed 200 fps frames
    n = len(frames)
    cases = [
        ("emulator (C=0.2, no noise, no refractory)", EmulatorParams()),
        (
            "emulator (+refr 100us, noise 0.1 Hz, LP 200 Hz)",
            EmulatorParams(refractory_us=100, noise_rate_hz=0.1, cutoff_hz=200.0),
        ),
        ("emulator (EmulatorParams.davis346())", EmulatorParams.davis346()),
    ]
    for label, params in cases:
        bench(label, lambda: zip(frames, times), n, simulated_s, params, args.repeat)
    # end to end: DIS upsampling streamed into the emulator
    bench(
        "DIS upsampling + emulator, streamed",
        lambda: upsample_frames(source, source_times, factor=args.factor),
        n,
        simulated_s,
        EmulatorParams(),
        args.repeat,
    )


if __name__ == "__main__":
    main()
