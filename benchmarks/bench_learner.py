"""Speed of the whole continual learner (``ContinualDetector.step``) on real vtest-drone input.

``--preset people`` (the default network, kernel 10 / stride 3 / readout 5: 2,255 patches of 200
inputs) or ``--preset paper`` (kernel 30 / stride 5 / readout 12: 609 patches of 1,800 inputs), as
``snn-cl-run preset=NAME`` builds it.  One learner step is what ``snn_cl.learn.learn_sequence`` runs per 5 ms
step: SNN coding and error layers, negative trace STDP on Phi (lambda_u = 0.2), the rate window,
eqs. ``norm``/``norm2``, the readout forward, focal loss, backward and Adam (lambda_s = 0.8), and the
TD-feedback synapse.  Inference is the exported network (coding layer + readout, learning off).
Input: vtest-drone sequence ``--sequence`` (events halved to 173 x 130 and binned at dt = 5 ms, as
``snn_cl.learn.prepare_input`` does), with the default oracle's boxes as labels (cached after the
first labelling), held from each RGB frame's step as the learner does.  Real time is 200 steps/s.

For every thread setting (``--threads``: integers and/or ``auto``, the library's default policy of
``snn_cl.runtime``, called before every step as the library's loops do) the script builds fresh learners, warms them up, and times blocks of steps;
with ``--baseline DIR`` (a copy of an earlier ``snn_cl/nn`` package, ``DIR/nn``, and optionally of
``snn_cl/learn/detector.py``, ``DIR/detector.py``) the earlier code runs in the same process,
**interleaved block by block** with the current code (order A B B A ...), so that a machine whose
load changes affects both alike: the ratio of the two is the figure to trust on a shared machine.
The baseline's "auto" is torch's default thread count (what the earlier code did).  ``--sparse``
adds the current code with the spike-driven kernels (``ConvDLBP.sparse_kernels`` and
``AttentionReadout.direct``, the default's kernels) as a variant ``sparse``, ``--blas`` the BLAS /
oneDNN path (``model.sparse_kernels=false``) as ``blas``.

``--busy-cores N`` then starts N busy-looping processes of its own (``--busy-kind loop``) or N
copies of the learner itself (``--busy-kind learner``, default thread policy), repeats every
measurement beside them, ends them, and prints quiet and busy figures side by side.  Each
measurement reports the 1-minute load average before and after, and the CPU time the *other*
processes of the machine used during it (from ``/proc/stat``, in cores).

Printed per row: steps/s, real-time factor (simulated s / wall s), steps per second of the process's
CPU time (``cpu``: at one thread the speed on the core it got, less sensitive to the machine's other
processes than the wall clock; with ``--baseline`` also the median per-block ratio in CPU time), and
the time per step (wall, or with ``--split-clock cpu`` the stepping thread's CPU time) split by
stage (ms): ``snn`` coding + error layers (forward of ``ConvDLBP`` without its rules), ``stdp`` the
unsupervised rule's update, ``window`` the rate window, ``scaler`` eq. ``norm2``, ``readout`` the
convolution forward, ``backward`` autograd of the loss, ``adam``, ``td`` the TD synapse, ``other``
the rest of the step (eq. ``norm``, the loss, Python).

    SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/bench_learner.py \\
        --threads 1 2 auto --baseline /tmp/nn_baseline --sparse --busy-cores 1
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

TORCH_DEFAULT_THREADS = torch.get_num_threads()  # before anything here changes it

from _presets import PRESETS, describe, preset_config  # noqa: E402 (benchmarks/_presets.py)

from snn_cl.runtime import adapt_threads  # noqa: E402 (after reading torch's default threads)

STAGES = ("snn", "stdp", "window", "scaler", "readout", "backward", "adam", "td", "other")


# ---------------------------------------------------------------------------------------- input
def vtest_drone_steps(sequence: int, first: int, n_steps: int, grid_config):
    """``[(spikes [2, H, W] bool, label [D_x, D_y] or None)]`` for steps ``first .. first + n_steps - 1``.

    The label held at ``first`` (the last frame at or before it) is given at the first step.
    """
    from snn_cl.labels.maps import label_map
    from snn_cl.learn.loop import InputSettings, prepare_input
    from snn_cl.pipeline import load_vtest_drone

    cfg = grid_config
    seq = load_vtest_drone(sequence, oracle="default", progress=False)
    data = prepare_input(seq, InputSettings(label_source="oracle"), input_size=(cfg.height, cfg.width))
    frames = {int(k): i for i, k in enumerate(data.label_steps)}
    held = max((k for k in frames if k <= first), default=None)
    out = []
    for k, s in data.steps(first):
        if k >= first + n_steps:
            break
        frame = frames.get(k, frames.get(held) if k == first else None)
        label = (
            None
            if frame is None
            else label_map(
                data.boxes[frame],
                (cfg.height, cfg.width),
                cfg.kernel_size,
                cfg.stride,
                geometry=cfg.label_geometry,
                rule=cfg.label_rule,
            )
        )
        out.append((s, label))
    return out


# ---------------------------------------------------------------------------------------- code under test
def load_baseline(directory: Path):
    """The ``ContinualDetector`` class of an earlier copy: ``DIR/nn`` imported as package ``_baseline_nn``,
    the learner from ``DIR/detector.py`` (or the current ``snn_cl/learn/detector.py``) built on it."""
    directory = Path(directory)
    if not (directory / "nn" / "__init__.py").is_file():
        raise SystemExit(f"--baseline: expected {directory}/nn/__init__.py (a copy of snn_cl/nn), not found")
    nn_dir = _renamed_operators(directory / "nn")
    spec = importlib.util.spec_from_file_location(
        "_baseline_nn", nn_dir / "__init__.py", submodule_search_locations=[str(nn_dir)]
    )
    package = importlib.util.module_from_spec(spec)
    sys.modules["_baseline_nn"] = package
    spec.loader.exec_module(package)
    source_file = directory / "detector.py"
    if not source_file.is_file():
        import snn_cl.learn.detector as current

        source_file = Path(current.__file__)
    source = source_file.read_text().replace("from snn_cl.nn", "from _baseline_nn")
    module = type(sys)("_baseline_detector")
    sys.modules["_baseline_detector"] = module  # dataclasses look their module up
    exec(compile(source, str(source_file), "exec"), module.__dict__)
    return module.ContinualDetector


#: the clock of the per-stage split: the wall clock, or with ``--split-clock cpu`` the CPU time of the
#: stepping thread (at one thread the stage's own cost, whatever else runs on the machine)
CLOCK = {"wall": time.perf_counter, "cpu": time.thread_time}
_clock = time.perf_counter


def _renamed_operators(nn_dir: Path) -> Path:
    """A copy of ``nn_dir`` whose C++ operators are registered as ``torch.ops.snn_cl_baseline``: one
    process cannot register the namespace ``snn_cl`` twice, and the current code's kernels are there.
    The copy's place depends only on ``nn_dir`` and a file is rewritten only when its text changed,
    so torch's extension builder finds its earlier build of the copy up to date."""
    import hashlib
    import tempfile

    digest = hashlib.sha1(str(nn_dir.resolve()).encode()).hexdigest()[:10]
    copy = Path(tempfile.gettempdir()) / f"snn_cl_baseline_{digest}" / "nn"
    for source in nn_dir.rglob("*"):
        if "__pycache__" in source.parts or not source.is_file():
            continue
        target = copy / source.relative_to(nn_dir)
        text = source.read_bytes()
        if source.suffix in (".cpp", ".py"):
            text = (
                text.decode()
                .replace("TORCH_LIBRARY(snn_cl,", "TORCH_LIBRARY(snn_cl_baseline,")
                .replace("TORCH_LIBRARY_IMPL(snn_cl,", "TORCH_LIBRARY_IMPL(snn_cl_baseline,")
                .replace("torch.ops.snn_cl", "torch.ops.snn_cl_baseline")
                .replace('"snn_cl::', '"snn_cl_baseline::')
                .replace('f"snn_cl::', 'f"snn_cl_baseline::')
                .encode()
            )
        if not target.is_file() or target.read_bytes() != text:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(text)
    return copy


