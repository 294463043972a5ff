"""Our whole learner beside a peer library's single conv-STDP layer, in one process, on the same real input.

Timed, interleaved block by block (order A B C D, D C B A, ...: a machine whose load changes affects
all alike, so the same-run ratios are the figures to trust on a shared machine), each on vtest-drone
sequence ``--sequence`` (events halved to 173 x 130, binned at dt = 5 ms: input ``2 x 130 x 173``
binary per step, as ``snn_cl.learn.prepare_input`` gives it, with the default oracle's labels):

* ``learner``: the whole continual learner, ``ContinualDetector.step(spikes, label)`` of
  ``--preset`` (``snn-cl-run preset=NAME``'s config, with its default spike-driven kernels): coding
  and error layers, negative trace STDP on Phi, the rate window, eqs. ``norm``/``norm2``, the readout,
  focal loss, backward and Adam, the TD-feedback synapse (benchmarks/bench_learner.py splits it by stage);
* ``blas`` (``--blas``): the same on the BLAS / oneDNN products (``model.sparse_kernels=false``, as
  ``bench_learner.py --blas``);
* ``inference``: the exported inference network (coding layer + readout, learning off), exported from
  the learner after its warm-up;
* ``bindsnet``: BindsNET 0.3.4's single layer of the same size, the way its convolutional STDP example
  builds one: ``Input(shape=(2, H, W), traces=True)`` -> ``Conv2dConnection`` (M filters of
  ``2 x l x l`` at stride d, ``PostPre`` STDP, nu = (1e-4, 1e-2), weights in [0, 1]) ->
  ``LIFNodes(shape=(M, D_x, D_y), traces=True)`` (``--bindsnet-nodes diehl-cook``: its adaptive-threshold
  ``DiehlAndCookNodes``), learning on, stepped one dt per call as BindsNET runs time:
  ``network.run({"X": spikes[None, None]}, time=dt)`` with ``Network(dt=5.0)`` (ms), one
  simulation step per call.

What is comparable and what is not: the same input tensors, the same network size (M kernels of
``2 x l x l`` shared over the same D_x x D_y patch grid: the same number of synapses and of first-layer
neurons; checked before timing), STDP on at every step in both.  BindsNET's layer is *one* layer:
conv current, LIF update, the input and output traces and PostPre's two products over an im2col of the
whole input.  Ours is the whole learner, the figure the comparison is about: besides its coding layer
(push-pull LIF pairs, lateral inhibition through W~ = Phi^T Phi) it runs an error layer of N neurons
per patch, the rate window, the normalisations, a trained readout (autograd + Adam) and the TD
synapse, none of which BindsNET's layer has.  The example's recurrent inhibition among filters is left
out (a dense ``(M D_x D_y)^2`` weight: 2e10 synapses at the default preset), and so is its weight
normalisation (``--bindsnet-norm``: ``norm = 0.4 l^2`` per filter after every call, as the example),
both of which would only slow BindsNET down.

One step is one dt of input (5 ms) for every variant; real time is 200 steps/s.  Printed per variant
and thread setting (``--threads``: integers, fixed with ``snn_cl.runtime.set_threads`` for all):
steps/s, real-time factor, steps per second of the process's CPU time, and against BindsNET the median
over paired blocks of (BindsNET's block wall time / the variant's), in wall and in CPU time; with the
torch CPU capability, the CPU model, the 1-minute load average before and after and the cores' worth
of CPU the machine's other processes used meanwhile.

BindsNET is not a dependency of snn_cl (it brings an Atari emulator and a GUI OpenCV): it lives in a
venv of its own, set up as benchmarks/peers-requirements.txt says (that venv links the project venv's
torch instead of installing it again).  Without it the script says so in one line and times ours.

    SNN_CL_ASSETS=/work/shared/data .peers-venv/bin/python benchmarks/bench_peers.py --threads 1 2 --blas
    ... --preset paper  # kernel 30, stride 5: 609 patches of 1,800 inputs
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import sys
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
import torch
from _presets import PRESETS, describe, preset_config  # benchmarks/_presets.py
from bench_learner import LoadMeter, blas_path, vtest_drone_steps

REAL_TIME_STEPS_PER_S = 200  # dt = 5 ms
BINDSNET_NODES = ("lif", "diehl-cook")


# ---------------------------------------------------------------------------------------- the peer
def bindsnet_status() -> tuple[str | None, str]:
    """(BindsNET's version or None, one line saying which)."""
    try:
        import bindsnet  # imports gymnasium, ale_py, pandas and tensorboardX as well

        v = version("bindsnet")
    except ImportError as exc:
        return None, (
            f"BindsNET is not installed for {sys.executable} ({exc}): its single layer is left out; "
            "set up its venv as benchmarks/peers-requirements.txt says"
        )
    return v, f"BindsNET {v} from {Path(bindsnet.__file__).parent}"


class BindsnetLayer:
    """BindsNET's single conv-STDP layer of the learner's size; ``step(spikes)`` runs one dt."""

    def __init__(self, config, nodes: str = "lif", norm: bool = False):
        from bindsnet.learning import PostPre
        from bindsnet.network import Network
        from bindsnet.network.nodes import DiehlAndCookNodes, Input, LIFNodes
        from bindsnet.network.topology import Conv2dConnection

        from snn_cl.nn import patch_grid

        torch.manual_seed(config.seed)
        C, H, W, l, d, M = (
            config.in_channels,
            config.height,
            config.width,
            config.kernel_size,
            config.stride,
            config.n_kernels,
        )
        Dx, Dy = patch_grid(H, W, l, d)  # rows, columns of the patch grid
        self.dt_ms = 1e3 * config.dt
        self.shape = (1, 1, C, H, W)  # [time, batch, C, H, W]
        self.network = Network(dt=self.dt_ms, batch_size=1, learning=True)
        source = Input(shape=(C, H, W), traces=True)
        target = (LIFNodes if nodes == "lif" else DiehlAndCookNodes)(shape=(M, Dx, Dy), traces=True)
        self.connection = Conv2dConnection(
            source,
            target,
            kernel_size=l,
            stride=d,
            update_rule=PostPre,
            nu=(1e-4, 1e-2),
            wmin=0.0,
            wmax=1.0,
            norm=0.4 * l**2 if norm else None,
        )
        self.network.add_layer(source, name="X")
        self.network.add_layer(target, name="Y")
        self.network.add_connection(self.connection, source="X", target="Y")
        self.target = target
        self.w0 = self.connection.w.detach().clone()
        self.output_spikes = 0
        self.steps = 0

    def step(self, spikes: torch.Tensor) -> None:
        self.network.run(inputs={"X": spikes.view(self.shape)}, time=self.dt_ms)
        self.output_spikes += int(self.target.s.sum())
        self.steps += 1

    @property
    def n_synapses(self) -> int:
        return self.connection.w.numel()

    @property
    def n_neurons(self) -> int:
        return self.target.n

    def activity(self) -> dict:
        """Evidence the layer did the work: its output spike density and how far STDP moved the weights."""
        return {
            "output_density": self.output_spikes / max(1, self.steps * self.target.n),
            "weight_change_l1": float((self.connection.w - self.w0).abs().sum()),
        }


# ---------------------------------------------------------------------------------------- ours
class OurVariant:
    """A ``step(spikes, label)`` callable of ours, with what it reports afterwards."""

    def __init__(self, name, step, det):
        self.name, self.step, self.det = name, step, det

    def activity(self) -> dict:
        return {"coding_density": float(self.det.snn.coding_spikes.abs().mean())}


def sizes_match(config, layer: BindsnetLayer) -> None:
    """The same synapses and first-layer neurons as ours, or a one-line error before any timing."""
    from snn_cl.nn import patch_grid

    Dx, Dy = patch_grid(config.height, config.width, config.kernel_size, config.stride)
    ours_synapses = config.in_channels * config.kernel_size**2 * config.n_kernels
    ours_neurons = Dx * Dy * config.n_kernels
    if (layer.n_synapses, layer.n_neurons) != (ours_synapses, ours_neurons):
        raise SystemExit(
            f"bench_peers: BindsNET's layer has {layer.n_synapses} synapses / {layer.n_neurons} neurons, "
            f"ours {ours_synapses} / {ours_neurons}: not the same network size"
        )


# ---------------------------------------------------------------------------------------- measurement
def build_variants(config, blas: bool, bindsnet: bool, bindsnet_nodes: str = "lif", bindsnet_norm: bool = False):
    """``{name: (make, kind)}``: ``make()`` builds the variant; kind "learner", "inference" or "peer"."""
    from snn_cl.learn import ContinualDetector

    variants = {"learner": (lambda: ContinualDetector(config), "learner")}
    if blas:
        variants["blas"] = (lambda: blas_path(ContinualDetector(config)), "learner")
    variants["inference"] = (None, "inference")  # exported from "learner" after its warm-up
    if bindsnet:
        variants["bindsnet"] = (lambda: BindsnetLayer(config, bindsnet_nodes, bindsnet_norm), "peer")
    return variants


def measure(steps, variants, threads: int, warmup: int, block: int) -> dict:
    """Every variant fresh, warmed up on ``steps[:warmup]``, then timed on the rest in interleaved blocks."""
    from snn_cl import runtime

    runtime.set_threads(threads)
    built = {}
    for name, (make, kind) in variants.items():
        if kind == "learner":
            det = make()
            built[name] = OurVariant(name, det.step, det)
        elif kind == "peer":
            built[name] = make()
    for name, runner in built.items():
        for spikes, label in steps[:warmup]:
            runner.step(spikes) if isinstance(runner, BindsnetLayer) else runner.step(spikes, label)
    if "inference" in variants:
        net = built["learner"].det.export_inference()
        for spikes, _ in steps[:warmup]:
            net.step(spikes)
        built["inference"] = OurVariant("inference", lambda spikes, label: net.step(spikes), net)
    names = list(variants)
    walls = {name: [] for name in names}
    cpus = {name: [] for name in names}
    n_blocks = (len(steps) - warmup) // block
    if n_blocks < 1:
        raise SystemExit(f"bench_peers: {len(steps) - warmup} timed steps make no block of {block}")
    with LoadMeter() as meter:
        for b in range(n_blocks):
            chunk = steps[warmup + b * block : warmup + (b + 1) * block]
            for name in names if b % 2 == 0 else names[::-1]:
                runner = built[name]
                peer = isinstance(runner, BindsnetLayer)
                c0, t0 = time.process_time(), time.perf_counter()
                for spikes, label in chunk:
                    runner.step(spikes) if peer else runner.step(spikes, label)
                walls[name].append(time.perf_counter() - t0)
                cpus[name].append(time.process_time() - c0)
    n = n_blocks * block
    results = {}
    for name in names:
        r = {
            "steps_per_s": n / sum(walls[name]),
            "rtf": n / sum(walls[name]) / REAL_TIME_STEPS_PER_S,
            "steps_per_cpu_s": n / sum(cpus[name]),
            "blocks_s": walls[name],
            **built[name].activity(),
        }
        if "bindsnet" in names and name != "bindsnet":
            r["vs_bindsnet"] = float(np.median([p / o for p, o in zip(walls["bindsnet"], walls[name])]))
            r["vs_bindsnet_cpu"] = float(np.median([p / o for p, o in zip(cpus["bindsnet"], cpus[name])]))
        results[name] = r
    return {
        "threads": threads,
        "steps": n,
        "block": block,
        "load": meter.load,
        "others_cores": meter.others,
        "variants": results,
    }


# ---------------------------------------------------------------------------------------- report
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def print_rows(res: dict) -> None:
    others = "n/a" if res["others_cores"] is None else f"{res['others_cores']:.2f}"
    for name, r in res["variants"].items():
        ratio = f"x{r['vs_bindsnet']:5.2f} (cpu x{r['vs_bindsnet_cpu']:5.2f})" if "vs_bindsnet" in r else f"{'':19}"
        extra = ", ".join(f"{k} {v:.3g}" for k, v in r.items() if k.endswith(("density", "_l1")))
        print(
            f"{res['threads']:>3} {name:<10} {r['steps_per_s']:8.1f} {r['rtf']:6.2f}x {r['steps_per_cpu_s']:8.1f}  "
            f"{ratio}  load {res['load'][0]:4.2f}->{res['load'][1]:4.2f} others {others}  {extra}",
            flush=True,
        )


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=PRESETS, default="people", help="the network: people (default) or paper")
    ap.add_argument("--sequence", type=int, default=0, choices=(0, 1, 2), help="vtest-drone sequence")
    ap.add_argument("--first", type=int, default=0, help="first step of the sequence used")
    ap.add_argument("--steps", type=int, default=300, help="timed steps per variant and thread setting")
    ap.add_argument("--warmup", type=int, default=40)
    ap.add_argument("--block", type=int, default=20, help="steps per interleaved block")
    ap.add_argument("--threads", nargs="+", type=_threads, default=[1, 2], help="torch threads, integers >= 1")
    ap.add_argument("--blas", action="store_true", help="also our learner on the BLAS / oneDNN products")
    ap.add_argument("--bindsnet-nodes", choices=BINDSNET_NODES, default="lif")
    ap.add_argument("--bindsnet-norm", action="store_true", help="BindsNET's per-filter weight normalisation too")
    ap.add_argument("--no-bindsnet", action="store_true", help="time ours only")
    ap.add_argument("--json", type=Path, default=None, help="write the report here")
    args = ap.parse_args(argv)
    for name in ("steps", "warmup", "block"):
        if getattr(args, name) < (0 if name == "warmup" else 1):
            ap.error(f"--{name}: expected a positive integer, got {getattr(args, name)}")
    if args.steps < args.block:
        ap.error(f"--steps {args.steps} is less than one block (--block {args.block})")
    return args


