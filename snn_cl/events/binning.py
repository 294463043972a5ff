"""Events -> spike tensors: spatial downsampling and time binning, whole-stream or streaming.

The network of the paper consumes binary input spikes ``s`` on a 2 x H x W grid (one channel per
polarity) at a fixed simulation step dt = 5 ms (Table ``paramsdvstrain1``), on the DAVIS346 sensor
halved to 130 x 173 (Table ``paramsdvstrain2``).  This module makes those tensors:

* :func:`downsample_events` maps events to a coarser pixel grid (x // f, y // f);
* :func:`bin_events` gives a bool tensor ``[T, 2, H, W]`` (a bin is set when at least one event
  falls in it), :func:`bin_event_counts` the number of events per bin (event frames);
* :class:`StreamingBinner` and :func:`iter_spike_steps` do the same on a stream of chunks, keeping
  only the events of the current unfinished step, and give exactly what :func:`bin_events` gives on
  the concatenated stream.

Conventions (the reasons are in ``docs/assets.md``, section "Spike binning"):

* channel 0 = OFF (p == 0), channel 1 = ON (p == 1);
* step k covers the half-open interval ``[t_start + k*dt, t_start + (k+1)*dt)``;
* ``t_start`` defaults to the earliest event's t (the first event of a time-sorted stream);
  ``n_steps`` defaults to the number of steps that reaches the last event;
* events outside ``[t_start, t_start + n_steps*dt)`` are left out, silently, by design: a fixed
  window is how callers cut a sequence into pieces;
* downsampling floors the sensor size and drops events that land outside it (only possible when
  the size is not a multiple of the factor), so every output pixel pools exactly f x f inputs.

Everything is vectorised: one flat index per event computed in numpy and a single scatter, no
Python loop over events or steps.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Iterator

import numpy as np
import torch

from .types import SensorSize, as_event_layout

__all__ = [
    "downsample_events",
    "bin_events",
    "bin_event_counts",
    "event_count_frames",
    "spikes_from_counts",
    "StreamingBinner",
    "iter_spike_steps",
]


# --------------------------------------------------------------------------- validation helpers
def _check_sensor_size(sensor_size) -> SensorSize:
    """A :class:`SensorSize` from itself, ``(width, height)`` or tonic's ``(width, height, polarities)``."""
    if isinstance(sensor_size, SensorSize):
        return sensor_size
    try:
        values = tuple(sensor_size)
        if len(values) == 3 and int(values[2]) not in (1, 2):
            raise ValueError
        width, height = values[:2] if len(values) == 3 else values
    except (TypeError, ValueError):
        raise TypeError(
            "sensor_size must be a SensorSize(width, height), a (width, height) pair or tonic's "
            f"(width, height, 2), got {sensor_size!r}"
        ) from None
    return SensorSize(int(width), int(height))


def _check_positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_events(events, sensor_size: SensorSize, name: str = "events") -> np.ndarray:
    """Refuse anything that is not a structured event array inside the sensor, saying why; tonic's and
    dv-processing's layouts are taken as they come (:func:`snn_cl.events.types.as_event_layout`)."""
    events = as_event_layout(events, name)
    if events.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {events.shape}")
    if events.shape[0] == 0:
        return events
    # min/max passes are cheap next to the binning itself and catch wrong sensor sizes early
    for field, limit, what in (("x", sensor_size.width, "width"), ("y", sensor_size.height, "height")):
        column = events[field]
        lo, hi = int(column.min()), int(column.max())
        if lo < 0 or hi >= limit:
            raise ValueError(
                f"{name}: {field} spans [{lo}, {hi}] but the sensor {what} is {limit} "
                f"(expected 0 <= {field} < {limit}; is sensor_size right?)"
            )
    p = events["p"]
    lo, hi = int(p.min()), int(p.max())
    if lo < 0 or hi > 1:
        raise ValueError(f"{name}: polarity p spans [{lo}, {hi}]; expected 0 (OFF) or 1 (ON)")
    return events


def _check_window(t_start, n_steps):
    if t_start is not None:
        if isinstance(t_start, bool) or not isinstance(t_start, numbers.Integral):
            raise ValueError(f"t_start must be an integer time in microseconds or None, got {t_start!r}")
        t_start = int(t_start)
    if n_steps is not None:
        if isinstance(n_steps, bool) or not isinstance(n_steps, numbers.Integral) or int(n_steps) < 0:
            raise ValueError(f"n_steps must be a non-negative integer or None, got {n_steps!r}")
        n_steps = int(n_steps)
    return t_start, n_steps