class Timed:
    """Per-stage time of a detector's steps (``_clock``), from hooks on its modules (no change to the code timed)."""

    def __init__(self, det):
        self.det, self.total, self._start = det, defaultdict(float), {}
        self.active = False
        hooks = {"snn": det.snn, "window": det.window, "scaler": det.scaler, "readout": det.readout}
        if det.td is not None:
            hooks["td"] = det.td
        for name, module in hooks.items():
            module.register_forward_pre_hook(self._pre(name))
            # appended after the rules' hooks: the module's time includes its rules' updates
            module.register_forward_hook(self._post(name))
        for rule in det.snn.plasticity.values():
            rule.update = self._wrap("stdp", rule.update)
        if det.optimizer is not None:
            det.optimizer.step = self._wrap("adam", det.optimizer.step)

    def _pre(self, name):
        def hook(module, inputs):
            self._start[name] = _clock()

        return hook

    def _post(self, name):
        def hook(module, inputs, output):
            if self.active:
                self.total[name] += _clock() - self._start[name]

        return hook

    def _wrap(self, name, fn):
        def timed(*args, **kwargs):
            t0 = _clock()
            try:
                return fn(*args, **kwargs)
            finally:
                if self.active:
                    self.total[name] += _clock() - t0

        return timed

    def split(self, steps: int, wall: float) -> dict:
        ms = {k: 1e3 * v / steps for k, v in self.total.items()}
        ms["snn"] = ms.get("snn", 0.0) - ms.get("stdp", 0.0)
        ms["other"] = 1e3 * wall / steps - sum(ms.get(k, 0.0) for k in STAGES if k != "other")
        return {k: ms.get(k, 0.0) for k in STAGES}