def _threads(text: str) -> int:
    if not (text.isdigit() and int(text) >= 1):
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return int(text)


def main(argv=None):
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    version, line = (None, "BindsNET left out (--no-bindsnet)") if args.no_bindsnet else bindsnet_status()
    print(line, flush=True)
    config = preset_config(args.preset)
    variants = build_variants(config, args.blas, version is not None, args.bindsnet_nodes, args.bindsnet_norm)
    if version is not None:
        sizes_match(config, variants["bindsnet"][0]())
    load_start = os.getloadavg()
    steps = vtest_drone_steps(args.sequence, args.first, args.warmup + args.steps, config)
    density = float(np.mean([float(s.float().mean()) for s, _ in steps]))
    capability = torch.backends.cpu.get_cpu_capability()
    print(
        f"vtest-drone-{args.sequence} steps {args.first}..{args.first + len(steps) - 1}: input "
        f"{tuple(steps[0][0].shape)} binary, {100 * density:.2f} % of bins set; real time = 200 steps/s"
    )
    print(
        f"preset {args.preset}: {describe(config)}; synapses {config.in_channels * config.kernel_size**2 * config.n_kernels}"
    )
    print(f"{cpu_model()}, {os.cpu_count()} CPUs, torch {torch.__version__} CPU capability {capability}")
    print(f"{'thr':>3} {'variant':<10} {'steps/s':>8} {'RTF':>7} {'cpu st/s':>8}  {'vs BindsNET (median/block)':<26}")
    report = {
        "preset": args.preset,
        "config": config.to_dict(),
        "sequence": args.sequence,
        "input_density": density,
        "cpu": cpu_model(),
        "cpu_capability": capability,
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "bindsnet": version,
        "bindsnet_nodes": args.bindsnet_nodes if version else None,
        "bindsnet_norm": args.bindsnet_norm if version else None,
        "load_at_start": load_start,
        "settings": [],
    }
    for threads in args.threads:
        res = measure(steps, variants, threads, args.warmup, args.block)
        print_rows(res)
        report["settings"].append(res)
    report["load_at_end"] = os.getloadavg()
    if args.json:
        from snn_cl._atomic import atomic_path

        with atomic_path(args.json) as tmp:
            Path(tmp).write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
