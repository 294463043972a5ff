"""The machine's limit for one learner step: bytes moved and FLOPs per step against measured bandwidth and GEMM rate.

`bench_learner.py` says how fast the learner *is*; this script says how fast it *could* be on this
machine, so the distance to the limit is visible beside every figure (issue "Speed, unblocked").

What it counts, from a learner of ``--preset`` as ``snn-cl-run preset=NAME`` builds it at the
vtest-drone input size (``people``, the default network: P = 2,255 patches of N = 2 x 10 x 10
inputs, readout 5 x 5; ``paper``: P = 609 patches of N = 2 x 30 x 30, readout 12 x 12; M = 64 atoms):

* **state traffic** — every buffer of the learner that holds one entry per (patch, input) pair, i.e.
  the error layer's current, both push-pull membranes, its spike indicators and the STDP post trace
  (``numel >= P * N``, less the rate window's ring, of which a step touches one slot), found by
  walking the module tree, not by a hand-kept list.  Every step reads
  and writes each at least once (the leaky updates touch every entry), so ``2 x bytes`` is the least
  memory traffic of a step whatever the kernels do;
* **dense FLOPs** — the six P x N x M products of a step (Phi^T s, Phi c, the two STDP outer
  products and the TD synapse's two terms), the Gram matrix Phi^T Phi (N x M x M) and the lateral
  product (P x M x M), and the readout's convolution with its two gradients (3 x P x M x k_r^2).
  Spike-driven kernels skip the zero rows, so for them this is an upper bound of the work, not a
  lower bound.

What it measures, at each ``--threads`` setting, best of ``--repeats``:

* **bandwidth**: ``torch.mul(a, c, out=b)`` over arrays far larger than the caches (read + write),
  and the same over a set of arrays the size of the state above (what the step really streams; it
  may partly stay in the last-level cache);
* **GEMM rate**: ``torch.mm`` at the step's own shapes, [P, N] x [N, M], [P, M] x [M, N] and
  [N, P] x [P, M].

Printed: each rate, then the two lower bounds of a step's time (traffic / bandwidth, FLOPs at each
product's GEMM rate) and the steps/s and real-time factor (200 steps/s is real time at dt = 5 ms)
they allow: for dense products the larger of the two bounds, for products that follow the spikes
(whose FLOPs shrink with the spike counts) the traffic alone.

    .venv/bin/python benchmarks/bench_limits.py --preset people --threads 1 2 [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch

REAL_TIME_STEPS_PER_S = 200.0  # dt = 5 ms


def step_counts(preset: str = "people") -> dict:
    """Bytes of the per-pair state and the dense FLOPs of one learner step of the preset's network."""
    from _presets import preset_config

    from snn_cl.learn import ContinualDetector

    det = ContinualDetector(preset_config(preset))
    cfg = det.config
    P = det.snn.n_patches
    N = cfg.in_channels * cfg.kernel_size**2
    M = cfg.n_kernels
    big = {}
    for name, tensor in list(det.named_buffers()) + list(det.named_parameters()):
        if name.endswith("history"):  # the rate window's ring: one slot of it is touched a step
            continue
        if tensor.numel() >= P * N and tensor.dtype.is_floating_point:
            big[name] = tensor.numel() * tensor.element_size()
    readout_k = det.readout.weight.shape[-1] if hasattr(det.readout, "weight") else 12
    # (FLOPs, the GEMM shape whose measured rate it runs at)
    flops = {
        "Phi^T s (2PNM)": (2 * P * N * M, "PN_NM"),
        "Phi c (2PMN)": (2 * P * M * N, "PM_MN"),
        "2 STDP outer products (2 x 2NPM)": (2 * 2 * N * P * M, "NP_PM"),
        "2 TD terms (2 x 2NPM)": (2 * 2 * N * P * M, "NP_PM"),
        "Gram Phi^T Phi (2NM^2)": (2 * N * M * M, "PN_NM"),
        "lateral (2PM^2)": (2 * P * M * M, "PN_NM"),
        f"readout conv + 2 gradients (3 x 2PMk^2, k = {readout_k})": (3 * 2 * P * M * readout_k**2, "PN_NM"),
    }
    return {
        "P": P,
        "N": N,
        "M": M,
        "state_buffers": big,
        "state_bytes": sum(big.values()),
        "traffic_bytes": 2 * sum(big.values()),
        "flops": flops,
        "total_flops": sum(f for f, _ in flops.values()),
    }


