"""Frame-rate upsampling by optical-flow interpolation, for emulating events from low-fps video.

A DVS emulator fed with 10 fps video sees each pixel jump once per frame; interpolating frames
in between makes the log-intensity change (and so the event stream) follow the motion instead.
:func:`upsample_frames` interpolates with OpenCV's DIS optical flow (``cv2.DISOpticalFlow``),
bidirectional backward warping with ``cv2.remap`` and an occlusion-aware blend, or with a plain
cross-fade (``method="linear"``) for comparison.  Interpolation leaves a rhythm at the source
frame rate in the emulated event rate; :func:`frame_rhythm_ratio` measures it (docs/emulator.md,
"The frame-rate rhythm artefact").  Choices are recorded in ``docs/emulator.md``.
"""

from __future__ import annotations

import math
from typing import Iterable, Iterator

import numpy as np

from snn_cl._optional import require

cv2 = require("cv2", "snn_cl.events.flow")

__all__ = ["FlowInterpolator", "upsample_frames", "frame_rhythm_ratio", "frame_rhythm_profile", "measure_frame_rhythm"]

_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


def _grey_uint8(frame: np.ndarray) -> np.ndarray:
    # to uint8 before the colour conversion: cv2.cvtColor refuses float64 images
    if np.issubdtype(frame.dtype, np.floating):
        frame = np.clip(frame * 255.0 + 0.5, 0, 255).astype(np.uint8)
    elif frame.dtype != np.uint8:
        frame = np.clip(frame, 0, 255).astype(np.uint8)
    if frame.ndim == 3:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.shape[2] == 3 else frame[..., 0]
    return np.ascontiguousarray(frame)


def _check_frame(frame, shape=None) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.ndim not in (2, 3) or (frame.ndim == 3 and frame.shape[2] not in (1, 3)):
        raise ValueError(f"frames must be [H, W] grey or [H, W, 3] BGR arrays, got shape {frame.shape}")
    if shape is not None and frame.shape != shape:
        raise ValueError(f"all frames must have the same shape: got {frame.shape} after {shape}")
    if not (frame.dtype == np.uint8 or np.issubdtype(frame.dtype, np.floating)):
        raise ValueError(f"frames must be uint8 (0..255) or float ([0, 1]), got dtype {frame.dtype}")
    return frame


