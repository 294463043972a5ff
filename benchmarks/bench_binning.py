"""Throughput of event binning: whole-array ``bin_events`` vs ``StreamingBinner``.

Two inputs, both at the DAVIS346 size (346 x 260):

* ``real``: ``davis346_street.aedat4`` tiled in time (each copy shifted past the previous one) to
  about ``--events`` events, a low-rate street scene (~33 k events/s, sparse steps);
* ``uniform``: synthetic events, uniform in x, y, p, sorted uniform times at ``--rate`` events/s
  (the vtest-drone prototype measured 0.43-0.47 M events/s).

Whole-array binning runs over consecutive windows of ``--window-steps`` steps (one ``bin_events``
call per window on the events of that window, found by ``time_index`` as the learner's loop finds
them) so memory stays bounded; streaming pushes chunks of ``--chunk`` events.  Each is run at full
resolution and downsampled by 2 (the paper's 173 x 130 input).  Printed: events/s and real-time
factor (simulated s / wall s at dt = 5 ms), timing only the binning calls (the consistency check
that both paths set the same number of bins runs outside the timed part).  Run:

    SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/bench_binning.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from tqdm.auto import tqdm

from snn_cl.assets import asset_path
from snn_cl.events import SensorSize, make_events, read_events, time_index
from snn_cl.events.binning import StreamingBinner, bin_events, downsample_events

DAVIS346 = SensorSize(346, 260)


def tiled_real(n_events: int) -> np.ndarray:
    base = read_events(asset_path("davis346_street.aedat4"))
    t = base["t"] - base["t"][0]
    period = int(t[-1]) + 1
    copies = max(1, -(-n_events // base.shape[0]))
    tiled = np.concatenate([base] * copies)
    tiled["t"] = np.concatenate([t + k * period for k in range(copies)])
    return tiled[:n_events]


def uniform(n_events: int, rate: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    duration_us = int(n_events / rate * 1e6)
    t = np.sort(rng.integers(0, duration_us, n_events))
    return make_events(
        t,
        rng.integers(0, DAVIS346.width, n_events),
        rng.integers(0, DAVIS346.height, n_events),
        rng.integers(0, 2, n_events),
    )


def whole_windows(events, dt_us, window_steps, factor):
    """(wall s spent binning, steps, set bins); the set-bin count is taken outside the timing."""
    sensor = DAVIS346
    start = time.perf_counter()
    if factor > 1:
        events, sensor = downsample_events(events, sensor, factor)
    wall = time.perf_counter() - start
    t0 = int(events["t"][0])
    total_steps = (int(events["t"][-1]) - t0) // dt_us + 1
    set_bins = 0
    for first in range(0, total_steps, window_steps):
        start = time.perf_counter()
        lo, hi = time_index(events, [t0 + first * dt_us, t0 + (first + window_steps) * dt_us])
        n = min(window_steps, total_steps - first)
        spikes = bin_events(events[lo:hi], sensor, dt_us, t_start=t0 + first * dt_us, n_steps=n)
        wall += time.perf_counter() - start
        set_bins += int(torch.count_nonzero(spikes))
    return wall, total_steps, set_bins


def streaming(events, dt_us, chunk, factor):
    """(wall s spent in push/flush, steps, set bins)."""
    binner = StreamingBinner(DAVIS346, dt_us, downsample=factor)
    steps = set_bins = 0
    wall = 0.0
    chunks = [events[i : i + chunk] for i in range(0, events.shape[0], chunk)]
    for k in range(len(chunks) + 1):
        start = time.perf_counter()
        out = binner.push(chunks[k]) if k < len(chunks) else binner.flush()
        wall += time.perf_counter() - start
        steps += out.shape[0]
        set_bins += int(torch.count_nonzero(out))
    return wall, steps, set_bins


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--events", type=int, default=3_000_000)
    parser.add_argument("--rate", type=float, default=1e6, help="uniform input, events/s")
    parser.add_argument("--dt-us", type=int, default=5000)
    parser.add_argument("--window-steps", type=int, default=200)
    parser.add_argument("--chunk", type=int, nargs="+", default=[1000, 50_000])
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args(argv)

    inputs = {"real (tiled)": tiled_real(args.events), "uniform": uniform(args.events, args.rate)}
    runs = []
    for name, events in inputs.items():
        for factor in (1, 2):
            runs.append(
                (name, factor, "whole", lambda e=events, f=factor: whole_windows(e, args.dt_us, args.window_steps, f))
            )
            for chunk in args.chunk:
                runs.append(
                    (
                        name,
                        factor,
                        f"stream/{chunk}",
                        lambda e=events, f=factor, c=chunk: streaming(e, args.dt_us, c, f),
                    )
                )

    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; dt = {args.dt_us} us; "
        f"whole = bin_events per {args.window_steps}-step window; stream/N = StreamingBinner, N-event chunks"
    )
    rows = []
    check = {}
    for name, factor, mode, run in tqdm(runs, desc="benchmark"):
        best = float("inf")
        for _ in range(args.repeats):
            wall, steps, set_bins = run()
            best = min(best, wall)
        # both paths must agree on what they produced
        key = (name, factor)
        check.setdefault(key, (steps, set_bins))
        assert check[key] == (steps, set_bins), f"{name} x{factor} {mode}: {(steps, set_bins)} != {check[key]}"
        events = inputs[name]
        simulated_s = steps * args.dt_us * 1e-6
        rows.append((name, factor, mode, events.shape[0], steps, best, events.shape[0] / best, simulated_s / best))
    print(
        f"{'input':<13} {'down':>4} {'mode':<13} {'events':>9} {'steps':>7} {'wall s':>7} {'Mev/s':>7} {'RT factor':>9}"
    )
    for name, factor, mode, n, steps, wall, ev_s, rtf in rows:
        print(f"{name:<13} {factor:>4} {mode:<13} {n:>9} {steps:>7} {wall:>7.3f} {ev_s / 1e6:>7.2f} {rtf:>9.1f}")


if __name__ == "__main__":
    main()