_TIMED_BACKWARD = []


def _install_backward_timer():
    """Time ``Tensor.backward`` (the readout's autograd) into whichever learner is active."""
    original = torch.Tensor.backward

    def backward(self, *args, **kwargs):
        t0 = _clock()
        try:
            return original(self, *args, **kwargs)
        finally:
            for timed in _TIMED_BACKWARD:
                if timed.active:
                    timed.total["backward"] += _clock() - t0

    torch.Tensor.backward = backward


# ---------------------------------------------------------------------------------------- machine load
class LoadMeter:
    """Over a ``with`` block: the 1-minute load average before and after, and the cores' worth of CPU
    the other processes of the machine used (``others``; None without /proc/stat)."""

    def __enter__(self):
        from snn_cl.runtime import machine_busy_seconds

        self._busy = lambda: (machine_busy_seconds() or (None,))[0]
        self.load0, self.busy0 = os.getloadavg()[0], self._busy()
        self.own0, self.wall0 = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        wall = time.perf_counter() - self.wall0
        busy = self._busy()
        self.others = None if busy is None else max(0.0, (busy - self.busy0) - (time.process_time() - self.own0)) / wall
        self.load = (self.load0, os.getloadavg()[0])


# ---------------------------------------------------------------------------------------- threads
def _set_threads(setting, current: bool):
    """Apply a thread setting before a block; the current code's "auto" is snn_cl.runtime's policy."""
    from snn_cl import runtime

    if setting == "auto":
        if current:
            runtime.use_thread_policy()
        else:
            runtime.set_threads(TORCH_DEFAULT_THREADS)  # the earlier code: torch's default, no policy
    else:
        runtime.set_threads(int(setting))


