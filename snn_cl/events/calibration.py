"""Emulator realism against a real sensor: compare and fit the DVS emulator to a DAVIS recording.

A DAVIS sensor records intensity (APS) frames and events of the same scene through the same
pixels, so emulating events from its frames and comparing them with its real events measures how
realistic the emulator is (docs/emulator.md, "Calibration against the real DAVIS346"):

* :func:`compare_to_real` — per-pixel event-count correlation (Pearson, over pixels) and the
  count ratio emulated / real inside the frame span, overall and per polarity;
* :func:`calibrate_thresholds` — fits the contrast thresholds ``C±`` so that the emulated count
  of each polarity matches the real one (a secant search on log count vs log threshold, counts
  scale roughly as ``1/C``), for each value of a small grid over ``log_eps`` (and optionally
  noise, refractory period, mismatch ...), and keeps the count-matched candidate with the highest correlation.

``snn-cl calibrate-emulator [recording.aedat4]`` (:mod:`snn_cl.cli.calibrate`) prints the before / after report for
``davis346_street.aedat4`` (the default).  Choices are recorded in ``docs/emulator.md``.
"""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np

from .emulator import EmulatorParams, emulate_frames
from .flow import upsample_frames

__all__ = ["RealComparison", "compare_to_real", "calibrate_thresholds", "format_report"]


def _check_inputs(frames, frame_times, real_events):
    frames = np.asarray(frames)
    if frames.ndim not in (3, 4) or frames.shape[0] < 2:
        raise ValueError(
            f"frames must be [F, H, W] (or [F, H, W, 3]) with at least two frames, got shape {frames.shape}"
        )
    frame_times = np.asarray(frame_times, dtype=np.int64).ravel()
    if frame_times.shape[0] != frames.shape[0]:
        raise ValueError(f"got {frames.shape[0]} frames but {frame_times.shape[0]} frame times")
    if np.any(np.diff(frame_times) <= 0):
        raise ValueError("frame_times must increase strictly")
    names = getattr(getattr(real_events, "dtype", None), "names", None) or ()
    if not {"t", "x", "y", "p"} <= set(names):
        raise ValueError(
            "real_events must be a structured array with fields t, x, y, p (see snn_cl.events.EVENT_DTYPE)"
        )
    return frames, frame_times


def _pixel_counts(events, height, width, polarity=None):
    if polarity is not None:
        events = events[events["p"] == polarity]
    flat = events["y"].astype(np.int64) * width + events["x"].astype(np.int64)
    return np.bincount(flat, minlength=height * width).astype(np.float64)


def _pearson(a, b):
    if a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


class RealComparison:
    """Frames (optionally flow-upsampled, done once) and real per-pixel counts, ready to score
    many parameter sets; :meth:`evaluate` emulates with one ``EmulatorParams`` and compares.

    Real events are kept in ``(frame_times[0], frame_times[-1]]``, the span the emulator covers.
    The event rate over time is binned by the given frame intervals ``(t_k, t_k+1]`` (events per
    second in each), not on a fixed grid: a file's frame intervals jitter (davis346_street has one
    of 40,001 µs among 40,000 µs ones), and a fixed grid then adds a sliver of a last bin, nearly
    empty in both series, that inflates the correlation (0.861 instead of 0.685 for the preset).
    """

    def __init__(self, frames, frame_times, real_events, upsample: int = 1):
        frames, frame_times = _check_inputs(frames, frame_times, real_events)
        self.height, self.width = frames.shape[1], frames.shape[2]
        # event rate over time per source frame interval (finer steps would see interpolation rhythm)
        self.rate_edges = frame_times
        self.time_step_us = int(np.median(np.diff(frame_times)))
        if int(upsample) > 1:
            pairs = list(upsample_frames(frames, frame_times, factor=int(upsample)))
            frames = np.stack([frame for frame, _ in pairs])
            frame_times = np.array([t for _, t in pairs], dtype=np.int64)
        self.frames, self.frame_times, self.upsample = frames, frame_times, int(upsample)
        t = real_events["t"]
        inside = (t > frame_times[0]) & (t <= frame_times[-1])
        real = real_events[inside]
        if np.any(real["x"] >= self.width) or np.any(real["y"] >= self.height):
            raise ValueError(
                f"real event coordinates exceed the frame size (width, height) = ({self.width}, {self.height})"
            )
        self.n_real = {None: len(real), 1: int((real["p"] == 1).sum()), 0: int((real["p"] == 0).sum())}
        if self.n_real[0] == 0 or self.n_real[1] == 0:
            raise ValueError("the real events hold no ON or no OFF events inside the frame span")
        self.real_counts = {pol: _pixel_counts(real, self.height, self.width, pol) for pol in (None, 1, 0)}
        self.real_rate = self._rate(real)
        self.span_us = int(frame_times[-1] - frame_times[0])
        self.n_evaluations = 0

    def _rate(self, events) -> np.ndarray:
        """Events per second in each source frame interval ``(t_k, t_k+1]`` (events lie in the span)."""
        edges = self.rate_edges
        interval = np.searchsorted(edges, events["t"], side="left") - 1
        counts = np.bincount(interval, minlength=edges.shape[0] - 1)
        return counts / (np.diff(edges) * 1e-6)

    def emulate(self, params: EmulatorParams) -> np.ndarray:
        events = emulate_frames(self.frames, self.frame_times, params, progress=False)
        self.n_evaluations += 1
        return events

    def evaluate(self, params: EmulatorParams) -> dict:
        """Correlations and count ratios for ``params`` (keys as in :func:`compare_to_real`)."""
        emulated = self.emulate(params)
        report = {"n_real": self.n_real[None], "n_emulated": len(emulated), "span_us": self.span_us}
        report["count_ratio"] = len(emulated) / self.n_real[None]
        for pol, name in ((1, "on"), (0, "off")):
            report[f"count_ratio_{name}"] = int((emulated["p"] == pol).sum()) / self.n_real[pol]
        for pol, suffix in ((None, ""), (1, "_on"), (0, "_off")):
            counts = _pixel_counts(emulated, self.height, self.width, pol)
            report[f"correlation{suffix}"] = _pearson(counts, self.real_counts[pol])
        report["rate_correlation"] = _pearson(self._rate(emulated), self.real_rate)
        report["rate_step_us"] = self.time_step_us
        report["rate_bins"] = int(self.rate_edges.shape[0] - 1)
        report["upsample"] = self.upsample
        report["params"] = asdict(params)
        return report


