"""Throughput of ``ContinualDetector.forward`` over B streams: one batched detector against B
single-stream detectors run one after the other.

Paper configuration (130 x 173 input, 64 kernels of 30 x 30 at stride 5, 21 x 29 map), random
DVS-like input (each bin set with probability ``--density`` per step; vtest-drone has ~3 %).

Modes:
  inference  ``export_inference(streams=B)``: one network whose tensors carry the B streams in
             their batch dimension, against B single-stream inference networks
  learning   ``ContinualDetector(streams=B)`` in ``train()`` mode with a label every 10 steps: B
             independent learners stepped in turn, against B separate learners

Prints, per mode and B, stream-steps per second (B x T / wall time) of each way and their ratio,
and the machine's load average before and after (the machine may be shared: compare figures
taken at the same load).  Threads are fixed (``--threads``, default 1) so the figures do not
follow the load.

    python benchmarks/bench_forward.py --streams 1 4 8 --steps 100
    python benchmarks/bench_forward.py --modes inference --streams 8 --threads 2
"""

from __future__ import annotations

import argparse
import json
import os
import time

MODES = ("inference", "learning")


def _frames(steps, streams, density, seed):
    import torch

    g = torch.Generator().manual_seed(seed)
    return torch.rand(steps, streams, 2, 130, 173, generator=g) < density


def _labels(steps, streams, grid):
    import torch

    y = torch.zeros(grid)
    y[8:14, 10:16] = 1.0
    return {t: y.expand(streams, *grid).clone() for t in range(0, steps, 10)}


def _build(mode, streams):
    from snn_cl.learn import ContinualDetector

    if mode == "inference":
        return ContinualDetector().export_inference(streams=streams)
    return ContinualDetector(streams=streams).train()


def measure(mode: str, streams: int, steps: int, warmup: int, density: float, seed: int, rounds: int) -> dict:
    x = _frames(warmup + steps, streams, density, seed)
    labels = _labels(warmup + steps, streams, (21, 29)) if mode == "learning" else None
    head = {t: m for t, m in (labels or {}).items() if t < warmup} or None
    tail = {t - warmup: m for t, m in (labels or {}).items() if t >= warmup} or None
    one = lambda lab, b: None if lab is None else {t: m[b] for t, m in lab.items()}
    batched = _build(mode, streams)  # B streams in one detector
    singles = [_build(mode, 1) for _ in range(streams)]  # B single-stream detectors, one after the other
    batched(x[:warmup], head)
    for b, det in enumerate(singles):
        det(x[:warmup, b], one(head, b))
    batched_s = loop_s = 0.0
    for _ in range(rounds):  # in turns, so that a change of the machine's load hits both ways
        t0 = time.perf_counter()
        batched(x[warmup:], tail)
        t1 = time.perf_counter()
        for b, det in enumerate(singles):
            det(x[warmup:, b], one(tail, b))
        t2 = time.perf_counter()
        batched_s += t1 - t0
        loop_s += t2 - t1
    n = rounds * streams * steps
    return {
        "mode": mode,
        "streams": streams,
        "steps": rounds * steps,
        "batched_stream_steps_per_s": n / batched_s,
        "loop_stream_steps_per_s": n / loop_s,
        "speedup": loop_s / batched_s,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES), help="what to measure")
    parser.add_argument("--streams", nargs="+", type=int, default=[1, 4, 8], help="batch sizes B")
    parser.add_argument("--steps", type=int, default=100, help="timed steps per stream")
    parser.add_argument("--warmup", type=int, default=20, help="untimed steps per stream first")
    parser.add_argument("--rounds", type=int, default=2, help="the two ways timed in turns, this often")
    parser.add_argument("--density", type=float, default=0.03, help="probability of a spike per bin and step")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON object per line")
    args = parser.parse_args(argv)

    import torch

    from snn_cl.nn import backend

    torch.set_num_threads(args.threads)
    backend.load()  # the C++ kernels built before any timing
    load_before = os.getloadavg()
    rows = [
        measure(mode, b, args.steps, args.warmup, args.density, args.seed, args.rounds)
        for mode in args.modes
        for b in args.streams
    ]
    load_after = os.getloadavg()
    if args.json:
        for row in rows:
            print(json.dumps(row))
    else:
        print(f"threads {args.threads}, density {args.density}, {args.rounds} x {args.steps} timed steps per stream")
        print(f"{'mode':10s} {'B':>3s} {'batched':>14s} {'B loops':>14s} {'ratio':>6s}   (stream-steps/s)")
        for r in rows:
            print(
                f"{r['mode']:10s} {r['streams']:3d} {r['batched_stream_steps_per_s']:14.1f} "
                f"{r['loop_stream_steps_per_s']:14.1f} {r['speedup']:6.2f}"
            )
    print(
        f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} ({os.cpu_count()} CPUs), "
        f"this process's nice {os.nice(0)}"
    )


if __name__ == "__main__":
    main()
