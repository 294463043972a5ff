"""The paper's learn-on-one / test-on-another protocol (section ``expres``), with its references and outputs.

For each fold ``(learn, test)`` a fresh :class:`ContinualDetector` is shown the learning sequence
once, in order, then learning stops and the test sequence is run; at each test label time the
attention map (interpolated back to H x W) and the **event-density reference** (events per pixel in
the same N_s-step window, normalised; no learning) are scored by the same post-processing
(threshold d_th + DBSCAN, :mod:`snn_cl.eval`). The averaged PR curve is the mean of the folds' P and R
at each d_th (paper); the peak F1 is read off the averaged curve, and per fold.

Outputs in ``out_dir`` (all written atomically; a rerun resumes):

* ``fold<i>/checkpoint.pt`` — the learner's whole state while it learns (resume mid-sequence);
* ``fold<i>/test.npz`` — the test maps, density maps and boxes (a finished fold is not rerun);
* ``fold<i>/pr.png``, ``fold<i>/montage.png`` — the fold's PR curves and attention montage;
* ``pr.png`` — the averaged curves of the SNN and of the reference, with the folds;
* ``metrics.json`` — peak F1 (averaged and per fold, SNN and reference), P/R arrays, config,
  code version, seeds;
* ``tb/`` — TensorBoard scalars, attention figures, PR curves.
"""
from __future__ import annotations

import json
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from snn_cl._atomic import atomic_path

from .detector import ContinualDetector
from .loop import TestResult, learn_sequence, test_sequence

__all__ = ["EvalSettings", "run_protocol", "code_version", "PAPER_FOLDS"]

#: the paper's 3 folds on three acquisitions: learn 0 -> test 1, 1 -> 2, 2 -> 0
PAPER_FOLDS = ((0, 1), (1, 2), (2, 0))


@dataclass(frozen=True)
class EvalSettings:
    """Post-processing and scoring (sections ``postprocess``, ``expres``)."""

    eps: float = 5.0
    min_samples: int = 2
    n_thresholds: int = 101
    match_method: str = "centroid"
    assignment: str = "greedy"

    @property
    def thresholds(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.n_thresholds)


