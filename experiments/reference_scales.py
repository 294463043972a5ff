"""Which no-learning reference is the strongest?  Every spec scored on a data config's folds.

The references (``snn_cl.eval.references``) need no learner: each test sequence's event-density maps
at its label frames (input spikes per pixel over the rate window's N_s steps, as a run's
``test.npz`` stores them) are built once, then every spec is scored under each post-processing rule
on the config's folds (each fold scores its test sequence), and the 3-fold averaged curve's peak F1
is printed per spec and rule.  Choose on the tuning split (``--data vtest_drone_tune``), then
measure the chosen one on the reported folds::

    python experiments/reference_scales.py --data vtest_drone_tune --json tune.json
    python experiments/reference_scales.py --data vtest_drone --specs box:5x18 --detectors dbscan
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

DEFAULT_SPECS = (
    "density",
    "box:6",
    "box:8",
    "box:10",
    "box:12",
    "gaussian:2",
    "gaussian:3",
    "gaussian:4",
    "box:4x12",
    "box:5x14",
    "box:6x16",
    "box:5x18",
    "box:7x18",
    "box:8x20",
    "box:7x22",
    "box:8x24",
    "box:9x26",
    "gaussian:2x5",
    "gaussian:2.5x6",
)
DEFAULT_DETECTORS = ("dbscan", "peaks:5", "peaks:8", "peaks:10", "peaks:12")


def density_frames(data: str, window_steps: int, overrides=()) -> dict:
    """``{sequence key: (density maps [F, H, W], boxes per frame)}`` of a data config's sequences."""
    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR
    from snn_cl.learn.loop import EventWindow, InputSettings, prepare_input, test_frames
    from snn_cl.pipeline import sequence_loaders

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"data={data}", "progress=false", *overrides])
    out = {}
    for key, load in sequence_loaders(cfg.data, cfg.oracle, progress=False).items():
        inputs = InputSettings(
            downsample=int(cfg.data.downsample), dt_us=int(cfg.data.dt_us), label_source=str(cfg.eval.label_source)
        )
        inp = prepare_input(load(), inputs)
        wanted, frames = test_frames(inp, inp.n_steps)
        slot = {i: j for j, i in enumerate(frames)}
        H, W = inp.input_size
        window = EventWindow(window_steps, H, W)
        maps = np.zeros((len(frames), H, W), np.float32)
        for k, spikes in inp.steps(0):
            if k >= inp.n_steps:
                break
            window.push(k, spikes)
            for i in wanted.get(k, ()):
                maps[slot[i]] = window.density()
        out[key] = (maps, [inp.boxes[i] for i in frames])
    return out, [tuple(f) for f in cfg.data.folds]


def _scorer(detector: str) -> dict:
    if detector == "dbscan":
        return {}
    kind, _, radius = detector.partition(":")
    if kind != "peaks" or not radius:
        raise ValueError(f"--detectors: expected dbscan or peaks:<radius>, got {detector!r}")
    return {"detector": "peaks", "peak_radius": float(radius)}


_FRAMES: dict = {}


def _share(frames, folds) -> None:
    _FRAMES["frames"], _FRAMES["folds"] = frames, folds


def _score(job):
    spec, detector = job
    frames, folds = _FRAMES["frames"], _FRAMES["folds"]
    from snn_cl.eval import average_curves, pr_curve
    from snn_cl.eval import peak_f1 as peak
    from snn_cl.eval.references import reference_maps

    curves = [
        pr_curve(list(reference_maps(frames[test][0], spec)), frames[test][1], **_scorer(detector)) for _, test in folds
    ]
    return {
        "spec": spec,
        "detector": detector,
        "peak_f1": peak(average_curves(curves)),
        "per_fold": [peak(c) for c in curves],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="vtest_drone_tune", help="a data config (default: the tuning split)")
    ap.add_argument("--window-steps", type=int, default=20, help="the rate window N_s the maps are counted over (20)")
    ap.add_argument(
        "--specs", nargs="+", default=list(DEFAULT_SPECS), help="reference specs (box:WxH, gaussian:S, ...)"
    )
    ap.add_argument("--detectors", nargs="+", default=list(DEFAULT_DETECTORS), help="dbscan and/or peaks:<radius>")
    ap.add_argument("--workers", type=int, default=1, help="processes scoring at once")
    ap.add_argument("--json", default=None, help="also write the rows here")
    args = ap.parse_args(argv)
    from snn_cl.eval.references import parse_reference

    for spec in args.specs:
        parse_reference(spec)
    for detector in args.detectors:
        _scorer(detector)
    frames, folds = density_frames(args.data, args.window_steps)
    jobs = [(s, d) for s in args.specs for d in args.detectors]
    _share(frames, folds)
    if args.workers <= 1:
        rows = [_score(job) for job in jobs]
    else:  # the maps reach each worker once, through its initializer (fork shares them)
        with ProcessPoolExecutor(args.workers, initializer=_share, initargs=(frames, folds)) as pool:
            rows = list(pool.map(_score, jobs))
    print(f"| reference | {' | '.join(args.detectors)} |")
    print("|---|" + "---|" * len(args.detectors))
    by = {(r["spec"], r["detector"]): r for r in rows}
    for spec in args.specs:
        print(f"| {spec} | " + " | ".join(f"{by[spec, d]['peak_f1']:.3f}" for d in args.detectors) + " |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"data": args.data, "window_steps": args.window_steps, "folds": folds, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