# ---------------------------------------------------------------------------------------- measurement
def spike_driven(det):
    """The spike-driven kernels (the default): ``ConvDLBP.sparse_kernels`` (error layer, trace STDP,
    TD) and the direct readout convolution."""
    det.snn.sparse_kernels = True
    det.readout.direct = True
    return det


def blas_path(det):
    """The BLAS / oneDNN products with the fused bit-identical passes (``model.sparse_kernels=false``,
    the default before 2026-12-24)."""
    det.snn.sparse_kernels = False
    det.readout.direct = bool(det.config.readout_direct)
    return det


def measure(steps, variants, setting, warmup: int, block: int, inference: bool, config):
    """Learners of every variant, fresh, interleaved block by block; returns one result per variant."""
    results = {}
    learners = {}
    for name, (cls, configure) in variants.items():
        det = configure(cls(config))
        timed = Timed(det)
        _TIMED_BACKWARD.append(timed)
        learners[name] = (det, timed)
    names = list(learners)
    position = {name: 0 for name in names}
    walls = {name: [] for name in names}
    cpus = {name: [] for name in names}
    split_totals = {name: 0.0 for name in names}  # the split clock's time over the timed blocks

    def advance(name, n, record):
        det, timed = learners[name]
        _set_threads(setting, current=(name != "baseline"))
        timed.active = record
        k = position[name]
        c0, s0, t0 = time.process_time(), _clock(), time.perf_counter()
        for spikes, label in steps[k : k + n]:
            adapt_threads()  # the loop owns the thread policy, as in learn_sequence (a no-op when fixed)
            det.step(spikes, label)
        wall = time.perf_counter() - t0
        if record:
            cpus[name].append(time.process_time() - c0)
            split_totals[name] += _clock() - s0
        timed.active = False
        position[name] = k + n
        return wall

    for name in names:
        advance(name, warmup, False)
    n_blocks = (len(steps) - warmup) // block
    with LoadMeter() as meter:
        for b in range(n_blocks):
            order = names if b % 2 == 0 else names[::-1]
            for name in order:
                walls[name].append(advance(name, block, True))
    for name in names:
        det, timed = learners[name]
        wall = sum(walls[name])
        n = n_blocks * block
        results[name] = {
            "steps_per_s": n / wall,
            # the process's CPU time: at one thread, steps per second of the core it got (less sensitive
            # to other processes than the wall clock; at two threads it counts both)
            "steps_per_cpu_s": n / sum(cpus[name]),
            "rtf": n * det.config.dt / wall,
            "blocks": walls[name],
            "split_ms": timed.split(n, split_totals[name]),
            "split_clock": "cpu" if _clock is time.thread_time else "wall",
            "load": meter.load,
            "others_cores": meter.others,
            "coding_density": float(det.snn.coding_spikes.abs().mean()),
        }
    if "baseline" in names:
        for name in names[1:]:  # baseline wall / this variant's wall, per block
            results[name]["speedup_median"] = float(np.median([a / b for a, b in zip(walls["baseline"], walls[name])]))
            # the same per block in the process's CPU time (at one thread: less sensitive to the machine's load)
            results[name]["cpu_speedup_median"] = float(
                np.median([a / b for a, b in zip(cpus["baseline"], cpus[name])])
            )
    if inference:
        inf = {name: variants[name][1](learners[name][0].export_inference()) for name in names}
        inf_walls = {name: [] for name in names}
        inf_cpus = {name: [] for name in names}
        for name in names:
            _set_threads(setting, current=(name != "baseline"))
            for spikes, _ in steps[:warmup]:
                adapt_threads()
                inf[name].step(spikes)
        with LoadMeter() as meter:
            for b in range(n_blocks):
                order = names if b % 2 == 0 else names[::-1]
                for name in order:
                    _set_threads(setting, current=(name != "baseline"))
                    c0, t0 = time.process_time(), time.perf_counter()
                    for spikes, _ in steps[warmup + b * block : warmup + (b + 1) * block]:
                        adapt_threads()
                        inf[name].step(spikes)
                    inf_walls[name].append(time.perf_counter() - t0)
                    inf_cpus[name].append(time.process_time() - c0)
        for name in names:
            wall, n = sum(inf_walls[name]), n_blocks * block
            results[name]["inference"] = {
                "steps_per_s": n / wall,
                "steps_per_cpu_s": n / sum(inf_cpus[name]),
                "rtf": n * 0.005 / wall,
                "load": meter.load,
                "others_cores": meter.others,
            }
        if "baseline" in names:
            for name in names[1:]:
                results[name]["inference"]["speedup_median"] = float(
                    np.median([a / b for a, b in zip(inf_walls["baseline"], inf_walls[name])])
                )
                results[name]["inference"]["cpu_speedup_median"] = float(
                    np.median([a / b for a, b in zip(inf_cpus["baseline"], inf_cpus[name])])
                )
    _TIMED_BACKWARD.clear()
    return results


