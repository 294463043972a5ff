"""Smooth, seeded camera trajectories: a zooming, panning crop window over a larger image.

The virtual drone of the vtest-drone benchmark (docs/data.md) and the ego-motion of the
synthetic scenes are both a crop window of the sensor's aspect ratio moving over a larger
source image.  The window is described in continuous source-pixel coordinates (pixel ``i``
covers ``[i, i + 1)``) by its top-left corner ``(x0, y0)`` and size ``(w, h)``.

* **Zoom** ``z = w_max / w``, where ``w_max`` is the widest window of the view's aspect ratio
  that fits in the source (so ``z >= 1`` always fits): ``z(t)`` is the mid-range plus two
  seeded low-frequency sinusoids (periods 15–30 s and 5–10 s), scaled so it never leaves
  ``zoom_range``.
* **Pan**: the window centre follows a seeded smooth curve in "free-range" coordinates
  ``u ∈ [0.05, 0.95]²`` (``x0 = u_x (W - w)``, so the window stays inside the source at every
  zoom), a sum of three sinusoids per axis whose parameter advances at ``v (1 + m sin(...))``
  (so the camera slows down in tight turns and its speed varies slowly); ``v`` is tuned by
  bisection so that the realised **median speed of the window centre** (source px/s,
  zoom-induced motion included) equals ``pan_speed_px_s``.  Zooming about a point off the
  source centre moves the window centre too; a requested speed below that floor warns and
  gives a zoom-only trajectory.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from snn_cl._optional import require

cv2 = require("cv2", "snn_cl.data.trajectory")

__all__ = ["CropTrajectory", "smooth_crop_trajectory", "crop_window", "window_affine"]


@dataclass(eq=False)
class CropTrajectory:
    """A crop window sampled on a dense time grid; :meth:`window_at` interpolates it.

    Attributes:
        times_s: grid times, seconds from 0.
        x0, y0, width, height: the window on the grid (source pixels).
        source_size: ``(W, H)`` of the source image.
        view_size: ``(w, h)`` of the rendered view (the sensor).
    """

    times_s: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    width: np.ndarray
    height: np.ndarray
    source_size: tuple
    view_size: tuple

    def window_at(self, t_s) -> np.ndarray:
        """``[..., 4]`` windows ``(x0, y0, w, h)`` at times ``t_s`` (s), linearly interpolated."""
        t = np.asarray(t_s, dtype=np.float64)
        cols = [np.interp(t, self.times_s, a) for a in (self.x0, self.y0, self.width, self.height)]
        return np.stack(cols, axis=-1)

    def zoom_at(self, t_s) -> np.ndarray:
        w_max = _widest_window(self.source_size, self.view_size)[0]
        return w_max / self.window_at(t_s)[..., 2]

    def centre_speed(self) -> np.ndarray:
        """Speed of the window centre on the grid (source px/s), one value per grid interval."""
        cx = self.x0 + self.width / 2
        cy = self.y0 + self.height / 2
        return np.hypot(np.diff(cx), np.diff(cy)) / np.diff(self.times_s)

    def summary(self) -> dict:
        """Realised figures: pan speed (median / p10 / p90, source px/s and view px/s) and zoom."""
        speed = self.centre_speed()
        zoom = self.zoom_at(self.times_s)
        view_scale = self.view_size[0] / self.width[:-1]  # view px per source px
        view_speed = speed * view_scale
        return {
            "pan_speed_median_px_s": float(np.median(speed)),
            "pan_speed_p10_px_s": float(np.percentile(speed, 10)),
            "pan_speed_p90_px_s": float(np.percentile(speed, 90)),
            "pan_speed_median_view_px_s": float(np.median(view_speed)),
            "zoom_min": float(zoom.min()),
            "zoom_max": float(zoom.max()),
            "duration_s": float(self.times_s[-1]),
        }


def _widest_window(source_size, view_size) -> tuple[float, float]:
    W, H = source_size
    vw, vh = view_size
    w = min(float(W), float(H) * vw / vh)
    return w, w * vh / vw


def _sinusoid_sum(x, periods, phases, amplitudes):
    """Σ a_k sin(2π x / P_k + φ_k) / Σ a_k, in [-1, 1]."""
    out = np.zeros_like(x, dtype=np.float64)
    for p, ph, a in zip(periods, phases, amplitudes):
        out += a * np.sin(2 * np.pi * x / p + ph)
    return out / float(np.sum(amplitudes))


def smooth_crop_trajectory(
    duration_s: float,
    source_size,
    view_size,
    *,
    pan_speed_px_s: float = 17.0,
    zoom_range=(1.1, 1.8),
    speed_modulation: float = 0.5,
    seed: int = 0,
    grid_dt_s: float = 0.001,
) -> CropTrajectory:
    """A smooth seeded crop-window trajectory (see the module docstring for the construction).

    Args:
        duration_s: length of the trajectory (s).
        source_size: ``(W, H)`` of the source image in pixels.
        view_size: ``(w, h)`` of the view; the window keeps this aspect ratio.
        pan_speed_px_s: median speed of the window centre, source pixels per second (>= 0).
        zoom_range: ``(z_min, z_max)`` with ``1 <= z_min <= z_max``; zoom 1 is the widest window.
        speed_modulation: relative amplitude ``m`` in ``[0, 1)`` of the slow (8–16 s period)
            variation of the pan speed, so that background event rates vary with pan speed.
        seed: seed of every random choice (periods, phases).
        grid_dt_s: time step of the dense grid the trajectory is sampled on.
    """
    duration_s = float(duration_s)
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
    z_min, z_max = (float(z) for z in zoom_range)
    if not (1.0 <= z_min <= z_max and math.isfinite(z_max)):
        raise ValueError(f"zoom_range must be (z_min, z_max) with 1 <= z_min <= z_max, got {tuple(zoom_range)!r}")
    if not (math.isfinite(pan_speed_px_s) and pan_speed_px_s >= 0):
        raise ValueError(f"pan_speed_px_s must be a finite number >= 0, got {pan_speed_px_s!r}")
    if not 0.0 <= speed_modulation < 1.0:
        raise ValueError(f"speed_modulation must lie in [0, 1), got {speed_modulation!r}")
    W, H = (float(v) for v in source_size)
    rng = np.random.default_rng(seed)
    n = int(math.ceil(duration_s / grid_dt_s)) + 1
    t = np.linspace(0.0, duration_s, n)

    # zoom: mid-range plus two slow sinusoids, never outside the range
    zoom_periods = [rng.uniform(15.0, 30.0), rng.uniform(5.0, 10.0)]
    zoom_phases = rng.uniform(0, 2 * np.pi, 2)
    zoom = 0.5 * (z_min + z_max) + 0.5 * (z_max - z_min) * _sinusoid_sum(t, zoom_periods, zoom_phases, [1.0, 0.4])
    w_max, h_max = _widest_window((W, H), view_size)
    width = w_max / zoom
    height = h_max / zoom

    # pan: a smooth curve in free-range coordinates u, parametrised by a path coordinate p
    free_x = W - width.mean()
    free_y = H - height.mean()
    wave = {
        axis: (rng.uniform(1.0, 3.0, 3) * max(free, 1.0), rng.uniform(0, 2 * np.pi, 3), np.array([1.0, 0.5, 0.25]))
        for axis, free in (("x", free_x), ("y", free_y))
    }
    speed_period = rng.uniform(8.0, 16.0)
    speed_phase = rng.uniform(0, 2 * np.pi)
    profile = 1.0 + speed_modulation * np.sin(2 * np.pi * t / speed_period + speed_phase)
    distance_unit = np.concatenate([[0.0], np.cumsum(0.5 * (profile[1:] + profile[:-1]) * np.diff(t))])

    def u_of(p, axis):
        periods, phases, amps = wave[axis]
        return 0.5 + 0.45 * _sinusoid_sum(p, periods, phases, amps)

    def windows_for(v):
        # the curve's own parameter advances at v (1 + m sin(...)): the camera slows down in
        # tight turns like a real one (a constant speed along the arc would jerk at cusps)
        p_t = v * distance_unit
        x0 = u_of(p_t, "x") * (W - width)
        y0 = u_of(p_t, "y") * (H - height)
        return CropTrajectory(t, x0, y0, width, height, (W, H), tuple(view_size))

    def median_speed(v):
        return float(np.median(windows_for(v).centre_speed()))

    # zoom moves the centre too (x0 = u (W - w)), so the realised median speed is not
    # proportional to v: bracket the target, then bisect (the median is continuous in v)
    target = float(pan_speed_px_s)
    if target == 0:
        return windows_for(0.0)
    # the curve sweeps the free range, so with (almost) none the bisection below would find a
    # sub-pixel vibration at ever higher frequency (and NaN windows with none at all)
    room = max(W - float(width.min()), H - float(height.min()))
    if room < 1.0:
        warnings.warn(
            f"the window has {room:.2f} px of room to pan over the {W:g}x{H:g} source at zoom_range "
            f"{tuple(zoom_range)}; pan_speed_px_s={target} is ignored (zoom-only trajectory); raise the "
            "zoom or the source size to pan",
            stacklevel=2,
        )
        return windows_for(0.0)
    floor = median_speed(0.0)
    if floor >= target:
        warnings.warn(
            f"pan_speed_px_s={target} is below the {floor:.2f} px/s median centre speed that zooming over "
            f"{tuple(zoom_range)} alone causes; the trajectory has no pan component",
            stacklevel=2,
        )
        return windows_for(0.0)
    lo, hi = 0.0, target
    while median_speed(hi) < target:
        if hi > 1e6 * target:  # cannot happen with >= 1 px of room; never loop to inf / NaN
            raise RuntimeError(f"pan_speed_px_s={target} could not be bracketed (median speed stays below it)")
        lo, hi = hi, 2.0 * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        realised = median_speed(mid)
        if abs(realised / target - 1.0) < 1e-4:
            lo = hi = mid
            break
        if realised < target:
            lo = mid
        else:
            hi = mid
    return windows_for(0.5 * (lo + hi))


def window_affine(window, out_size) -> np.ndarray:
    """2×3 map from output pixel centres to source pixel centres (``cv2.WARP_INVERSE_MAP``)."""
    x0, y0, w, h = (float(v) for v in window)
    ow, oh = out_size
    sx, sy = w / ow, h / oh
    return np.array([[sx, 0.0, x0 + 0.5 * sx - 0.5], [0.0, sy, y0 + 0.5 * sy - 0.5]])


def crop_window(
    image: np.ndarray, window, out_size, antialias: bool = True, to_float: float | None = None
) -> np.ndarray:
    """Render the window ``(x0, y0, w, h)`` of ``image`` at ``out_size = (width, height)``.

    Sub-pixel window positions are honoured (bilinear ``cv2.warpAffine``); when the window is
    shrunk, the covered region is first low-passed with a Gaussian of σ = (scale − 1)/2 (the
    rule scikit-image's ``rescale`` uses) so that panning does not make aliasing flicker, which
    a DVS emulator would turn into spurious events.  ``to_float`` = ``s`` renders
    ``float32(image) * s`` (converting only the covered region, not the whole image).
    """
    x0, y0, w, h = (float(v) for v in window)
    ow, oh = (int(v) for v in out_size)
    scale = max(w / ow, h / oh)
    ih, iw = image.shape[:2]
    margin = 4 + int(math.ceil(2 * scale))
    ix0 = max(int(math.floor(x0)) - margin, 0)
    iy0 = max(int(math.floor(y0)) - margin, 0)
    ix1 = min(int(math.ceil(x0 + w)) + margin, iw)
    iy1 = min(int(math.ceil(y0 + h)) + margin, ih)
    roi = image[iy0:iy1, ix0:ix1]
    if to_float is not None:
        roi = roi.astype(np.float32) * np.float32(to_float)
    if antialias and scale > 1.0 + 1e-6:
        roi = cv2.GaussianBlur(roi, (0, 0), sigmaX=(scale - 1.0) / 2.0, borderType=cv2.BORDER_REFLECT)
    affine = window_affine((x0 - ix0, y0 - iy0, w, h), (ow, oh))
    return cv2.warpAffine(
        np.ascontiguousarray(roi),
        affine,
        (ow, oh),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REFLECT,
    )