# --------------------------------------------------------------------------- core kernels
def _step_of(t: np.ndarray, t_start: int, dt_us: int) -> np.ndarray:
    # int64 floor division: events before t_start get negative steps and are masked out later
    return (t.astype(np.int64, copy=False) - t_start) // dt_us


def _flat_bin_index(events: np.ndarray, steps: np.ndarray, height: int, width: int) -> np.ndarray:
    """Index into a flattened [T, 2, H, W] tensor for each (already windowed) event."""
    index = steps * 2
    index += events["p"]
    index *= height
    index += events["y"]
    index *= width
    index += events["x"]
    return index


def _window(events: np.ndarray, t_start: int, dt_us: int, n_steps: int):
    """(events, steps) of the events inside [t_start, t_start + n_steps*dt)."""
    steps = _step_of(events["t"], t_start, dt_us)
    inside = (steps >= 0) & (steps < n_steps)
    if not inside.all():
        events, steps = events[inside], steps[inside]
    return events, steps


def _scatter(index: np.ndarray, n_steps: int, sensor: SensorSize, *, counts: bool, dtype, device):
    shape = (n_steps, 2, sensor.height, sensor.width)
    size = n_steps * 2 * sensor.height * sensor.width
    device = torch.device("cpu") if device is None else torch.device(device)
    if device.type == "cpu":
        # numpy on the CPU: np.zeros is calloc (pages are zeroed lazily by the OS) and the scatter
        # runs on one thread; torch.zeros fills with its thread pool, which costs milliseconds per
        # call when the cores are busy
        if counts:
            out = np.zeros(size, dtype=torch.empty((), dtype=dtype).numpy().dtype)
            np.add.at(out, index, 1)
        else:
            out = np.zeros(size, dtype=bool)
            out[index] = True
        return torch.from_numpy(out).view(shape)
    # elsewhere, scatter on the device: only the sparse index travels, never the dense tensor
    flat_index = torch.from_numpy(np.ascontiguousarray(index, dtype=np.int64)).to(device)
    if counts:
        out = torch.zeros(size, dtype=dtype, device=device)
        out.index_put_(
            (flat_index,), torch.ones(1, dtype=dtype, device=device).expand(flat_index.shape[0]), accumulate=True
        )
    else:
        out = torch.zeros(size, dtype=torch.bool, device=device)
        out[flat_index] = True
    return out.view(shape)


def _concatenate(pieces: list[np.ndarray]) -> np.ndarray:
    """np.concatenate for many small structured arrays of one dtype (it promotes field by field for
    every piece, ~20 us each, which dominates streaming of tiny chunks)."""
    if len(pieces) == 1:
        return pieces[0]
    dtype = pieces[0].dtype
    if any(piece.dtype != dtype for piece in pieces):
        return np.concatenate(pieces)
    out = np.empty(sum(piece.shape[0] for piece in pieces), dtype=dtype)
    start = 0
    for piece in pieces:  # a loop over chunks, not events
        out[start : start + piece.shape[0]] = piece
        start += piece.shape[0]
    return out