def print_rows(tag, setting, results):
    for name, r in results.items():
        split = " ".join(f"{r['split_ms'][k]:5.2f}" for k in STAGES)
        others = "  n/a" if r["others_cores"] is None else f"{r['others_cores']:5.2f}"
        speed = f" x{r['speedup_median']:.2f}" if "speedup_median" in r else ""
        cpu_speed = f" x{r['cpu_speedup_median']:.2f}" if "cpu_speedup_median" in r else ""
        inf = r.get("inference")
        inf_text = (
            ""
            if inf is None
            else (
                f" | inference {inf['steps_per_s']:7.1f} ({inf['rtf']:5.2f}x)"
                + (f" x{inf['speedup_median']:.2f}" if "speedup_median" in inf else "")
                + f" cpu {inf['steps_per_cpu_s']:6.1f}"
                + (f" x{inf['cpu_speedup_median']:.2f}" if "cpu_speedup_median" in inf else "")
            )
        )
        print(
            f"{tag:<6} {str(setting):>5} {name:<8} {r['steps_per_s']:7.1f} {r['rtf']:5.2f}x{speed:<7} "
            f"cpu {r['steps_per_cpu_s']:6.1f}{cpu_speed:<6} "
            f"load {r['load'][0]:4.2f}->{r['load'][1]:4.2f} others {others} | {split}{inf_text}",
            flush=True,
        )


def start_busy(n: int, kind: str, preset: str):
    """N CPU-bound children; each also ends by itself once this process is gone (even if killed)."""
    if kind == "loop":
        cmd = [sys.executable, "-c", "import os\nparent = os.getppid()\nwhile os.getppid() == parent: pass"]
    else:
        cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--preset", preset]
    return [subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(n)]


