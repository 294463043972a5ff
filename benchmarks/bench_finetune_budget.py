"""The real-time budget of on-line fine-tuning: how many CNN gradient steps cost what the SNN's learning costs.

The SNN learns on the fly at a measured wall time per second of its stream; the CNN fine-tuned on
line (:func:`snn_cl.baselines.finetune_online`) is given the same compute: ``finetune_steps_per_s``
gradient steps per second of the stream, each on ``--window`` frames.  This script measures both on
the same learning sequence, at the same thread count, interleaved (``--repeats`` rounds of: the SNN
over ``--snn-steps`` steps, then each CNN over ``--cnn-steps`` steps), and prints

    budget = (SNN wall s per stream s) / (CNN wall s per gradient step)   [steps per stream s]

per modality with the rounds' spread.  The SNN is the default configuration (``preset=people``: the
network sized to the people) unless ``--preset paper``.  The load average is printed: on a shared
machine the two are measured side by side, so the ratio holds better than either figure.

    SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/bench_finetune_budget.py --threads 1
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import torch


def _snn_config(preset: str, size):
    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR, learner_config

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"preset={preset}"])
    return learner_config(cfg, size)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sequence", type=int, default=0)
    ap.add_argument("--preset", default="people", choices=("people", "paper"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--snn-steps", type=int, default=1000, help="SNN learning steps per round (5 ms each)")
    ap.add_argument("--cnn-steps", type=int, default=40, help="CNN gradient steps per round")
    ap.add_argument("--window", type=int, default=8, help="frames per fine-tuning step")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from snn_cl.baselines import BaselineConfig, finetune_online, frame_set, train_baseline
    from snn_cl.learn import ContinualDetector, InputSettings, learn_sequence
    from snn_cl.pipeline import load_vtest_drone

    sequence = load_vtest_drone(args.sequence, oracle="default", progress=False)
    size = (sequence.sensor_size.height // 2, sequence.sensor_size.width // 2)
    learner = _snn_config(args.preset, size)
    cnns = {}
    for modality in ("rgb", "dvs"):
        frames = frame_set(sequence, modality)
        # one epoch gives weights to start from; the cost of a step does not depend on them
        trained = train_baseline(frames, BaselineConfig(modality=modality, epochs=1), progress=False)
        cnns[modality] = (trained, frames)
    snn_rates, cnn_costs = [], {m: [] for m in cnns}
    load0 = os.getloadavg()[0]
    for r in range(args.repeats):
        detector = ContinualDetector(learner)
        summary = learn_sequence(detector, sequence, InputSettings(max_steps=args.snn_steps), progress=False)
        snn_rates.append(summary.wall_s / summary.simulated_s)
        for modality, (trained, frames) in cnns.items():
            # fine-tune over the first frames at a rate that takes --cnn-steps steps in all
            n = min(len(frames), max(2, args.cnn_steps // 2))
            span = (frames.frame_times[n - 1] - frames.frame_times[0]) / 1e6
            period = float(np.median(np.diff(frames.frame_times[:n]))) / 1e6
            rate = args.cnn_steps / (span + period)
            config = BaselineConfig(
                modality=modality, finetune=True, finetune_steps_per_s=rate, finetune_window=args.window, seed=r
            )
            subset = type(frames)(frames.name, modality, frames.images[:n], frames.boxes[:n], frames.frame_times[:n])
            _, stats = finetune_online(trained, subset, config, progress=False)
            cnn_costs[modality].append(stats["finetune_wall_s"] / max(stats["finetune_steps"], 1))
        print(
            f"round {r}: SNN ({args.preset}) {snn_rates[-1]:.2f} wall s per stream s; "
            + ", ".join(f"CNN-{m.upper()} {1e3 * cnn_costs[m][-1]:.0f} ms per step" for m in cnns),
            flush=True,
        )
    print(
        f"{sequence.name}, {args.threads} thread(s), window {args.window} frames, load {load0:.2f}->"
        f"{os.getloadavg()[0]:.2f}; SNN {learner.kernel_size}-px kernel stride {learner.stride}: "
        f"{np.mean(snn_rates):.2f} wall s per stream s (rounds {min(snn_rates):.2f}-{max(snn_rates):.2f})"
    )
    for modality, costs in cnn_costs.items():
        budgets = [s / c for s, c in zip(snn_rates, costs)]
        print(
            f"CNN-{modality.upper()}: {1e3 * np.mean(costs):.0f} ms per step; the SNN's budget = "
            f"{np.mean(budgets):.1f} steps per stream s (rounds {min(budgets):.1f}-{max(budgets):.1f})"
        )


if __name__ == "__main__":
    main()