def _resolve_window(events: np.ndarray, dt_us: int, t_start, n_steps):
    if t_start is None:
        t_start = int(events["t"].min()) if events.shape[0] else 0
    if n_steps is None:
        if events.shape[0] == 0:
            n_steps = 0
        else:
            last = int(events["t"].max())
            n_steps = max(0, (last - t_start) // dt_us + 1)
    return t_start, n_steps


def _bin(events, sensor: SensorSize, dt_us: int, t_start, n_steps, *, counts: bool, dtype, device):
    """bin_events / bin_event_counts after their argument checks: check the events, window, scatter."""
    events = _check_events(events, sensor)
    t_start, n_steps = _resolve_window(events, dt_us, t_start, n_steps)
    inside, steps = _window(events, t_start, dt_us, n_steps)
    index = _flat_bin_index(inside, steps, sensor.height, sensor.width)
    return _scatter(index, n_steps, sensor, counts=counts, dtype=dtype, device=device)


# --------------------------------------------------------------------------- public API
def downsample_events(events: np.ndarray, sensor_size, factor: int = 2):
    """Map events onto a grid ``factor`` times coarser: ``x // factor``, ``y // factor``.

    The new size is ``floor(width / factor) x floor(height / factor)`` (DAVIS346 346 x 260 ->
    173 x 130 at the default factor 2, the input size of Table ``paramsdvstrain2``).  When a side is
    not a multiple of ``factor`` its last partial block of pixels would form an output pixel that
    pools fewer inputs than the others; those events are dropped instead, so every output pixel
    pools exactly ``factor x factor`` sensor pixels.  Timestamps, polarities and order are kept;
    several events may now share a pixel (binning merges them).

    Returns ``(events, SensorSize)``; ``factor == 1`` returns a copy of the input.
    """
    sensor = _check_sensor_size(sensor_size)
    factor = _check_positive_int(factor, "factor")
    events = _check_events(events, sensor)
    new_width, new_height = sensor.width // factor, sensor.height // factor
    if new_width == 0 or new_height == 0:
        raise ValueError(
            f"factor {factor} is larger than the sensor {sensor.width}x{sensor.height}; "
            f"expected factor <= {min(sensor.width, sensor.height)}"
        )
    new_sensor = SensorSize(new_width, new_height)
    return _downsample(events, factor, new_sensor), new_sensor


def _downsample(events: np.ndarray, factor: int, new_sensor: SensorSize) -> np.ndarray:
    """downsample_events without the validation (callers have done it); always a new array."""
    if factor == 1:
        return events.copy()
    x = events["x"] // factor
    y = events["y"] // factor
    keep = (x < new_sensor.width) & (y < new_sensor.height)
    if keep.all():  # sizes divisible by the factor (DAVIS346 / 2): nothing to drop
        out = events.copy()
        out["x"], out["y"] = x, y
        return out
    out = events[keep]  # boolean indexing copies, so the caller's array is untouched
    out["x"] = x[keep]
    out["y"] = y[keep]
    return out


def bin_events(
    events: np.ndarray,
    sensor_size,
    dt_us: int = 5000,
    *,
    t_start: int | None = None,
    n_steps: int | None = None,
    device=None,
) -> torch.Tensor:
    """Binary input spikes: bool ``[T, 2, H, W]``, set where at least one event falls in the bin.

    Channel 0 is OFF (p == 0), channel 1 is ON.  Step ``k`` covers
    ``[t_start + k*dt_us, t_start + (k+1)*dt_us)`` (half-open: an event exactly on a border belongs
    to the later step).  ``t_start`` defaults to the earliest event's t; ``n_steps`` defaults to
    enough steps to cover the last event (0 for an empty array).  Events outside
    ``[t_start, t_start + n_steps*dt_us)`` are left out.  The default dt = 5 ms is the paper's
    simulation step (Table ``paramsdvstrain1``); the spikes are the input ``s`` of eqs. ``infer``
    and ``eerr``.  Events need not be sorted.  ``device`` chooses where the tensor is made.
    """
    sensor = _check_sensor_size(sensor_size)
    dt_us = _check_positive_int(dt_us, "dt_us")
    t_start, n_steps = _check_window(t_start, n_steps)
    return _bin(events, sensor, dt_us, t_start, n_steps, counts=False, dtype=torch.bool, device=device)


def bin_event_counts(
    events: np.ndarray,
    sensor_size,
    dt_us: int = 5000,
    *,
    t_start: int | None = None,
    n_steps: int | None = None,
    dtype: torch.dtype = torch.int32,
    device=None,
) -> torch.Tensor:
    """Event frames: the number of events per bin, ``[T, 2, H, W]`` of ``dtype`` (int32 default).

    Same window and channel conventions as :func:`bin_events`; ``bin_event_counts(...) > 0`` equals
    ``bin_events(...)`` and the counts sum to the number of events inside the window.
    """
    sensor = _check_sensor_size(sensor_size)
    dt_us = _check_positive_int(dt_us, "dt_us")
    t_start, n_steps = _check_window(t_start, n_steps)
    if dtype in (torch.bool, torch.uint8, torch.int8):
        raise ValueError(f"dtype {dtype} is too narrow for event counts; expected int16/int32/int64 or a float")
    return _bin(events, sensor, dt_us, t_start, n_steps, counts=True, dtype=dtype, device=device)


def event_count_frames(events: np.ndarray, sensor_size, frame_times, window_us: int = 33_333) -> np.ndarray:
    """DVS frames: per-polarity event counts in the window ending at each frame time, ``[F, 2, H, W]`` float32.

    Frame ``i`` counts the events with ``frame_times[i] - window_us < t <= frame_times[i]`` (the
    window *ends* at the frame, so a frame holds only what the camera had seen by then; it includes
    an event exactly at the frame time and excludes one exactly ``window_us`` earlier, so frames
    ``window_us`` apart never count an event twice).  Channel 0 is OFF, 1 is ON, as in
    :func:`bin_events`.  The default window is one frame at 30 FPS (33.3 ms): the "DVS frames" of the
    paper's CNN baseline (sec. ``expres``: event data averaged over time into 30-FPS frames).
    Events need not be sorted.
    """
    sensor = _check_sensor_size(sensor_size)
    window_us = _check_positive_int(window_us, "window_us")
    events = _check_events(events, sensor)
    times = np.asarray(frame_times)
    if times.ndim != 1 or (times.size and not np.issubdtype(times.dtype, np.integer)):
        raise ValueError(f"frame_times must be a 1-D integer array (µs), got shape {times.shape} dtype {times.dtype}")
    times = times.astype(np.int64)
    out = np.zeros((times.size, 2, sensor.height, sensor.width), np.float32)
    if events.size == 0 or times.size == 0:
        return out
    order = np.argsort(events["t"], kind="stable")
    t = events["t"][order].astype(np.int64)
    pixel = (events["p"][order].astype(np.int64) * sensor.height + events["y"][order]) * sensor.width + events["x"][
        order
    ]
    first = np.searchsorted(t, times - window_us, side="right")  # t > frame - window
    last = np.searchsorted(t, times, side="right")  # t <= frame
    plane = 2 * sensor.height * sensor.width
    for i, (a, b) in enumerate(zip(first, last)):
        if b > a:
            out[i] = np.bincount(pixel[a:b], minlength=plane).reshape(2, sensor.height, sensor.width)
    return out


def spikes_from_counts(counts, *, name: str = "counts") -> torch.Tensor:
    """Spikes from event-count frames: bool, set where a bin holds at least one event (``counts > 0``).

    The conversion for count frames where a spike tensor is expected (tonic's ``ToFrame``, event
    histograms, :func:`bin_event_counts`): a bin of one event and a bin of ten are the same spike,
    as in :func:`bin_events`, so ``spikes_from_counts(bin_event_counts(e, s, dt)) == bin_events(e, s, dt)``
    for the same bins.  A frame that spans several simulation steps is not split into sub-steps (the
    events' times inside it are gone); bin the events at the network's dt instead.  ``counts`` is a
    torch tensor or numpy array of any shape (``[T, 2, H, W]`` for the network) holding non-negative
    whole numbers (integers, bool, or whole-valued floats); anything else is refused.
    """
    tensor = torch.as_tensor(counts)
    if tensor.dtype == torch.bool:
        return tensor
    if tensor.is_complex():
        raise TypeError(f"{name} must hold event counts (integers or whole-valued floats), got dtype {tensor.dtype}")
    if tensor.numel():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all() and (tensor == tensor.floor()).all()):
            raise ValueError(
                f"{name} holds values that are not whole numbers (dtype {tensor.dtype}); expected event counts "
                "(a normalised frame or a time surface is not a count: bin the events with bin_events instead)"
            )
        low = float(tensor.min())
        if low < 0:
            raise ValueError(f"{name} holds negative values (min {low:g}); expected event counts >= 0")
    return tensor > 0


