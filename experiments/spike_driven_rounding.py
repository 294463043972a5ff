"""How far one learner step of the spike-driven kernels lands from exact arithmetic, beside the default's.

The opt-in spike-driven kernels (``model.sparse_kernels=true``) sum the same terms as the default's
BLAS / oneDNN products in another order, skipping the terms that are exactly zero (no spike). Both are
float32 roundings of one exact step. This script measures, on real vtest-drone states of a preset's
learner, how far each float32 path's step lands from the same step computed in float64:

1. the default learner (float32) runs over ``--steps`` steps of a vtest-drone sequence with the
   oracle's labels; every ``--every`` steps its whole state (network, rules' traces, TD synapse,
   readout, scaler, Adam) is copied;
2. from each copied state one step is taken three times: by the default kernels (float32), by the
   spike-driven kernels (float32) and by the eager kernels in float64 (the exact step, to float64
   rounding);
3. per state tensor: the largest and the 99.9th-percentile deviation of each float32 step from the
   float64 step, in units of float32's rounding of the tensor's scale (``eps32 * max|x|``), and the
   number of spikes (coding, error, TD) that differ from the float64 step's.

If the spike-driven step is as close to the float64 step as the default's (the same number of spike
flips, deviations of the same rounding size), the two float32 paths are two roundings of one model
and neither is nearer to it; their runs then part only as any rounding-level perturbation makes a
spiking network's runs part.

    python experiments/spike_driven_rounding.py --preset people --steps 400 --every 20 --json out.json
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _presets import PRESETS, preset_config  # noqa: E402
from bench_learner import vtest_drone_steps  # noqa: E402

from snn_cl.learn.detector import ContinualDetector  # noqa: E402

EPS32 = float(np.finfo(np.float32).eps)
SPIKES = ("coding_spikes", "error_spikes", "td_spikes")


def _double_optimizer(det) -> None:
    for state in det.optimizer.state.values():
        for key, value in list(state.items()):
            if torch.is_tensor(value) and value.is_floating_point() and key != "step":
                state[key] = value.double()


def _observed(det) -> dict:
    """Every floating state tensor after a step, and its spikes, as float64 numpy arrays."""
    out = {}
    for name, value in det.state_dict().items():
        if torch.is_tensor(value) and value.is_floating_point() and value.numel() > 1:
            out[name] = value.detach().double().numpy().copy()
    out["coding_spikes"] = det.snn.coding_spikes.double().numpy().copy()
    out["error_spikes"] = det.snn.error_spikes.double().numpy().copy()
    out["td_spikes"] = det.td.td_spikes.double().numpy().copy()
    for i, state in enumerate(det.optimizer.state.values()):
        for key in ("exp_avg", "exp_avg_sq"):
            out[f"adam.{i}.{key}"] = state[key].double().numpy().copy()
    return out


def one_step(config, state, spikes, label, variant: str) -> dict:
    state = copy.deepcopy(state)  # every variant from the same state, nothing shared
    if variant == "exact64":
        det = ContinualDetector(config, fused=False)
        det.load_checkpoint_state(state)
        det.double()
        _double_optimizer(det)
    else:
        det = ContinualDetector(config, sparse_kernels=variant == "spike_driven")
        det.load_checkpoint_state(state)
    attention = det.step(spikes, label)
    observed = _observed(det)
    observed["attention"] = attention.detach().double().numpy().copy()
    return observed


def compare(path: dict, exact: dict) -> dict:
    rows = {}
    for name, x in exact.items():
        y = path[name]
        if name in SPIKES:
            rows[name] = {"flips": int((y != x).sum()), "spikes": int((x != 0).sum())}
            continue
        scale = float(np.abs(x).max())
        if scale == 0.0:
            continue
        dev = np.abs(y - x) / (EPS32 * scale)
        rows[name] = {"max": float(dev.max()), "p999": float(np.quantile(dev, 0.999)), "median": float(np.median(dev))}
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", choices=PRESETS, default="people")
    ap.add_argument("--sequence", type=int, default=0)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--every", type=int, default=20)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    config = preset_config(args.preset)
    steps = vtest_drone_steps(args.sequence, 0, args.steps + 1, config)
    det = ContinualDetector(config)
    records = []
    for k, (spikes, label) in enumerate(steps[:-1]):
        det.step(spikes, label)
        if (k + 1) % args.every:
            continue
        state = det.checkpoint_state()
        nxt_spikes, nxt_label = steps[k + 1]
        exact = one_step(config, state, nxt_spikes, nxt_label, "exact64")
        record = {"step": k + 1}
        for variant in ("default", "spike_driven"):
            record[variant] = compare(one_step(config, state, nxt_spikes, nxt_label, variant), exact)
        records.append(record)
        d, s = record["default"], record["spike_driven"]
        print(
            f"step {k + 1:4d}: flips vs float64 (default / spike-driven): coding "
            f"{d['coding_spikes']['flips']}/{s['coding_spikes']['flips']} of {d['coding_spikes']['spikes']}, "
            f"error {d['error_spikes']['flips']}/{s['error_spikes']['flips']} of {d['error_spikes']['spikes']}, "
            f"TD {d['td_spikes']['flips']}/{s['td_spikes']['flips']}; Phi max dev "
            f"{d['snn.phi']['max']:.1f}/{s['snn.phi']['max']:.1f} eps32, attention "
            f"{d['attention']['max']:.1f}/{s['attention']['max']:.1f}",
            flush=True,
        )
    summary = {}
    for variant in ("default", "spike_driven"):
        per = {}
        for name in records[0][variant]:
            rows = [r[variant][name] for r in records]
            if name in SPIKES:
                per[name] = {
                    "flips_total": sum(r["flips"] for r in rows),
                    "spikes_total": sum(r["spikes"] for r in rows),
                }
            else:
                per[name] = {"max": max(r["max"] for r in rows), "p999_mean": float(np.mean([r["p999"] for r in rows]))}
        summary[variant] = per
    print(f"\n{len(records)} states; per tensor, default / spike-driven (deviation from float64 in eps32 * max|x|)")
    for name in summary["default"]:
        d, s = summary["default"][name], summary["spike_driven"][name]
        if name in SPIKES:
            print(f"  {name:40s} flips {d['flips_total']:6d} / {s['flips_total']:6d} of {d['spikes_total']} spikes")
        else:
            print(
                f"  {name:40s} max {d['max']:10.2f} / {s['max']:10.2f}   p99.9 {d['p999_mean']:8.3f} / {s['p999_mean']:8.3f}"
            )
    if args.json:
        args.json.write_text(json.dumps({"preset": args.preset, "records": records, "summary": summary}, indent=1))


if __name__ == "__main__":
    main()
