"""Whether the current code gives the earlier code's bits: both learners stepped side by side on real input.

For a change meant to be exact (a faster kernel with the same arithmetic), this runs an earlier copy
of ``snn_cl/nn`` (and optionally ``snn_cl/learn/detector.py``; the folder layout of
``bench_learner.py --baseline``) and the current code on the same vtest-drone steps of a preset's
network, and stops at the first difference: every step's attention map and coding spikes, then
every tensor of both checkpoints (SNN, TD synapse, window, scaler, readout, Adam), then the
attention maps of both exported inference networks.  Exit status 0: identical.

    SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/compare_baseline.py \\
        --baseline /tmp/nn_baseline --preset people --steps 150 --threads 1
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
import yaml
from _presets import PRESETS, preset_config  # benchmarks/_presets.py
from bench_learner import load_baseline, vtest_drone_steps


def _flat(state, prefix=""):
    for key, value in state.items():
        if isinstance(value, dict):
            yield from _flat(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, required=True, help="folder with an earlier copy of snn_cl/nn as nn/")
    ap.add_argument("--preset", choices=PRESETS, default="people")
    ap.add_argument("--sequence", type=int, default=0, help="vtest-drone sequence (0, 1, 2)")
    ap.add_argument("--first", type=int, default=0, help="first step of the sequence used")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--inference-steps", type=int, default=60)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a LearnerConfig field for both learners, e.g. sparse_kernels=true or fused=false (repeatable)",
    )
    args = ap.parse_args(argv)

    from snn_cl import runtime
    from snn_cl.learn import ContinualDetector

    runtime.set_threads(args.threads)
    overrides = {}
    for item in args.set:
        field, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--set: expected FIELD=VALUE, got {item!r}")
        overrides[field] = yaml.safe_load(value)
    config = preset_config(args.preset, **overrides)
    steps = vtest_drone_steps(args.sequence, args.first, args.steps, config)
    earlier, current = load_baseline(args.baseline)(config), ContinualDetector(config)
    for k, (spikes, label) in enumerate(steps):
        a, b = earlier.step(spikes, label), current.step(spikes, label)
        if not torch.equal(a, b) or not torch.equal(earlier.snn.coding_spikes, current.snn.coding_spikes):
            print(f"differ at step {args.first + k}: attention or coding spikes")
            return 1
    fa, fb = dict(_flat(earlier.checkpoint_state())), dict(_flat(current.checkpoint_state()))
    if fa.keys() != fb.keys():
        print(f"the checkpoints hold different entries: {sorted(set(fa) ^ set(fb))}")
        return 1
    bad = [k for k in fa if torch.is_tensor(fa[k]) and not torch.equal(fa[k], fb[k])]
    if bad:
        print(f"checkpoint tensors differ after {args.steps} steps: {bad}")
        return 1
    ia, ib = earlier.export_inference(), current.export_inference()
    for k, (spikes, _) in enumerate(steps[: args.inference_steps]):
        if not torch.equal(ia.step(spikes), ib.step(spikes)):
            print(f"inference maps differ at step {k}")
            return 1
    print(
        f"identical: preset {args.preset} {' '.join(args.set)}, {args.steps} learner steps from step {args.first} at {args.threads} "
        f"thread(s) ({len(fa)} checkpoint entries), {min(args.inference_steps, len(steps))} inference steps"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