class FlowInterpolator:
    """Interpolates between two frames with bidirectional DIS flow.

    With ``F01`` (frame 0 → 1) and ``F10`` (1 → 0) the flow from an intermediate time ``τ`` back
    to each frame is approximated under linear motion as
    ``F_τ0 = -(1-τ)τ·F01 + τ²·F10`` and ``F_τ1 = (1-τ)²·F01 - τ(1-τ)·F10`` (Jiang et al.,
    Super SloMo, 2018); each frame is backward-warped with ``cv2.remap`` and the two are blended
    with weights ``(1-τ)·v0`` and ``τ·v1``, where the visibility ``v`` = exp(-e/σ) falls with the
    forward-backward inconsistency ``e`` (px) of that frame's flow, a cheap occlusion cue: a pixel
    occluded in frame 1 has an inconsistent ``F01`` there, so the blend leans on frame 0.
    """

    def __init__(self, preset: str = "medium", occlusion_sigma_px: float = 1.0):
        if preset not in _PRESETS:
            raise ValueError(f"preset must be one of {sorted(_PRESETS)}, got {preset!r}")
        if not occlusion_sigma_px > 0:
            raise ValueError(f"occlusion_sigma_px must be positive, got {occlusion_sigma_px!r}")
        self.dis = cv2.DISOpticalFlow_create(_PRESETS[preset])
        self.occlusion_sigma_px = float(occlusion_sigma_px)
        self._grid = None

    def _base_grid(self, shape):
        if self._grid is None or self._grid[0].shape != shape:
            ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
            self._grid = (xs, ys)
        return self._grid

    def _warp(self, image, flow):
        xs, ys = self._base_grid(flow.shape[:2])
        return cv2.remap(image, xs + flow[..., 0], ys + flow[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def prepare(self, frame0: np.ndarray, frame1: np.ndarray) -> dict:
        """Flows and visibility maps of a frame pair, shared by all intermediate times."""
        grey0, grey1 = _grey_uint8(frame0), _grey_uint8(frame1)
        flow01 = self.dis.calc(grey0, grey1, None)
        flow10 = self.dis.calc(grey1, grey0, None)
        # forward-backward check: F01(x) + F10(x + F01(x)) ~ 0 where x is visible in both
        err0 = np.linalg.norm(flow01 + self._warp(flow10, flow01), axis=2)
        err1 = np.linalg.norm(flow10 + self._warp(flow01, flow10), axis=2)
        return {
            "frame0": frame0.astype(np.float32),
            "frame1": frame1.astype(np.float32),
            "flow01": flow01,
            "flow10": flow10,
            "vis0": np.exp(-err0 / self.occlusion_sigma_px).astype(np.float32),
            "vis1": np.exp(-err1 / self.occlusion_sigma_px).astype(np.float32),
            "dtype": frame0.dtype,
        }

    def interpolate(self, pair: dict, tau: float) -> np.ndarray:
        """The frame at fraction ``tau`` in (0, 1) of the interval, in the input dtype."""
        f01, f10 = pair["flow01"], pair["flow10"]
        flow_t0 = -(1 - tau) * tau * f01 + tau * tau * f10
        flow_t1 = (1 - tau) ** 2 * f01 - tau * (1 - tau) * f10
        warped0 = self._warp(pair["frame0"], flow_t0)
        warped1 = self._warp(pair["frame1"], flow_t1)
        w0 = (1 - tau) * self._warp(pair["vis0"], flow_t0) + 1e-6
        w1 = tau * self._warp(pair["vis1"], flow_t1) + 1e-6
        if warped0.ndim == 3:
            w0, w1 = w0[..., None], w1[..., None]
        blended = (w0 * warped0 + w1 * warped1) / (w0 + w1)
        return _to_dtype(blended, pair["dtype"])


def _to_dtype(image: np.ndarray, dtype) -> np.ndarray:
    if dtype == np.uint8:
        return np.clip(image + 0.5, 0, 255).astype(np.uint8)
    return image.astype(dtype)


def _steps_per_interval(dt_us: int, factor, target_fps) -> int:
    if factor is not None:
        return int(factor)
    return max(1, int(round(dt_us * target_fps * 1e-6)))


def upsample_frames(
    frames: Iterable,
    times_us: Iterable,
    factor: int | None = None,
    target_fps: float | None = None,
    method: str = "dis",
    preset: str = "medium",
    occlusion_sigma_px: float = 1.0,
) -> Iterator[tuple[np.ndarray, int]]:
    """Yield ``(frame, t_us)`` at a higher frame rate, source frames included unchanged.

    Give either ``factor`` (each source interval split into ``factor`` equal steps) or
    ``target_fps`` (each interval split into ``round(Δt·fps)`` equal steps, at least one).
    ``method="dis"`` interpolates along DIS optical flow (:class:`FlowInterpolator`);
    ``method="linear"`` cross-fades ``(1-τ)·I0 + τ·I1``.  A generator: it holds two source
    frames at a time.  Intermediate timestamps are ``t0 + round(i·Δt/n)``.
    """
    if (factor is None) == (target_fps is None):
        raise ValueError("give exactly one of factor (int >= 1) or target_fps (> 0)")
    if factor is not None and not (isinstance(factor, (int, np.integer)) and factor >= 1):
        raise ValueError(f"factor must be an integer >= 1, got {factor!r}")
    if target_fps is not None and not (math.isfinite(target_fps) and target_fps > 0):
        raise ValueError(f"target_fps must be a positive number, got {target_fps!r}")
    if method not in ("dis", "linear"):
        raise ValueError(f"method must be 'dis' or 'linear', got {method!r}")
    interpolator = FlowInterpolator(preset, occlusion_sigma_px) if method == "dis" else None

    previous = previous_t = None
    times_iter = iter(times_us)
    for frame in frames:
        try:
            t = int(next(times_iter))
        except StopIteration:
            raise ValueError("more frames than frame times; they must match one to one") from None
        frame = _check_frame(frame, None if previous is None else previous.shape)
        if previous is not None:
            if t <= previous_t:
                raise ValueError(f"frame times must increase strictly: got {t} after {previous_t}")
            n = _steps_per_interval(t - previous_t, factor, target_fps)
            pair = interpolator.prepare(previous, frame) if interpolator is not None else None
            for i in range(1, n):
                tau = i / n
                if pair is not None:
                    image = interpolator.interpolate(pair, tau)
                else:
                    blend = (1 - tau) * previous.astype(np.float32) + tau * frame.astype(np.float32)
                    image = _to_dtype(blend, frame.dtype)
                yield image, previous_t + int(round(i * (t - previous_t) / n))
        yield frame, t
        previous, previous_t = frame, t
    if next(times_iter, None) is not None:
        raise ValueError("more frame times than frames; they must match one to one")


def frame_rhythm_profile(events: np.ndarray, frame_times, dt_us: int = 5000):
    """Event counts per ``dt_us`` step over the source-frame span and each step's distance to
    the nearest source frame time: ``(counts, distance_us)``; steps start at ``frame_times[0]``."""
    frame_times = np.asarray(frame_times, dtype=np.int64).ravel()
    if frame_times.size < 2:
        raise ValueError(f"need at least two source frame times, got {frame_times.size}")
    if int(dt_us) <= 0:
        raise ValueError(f"dt_us must be a positive number of µs, got {dt_us!r}")
    t0, t1 = int(frame_times[0]), int(frame_times[-1])
    n_steps = (t1 - t0) // int(dt_us)
    edges = t0 + np.arange(n_steps + 1, dtype=np.int64) * int(dt_us)
    inside = (events["t"] >= t0) & (events["t"] < edges[-1])
    counts = np.bincount((events["t"][inside] - t0) // int(dt_us), minlength=n_steps)[:n_steps]
    centres = edges[:-1] + int(dt_us) / 2.0
    pos = np.searchsorted(frame_times, centres)
    left = frame_times[np.clip(pos - 1, 0, frame_times.size - 1)]
    right = frame_times[np.clip(pos, 0, frame_times.size - 1)]
    distance = np.minimum(np.abs(centres - left), np.abs(right - centres))
    return counts, distance


def frame_rhythm_ratio(events: np.ndarray, frame_times, dt_us: int = 5000) -> float:
    """Event rate in the steps next to source frame times over the mean rate (1 = no rhythm).

    A step counts as "at a frame time" when its centre lies within ``dt_us / 2`` of a source
    frame time (with steps aligned to the frames: the step ending and the step starting there).
    The prototype of vtest-drone measured 1.4 with linear blending and 1.14 with DIS flow at 10 → 200 fps.
    """
    counts, distance = frame_rhythm_profile(events, frame_times, dt_us)
    if counts.sum() == 0:
        raise ValueError("no events inside the source-frame span; the ratio is undefined")
    near = distance <= dt_us / 2.0 + 1e-6
    return float(counts[near].mean() / counts.mean())


def measure_frame_rhythm(frames, times_us, factor: int = 20, method: str = "dis", params=None, dt_us: int = 5000):
    """Upsample ``frames`` by ``factor`` with ``method``, emulate events (streamed) and return
    ``(frame_rhythm_ratio, events)`` against the source frame times."""
    from .emulator import DVSEmulator, EmulatorParams

    params = EmulatorParams() if params is None else params
    emulator, chunks = None, []
    for frame, t in upsample_frames(frames, times_us, factor=factor, method=method):
        if emulator is None:
            emulator = DVSEmulator(frame.shape[0], frame.shape[1], params)
        chunks.append(emulator.feed(frame, t))
    events = np.concatenate(chunks)
    return frame_rhythm_ratio(events, times_us, dt_us), events
