"""A DVS pixel emulator: intensity frames in, events in the project layout out.

Each pixel of a dynamic vision sensor remembers a reference log intensity and emits an event
whenever its log intensity has moved by a contrast threshold ``C`` away from that reference: an ON
event (p = 1) for a rise, an OFF event (p = 0) for a fall, after which the reference moves by ``C``
(paper, Fig. ``dvsimg``: a spike when ``|ΔL_ij|`` crosses ``C``, positive when ``ΔL_ij > 0``).

Between two frames the log intensity of each pixel is taken to change linearly in time, so a pixel
whose log intensity moved by ``k·C`` beyond its reference emits ``k`` events whose timestamps are
the interpolated threshold-crossing times inside the frame interval, not all at the frame time.
On top of that the model has per-pixel threshold mismatch (drawn once from the seed), a
refractory period, Poisson background-activity noise, an optional first-order low-pass (the
photoreceptor bandwidth) and an optional leak (slow drift of the reference that yields ON events
in a static scene).  Design choices are recorded in ``docs/emulator.md``.

The model is Norse-like: :func:`emulator_step` is a pure function of ``(state, frame)`` with the
parameters in an :class:`EmulatorParams` dataclass; :class:`DVSEmulator` is the thin stateful
wrapper that streams frames in and event chunks out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, NamedTuple

import numpy as np

from snn_cl._optional import require

from .types import empty_events, make_events

cv2 = require("cv2", "snn_cl.events.emulator")

__all__ = [
    "EmulatorParams",
    "EmulatorState",
    "DVSEmulator",
    "emulate_frames",
    "emulator_step",
    "frame_time",
    "frame_to_intensity",
]


@dataclass(frozen=True)
class EmulatorParams:
    """Parameters of the DVS pixel model.

    Attributes:
        c_pos: ON contrast threshold, in units of natural-log intensity (0.2 ≈ a 22 % brightness
            rise; DAVIS346 pixels are specified at roughly 0.15–0.3).
        c_neg: OFF contrast threshold (positive number; a fall of ``c_neg`` in log intensity).
        c_sigma: standard deviation of the per-pixel Gaussian threshold mismatch, in the same
            log units; drawn once per emulator from ``seed`` (0 = identical pixels).
        c_min: floor the mismatched thresholds are clipped to, so that no pixel gets a
            non-positive threshold.
        refractory_us: after an event, further threshold crossings of the same pixel within this
            many µs are dropped (their reference step still happens; see ``docs/emulator.md``).
        noise_rate_hz: background-activity noise, events per second per pixel (ON + OFF
            together), a Poisson process with uniform timestamps; noise events do not move the
            reference but share the refractory period with the signal events.
        noise_on_fraction: fraction of the noise events that are ON.
        log_eps: offset in ``log(I + log_eps)`` with the intensity ``I`` scaled to [0, 1]
            (uint8 frames are divided by 255); it keeps the log finite at black and damps the
            huge log steps a one-grey-level change makes in dark pixels.
        cutoff_hz: cutoff of an optional first-order low-pass on the log intensity (the finite
            photoreceptor bandwidth); ``None`` = off (infinite bandwidth).
        leak_rate_hz: optional leak: the reference drifts down by ``leak_rate_hz · c_pos`` per
            second, so a static pixel emits ON events at about that rate; 0 = off.
        seed: seed of the random generator for threshold mismatch and noise.
    """

    c_pos: float = 0.2
    c_neg: float = 0.2
    c_sigma: float = 0.03
    c_min: float = 0.01
    refractory_us: int = 0
    noise_rate_hz: float = 0.0
    noise_on_fraction: float = 0.5
    log_eps: float = 0.02
    cutoff_hz: float | None = None
    leak_rate_hz: float = 0.0
    seed: int = 0

    def __post_init__(self):
        for name in ("c_pos", "c_neg", "c_min", "log_eps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"EmulatorParams.{name} must be a positive finite number, got {value!r}")
        for name in ("c_sigma", "noise_rate_hz", "leak_rate_hz"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"EmulatorParams.{name} must be a finite number >= 0, got {value!r}")
        if not (isinstance(self.refractory_us, (int, np.integer)) and self.refractory_us >= 0):
            raise ValueError(f"EmulatorParams.refractory_us must be an integer >= 0 (µs), got {self.refractory_us!r}")
        if not 0.0 <= self.noise_on_fraction <= 1.0:
            raise ValueError(f"EmulatorParams.noise_on_fraction must lie in [0, 1], got {self.noise_on_fraction!r}")
        if self.cutoff_hz is not None and not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise ValueError(f"EmulatorParams.cutoff_hz must be None or a positive number, got {self.cutoff_hz!r}")

    @classmethod
    def davis346(cls, **changes) -> "EmulatorParams":
        """Thresholds fitted to the real DAVIS346 recording ``davis346_street.aedat4``.

        Result of ``snn-cl calibrate-emulator`` (59 APS frames, DIS upsampling x4,
        default grid): ``C+ = 0.209``, ``C- = 0.243`` at ``log_eps = 0.1``, which matches the
        real ON / OFF counts within 1 % and raises the per-pixel count correlation from 0.755
        (defaults) to 0.937.  One street scene only; refit for another sensor or bias setting.
        """
        fitted = dict(c_pos=0.209, c_neg=0.243, c_sigma=0.03, log_eps=0.1)
        fitted.update(changes)
        return cls(**fitted)

    def replace(self, **changes) -> "EmulatorParams":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


class EmulatorState(NamedTuple):
    """Per-pixel state of the emulator; every array is ``[H, W]`` float64 unless said otherwise.

    ``signal`` is the (low-passed) log intensity at ``t_us`` plus the accumulated leak, so that
    the reference is a constant between events in that space; ``reference`` is the level of the
    last threshold crossing; ``last_event_t`` is the exact (float µs) time of the pixel's last
    emitted event (``-inf`` before the first; tracked only when ``refractory_us > 0``);
    ``log_filtered`` is the low-pass state, ``leak_offset`` the accumulated leak and
    ``log_input`` the last frame's raw log intensity.  ``t_us`` is the last frame's exact time
    (an ``int``, or a ``float`` when the frame time was fractional; see :func:`frame_time`).
    """

    signal: np.ndarray
    reference: np.ndarray
    last_event_t: np.ndarray
    log_filtered: np.ndarray
    leak_offset: np.ndarray
    log_input: np.ndarray
    t_us: int | float


_GREY_CODES = {
    "bgr": (cv2.COLOR_BGR2GRAY, cv2.COLOR_BGRA2GRAY),
    "rgb": (cv2.COLOR_RGB2GRAY, cv2.COLOR_RGBA2GRAY),
}


def _check_channel_order(channel_order: str) -> str:
    if channel_order not in _GREY_CODES:
        raise ValueError(f"channel_order must be 'bgr' (OpenCV) or 'rgb', got {channel_order!r}")
    return channel_order


def frame_to_intensity(frame, channel_order: str = "bgr") -> np.ndarray:
    """Grey intensity in [0, 1] as float64 ``[H, W]`` from a grey or 3-channel frame.

    uint8 / uint16 frames are divided by their dtype's maximum; float frames must be in [0, 1]
    already (anything else is refused, so that a 0..255 float image is not silently misread).
    Three-channel frames are converted with ``cv2.cvtColor``, read as BGR (OpenCV's order) or,
    with ``channel_order="rgb"``, as RGB (the order of ``Recording.frames``).
    """
    frame = np.asarray(frame)
    if frame.ndim == 3 and frame.shape[2] in (3, 4):
        codes = _GREY_CODES[_check_channel_order(channel_order)]
        code = codes[0] if frame.shape[2] == 3 else codes[1]
        if frame.dtype not in (np.uint8, np.uint16, np.float32):
            frame = frame.astype(np.float32)
        frame = cv2.cvtColor(np.ascontiguousarray(frame), code)
    elif frame.ndim == 3 and frame.shape[2] == 1:
        frame = frame[..., 0]
    if frame.ndim != 2:
        raise ValueError(f"frame must be [H, W] grey or [H, W, 3] BGR, got an array of shape {frame.shape}")
    if frame.dtype == np.uint8:
        return frame.astype(np.float64) / 255.0
    if frame.dtype == np.uint16:
        return frame.astype(np.float64) / 65535.0
    if np.issubdtype(frame.dtype, np.floating):
        intensity = frame.astype(np.float64)
        low, high = intensity.min(), intensity.max()
        if not (low >= 0.0 and high <= 1.0):  # also catches NaN
            raise ValueError(
                f"float frames must hold intensities in [0, 1], got values in [{low:g}, {high:g}]; "
                "pass uint8 for 0..255 images (or divide by 255)"
            )
        return intensity
    raise ValueError(f"frame dtype must be uint8, uint16 or float, got {frame.dtype}")


def draw_thresholds(shape, params: EmulatorParams, rng: np.random.Generator):
    """Per-pixel ``(c_pos_map, c_neg_map)``: nominal thresholds plus Gaussian mismatch."""
    c_pos = params.c_pos + params.c_sigma * rng.standard_normal(shape)
    c_neg = params.c_neg + params.c_sigma * rng.standard_normal(shape)
    return np.maximum(c_pos, params.c_min), np.maximum(c_neg, params.c_min)


def frame_time(t_us) -> int | float:
    """A frame time in µs as given: integers stay exact ``int``, fractional times stay ``float``.

    Crossing times are interpolated between the exact frame times; only the event timestamps
    go onto the integer µs grid (``ceil``, see :func:`emulator_step`).  Truncating a fractional
    frame time (``int(t)``) would shift every crossing of its interval.
    """
    if isinstance(t_us, (int, np.integer)):
        return int(t_us)
    value = float(t_us)
    if not math.isfinite(value):
        raise ValueError(f"frame times must be finite numbers of µs, got {t_us!r}")
    return value


def initial_state(log_intensity: np.ndarray, t_us: int | float) -> EmulatorState:
    """State after the first frame: references at its log intensity, no events yet."""
    zeros = np.zeros_like(log_intensity)
    return EmulatorState(
        signal=log_intensity.copy(),
        reference=log_intensity.copy(),
        last_event_t=np.full_like(log_intensity, -np.inf),
        log_filtered=log_intensity.copy(),
        leak_offset=zeros,
        log_input=log_intensity,
        t_us=frame_time(t_us),
    )


def _crossing_events(state, signal_new, difference, thresholds, polarity, t_new, refractory_us, every_crossing=None):
    """Threshold crossings of one polarity in ``(state.t_us, t_new]``.

    Returns ``(pixel per event, float time per event, pixels that emitted, their last event
    time, pixels that crossed, their number of crossings, their thresholds)`` or ``None``.
    The signal is linear in time between the frames, so the crossings of one pixel are evenly
    spaced by ``Δ = dt·C/|ΔS|``; refractory selection then has a closed form (keep the first
    crossing at least ``refractory_us`` after the last event, then every ``ceil(R/Δ)``-th), which
    lets the whole expansion run as ``np.repeat`` over pixels.  Pixels flagged in the flat
    boolean mask ``every_crossing`` return all their crossings (their refractory selection is
    done later together with their noise events).
    """
    sign = 1.0 if polarity == 1 else -1.0
    signal_old = state.signal.ravel()
    reference = state.reference.ravel()
    new = signal_new.ravel()
    c = thresholds.ravel()
    # k = number of crossings beyond the reference (reference stays within (-C_off, C_on) of signal)
    excess = difference if polarity == 1 else -difference
    candidates = np.flatnonzero(excess >= c)
    if candidates.size == 0:
        return None
    c = c[candidates]
    n_crossings = np.floor(excess[candidates] / c).astype(np.int64)
    # float error may put excess/c a hair under an integer; the invariant keeps k >= 1 here
    n_crossings = np.maximum(n_crossings, 1)
    # ... and may leave the pixel a hair at or beyond its next threshold after the k steps (a
    # signal landing exactly on a level, common with uint8 frames and no mismatch).  Count that
    # crossing now (it is reached at the end of this interval), so that the invariant holds in
    # float too; otherwise the next interval would see its first crossing at or before its start
    # (an event in the previous interval) or, for a pixel that does not move, at 0/0 = NaN µs.
    # The reference update in emulator_step uses this very expression, so the check is exact.
    left = sign * (new[candidates] - (reference[candidates] + sign * n_crossings * c))
    n_crossings += left >= c
    progress_old = sign * (signal_old[candidates] - reference[candidates])  # in (-C_other, C)
    change = sign * (new[candidates] - signal_old[candidates])  # > 0
    dt = float(t_new - state.t_us)
    spacing = dt * c / change
    t_first = state.t_us + dt * (c - progress_old) / change
    if refractory_us > 0:
        last = state.last_event_t.ravel()[candidates]
        wait = last + refractory_us - t_first
        with np.errstate(invalid="ignore"):
            skip = np.where(wait > 0, np.ceil(wait / spacing), 0.0)
        first_kept = 1 + skip.astype(np.int64)
        stride = np.maximum(np.ceil(refractory_us / spacing), 1.0).astype(np.int64)
        if every_crossing is not None:
            full = every_crossing[candidates]
            first_kept[full] = 1
            stride[full] = 1
    else:
        first_kept = np.ones_like(n_crossings)
        stride = np.ones_like(n_crossings)
    n_kept = np.where(first_kept <= n_crossings, 1 + (n_crossings - first_kept) // stride, 0)
    total = int(n_kept.sum())
    owner = np.repeat(np.arange(candidates.size), n_kept)
    starts = np.cumsum(n_kept) - n_kept
    rank = np.arange(total) - starts[owner]
    index = first_kept[owner] + rank * stride[owner]  # 1-based crossing number
    t_float = t_first[owner] + (index - 1) * spacing[owner]
    has = n_kept > 0
    last_index = first_kept[has] + (n_kept[has] - 1) * stride[has]
    last_t = t_first[has] + (last_index - 1) * spacing[has]
    return candidates[owner], t_float, candidates[has], last_t, candidates, n_crossings, c


def _refractory_with_noise(pixel, t, polarity, noisy, last_before, last_after, refractory_us):
    """Greedy refractory selection for the pixels in ``noisy`` over their merged signal and noise
    events: an event is kept when it comes at least ``refractory_us`` after the pixel's last
    kept event.  One vectorised round per event rank within a pixel (noise is sparse, so the
    groups are short).  Writes those pixels' last kept time into ``last_after``; returns the
    kept events as one-element lists ``(pixels, times, polarities)``.
    """
    involved = noisy[pixel]
    free = ~involved
    p, tt, pol = pixel[involved], t[involved], polarity[involved]
    order = np.lexsort((tt, p))
    p, tt, pol = p[order], tt[order], pol[order]
    starts = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
    sizes = np.diff(np.r_[starts, p.size])
    group_pixel = p[starts]
    last = last_before[group_pixel].copy()
    keep = np.zeros(p.size, dtype=bool)
    for rank in range(int(sizes.max())):
        groups = np.flatnonzero(sizes > rank)
        index = starts[groups] + rank
        ok = tt[index] - last[groups] >= refractory_us
        keep[index[ok]] = True
        last[groups[ok]] = tt[index[ok]]
    last_after[group_pixel] = last
    return (
        [np.concatenate([pixel[free], p[keep]])],
        [np.concatenate([t[free], tt[keep]])],
        [np.concatenate([polarity[free], pol[keep]])],
    )


def emulator_step(
    state: EmulatorState,
    log_intensity: np.ndarray,
    t_us: int,
    c_pos_map: np.ndarray,
    c_neg_map: np.ndarray,
    params: EmulatorParams,
    rng: np.random.Generator,
) -> tuple[np.ndarray, EmulatorState]:
    """Advance the pixel array to a new frame; returns ``(events in (state.t_us, t_us], new state)``.

    An event's timestamp is the first µs tick at or after its exact crossing time (``ceil``), so
    the events of the interval ``(t_prev, t]`` carry integer times in ``[floor(t_prev) + 1,
    ceil(t)]`` (``(t_prev, t]`` itself for integer frame times).  Frame times may be fractional
    (:func:`frame_time`).  Pure in the model sense: the input state is not modified (the noise
    draws consume ``rng``).
    """
    t_us = frame_time(t_us)
    if not t_us > state.t_us:
        raise ValueError(f"frame times must increase strictly: got t_us={t_us} after {state.t_us}")
    dt = t_us - state.t_us
    first_tick, last_tick = math.floor(state.t_us) + 1, math.ceil(t_us)
    width = log_intensity.shape[1]
    if params.cutoff_hz is not None:
        alpha = 1.0 - math.exp(-2.0 * math.pi * params.cutoff_hz * dt * 1e-6)
        log_filtered = state.log_filtered + alpha * (log_intensity - state.log_filtered)
    else:
        log_filtered = log_intensity
    leak_offset = state.leak_offset
    if params.leak_rate_hz > 0:
        # a falling reference is a rising signal relative to a fixed reference
        leak_offset = leak_offset + params.leak_rate_hz * dt * 1e-6 * c_pos_map
    signal_new = log_filtered + leak_offset

    reference = state.reference.copy()
    # last event times only matter (and are only tracked) with a refractory period
    last_event_t = state.last_event_t.copy() if params.refractory_us > 0 else state.last_event_t
    pixels, times, polarities = [], [], []
    n_pixels = log_intensity.size
    noise = None
    if params.noise_rate_hz > 0:
        n_noise = rng.poisson(params.noise_rate_hz * n_pixels * dt * 1e-6)
        noise = (
            rng.integers(0, n_pixels, size=n_noise),
            # integer µs ticks of the interval; as float so that the ceil below keeps them
            rng.integers(first_tick, last_tick + 1, size=n_noise).astype(np.float64),
            (rng.random(n_noise) < params.noise_on_fraction).astype(np.int8),
        )
    # pixels with noise events get their refractory selection over signal + noise together
    noisy = None
    if noise is not None and params.refractory_us > 0 and noise[0].size:
        noisy = np.zeros(n_pixels, dtype=bool)
        noisy[noise[0]] = True
    difference = (signal_new - state.reference).ravel()
    for polarity, c_map in ((1, c_pos_map), (0, c_neg_map)):
        found = _crossing_events(state, signal_new, difference, c_map, polarity, t_us, params.refractory_us, noisy)
        if found is None:
            continue
        pix, t_float, pix_last, last_t, cand, n_cross, c = found
        sign = 1.0 if polarity == 1 else -1.0
        # every crossing moves the reference, dropped (refractory) ones too
        reference.ravel()[cand] += sign * n_cross * c
        if params.refractory_us > 0:
            last_event_t.ravel()[pix_last] = last_t
        pixels.append(pix)
        times.append(t_float)
        polarities.append(np.full(pix.size, polarity, dtype=np.int8))

    if noise is not None:
        pixels.append(noise[0])
        times.append(noise[1])
        polarities.append(noise[2])
    if noisy is not None:
        pixels, times, polarities = _refractory_with_noise(
            np.concatenate(pixels),
            np.concatenate(times),
            np.concatenate(polarities),
            noisy,
            state.last_event_t.ravel(),
            last_event_t.ravel(),
            params.refractory_us,
        )

    new_state = EmulatorState(
        signal=signal_new,
        reference=reference,
        last_event_t=last_event_t,
        log_filtered=log_filtered,
        leak_offset=leak_offset,
        log_input=log_intensity,
        t_us=t_us,
    )
    if not pixels:
        return empty_events(0), new_state
    pixel = np.concatenate(pixels)
    # ceil, the first µs tick at or after the crossing: never stamped before the crossing happened
    # (as a sensor's clock stamps it), inside the interval's ticks, and integer gaps >= R stay >= R
    # (round-half-even would make odd-R ties R - 1).  The clip only acts on float round-off (a first
    # crossing a few ulps after an integer t_prev rounds onto it)
    t_int = np.clip(np.ceil(np.concatenate(times)), first_tick, last_tick).astype(np.int64)
    polarity = np.concatenate(polarities)
    order = np.lexsort((polarity, pixel, t_int))
    pixel = pixel[order]
    events = make_events(t_int[order], pixel % width, pixel // width, polarity[order])
    return events, new_state


class DVSEmulator:
    """Streaming DVS emulator for a ``height × width`` sensor.

    ``feed(frame, t_us)`` consumes one frame and returns the events since the previous frame,
    sorted by time; the first frame only sets the references.  Memory is one frame of per-pixel
    state plus the events of the current interval.

    Example::

        emulator = DVSEmulator(260, 346, EmulatorParams(c_pos=0.25, c_neg=0.25))
        for frame, t in zip(frames, times_us):
            events = emulator.feed(frame, t)
    """

    def __init__(self, height: int, width: int, params: EmulatorParams | None = None, channel_order: str = "bgr"):
        if int(height) <= 0 or int(width) <= 0:
            raise ValueError(f"sensor size must be positive, got height={height}, width={width}")
        self.height = int(height)
        self.width = int(width)
        self.params = EmulatorParams() if params is None else params
        if not isinstance(self.params, EmulatorParams):
            raise TypeError(f"params must be an EmulatorParams, got {type(self.params).__name__}")
        self.rng = np.random.default_rng(self.params.seed)
        self.c_pos_map, self.c_neg_map = draw_thresholds((self.height, self.width), self.params, self.rng)
        self.state: EmulatorState | None = None
        self.channel_order = _check_channel_order(channel_order)
        self._log_table = np.log(np.arange(256, dtype=np.float64) / 255.0 + self.params.log_eps)

    @property
    def t_us(self) -> int | float | None:
        """Time of the last frame (or flush) consumed, ``None`` before the first frame."""
        return None if self.state is None else self.state.t_us

    def log_intensity(self, frame) -> np.ndarray:
        """``log(I + log_eps)`` of a frame, checked against the sensor size."""
        frame = np.asarray(frame)
        if frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3:
            frame = cv2.cvtColor(np.ascontiguousarray(frame), _GREY_CODES[self.channel_order][0])
        if frame.dtype == np.uint8 and frame.ndim == 2:
            self._check_shape(frame.shape)
            # 256-entry table: same values as the formula, without a log per pixel
            return self._log_table[frame]
        intensity = frame_to_intensity(frame, self.channel_order)
        self._check_shape(intensity.shape)
        return np.log(intensity + self.params.log_eps)

    def _check_shape(self, shape):
        if shape != (self.height, self.width):
            raise ValueError(
                f"frame shape {shape} does not match the emulator's sensor "
                f"(height, width) = ({self.height}, {self.width})"
            )

    def feed(self, frame, t_us: int | float) -> np.ndarray:
        """Consume a frame taken at ``t_us`` (µs, may be fractional); return the events in
        ``(t_prev, t_us]`` (timestamps: see :func:`emulator_step`)."""
        log_intensity = self.log_intensity(frame)
        if self.state is None:
            self.state = initial_state(log_intensity, t_us)
            return empty_events(0)
        events, self.state = emulator_step(
            self.state, log_intensity, t_us, self.c_pos_map, self.c_neg_map, self.params, self.rng
        )
        return events

    def flush(self, t_end_us: int | None = None) -> np.ndarray:
        """Finish the stream, optionally holding the last frame until ``t_end_us``.

        With ``t_end_us`` the scene is held static after the last frame, so the interval
        ``(t_last, t_end_us]`` yields background noise (and leak / low-pass settling events);
        without it there is nothing pending and an empty array is returned.
        """
        if self.state is None or t_end_us is None or frame_time(t_end_us) <= self.state.t_us:
            return empty_events(0)
        events, self.state = emulator_step(
            self.state, self.state.log_input, t_end_us, self.c_pos_map, self.c_neg_map, self.params, self.rng
        )
        return events

    def reset(self) -> None:
        """Forget the frame state (thresholds and the random stream are kept)."""
        self.state = None


def emulate_frames(
    frames: Iterable,
    times_us,
    params: EmulatorParams | None = None,
    progress: bool = True,
    t_end_us: int | None = None,
    channel_order: str = "bgr",
) -> np.ndarray:
    """Emulate a whole frame sequence; the concatenated events, sorted by time.

    ``frames`` is an ``[F, H, W]`` / ``[F, H, W, 3]`` array or any iterable of frames, with
    ``times_us`` their strictly increasing times (µs; fractional times are used exactly, not
    truncated).  ``progress`` shows a tqdm bar;
    ``t_end_us`` holds the last frame until then (see :meth:`DVSEmulator.flush`);
    ``channel_order`` says how 3-channel frames are stored (``"bgr"`` or ``"rgb"``).
    """
    from tqdm.auto import tqdm

    times_us = np.asarray(times_us).ravel()
    if times_us.dtype.kind not in "iuf":
        raise ValueError(f"times_us must be numbers of µs, got dtype {times_us.dtype}")
    chunks = []
    emulator = None
    count = 0
    total = len(times_us)
    if hasattr(frames, "__len__") and len(frames) != total:
        raise ValueError(f"got {len(frames)} frames but {total} frame times; they must match one to one")
    for frame in tqdm(frames, total=total, disable=not progress, desc="emulating", unit="frame"):
        if count >= total:
            raise ValueError(f"got more frames than the {total} frame times; they must match one to one")
        t = times_us[count]
        if emulator is None:
            first = np.asarray(frame)
            emulator = DVSEmulator(first.shape[0], first.shape[1], params, channel_order)
        chunks.append(emulator.feed(frame, t))
        count += 1
    if count != total:
        raise ValueError(f"got {count} frames but {total} frame times; they must match one to one")
    if emulator is None:
        return empty_events(0)
    chunks.append(emulator.flush(t_end_us))
    return np.concatenate(chunks)