def _best(fn, repeats: int) -> float:
    fn()  # warm-up (page faults, thread pool)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bandwidth(n_bytes: int, n_arrays: int, repeats: int) -> float:
    """GB/s of ``b = a * c`` (one read, one write per element) over ``n_arrays`` arrays of ``n_bytes`` in all."""
    per = max(1, n_bytes // n_arrays // 4)
    src = [torch.rand(per) for _ in range(n_arrays)]
    dst = [torch.empty(per) for _ in range(n_arrays)]

    def run():
        for a, b in zip(src, dst):
            torch.mul(a, 1.0001, out=b)

    return 2 * per * 4 * n_arrays / _best(run, repeats) / 1e9


def gemm_rate(m: int, k: int, n: int, repeats: int) -> float:
    """GFLOP/s of ``torch.mm`` of [m, k] x [k, n] (2mkn FLOPs)."""
    a, b = torch.rand(m, k), torch.rand(k, n)
    out = torch.empty(m, n)
    inner = 10

    def run():
        for _ in range(inner):
            torch.mm(a, b, out=out)

    return 2 * m * k * n * inner / _best(run, repeats) / 1e9


def load_average() -> float:
    return os.getloadavg()[0]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", choices=("people", "paper"), default="people", help="the network (default people)")
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--big-mb", type=int, default=512, help="array size for the out-of-cache bandwidth")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    counts = step_counts(args.preset)
    P, N, M = counts["P"], counts["N"], counts["M"]
    print(
        f"preset {args.preset}: P = {P} patches, N = {N} inputs, M = {M} atoms; "
        f"CPU capability {torch.backends.cpu.get_cpu_capability()}"
    )
    print(
        f"per-pair state: {len(counts['state_buffers'])} buffers, {counts['state_bytes'] / 1e6:.1f} MB "
        f"({', '.join(counts['state_buffers'])}); least traffic per step {counts['traffic_bytes'] / 1e6:.1f} MB"
    )
    for name, (f, _) in counts["flops"].items():
        print(f"  {name}: {f / 1e6:.1f} MFLOP")
    print(f"dense FLOPs per step: {counts['total_flops'] / 1e6:.0f} MFLOP")

    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        load_before = load_average()
        row = {
            "threads": threads,
            "bandwidth_big_GBps": bandwidth(args.big_mb * 2**20, 1, args.repeats // 4 or 1),
            "bandwidth_state_GBps": bandwidth(counts["state_bytes"], len(counts["state_buffers"]), args.repeats),
            "gemm_GFLOPs": {
                "PN_NM": gemm_rate(P, N, M, args.repeats),
                "PM_MN": gemm_rate(P, M, N, args.repeats),
                "NP_PM": gemm_rate(N, P, M, args.repeats),
            },
        }
        row["load_before"], row["load_after"] = load_before, load_average()
        t_mem = counts["traffic_bytes"] / (row["bandwidth_state_GBps"] * 1e9)
        t_flop = sum(f / (row["gemm_GFLOPs"][shape] * 1e9) for f, shape in counts["flops"].values())
        row.update(
            t_memory_ms=1e3 * t_mem,
            t_flops_ms=1e3 * t_flop,
            dense_limit_steps_per_s=1.0 / max(t_mem, t_flop),
            spike_driven_limit_steps_per_s=1.0 / t_mem,
        )
        rows.append(row)
        g = row["gemm_GFLOPs"]
        print(
            f"{threads} thread(s), load {load_before:.2f}->{row['load_after']:.2f}: bandwidth "
            f"{row['bandwidth_big_GBps']:.1f} GB/s ({args.big_mb} MB), {row['bandwidth_state_GBps']:.1f} GB/s "
            f"(state-sized); GEMM {g['PN_NM']:.0f} / {g['PM_MN']:.0f} / {g['NP_PM']:.0f} GFLOP/s "
            f"([P,N]x[N,M] / [P,M]x[M,N] / [N,P]x[P,M])"
        )
        d, s_ = row["dense_limit_steps_per_s"], row["spike_driven_limit_steps_per_s"]
        print(
            f"   least time per step: state traffic {row['t_memory_ms']:.2f} ms, dense FLOPs {row['t_flops_ms']:.2f} ms "
            f"-> dense products: at most {d:.0f} steps/s ({d / REAL_TIME_STEPS_PER_S:.2f}x real time); "
            f"products following the spikes (traffic-bound): at most {s_:.0f} steps/s "
            f"({s_ / REAL_TIME_STEPS_PER_S:.2f}x)"
        )
    result = {"preset": args.preset, "counts": {k: v for k, v in counts.items()}, "rows": rows}
    if args.json:
        from snn_cl._atomic import atomic_path

        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