def compare_to_real(frames, frame_times, real_events, params: EmulatorParams | None = None, upsample: int = 1) -> dict:
    """Emulate events from a sensor's own frames and compare them with its real events.

    Returns a dict with ``correlation`` (Pearson over pixels of per-pixel event counts; also
    ``correlation_on`` / ``correlation_off``), ``count_ratio`` = emulated / real events inside
    ``(frame_times[0], frame_times[-1]]`` (also ``count_ratio_on`` / ``count_ratio_off``),
    ``rate_correlation`` (Pearson over time of the event rate per frame interval: ``rate_bins``
    intervals of median length ``rate_step_us``),
    ``n_real``, ``n_emulated``, ``span_us`` and the ``params`` used.  ``upsample`` > 1
    interpolates that many steps per frame interval with DIS flow first.
    """
    params = EmulatorParams() if params is None else params
    return RealComparison(frames, frame_times, real_events, upsample).evaluate(params)


def _fit_counts(comparison: RealComparison, params: EmulatorParams, tol: float, max_iter: int):
    """Secant search, per polarity, on log(count ratio) vs log(threshold) until both ratios lie
    within ``tol`` of 1.  Returns ``(params, report, converged)``."""
    log_c = np.log([params.c_pos, params.c_neg])
    report = comparison.evaluate(params)
    history = []
    for _ in range(max_iter):
        log_ratio = np.log([max(report["count_ratio_on"], 1e-9), max(report["count_ratio_off"], 1e-9)])
        history.append((log_c.copy(), log_ratio))
        if np.all(np.abs(log_ratio) < math.log1p(tol)):
            return params, report, True
        # slope d log(count) / d log(C): about -1 for an ideal log pixel; estimated from the last two
        slope = np.full(2, -1.0)
        if len(history) >= 2:
            (c_a, r_a), (c_b, r_b) = history[-2], history[-1]
            with np.errstate(divide="ignore", invalid="ignore"):
                est = (r_b - r_a) / (c_b - c_a)
            ok = np.isfinite(est) & (est < -0.2) & (est > -5.0)
            slope = np.where(ok, est, slope)
        step = np.clip(-log_ratio / slope, -1.0, 1.0)  # at most a factor e per iteration
        log_c = log_c + step
        log_c = np.maximum(log_c, math.log(params.c_min * 1.01))
        params = params.replace(c_pos=float(np.exp(log_c[0])), c_neg=float(np.exp(log_c[1])))
        report = comparison.evaluate(params)
    ok = abs(report["count_ratio_on"] - 1) < tol and abs(report["count_ratio_off"] - 1) < tol
    return params, report, bool(ok)


