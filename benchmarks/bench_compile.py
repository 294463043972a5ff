"""What ``torch.compile`` gives the inference network: steps per second of the eager step against
the compiled one (``ContinualDetector.compile_step``), paper configuration.

The network is ``ContinualDetector().export_inference(streams=B)`` in ``eval()`` mode (coding
layer, rate window, eqs. ``norm`` / ``norm2``, readout, sigmoid) on random DVS-like input (each
bin set with probability ``--density`` per step).  Each backend runs the same frames after its own
warm-up (the compile happens there, and its time is printed); the two are timed in turns
(``--rounds``) so that a change of the machine's load hits both.  Also printed: the largest
difference between the compiled and the eager maps, and the load average before and after (the
machine may be shared).

    python benchmarks/bench_compile.py --streams 1 8 --steps 100
    python benchmarks/bench_compile.py --backends inductor aot_eager --threads 2
"""

from __future__ import annotations

import argparse
import os
import time


def measure(streams: int, steps: int, warmup: int, density: float, backend: str, rounds: int, seed: int) -> dict:
    import torch

    from snn_cl.learn import ContinualDetector

    g = torch.Generator().manual_seed(seed)
    x = torch.rand(warmup + steps, streams, 2, 130, 173, generator=g) < density
    eager = ContinualDetector().export_inference(streams=streams)
    compiled = ContinualDetector().export_inference(streams=streams).compile_step(backend=backend)
    eager(x[:warmup])
    t0 = time.perf_counter()
    compiled(x[:warmup])  # the trace and the compile happen at the first call
    compile_s = time.perf_counter() - t0
    eager_s = compiled_s = 0.0
    diff = 0.0
    for _ in range(rounds):  # both go on with the same frames: the same input history
        t0 = time.perf_counter()
        a = eager(x[warmup:])
        t1 = time.perf_counter()
        b = compiled(x[warmup:])
        t2 = time.perf_counter()
        eager_s += t1 - t0
        compiled_s += t2 - t1
        diff = max(diff, float((a - b).abs().max()))
    torch._dynamo.reset()
    n = rounds * steps
    return {
        "streams": streams,
        "backend": backend,
        "eager_steps_per_s": n / eager_s,
        "compiled_steps_per_s": n / compiled_s,
        "speedup": eager_s / compiled_s,
        "compile_s": compile_s,
        "max_abs_diff": diff,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--streams", nargs="+", type=int, default=[1, 8], help="batch sizes B")
    parser.add_argument("--backends", nargs="+", default=["inductor"], help="torch.compile backends")
    parser.add_argument("--steps", type=int, default=100, help="timed steps per round")
    parser.add_argument("--warmup", type=int, default=10, help="untimed steps first (the compile among them)")
    parser.add_argument("--rounds", type=int, default=3, help="eager and compiled timed in turns, this often")
    parser.add_argument("--density", type=float, default=0.03, help="probability of a spike per bin and step")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    import torch

    from snn_cl.nn import backend

    torch.set_num_threads(args.threads)
    backend.load()
    load_before = os.getloadavg()
    rows = [
        measure(b, args.steps, args.warmup, args.density, name, args.rounds, args.seed)
        for name in args.backends
        for b in args.streams
    ]
    load_after = os.getloadavg()
    print(f"threads {args.threads}, density {args.density}, {args.rounds} x {args.steps} timed steps")
    print(f"{'backend':10s} {'B':>3s} {'eager':>9s} {'compiled':>9s} {'ratio':>6s} {'compile s':>10s} {'max diff':>9s}")
    for r in rows:
        print(
            f"{r['backend']:10s} {r['streams']:3d} {r['eager_steps_per_s']:9.1f} {r['compiled_steps_per_s']:9.1f} "
            f"{r['speedup']:6.2f} {r['compile_s']:10.1f} {r['max_abs_diff']:9.1e}"
        )
    print("(steps/s of the whole batch; multiply by B for stream-steps/s)")
    print(
        f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} ({os.cpu_count()} CPUs), "
        f"this process's nice {os.nice(0)}"
    )


if __name__ == "__main__":
    main()