def worker(preset: str):
    """A second learner, stepping with the default thread policy while its parent lives (``--busy-kind learner``)."""
    from _presets import preset_config

    from snn_cl.learn import ContinualDetector

    parent = os.getppid()
    det = ContinualDetector(preset_config(preset))
    steps = vtest_drone_steps(0, 0, 400, det.config)
    while os.getppid() == parent:
        for spikes, label in steps:
            adapt_threads()
            det.step(spikes, label)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=PRESETS, default="people", help="the network: people (default) or paper")
    ap.add_argument("--sequence", type=int, default=0, help="vtest-drone sequence (0, 1, 2)")
    ap.add_argument("--first", type=int, default=0, help="first step of the sequence used")
    ap.add_argument("--steps", type=int, default=300, help="timed steps per learner and setting")
    ap.add_argument("--warmup", type=int, default=60)
    ap.add_argument("--block", type=int, default=20, help="steps per interleaved block")
    ap.add_argument("--threads", nargs="+", default=["1", "2", "auto"], help="integers and/or 'auto'")
    ap.add_argument("--baseline", type=Path, default=None, help="folder with an earlier copy of snn_cl/nn as nn/")
    ap.add_argument("--busy-cores", type=int, default=0, help="repeat beside N busy processes of its own")
    ap.add_argument("--busy-kind", choices=("loop", "learner"), default="loop")
    ap.add_argument(
        "--sparse",
        action="store_true",
        help="also the spike-driven kernels (sparse_kernels + direct readout, the default) set on the built learner, as 'sparse'",
    )
    ap.add_argument(
        "--blas",
        action="store_true",
        help="also the BLAS / oneDNN path (model.sparse_kernels=false, the default before 2026-12-24), as 'blas'",
    )
    ap.add_argument(
        "--split-clock",
        choices=tuple(CLOCK),
        default="wall",
        help="clock of the per-stage split: wall, or cpu (the stepping thread's CPU time; meaningful at one thread)",
    )
    ap.add_argument("--no-inference", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args.preset)
    global _clock
    _clock = CLOCK[args.split_clock]
    # a SIGTERM (e.g. from `timeout`) unwinds through the finally below, which ends the busy processes
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    for t in args.threads:
        if t != "auto" and not (t.isdigit() and int(t) >= 1):
            raise SystemExit(f"--threads: expected integers >= 1 or 'auto', got {t!r}")

    from snn_cl.learn import ContinualDetector

    variants = {}
    if args.baseline is not None:
        variants["baseline"] = (load_baseline(args.baseline), lambda det: det)
    variants["current"] = (ContinualDetector, lambda det: det)
    if args.sparse:
        variants["sparse"] = (ContinualDetector, spike_driven)
    if args.blas:
        variants["blas"] = (ContinualDetector, blas_path)
    _install_backward_timer()
    config = preset_config(args.preset)
    steps = vtest_drone_steps(args.sequence, args.first, args.warmup + args.steps, config)
    density = float(np.mean([float(s.float().mean()) for s, _ in steps]))
    n_labels = sum(label is not None for _, label in steps)
    print(
        f"vtest-drone-{args.sequence} steps {args.first}..{args.first + len(steps) - 1}: mean input density "
        f"{100 * density:.2f} % of bins, {n_labels} label frames; {os.cpu_count()} CPUs; torch default threads "
        f"{TORCH_DEFAULT_THREADS}; real time = 200 steps/s"
    )
    print(f"preset {args.preset}: {describe(config)}; CPU capability {torch.backends.cpu.get_cpu_capability()}")
    print(
        f"{'cond':<6} {'thr':>5} {'code':<8} {'steps/s':>7} {'RTF':>6} {'':7} {'cpu':>10} {'':27} | "
        + " ".join(f"{k[:5]:>5}" for k in STAGES)
        + "  (ms/step)"
    )
    report = {"preset": args.preset, "config": config.to_dict(), "density": density, "conditions": {}}
    conditions = [("quiet", 0)] + ([("busy", args.busy_cores)] if args.busy_cores else [])
    for tag, n_busy in conditions:
        busy = start_busy(n_busy, args.busy_kind, args.preset) if n_busy else []
        try:
            if busy:
                time.sleep(2.0)  # let them start (and learners load their input)
            for setting in args.threads:
                res = measure(steps, variants, setting, args.warmup, args.block, not args.no_inference, config)
                print_rows(tag, setting, res)
                report["conditions"].setdefault(tag, {})[setting] = res
        finally:
            for p in busy:
                p.terminate()
            for p in busy:
                p.wait()
    if args.busy_cores:
        print(f"busy ({args.busy_cores} x {args.busy_kind}) / quiet, steps/s:")
        for setting in args.threads:
            for name in variants:
                q = report["conditions"]["quiet"][setting][name]["steps_per_s"]
                b = report["conditions"]["busy"][setting][name]["steps_per_s"]
                print(f"  {setting:>5} {name:<8} {b:7.1f} / {q:7.1f} = {100 * b / q:5.1f} %")
    if args.json:
        from snn_cl._atomic import atomic_path

        with atomic_path(args.json) as tmp:
            Path(tmp).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
