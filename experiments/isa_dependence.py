"""Which of the learner's operations give other bits on another CPU: a per-op dump, and its comparison.

Runs every floating-point operation the continual learner uses -- torch's (oneDNN's convolution of
the readout and its gradients, MKL's matrix products, FBGEMM's ``embedding_bag``, ATen's vectorised
reductions, transcendental functions and Adam's update), the package's C++ kernels (built for
:func:`snn_cl.nn.backend.kernel_isa`), OpenCV's (the resize and the DIS optical flow of the
emulator, the YOLOv3-tiny oracle through OpenCV DNN when its files are found) -- on inputs that are
the same on every machine (numpy's PCG64 stream, whose bits do not depend on the CPU), and writes
each output, with a SHA-256 of its bytes, into one ``.npz``.  It also runs a short learning pass of
the paper-sized learner on such inputs (default kernels, eager kernels, the opt-in spike-driven
kernels) and records, per step, the hash of the learner's whole state and, for the first steps,
every aten operation's output hash in order (so a comparison names the first operation whose
output differs while its inputs were still equal).

    python experiments/isa_dependence.py dump OUT.npz              # under this process's settings
    python experiments/isa_dependence.py compare A.npz B.npz [--json out.json]
    python experiments/isa_dependence.py settings OUTDIR [--json out.json]

``settings`` dumps once per setting of the instruction sets in a fresh interpreter each (``default``;
``avx2``: ``ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 MKL_ENABLE_INSTRUCTIONS=AVX2``;
``avx2-cbwr``: those and ``MKL_CBWR=AVX2``, MKL's conditional numerical reproducibility;
``scalar``: ``ATEN_CPU_CAPABILITY=default ONEDNN_MAX_CPU_ISA=SSE41 MKL_ENABLE_INSTRUCTIONS=SSE4_2``)
and compares each with ``default``.  To compare two CPUs, run ``dump`` (or ``settings``) on each
and ``compare`` the files: an operation listed as differing is one whose result depends on the CPU.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

SETTINGS = {
    "default": {},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "avx2-cbwr": {
        "ATEN_CPU_CAPABILITY": "avx2",
        "ONEDNN_MAX_CPU_ISA": "AVX2",
        "MKL_ENABLE_INSTRUCTIONS": "AVX2",
        "MKL_CBWR": "AVX2",
    },
    "scalar": {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
}
#: the learning passes dumped: the default kernels, the eager reference, the opt-in spike-driven
#: kernels, and the default with the direct C++ readout convolution instead of oneDNN's
LEARNER_PASSES = ("default", "eager", "spike kernels", "direct readout")
ENV_KEYS = sorted({k for s in SETTINGS.values() for k in s} | {"SNN_CL_KERNEL_ISA", "OMP_NUM_THREADS", "MKL_CBWR"})


def _rng(name: str) -> np.random.Generator:
    """A PCG64 stream per case, seeded by the case's name: the same numbers on every machine."""
    return np.random.Generator(np.random.PCG64(int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")))


def _normal(name, *shape, scale=1.0):
    import torch

    return torch.from_numpy((_rng(name).standard_normal(shape) * scale).astype(np.float32))


def _digest(array: np.ndarray) -> str:
    a = np.ascontiguousarray(array)
    return hashlib.sha256(f"{a.dtype.str}{a.shape}".encode() + a.tobytes()).hexdigest()


def _as_numpy(value) -> np.ndarray:
    import torch

    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return np.asarray(value)


# ----------------------------------------------------------------------------------- the cases
def _cases() -> dict:
    """``{name: function() -> array or tuple of arrays}``: each of the learner's numeric operations at
    the paper configuration's shapes (130 x 173 input, 30 x 30 kernels at stride 5: P = 609 patches of
    N = 1800 inputs, M = 64 kernels, a 21 x 29 grid, a 12 x 12 readout)."""
    import torch
    import torch.nn.functional as F

    from snn_cl.nn.losses import focal_loss
    from snn_cl.nn.readout import AttentionReadout

    P, N, M = 609, 1800, 64

    def readout(direct=False):
        net = AttentionReadout(M, 12, generator=torch.Generator().manual_seed(0), direct=direct)
        with torch.no_grad():
            net.weight.copy_(_normal("psi", 1, M, 12, 12, scale=0.05))
        return net

    def readout_forward(direct=False):
        with torch.no_grad():
            return readout(direct)(_normal("rates", 1, M, 21, 29))

    def readout_gradients(direct=False):
        net = readout(direct)
        x = _normal("rates", 1, M, 21, 29).requires_grad_(True)
        target = torch.from_numpy((_rng("target").random((1, 1, 21, 29)) < 0.2).astype(np.float32))
        loss = focal_loss(net(x), target, gamma=0.5).mean()
        loss.backward()
        return x.grad, net.weight.grad, net.bias.grad

    def embedding_bag():
        rng = _rng("pairs")
        indices = torch.from_numpy(rng.integers(0, N, 20_000).astype(np.int64))
        offsets = torch.from_numpy(np.sort(rng.integers(0, 20_000, P)).astype(np.int64))
        offsets[0] = 0
        return F.embedding_bag(indices, _normal("phi", N, M, scale=0.01), offsets, mode="sum")

    def index_add():
        rng = _rng("index_add")
        out = torch.zeros(P * N)
        flat = torch.from_numpy(rng.integers(0, P * N, 50_000).astype(np.int64))
        return out.index_add_(0, flat, _normal("values", 50_000))

    def adam():
        param = torch.nn.Parameter(_normal("param", 1, M, 12, 12, scale=0.05))
        opt = torch.optim.Adam([param], lr=5e-6)
        for k in range(3):
            param.grad = _normal(f"grad{k}", 1, M, 12, 12)
            opt.step()
        return param.detach(), opt.state[param]["exp_avg_sq"]

    x = _normal("vector", 1 << 16)
    cases = {
        "readout forward (oneDNN conv2d)": readout_forward,
        "readout gradients (conv2d backward, focal loss)": readout_gradients,
        "readout forward, direct C++ kernel": lambda: readout_forward(True),
        "readout gradients, direct C++ kernel": lambda: readout_gradients(True),
        "Phi^T Phi (MKL sgemm)": lambda: (lambda phi: phi.t() @ phi)(_normal("phi", N, M, scale=0.01)),
        "patches x Phi (MKL sgemm)": lambda: _normal("patches", P, N) @ _normal("phi", N, M, scale=0.01),
        "addmm (MKL sgemm)": lambda: torch.addmm(
            _normal("c", P, M), _normal("a", P, M), _normal("w", M, M, scale=0.1), alpha=-0.5
        ),
        "embedding_bag sum (FBGEMM)": embedding_bag,
        "index_add_ float32": index_add,
        "sum float32 (ATen reduction)": lambda: x.sum(),
        "sum over a dim float32": lambda: _normal("matrix", P, M).sum(0),
        "mean / var float64": lambda: (
            _normal("matrix", P, M).double().mean(0),
            _normal("matrix", P, M).double().var(0),
        ),
        "vector norm float32": lambda: torch.linalg.vector_norm(_normal("phi", N, M, scale=0.01), dim=0),
        "exp float32": lambda: torch.exp(x),
        "sigmoid float32": lambda: torch.sigmoid(x),
        "log_sigmoid float32": lambda: F.logsigmoid(x),
        "sqrt / rsqrt / reciprocal": lambda: (x.abs().sqrt(), x.abs().rsqrt(), x.reciprocal()),
        "pow float64": lambda: x.double().abs().pow(0.75),
        "Adam, 3 steps": adam,
        "eigvalsh 64 x 64 (TensorBoard only)": lambda: torch.linalg.eigvalsh(
            (lambda a: a.t() @ a)(_normal("phi", N, M, scale=0.01))
        ),
    }
    cases.update(_opencv_cases())
    return cases


def _opencv_cases() -> dict:
    import cv2

    def image(name, h=288, w=384):
        # a smooth image: blurred noise, so the optical flow has structure to follow
        noise = (_rng(name).random((h, w)) * 255).astype(np.uint8)
        return cv2.GaussianBlur(noise, (0, 0), 3)

    def dis_flow():
        a, b = image("frame a"), image("frame a")
        b = np.roll(b, (2, 3), axis=(0, 1))
        flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        return flow.calc(a, b, None)

    cases = {
        "cv2.resize INTER_AREA": lambda: cv2.resize(
            image("resize", 576, 768), (346, 260), interpolation=cv2.INTER_AREA
        ),
        "cv2.resize INTER_LINEAR": lambda: cv2.resize(image("resize", 576, 768), (346, 260)),
        "cv2 DIS optical flow": dis_flow,
    }
    try:
        from snn_cl.assets import asset_path

        paths = [asset_path(n, download=False) for n in ("yolov3-tiny.cfg", "yolov3-tiny.weights", "vtest.avi")]
    except Exception:  # no assets here: the oracle case is left out
        return cases

    def yolo():
        net = cv2.dnn.readNetFromDarknet(str(paths[0]), str(paths[1]))
        video = cv2.VideoCapture(str(paths[2]))
        video.set(cv2.CAP_PROP_POS_FRAMES, 200)
        ok, frame = video.read()
        blob = cv2.dnn.blobFromImage(frame, 1 / 255.0, (608, 608), swapRB=True, crop=False)
        net.setInput(blob)
        return tuple(net.forward(net.getUnconnectedOutLayersNames()))

    cases["YOLOv3-tiny forward (OpenCV DNN)"] = yolo
    return cases


# --------------------------------------------------------------------------------- the learner
def _learner_pass(kind: str, steps: int, trace_steps: int) -> dict:
    """A learning pass of the paper-sized learner on fixed inputs: per-step state hashes, the aten
    operations of the first ``trace_steps`` steps with their output hashes, the final Phi."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode

    from snn_cl.learn import ContinualDetector

    flags = {
        "default": {},
        "eager": {"fused": False},
        "spike kernels": {"sparse_kernels": True},
        "direct readout": {"readout_direct": True},
    }[kind]
    det = ContinualDetector(**flags)
    rng = _rng("learner input")
    label = torch.zeros(det.grid)
    label[6:12, 8:14] = 1.0
    ops: list[tuple[str, str]] = []

    class Trace(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            out = func(*args, **(kwargs or {}))
            if "empty" in str(func):  # uninitialised memory: its bits mean nothing
                return out
            outs = out if isinstance(out, (tuple, list)) else (out,)
            for o in outs:
                if isinstance(o, torch.Tensor) and o.is_floating_point() and o.device.type == "cpu":
                    ops.append((str(func), _digest(o.detach().numpy())))
            return out

    state_hashes = []
    for k in range(steps):
        spikes = torch.from_numpy(rng.random((2, 130, 173)) < 0.02)
        give = label if k % 20 == 0 else None
        if k < trace_steps:
            with Trace():
                det.step(spikes, give)
        else:
            det.step(spikes, give)
        digest = hashlib.sha256()
        for name, value in det.state_dict().items():
            digest.update(name.encode() + value.detach().numpy().tobytes())
        state_hashes.append(digest.hexdigest())
    return {"state": state_hashes, "ops": ops, "phi": det.snn.phi.detach().numpy().copy()}


_VERBOSE_SNIPPET = """
import torch
from experiments.isa_dependence import _cases
torch.set_num_threads(1)
cases = _cases()
cases["readout forward (oneDNN conv2d)"]()
cases["readout gradients (conv2d backward, focal loss)"]()
"""


def _onednn_implementations() -> list[str]:
    """The oneDNN primitives the readout's convolutions ran here (``ONEDNN_VERBOSE``): which
    implementation (``brg:avx512_core``, ``jit:avx2``, ...) this CPU and these settings chose."""
    env = {**os.environ, "ONEDNN_VERBOSE": "1"}
    root = str(Path(__file__).resolve().parents[1])
    try:
        out = subprocess.run(
            [sys.executable, "-c", _VERBOSE_SNIPPET], env=env, cwd=root, capture_output=True, text=True, timeout=300
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    found = []
    for line in out.splitlines():
        parts = line.split(",")
        if len(parts) > 8 and parts[0].endswith("verbose") and parts[3] == "exec" and parts[5] != "reorder":
            found.append(f"{parts[5]} {parts[7]}: {parts[6]}")  # primitive, propagation: implementation
    return sorted(set(found))


def _machine() -> dict:
    import torch

    from snn_cl.nn import backend

    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("model name", "cpu family", "model", "flags") and key not in info:
                    info[key] = value.strip()
                if len(info) == 4:
                    break
    except OSError:
        pass
    model = info.get("model name") or platform.processor() or platform.machine()
    if "cpu family" in info:
        model += f" (family {info['cpu family']}, model {info.get('model', '?')})"
    flags = info.get("flags", "")
    isa = [f for f in ("avx2", "fma", "avx512f", "avx512vl", "avx512_bf16", "amx_tile") if f in flags.split()]
    return {
        "cpu": model,
        "isa": isa,
        "torch": torch.__version__,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "kernel_isa": backend.kernel_isa(),
        "kernel_build": backend.build_name() if backend.available() else None,
        "threads": torch.get_num_threads(),
        "onednn": _onednn_implementations(),
        "env": {k: os.environ[k] for k in ENV_KEYS if k in os.environ},
        "python": platform.python_version(),
    }


def dump(out: Path, steps: int = 60, trace_steps: int = 2) -> dict:
    import torch

    torch.set_num_threads(1)  # the results must not depend on threads: one, to leave the CPU as the variable
    arrays, summary = {}, {"machine": _machine(), "ops": {}, "learner": {}}
    for name, fn in _cases().items():
        try:
            result = fn()
        except Exception as exc:  # an operation this machine cannot run: recorded, not fatal
            summary["ops"][name] = {"error": f"{type(exc).__name__}: {exc}"[:200]}
            continue
        parts = result if isinstance(result, tuple) else (result,)
        digests = []
        for i, part in enumerate(parts):
            a = _as_numpy(part)
            arrays[f"op/{name}/{i}"] = a
            digests.append(_digest(a))
        summary["ops"][name] = {"sha256": digests}
    for kind in LEARNER_PASSES:
        run = _learner_pass(kind, steps, trace_steps)
        arrays[f"learner/{kind}/phi"] = run["phi"]
        summary["learner"][kind] = {"state": run["state"], "ops": run["ops"]}
    arrays["summary"] = np.frombuffer(json.dumps(summary).encode(), dtype=np.uint8)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **arrays)
    return summary


# ---------------------------------------------------------------------------------- comparing
def _load(path: Path):
    z = np.load(path, allow_pickle=False)
    return json.loads(z["summary"].tobytes().decode()), z


def _ulps(a: np.ndarray, b: np.ndarray) -> int:
    """The largest distance in units in the last place between two float arrays of one shape."""
    if a.dtype.kind != "f" or a.shape != b.shape:
        return -1
    kind = np.int64 if a.dtype == np.float64 else np.int32
    ia, ib = a.view(kind).astype(np.int64), b.view(kind).astype(np.int64)
    top = np.int64(1) << (63 if kind is np.int64 else 31)
    ia = np.where(ia < 0, top - ia, ia) if kind is np.int32 else ia
    ib = np.where(ib < 0, top - ib, ib) if kind is np.int32 else ib
    return int(np.abs(ia - ib).max()) if a.size else 0


def compare(a_path: Path, b_path: Path) -> dict:
    (a, za), (b, zb) = _load(a_path), _load(b_path)
    rows = []
    for name in a["ops"]:
        ra, rb = a["ops"][name], b["ops"].get(name)
        if rb is None or "error" in ra or "error" in rb:
            rows.append({"op": name, "same": None, "note": (rb or {}).get("error") or ra.get("error") or "missing"})
            continue
        same = ra["sha256"] == rb["sha256"]
        diff = ulps = 0.0
        for i in range(len(ra["sha256"])):
            x, y = za[f"op/{name}/{i}"], zb[f"op/{name}/{i}"]
            if x.shape == y.shape and x.dtype.kind == "f":
                diff = max(diff, float(np.abs(x.astype(np.float64) - y.astype(np.float64)).max()) if x.size else 0.0)
                ulps = max(ulps, _ulps(x, y))
        rows.append({"op": name, "same": same, "max_abs_diff": diff, "max_ulps": ulps})
    learner = {}
    for kind, run in a["learner"].items():
        other = b["learner"].get(kind)
        if other is None:
            continue
        first_step = next((k for k, (x, y) in enumerate(zip(run["state"], other["state"])) if x != y), None)
        first_op = next(
            (i for i, (x, y) in enumerate(zip(run["ops"], other["ops"])) if x != y),
            None if len(run["ops"]) == len(other["ops"]) else min(len(run["ops"]), len(other["ops"])),
        )
        phi_a, phi_b = za[f"learner/{kind}/phi"], zb[f"learner/{kind}/phi"]
        learner[kind] = {
            "steps": len(run["state"]),
            "first_differing_step": first_step,
            "first_differing_op": None if first_op is None else {"index": first_op, "op": run["ops"][first_op][0]},
            "phi_max_abs_diff": float(np.abs(phi_a - phi_b).max()),
        }
    return {"a": a["machine"], "b": b["machine"], "ops": rows, "learner": learner}


def report_lines(result: dict) -> list[str]:
    def who(m):
        env = " ".join(f"{k}={v}" for k, v in m["env"].items()) or "no ISA settings"
        return f"{m['cpu']} [{', '.join(m['isa'])}], torch {m['torch']} ({m['torch_cpu_capability']}), kernels {m['kernel_isa']}; {env}"

    lines = [f"A: {who(result['a'])}", f"B: {who(result['b'])}"]
    for side in ("a", "b"):
        if result[side].get("onednn"):
            lines.append(f"oneDNN in {side.upper()}: {'; '.join(result[side]['onednn'])}")
    lines += ["", "| operation | same bits | max abs diff | max ulps |"]
    lines.append("|---|---|---|---|")
    for row in result["ops"]:
        if row["same"] is None:
            lines.append(f"| {row['op']} | n/a | {row['note']} | |")
        else:
            lines.append(
                f"| {row['op']} | {'yes' if row['same'] else '**no**'} | {row['max_abs_diff']:.3g} | {row['max_ulps']} |"
            )
    lines.append("")
    for kind, run in result["learner"].items():
        if run["first_differing_step"] is None:
            lines.append(f"learner ({kind}): the same state after each of {run['steps']} steps")
        else:
            op = run["first_differing_op"]
            first = f"; first differing aten op #{op['index']}: {op['op']}" if op else ""
            lines.append(
                f"learner ({kind}): state differs from step {run['first_differing_step']}{first}; "
                f"Phi max |diff| after {run['steps']} steps {run['phi_max_abs_diff']:.3g}"
            )
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("dump", help="run every case under this process's settings into OUT.npz")
    d.add_argument("out", type=Path)
    d.add_argument("--steps", type=int, default=60)
    c = sub.add_parser("compare", help="compare two dumps")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    c.add_argument("--json", type=Path)
    s = sub.add_parser("settings", help="dump under each ISA setting (fresh interpreters) and compare with default")
    s.add_argument("outdir", type=Path)
    s.add_argument("--steps", type=int, default=60)
    s.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    if args.command == "dump":
        summary = dump(args.out, args.steps)
        print(f"{args.out}: {len(summary['ops'])} operations, {len(summary['learner'])} learning passes")
        return 0
    if args.command == "compare":
        result = compare(args.a, args.b)
        print("\n".join(report_lines(result)))
        if args.json:
            args.json.write_text(json.dumps(result, indent=1) + "\n")
        return 0
    results = {}
    for name, env in SETTINGS.items():
        out = args.outdir / f"{name}.npz"
        child = {k: v for k, v in os.environ.items() if k not in ENV_KEYS or k == "OMP_NUM_THREADS"}
        subprocess.run(
            [sys.executable, __file__, "dump", str(out), "--steps", str(args.steps)], env={**child, **env}, check=True
        )
        if name != "default":
            results[name] = compare(args.outdir / "default.npz", out)
            print(f"\n## default vs {name}\n")
            print("\n".join(report_lines(results[name])))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
