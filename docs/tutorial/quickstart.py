"""Quickstart: your own event recording -> spikes -> the continual detector -> an attention map.

    python docs/tutorial/quickstart.py RECORDING [--box X1 Y1 X2 Y2] [--seconds S] [--out attention.png]

RECORDING is any file snn_cl reads (aedat4, Prophesee .raw/.dat, HDF5, npz, csv, ...); --box is a
person box in sensor pixels that labels the first step (the readout's target; the on-line oracle of
the main job does this at every label frame).  Without a RECORDING the script writes a synthetic one
(a bright blob walking across a DAVIS346-sized sensor) to quickstart_events.npz and uses it.  The
detector learns on the first half of the recording and is run with learning off on the second; the
last attention map is written to --out (PNG with matplotlib, else .npy).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from snn_cl import ContinualDetector, LearnerConfig
from snn_cl.data import ToSpikeTensor
from snn_cl.events import SensorSize, make_events, read_recording, write_events


def synthetic_recording(path: Path, seconds: float = 1.0) -> tuple[Path, list[float]]:
    """A blob 40 x 90 px walking left to right over a 346 x 260 sensor: ON events at its leading edge,
    OFF events at its trailing edge, plus background noise.  Returns the file and the blob's box at t = 0."""
    rng = np.random.default_rng(0)
    sensor, t, x, y, p = SensorSize(346, 260), [], [], [], []
    for step in range(int(seconds * 200)):  # 5 ms steps
        left = 40 + step * 0.6
        rows = rng.integers(85, 175, 30)
        for edge, polarity in ((left + 40, 1), (left, 0)):
            t.append(step * 5000 + rng.integers(0, 5000, rows.size))
            x.append(np.clip(np.full(rows.size, int(edge)), 0, sensor.width - 1))
            y.append(rows)
            p.append(np.full(rows.size, polarity))
        noise = 20
        t.append(step * 5000 + rng.integers(0, 5000, noise))
        x.append(rng.integers(0, sensor.width, noise))
        y.append(rng.integers(0, sensor.height, noise))
        p.append(rng.integers(0, 2, noise))
    t = np.concatenate(t)
    order = np.argsort(t, kind="stable")
    events = make_events(t[order], np.concatenate(x)[order], np.concatenate(y)[order], np.concatenate(p)[order])
    return write_events(path, events, sensor), [40.0, 85.0, 80.0, 175.0]


def main(argv=None) -> np.ndarray:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", nargs="?", type=Path, help="an event file (default: a synthetic one)")
    parser.add_argument("--box", type=float, nargs=4, metavar=("X1", "Y1", "X2", "Y2"), help="a person, sensor px")
    parser.add_argument("--seconds", type=float, default=1.0, help="how much of the recording to use (default 1)")
    parser.add_argument("--out", type=Path, default=Path("attention.png"), help="where the attention map goes")
    args = parser.parse_args(argv)

    if args.recording is None:
        args.recording, box = synthetic_recording(Path("quickstart_events.npz"), args.seconds)
        args.box = args.box or box
    recording = read_recording(args.recording)  # events in the project layout, the sensor size, APS frames
    events = recording.events
    events = events[events["t"] < events["t"][0] + int(args.seconds * 1e6)]

    # events -> bool spikes [T, 2, H, W] at the paper's 5 ms step, the sensor halved (DAVIS346 -> 173 x 130)
    spikes = ToSpikeTensor(recording.sensor_size, dt_us=5000, downsample=2)(events)
    height, width = spikes.shape[2:]
    detector = ContinualDetector(LearnerConfig(height=height, width=width))  # the paper's constants
    label = None if args.box is None else detector.label_from_boxes([[v / 2 for v in args.box]])

    half = spikes.shape[0] // 2
    for k, s in enumerate(spikes[:half]):  # learning on line: STDP, negative STDP, the readout
        detector.step(s, label if k == 0 else None)
    inference = detector.eval().export_inference()  # learning off: the coding layer and the readout
    for s in spikes[half:]:
        attention = inference.step(s)  # [D_x, D_y] on the patch grid
    full = inference.attention_to_input(attention).numpy()  # [H, W] in input pixels

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        plt.imsave(args.out, full, cmap="magma")
    except ImportError:  # the core install: no matplotlib
        args.out = args.out.with_suffix(".npy")
        np.save(args.out, full)
    print(
        f"{args.recording}: {events.size:,} events, {spikes.shape[0]} steps of {width}x{height}; "
        f"learned on {half}, attention in [{full.min():.3f}, {full.max():.3f}] -> {args.out}"
    )
    torch.save(inference.state_dict(), args.out.with_suffix(".pt"))  # or snn_cl.learn.save_inference
    return full


if __name__ == "__main__":
    main()
