"""Real-time factor of the paper-size ConvDLBP network on random DVS-like input.

Paper configuration (Tables paramsdvstrain1/2): 130 x 173 input, 2 polarity channels, 64 kernels of
30 x 30 at stride 5 (609 patches x 1800 error-neuron pairs), dt = 5 ms, so real time = 200 steps/s.
Input: each step, every one of the 2 x 130 x 173 bins is set independently with probability
``density`` (vtest-drone has ~3 % per step, docs/data.md).

Modes:
  inference      coding layer only (what inference needs)
  error-layer    coding and error layers, no learning
  learning       + negative trace STDP on Phi (lambda_u = 0.2) with the exact lateral W~ = Phi^T Phi
  learning+td    + the TD-feedback synapse driven by a fixed random v (lambda_s = 0.8)

Prints steps/s, real-time factor (simulated s / wall s), input events/s processed, the peak
resident memory of a fresh process per configuration (CPU; "import MB" is the same process right
after importing torch and snn_cl) or the peak CUDA allocation, the size of the network's own
tensors (parameters + state buffers + traces, "state MB") and the fraction of coding neurons
spiking in the last step.

The network runs with its defaults (the fused C++ error-layer kernel, ``ConvDLBP(fused=True)``);
``--eager`` runs the eager reference kernels, ``--sparse`` the opt-in spike-driven kernels
(``ConvDLBP(sparse_kernels=True)``: error layer, trace STDP, TD synapse).  For the whole learner on
real input see ``benchmarks/bench_learner.py``.

    python benchmarks/bench_network.py --densities 0.01 0.03 0.05 --steps 200
    python benchmarks/bench_network.py --device cuda
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import time

MODES = ("inference", "error-layer", "learning", "learning+td")


def _run(
    mode: str,
    density: float,
    steps: int,
    warmup: int,
    device: str,
    threads: int | None,
    seed: int,
    fused: bool,
    sparse: bool,
    queue,
):
    import torch

    from snn_cl.nn import TDFeedbackSynapse, conv_dlbp

    if threads:
        torch.set_num_threads(threads)
    baseline_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # after importing torch
    g = torch.Generator(device="cpu").manual_seed(seed)
    net = conv_dlbp(error_layer=(mode != "inference"), fused=fused, sparse_kernels=sparse).to(device)
    td = None
    if mode.startswith("learning"):
        net.add_phi_stdp("trace", negative=True, strength=0.2)
    if mode == "learning+td":
        td = TDFeedbackSynapse(net, strength=0.8)
        v = torch.randn(1, net.n_kernels, *net.grid, generator=g).to(device) * 0.3
    tensors = list(net.parameters()) + list(net.buffers()) + (list(td.buffers()) if td is not None else [])
    state_mb = sum(t.numel() * t.element_size() for t in tensors) / 2**20
    frames = (torch.rand(warmup + steps, 1, 2, 130, 173, generator=g) < density).to(device)
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    for k in range(warmup):
        net(frames[k])
        if td is not None:
            td(v)
    sync()
    t0 = time.perf_counter()
    for k in range(warmup, warmup + steps):
        net(frames[k])
        if td is not None:
            td(v)
    sync()
    wall = time.perf_counter() - t0
    events = int(frames[warmup:].sum())
    if device.startswith("cuda"):
        peak_mb = torch.cuda.max_memory_allocated() / 2**20
    else:
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    queue.put(
        dict(
            mode=mode,
            density=density,
            device=device,
            threads=torch.get_num_threads(),
            steps_per_s=steps / wall,
            realtime_factor=steps * net.dt / wall,
            events_per_s=events / wall,
            peak_mb=peak_mb,
            state_mb=state_mb,
            baseline_mb=baseline_mb,
            coding_spike_fraction=float(net.coding_spikes.abs().mean()),
        )
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--densities", type=float, nargs="+", default=[0.01, 0.03, 0.05])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eager", action="store_true", help="the eager kernels (ConvDLBP(fused=False))")
    ap.add_argument("--sparse", action="store_true", help="the opt-in spike-driven kernels (sparse_kernels=True)")
    ap.add_argument("--json", default=None, help="also write the results to this file")
    args = ap.parse_args(argv)

    ctx = mp.get_context("spawn")  # a fresh process per configuration: its peak RSS is its own
    results = []
    print(
        f"{'mode':<12} {'density':>7} {'steps/s':>9} {'RTF':>6} {'Mev/s':>7} {'peak MB':>8} {'import MB':>9} "
        f"{'state MB':>8} {'coding':>7}"
    )
    for density in args.densities:
        for mode in args.modes:
            q = ctx.Queue()
            p = ctx.Process(
                target=_run,
                args=(
                    mode,
                    density,
                    args.steps,
                    args.warmup,
                    args.device,
                    args.threads,
                    args.seed,
                    not args.eager,
                    args.sparse,
                    q,
                ),
            )
            p.start()
            r = q.get()
            p.join()
            results.append(r)
            print(
                f"{mode:<12} {density:>7.3f} {r['steps_per_s']:>9.1f} {r['realtime_factor']:>6.2f} "
                f"{r['events_per_s'] / 1e6:>7.2f} {r['peak_mb']:>8.0f} {r['baseline_mb']:>9.0f} "
                f"{r['state_mb']:>8.1f} {r['coding_spike_fraction']:>7.3f}",
                flush=True,
            )
    print(
        f"device={args.device} threads={results[0]['threads']} fused={not args.eager} sparse={args.sparse}; "
        "real time = 200 steps/s (dt = 5 ms); "
        "RTF = simulated s / wall s"
    )
    if args.json:
        import os
        import tempfile

        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(args.json)) or ".", suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(results, f, indent=2)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