class StreamingBinner:
    """Bin an event stream chunk by chunk, exactly as :func:`bin_events` bins the whole stream.

    ``push(chunk)`` returns the steps that the chunk completes, ``[k, 2, H, W]`` bool (k may be 0);
    :meth:`flush` returns the last, partial step (``[1, 2, H, W]``, or ``[0, ...]`` when no event
    was kept).  A step is complete as soon as an event at or after its end has been seen, which is
    exact because chunks must not go back in time: each chunk's earliest t must be >= the latest t
    seen so far (equal times across a border are fine; order inside a chunk does not matter).
    Between calls only the events of the current unfinished step are kept.

    ``t_start`` defaults to the earliest t of the first non-empty chunk; ``downsample`` (integer
    factor) applies :func:`downsample_events` to each chunk first, so the output is
    ``[k, 2, H // f, W // f]`` and equals ``bin_events(*downsample_events(all_events, ...))``.
    After :meth:`flush` the stream is over; :meth:`reset` starts a new one.
    """

    def __init__(self, sensor_size, dt_us: int = 5000, t_start: int | None = None, downsample: int = 1, *, device=None):
        self.input_sensor_size = _check_sensor_size(sensor_size)
        self.dt_us = _check_positive_int(dt_us, "dt_us")
        self.downsample = _check_positive_int(downsample, "downsample")
        self._t_start_arg, _ = _check_window(t_start, None)
        w, h = self.input_sensor_size.width // self.downsample, self.input_sensor_size.height // self.downsample
        if w == 0 or h == 0:
            raise ValueError(f"downsample {downsample} is larger than the sensor {self.input_sensor_size}")
        self.sensor_size = SensorSize(w, h)
        self.device = device
        self._empty_steps = None
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next chunk starts a new stream."""
        self.t_start = self._t_start_arg
        self.next_step = 0  # index of the first step not yet returned
        self._pending: list[np.ndarray] = []  # kept events, all in step `next_step`
        self._last_t: int | None = None
        self._flushed = False

    @property
    def pending_events(self) -> int:
        """How many events wait in the current unfinished step."""
        return sum(chunk.shape[0] for chunk in self._pending)

    def _empty(self) -> torch.Tensor:
        # one shared zero-length tensor: most pushes of small chunks complete no step
        if self._empty_steps is None:
            self._empty_steps = torch.zeros(
                (0, 2, *self.sensor_size.shape),
                dtype=torch.bool,
                device=torch.device("cpu") if self.device is None else self.device,
            )
        return self._empty_steps

    def _accept(self, chunk) -> np.ndarray:
        if self._flushed:
            raise RuntimeError("StreamingBinner.push after flush(): the stream is over; call reset() first")
        chunk = _check_events(chunk, self.input_sensor_size, name="chunk")
        if chunk.shape[0] == 0:
            return chunk
        t = chunk["t"]
        first, last = int(t.min()), int(t.max())
        if self._last_t is not None and first < self._last_t:
            raise ValueError(
                f"chunk goes back in time: its earliest event is at t={first} us but an event at "
                f"t={self._last_t} us was already pushed; chunks must be time-ordered "
                f"(sort the stream, e.g. read_events(..., sort=True))"
            )
        self._last_t = last
        if self.downsample > 1:
            chunk = _downsample(chunk, self.downsample, self.sensor_size)
        return chunk

    def push(self, chunk: np.ndarray) -> torch.Tensor:
        """Add a chunk; return the steps it completes as bool ``[k, 2, H, W]`` (k >= 0)."""
        chunk = self._accept(chunk)
        if chunk.shape[0] == 0:
            return self._empty()
        if self.t_start is None:
            self.t_start = int(chunk["t"].min())
        # the step holding the latest event stays open; all steps before it are complete
        open_step = (int(chunk["t"].max()) - self.t_start) // self.dt_us
        if open_step <= self.next_step:
            if open_step >= 0:
                self._pending.append(chunk)  # may include events before t_start; dropped at emission
            return self._empty()
        events = _concatenate([*self._pending, chunk])
        steps = _step_of(events["t"], self.t_start, self.dt_us)
        n_done = open_step - self.next_step
        done = (steps >= self.next_step) & (steps < open_step)
        keep = steps == open_step
        index = _flat_bin_index(
            events[done], steps[done] - self.next_step, self.sensor_size.height, self.sensor_size.width
        )
        out = _scatter(index, n_done, self.sensor_size, counts=False, dtype=torch.bool, device=self.device)
        self._pending = [events[keep]]
        self.next_step = open_step
        return out

    def flush(self) -> torch.Tensor:
        """End the stream: return the last partial step ``[1, 2, H, W]`` (``[0, ...]`` if none)."""
        if self._flushed:
            return self._empty()
        self._flushed = True
        events = _concatenate(self._pending) if self._pending else None
        self._pending = []
        if events is None or events.shape[0] == 0 or self.t_start is None:
            return self._empty()
        steps = _step_of(events["t"], self.t_start, self.dt_us)
        inside = steps == self.next_step  # drops events before an explicit t_start
        if not inside.any():
            return self._empty()
        index = _flat_bin_index(
            events[inside], steps[inside] - self.next_step, self.sensor_size.height, self.sensor_size.width
        )
        out = _scatter(index, 1, self.sensor_size, counts=False, dtype=torch.bool, device=self.device)
        self.next_step += 1
        return out


def iter_spike_steps(
    chunks: Iterable[np.ndarray],
    sensor_size,
    dt_us: int = 5000,
    *,
    t_start: int | None = None,
    downsample: int = 1,
    device=None,
) -> Iterator[torch.Tensor]:
    """Yield one bool ``[2, H, W]`` spike step at a time from an iterable of event chunks.

    A thin loop over :class:`StreamingBinner` (including its final :meth:`~StreamingBinner.flush`),
    e.g. ``for s in iter_spike_steps(iter_events(path), SensorSize(346, 260), downsample=2): ...``.
    """
    binner = StreamingBinner(sensor_size, dt_us, t_start=t_start, downsample=downsample, device=device)
    for chunk in chunks:
        yield from binner.push(chunk)
    yield from binner.flush()
