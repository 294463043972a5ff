"""False alarms per frame of finished runs' saved detectors on a recording without people.

    python experiments/false_alarms.py RUN [RUN ...] [--recording davis346_street.aedat4] [--json out.json]

What ``snn-cl-run negatives=RECORDING`` adds to a run, for runs that finished without it: each
(seed, fold)'s saved detector (the SNN's ``inference.pt``; a CNN's ``cnn_finetuned.pt`` or
``cnn.pt``) is run over the recording, labelled by the run's oracle (the default oracle for a
``ground-truth`` run on a recording without exact boxes), and only the frames in which the oracle
finds nobody are kept: every cluster there is a false alarm. Each seed is taken at its own operating
point, the d_th where its folds' averaged test curve (in the run's ``metrics.json``) peaks; the event
density and the run's reference at theirs. Nothing in the run folders is written; the learners are
not tested again on their test sequences.

Prints, per run and over all the runs given (their seeds pooled: one value per seed), the false
alarms per frame of the detector, the event density and the reference, means with 95 % intervals.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _curve(entry: dict):
    import numpy as np

    from snn_cl.eval.metrics import PRCurve

    return PRCurve(*(np.asarray(entry[k]) for k in ("thresholds", "precision", "recall", "tp", "fp", "fn")))


def _peak_indices(metrics: dict, key: str) -> dict:
    """``{seed: index of the d_th where the seed's folds' averaged ``key`` curve peaks}``."""
    from snn_cl.eval import average_curves

    by_seed = {}
    for run in metrics["runs"]:
        by_seed.setdefault(run["seed"], []).append(_curve(run[key]))
    return {seed: average_curves(curves).peak_index for seed, curves in by_seed.items()}


def run_false_alarms(run: Path, recording: str) -> dict:
    """Per seed of the run folder ``run``: its false alarms per frame and those of the references."""
    from dataclasses import replace

    from omegaconf import OmegaConf

    from snn_cl.app import _input_size, build_baseline_config, build_eval_settings, learner_config, negatives_sequence
    from snn_cl.eval.registry import contender_key
    from snn_cl.learn import InputSettings
    from snn_cl.learn.contenders import CNNContender, LearnerContender
    from snn_cl.learn.export import load_inference
    from snn_cl.learn.protocol import negatives_curves

    metrics = json.loads((run / "metrics.json").read_text())
    cfg = OmegaConf.create(metrics["config"])
    inputs = InputSettings(
        downsample=int(cfg.data.downsample), dt_us=int(cfg.data.dt_us), label_source="auto", max_steps=cfg.max_steps
    )  # a real recording: its oracle's boxes
    size = _input_size(cfg.data)
    negatives = negatives_sequence(recording, OmegaConf.to_container(cfg.oracle), inputs.downsample, size)
    baseline = build_baseline_config(cfg.get("baseline"))
    window = None if baseline is None else learner_config(cfg, size).window_steps  # the run's references' window
    settings = build_eval_settings(cfg.eval)
    key = contender_key(metrics)
    peaks = {name: _peak_indices(metrics, f"{name}_curve") for name in (key, "density", "reference")}
    rows = []
    for seed in sorted(peaks[key]):
        totals = {"detector": 0, "density": 0, "reference": 0}
        frames = 0
        cnn = None if baseline is None else CNNContender(replace(baseline, seed=seed), window)
        for run_row in (r for r in metrics["runs"] if r["seed"] == seed):
            fold_dir = run / f"seed{seed}" / f"fold{run_row['fold']}"
            # the learner's contender stands for its stored network (test_stored reads it again)
            contender = cnn or LearnerContender(load_inference(fold_dir / "inference.pt"))
            neg = negatives_curves(contender.test_stored(fold_dir, negatives, inputs), settings)
            frames += neg["frames"]
            totals["detector"] += int(neg["detector"].fp[peaks[key][seed]])
            totals["density"] += int(neg["references"]["density"].fp[peaks["density"][seed]])
            totals["reference"] += int(neg["references"][metrics["reference"]].fp[peaks["reference"][seed]])
        rows.append({"seed": seed, "frames": frames, **{k: v / frames for k, v in totals.items()}})
    return {
        "run": str(run),
        "detector": metrics.get("detector", "snn"),
        "reference": metrics.get("reference"),
        "recording": negatives.name,
        "frames_without_people": rows[0]["frames"] // len(metrics["config"]["data"]["folds"]),
        "frames_total": len(negatives.frame_times),
        "per_seed": rows,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--recording", default="davis346_street.aedat4", help="a recording without people, or an asset")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    missing = [r for r in args.runs if not (r / "metrics.json").is_file()]
    if missing:
        print(f"false_alarms: {missing[0]}: no metrics.json (not a finished run folder)", file=sys.stderr)
        return 2
    from snn_cl.eval.stats import interval_text, mean_interval

    results = [run_false_alarms(run, args.recording) for run in args.runs]
    pooled = {}
    for result in results:
        for row in result["per_seed"]:
            pooled.setdefault((result["detector"], result["reference"]), {}).setdefault(row["seed"], row)
        text = ", ".join(f"seed {r['seed']}: {r['detector']:.3f}" for r in result["per_seed"])
        print(f"{result['run']} ({result['detector']}): false alarms per frame {text}")
    summary = []
    for (detector, reference), seeds in pooled.items():
        rows = [seeds[s] for s in sorted(seeds)]
        entry = {
            "detector": detector,
            "reference": reference,
            "seeds": sorted(seeds),
            **{k: mean_interval([r[k] for r in rows]).as_dict() for k in ("detector", "density", "reference")},
        }
        summary.append(entry)
        print(
            f"{detector}, {len(rows)} seed(s), {results[0]['frames_without_people']} of {results[0]['frames_total']} "
            f"frames of {results[0]['recording']} without people: false alarms per frame {interval_text(entry['detector'])}; "
            f"event density {interval_text(entry['density'])}; reference {reference} {interval_text(entry['reference'])}"
        )
    if args.json is not None:
        from snn_cl._atomic import atomic_path

        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps({"runs": results, "summary": summary}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
