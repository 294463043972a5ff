"""Quickstart: your own event recording -> spikes -> the continual detector -> attention maps.

    python docs/tutorial/quickstart.py RECORDING [--box X1 Y1 X2 Y2] [--seconds S] [--out attention.png]

RECORDING is any file snn_cl reads (aedat4, Prophesee .raw/.dat, HDF5, npz, csv, ...) or a ``.npy``
structured array in tonic's layout (fields x, y, t in µs, p); --box is a person box in sensor pixels
that labels the first step (the readout's target; the on-line oracle of the main job does this at
every label frame).  Without a RECORDING the script writes a synthetic one (a bright blob walking
across a DAVIS346-sized sensor) to quickstart_events.npz and uses it.

The detector learns on the first half of the recording (``forward`` with a label); its inference
network then runs the second half cut into two streams at once (a batch ``[T, 2, 2, H, W]``), is
saved and loaded back (the same maps, bit for bit) and run again in float64.  The last attention
map of the first stream is written to --out (PNG with matplotlib, else .npy).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from snn_cl import ContinualDetector, LearnerConfig
from snn_cl.data import ToSpikeTensor
from snn_cl.events import SensorSize, make_events, read_recording, write_events
from snn_cl.learn import load_inference, save_inference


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
    parser.add_argument("--sensor-size", type=int, nargs=2, metavar=("W", "H"), help="for files that do not say")
    parser.add_argument("--seconds", type=float, default=1.0, help="how much of the recording to use (default 1)")
    parser.add_argument("--out", type=Path, default=Path("attention.png"), help="where the attention map goes")
    args = parser.parse_args(argv)

    if args.recording is None:
        args.recording, box = synthetic_recording(Path("quickstart_events.npz"), args.seconds)
        args.box = args.box or box
    # events in the project layout (t µs, x, y, p), the sensor size, APS frames; tonic's arrays and
    # sensor_size (W, H, 2) and dv-processing's EventStore.numpy() are accepted as they are
    recording = read_recording(args.recording, sensor_size=args.sensor_size)
    events = recording.events
    events = events[events["t"] < events["t"][0] + int(args.seconds * 1e6)]

    # events -> bool spikes [T, 2, H, W] at the paper's 5 ms step, the sensor halved (DAVIS346 -> 173 x 130)
    spikes = ToSpikeTensor(recording.sensor_size, dt_us=5000, downsample=2)(events)
    T, height, width = spikes.shape[0], *spikes.shape[2:]
    if T < 6:
        parser.error(f"{args.recording}: {T} steps of 5 ms in the first {args.seconds} s; expected at least 6")

    # learning on line (STDP, negative STDP, the readout): a whole sequence [T, C, H, W] at once, the
    # label (a map on the patch grid, from a box in input pixels) given at step 0 and held from then on
    detector = ContinualDetector(LearnerConfig(height=height, width=width))  # the paper's constants
    labels = None if args.box is None else {0: detector.label_from_boxes([[v / 2 for v in args.box]])}
    half = T // 2
    detector(spikes[:half], labels)

    # learning off: the coding layer and the readout only, two streams of one batch [T, B, C, H, W]
    # (each with its own state: stream b gives the maps a one-stream network gives on it alone)
    inference = detector.eval().export_inference(streams=2)
    quarter = (T - half) // 2
    batch = torch.stack([spikes[half : half + quarter], spikes[half + quarter : half + 2 * quarter]], dim=1)
    path = save_inference(inference, args.out.with_suffix(".pt"))  # ~0.5 MB: weights, scaler, config
    attention = inference(batch)  # [T', 2, D_x, D_y], float32

    loaded = load_inference(path)  # starts at rest, as the saved network did before its run
    if not torch.equal(loaded(batch), attention):
        raise RuntimeError(f"{path}: the loaded network gives other maps than the saved one")
    attention64 = load_inference(path).double()(batch)  # float64 end to end (for checks against references)
    difference = (attention64 - attention.double()).abs().max().item()

    full = inference.attention_to_input(attention[-1, 0]).numpy()  # [H, W] in input pixels
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        plt.imsave(args.out, full, cmap="magma")
    except ImportError:  # the core install: no matplotlib
        args.out = args.out.with_suffix(".npy")
        np.save(args.out, full)
    print(
        f"{args.recording}: {events.size:,} events, {T} steps of {width}x{height}; learned on {half}, "
        f"attention {list(attention.shape)} in [{full.min():.3f}, {full.max():.3f}] -> {args.out}; "
        f"{path} loaded back: the same maps; float64 within {difference:.1e} of float32"
    )
    return full


if __name__ == "__main__":
    main()