DEFAULT_GRID = {"log_eps": (0.005, 0.02, 0.05, 0.1, 0.2)}
_GRID_FIELDS = ("log_eps", "c_sigma", "noise_rate_hz", "refractory_us", "cutoff_hz", "leak_rate_hz")


def calibrate_thresholds(
    frames,
    frame_times,
    real_events,
    params: EmulatorParams | None = None,
    grid: dict | None = None,
    upsample: int = 1,
    tol: float = 0.02,
    max_iter: int = 12,
    progress: bool = True,
):
    """Fit ``C+`` and ``C-`` (and pick other fields from a small grid) to a real recording.

    ``grid`` maps ``EmulatorParams`` fields (``log_eps``, ``c_sigma``, ``noise_rate_hz``,
    ``refractory_us``, ``cutoff_hz``, ``leak_rate_hz``) to the values to try; default
    ``{"log_eps": (0.005, 0.02, 0.05, 0.1, 0.2)}``.  For every grid point the thresholds are
    searched so that the emulated ON and OFF counts each match the real ones within ``tol``;
    among the count-matched candidates the one with the highest per-pixel correlation wins.
    Fields outside the grid keep their values from ``params``.  Returns
    ``(fitted_params, report)``; ``report`` holds ``before`` (``params`` as given), ``after``
    (fitted) and ``candidates`` (one line per grid point).
    """
    import itertools

    from tqdm.auto import tqdm

    params = EmulatorParams() if params is None else params
    grid = dict(DEFAULT_GRID if grid is None else grid)
    unknown = set(grid) - set(_GRID_FIELDS)
    if unknown:
        raise ValueError(f"grid keys must be among {_GRID_FIELDS}, got {sorted(unknown)}")
    if not grid or any(len(values) == 0 for values in grid.values()):
        raise ValueError("grid must name at least one field, each with at least one value")
    comparison = RealComparison(frames, frame_times, real_events, upsample)
    before = comparison.evaluate(params)
    names = list(grid)
    points = list(itertools.product(*(grid[name] for name in names)))
    candidates = []
    best = None
    for values in tqdm(points, disable=not progress, desc="calibrating", unit="candidate"):
        start = params.replace(**dict(zip(names, values)))
        fitted, report, converged = _fit_counts(comparison, start, tol, max_iter)
        line = dict(zip(names, values))
        line.update(
            c_pos=fitted.c_pos,
            c_neg=fitted.c_neg,
            count_ratio_on=report["count_ratio_on"],
            count_ratio_off=report["count_ratio_off"],
            correlation=report["correlation"],
            converged=converged,
        )
        candidates.append(line)
        score = (converged, report["correlation"])
        if best is None or score > best[0]:
            best = (score, fitted, report)
    _, fitted, after = best
    return fitted, {
        "before": before,
        "after": after,
        "grid": {name: list(values) for name, values in grid.items()},
        "candidates": candidates,
        "n_emulations": comparison.n_evaluations,
        "upsample": comparison.upsample,
        "n_frames": int(np.asarray(frames).shape[0]),
    }


def format_report(report: dict) -> str:
    def row(name, r):
        p = r["params"]
        return (
            f"{name:<7} C+={p['c_pos']:.3f} C-={p['c_neg']:.3f} eps={p['log_eps']:<6g} sigma={p['c_sigma']:<5g} "
            f"noise={p['noise_rate_hz']:<4g}Hz refr={p['refractory_us']}us "
            f"corr={r['correlation']:.3f} (on {r['correlation_on']:.3f}, off {r['correlation_off']:.3f})  "
            f"rate corr={r['rate_correlation']:.3f}  count ratio={r['count_ratio']:.2f} "
            f"(on {r['count_ratio_on']:.2f}, off {r['count_ratio_off']:.2f})  "
            f"events {r['n_emulated']} vs real {r['n_real']}"
        )

    lines = [
        f"{report['n_frames']} APS frames, flow upsampling x{report['upsample']}, "
        f"{report['before']['span_us'] / 1e6:.2f} s, {report['n_emulations']} emulations",
        row("before", report["before"]),
        row("after", report["after"]),
        f"candidates ({', '.join(report['grid'])} -> fitted C+, C-, correlation):",
    ]
    for c in report["candidates"]:
        point = " ".join(f"{name}={c[name]:<6g}" for name in report["grid"])
        lines.append(
            f"  {point} -> C+={c['c_pos']:.3f} C-={c['c_neg']:.3f} corr={c['correlation']:.3f}"
            f"{'' if c['converged'] else '  (counts NOT matched)'}"
        )
    return "\n".join(lines)