def code_version() -> dict:
    """The package version and, when run from a git checkout, the commit (and whether it is dirty)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        out = {"package": version("snn-cl")}
    except PackageNotFoundError:
        out = {"package": None}
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        out.update(commit=commit or None, dirty=bool(dirty))
    except (OSError, subprocess.SubprocessError):
        out.update(commit=None, dirty=None)
    return out


def _save_test(path: Path, result: TestResult) -> None:
    counts = np.array([len(b) for b in result.boxes], dtype=np.int64)
    flat = np.concatenate([np.asarray(b, dtype=np.float64).reshape(-1, 4) for b in result.boxes]) if counts.sum() \
        else np.zeros((0, 4))
    with atomic_path(path, ".tmp.npz") as tmp:
        np.savez_compressed(tmp, name=np.array(result.name), frame_times=result.frame_times, attention=result.attention,
                            attention_cells=result.attention_cells, density=result.density, box_counts=counts,
                            boxes=flat, event_frames=result.event_frames,
                            real_time_factor=np.array(np.nan if result.real_time_factor is None
                                                      else result.real_time_factor))


def _load_test(path: Path) -> TestResult:
    with np.load(path, allow_pickle=False) as z:
        counts = z["box_counts"]
        boxes = np.split(z["boxes"], np.cumsum(counts)[:-1]) if len(counts) else []
        rtf = float(z["real_time_factor"])
        return TestResult(str(z["name"]), z["frame_times"], z["attention"], z["attention_cells"], z["density"], boxes,
                          z["event_frames"], None if np.isnan(rtf) else rtf)


def _curve_json(curve) -> dict:
    return {"thresholds": curve.thresholds.tolist(), "precision": curve.precision.tolist(),
            "recall": curve.recall.tolist(), "tp": curve.tp.tolist(), "fp": curve.fp.tolist(), "fn": curve.fn.tolist()}


def _add_pr_curve(writer, tag: str, curve, step: int = 0) -> None:
    n = len(curve.thresholds)
    # TensorBoard wants counts ordered by increasing threshold and a TN count (undefined here: 0)
    writer.add_pr_curve_raw(tag, curve.tp, curve.fp, np.zeros(n), curve.fn, curve.precision, curve.recall, step,
                            num_thresholds=n)


def run_protocol(sequences: dict, folds, make_detector: Callable[[], ContinualDetector], out_dir, *,
                 settings: EvalSettings = EvalSettings(), downsample: int = 2, dt_us: int = 5000,
                 label_source: str = "auto", progress: bool = True, tensorboard: bool = True,
                 checkpoint_every: int = 1000, max_steps: int | None = None, log_every: int = 50,
                 image_every: int = 1000, config: dict | None = None, seeds: dict | None = None) -> dict:
    """Run the folds and write the outputs listed in the module docstring; returns the metrics dict.

    Args:
        sequences: ``{key: Sequence or zero-argument callable returning one}`` (callables are
            called once, when a fold first needs that sequence).
        folds: ``[(learn_key, test_key), ...]``.
        make_detector: builds a fresh learner for each fold (same seed each time).
    """
    from snn_cl.eval import average_curves, peak_f1, pr_curve
    from snn_cl.eval.plots import attention_montage, plot_pr_curves

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    writer = None
    if tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir=str(out_dir / "tb"))
    cache = {}

    def get(key):
        if key not in cache:
            value = sequences[key]
            cache[key] = value() if callable(value) else value
        return cache[key]

    fold_rows, snn_curves, ref_curves = [], [], []
    t0 = time.perf_counter()
    for i, (learn_key, test_key) in enumerate(folds):
        fold_dir = out_dir / f"fold{i}"
        fold_dir.mkdir(exist_ok=True)
        test_file = fold_dir / "test.npz"
        learn_row = None
        if test_file.exists():
            result = _load_test(test_file)
            summary_file = fold_dir / "learn.json"
            learn_row = json.loads(summary_file.read_text()) if summary_file.exists() else None
        else:
            detector = make_detector()
            summary = learn_sequence(detector, get(learn_key), downsample=downsample, dt_us=dt_us,
                                     label_source=label_source, progress=progress, writer=writer,
                                     checkpoint=fold_dir / "checkpoint.pt", checkpoint_every=checkpoint_every,
                                     max_steps=max_steps, log_every=log_every, image_every=image_every,
                                     tag=f"fold{i}/learn")
            learn_row = {k: getattr(summary, k) for k in (
                "steps", "wall_s", "simulated_s", "real_time_factor", "mean_loss", "pruned_fraction",
                "psi_frozen_fraction", "td_spike_rate", "coding_rate", "phi_norm_start", "phi_norm_end")}
            with atomic_path(fold_dir / "learn.json") as tmp:
                tmp.write_text(json.dumps(learn_row, indent=1))
            result = test_sequence(detector, get(test_key), downsample=downsample, dt_us=dt_us,
                                   label_source=label_source, progress=progress, max_steps=max_steps)
            _save_test(test_file, result)
        kw = dict(thresholds=settings.thresholds, eps=settings.eps, min_samples=settings.min_samples,
                  match_method=settings.match_method, assignment=settings.assignment)
        snn = pr_curve(list(result.attention), result.boxes, **kw)
        ref = pr_curve(list(result.density), result.boxes, **kw)
        snn_curves.append(snn)
        ref_curves.append(ref)
        row = {"learn_sequence": str(learn_key), "test_sequence": str(test_key), "test_name": result.name,
               "snn_peak_f1": peak_f1(snn), "density_peak_f1": peak_f1(ref), "test_frames": len(result.boxes),
               "test_boxes": int(sum(len(b) for b in result.boxes)), "test_real_time_factor": result.real_time_factor,
               "learn_stats": learn_row, "snn_curve": _curve_json(snn), "density_curve": _curve_json(ref)}
        fold_rows.append(row)
        plot_pr_curves({"SNN (learned)": snn, "event density (no learning)": ref}, fold_dir / "pr.png",
                       title=f"fold {i}: learn {learn_key} -> test {test_key}")
        attention_montage(result.attention, result.boxes, fold_dir / "montage.png", events=result.event_frames)
        if writer is not None:
            writer.add_scalar(f"fold{i}/snn_peak_f1", row["snn_peak_f1"], 0)
            writer.add_scalar(f"fold{i}/density_peak_f1", row["density_peak_f1"], 0)
            _add_pr_curve(writer, f"fold{i}/snn", snn)
            _add_pr_curve(writer, f"fold{i}/density", ref)
            from snn_cl.eval.plots import attention_montage_figure

            writer.add_figure(f"fold{i}/test_attention",
                              attention_montage_figure(result.attention, result.boxes, events=result.event_frames), 0)
        print(f"fold {i} (learn {learn_key} -> test {test_key}): peak F1 SNN {row['snn_peak_f1']:.3f}, "
              f"event density {row['density_peak_f1']:.3f}", flush=True)
    snn_mean, ref_mean = average_curves(snn_curves), average_curves(ref_curves)
    curves = {"SNN, averaged": snn_mean, "event density, averaged": ref_mean}
    if len(folds) > 1:
        curves.update({f"SNN fold {i}": c for i, c in enumerate(snn_curves)})
    plot_pr_curves(curves, out_dir / "pr.png", title=f"{len(folds)}-fold precision vs. recall")
    if writer is not None:
        _add_pr_curve(writer, "mean/snn", snn_mean)
        _add_pr_curve(writer, "mean/density", ref_mean)
        writer.add_scalar("mean/snn_peak_f1", peak_f1(snn_mean), 0)
        writer.add_scalar("mean/density_peak_f1", peak_f1(ref_mean), 0)
        writer.close()
    metrics = {
        "snn_peak_f1": peak_f1(snn_mean), "density_peak_f1": peak_f1(ref_mean),
        "snn_peak_f1_per_fold": [r["snn_peak_f1"] for r in fold_rows],
        "density_peak_f1_per_fold": [r["density_peak_f1"] for r in fold_rows],
        "snn_curve": _curve_json(snn_mean), "density_curve": _curve_json(ref_mean),
        "folds": fold_rows, "eval": settings.__dict__, "config": config or {}, "seeds": seeds or {},
        "code_version": code_version(), "wall_s": time.perf_counter() - t0,
        "plots": {"pr": str(out_dir / "pr.png"),
                  "montages": [str(out_dir / f"fold{i}" / "montage.png") for i in range(len(folds))]},
    }
    with atomic_path(out_dir / "metrics.json") as tmp:
        tmp.write_text(json.dumps(metrics, indent=1, default=float))
    return metrics
