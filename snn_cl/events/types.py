"""The one event layout used throughout snn_cl.

Events are a structured numpy array with fields ``t`` (int64, microseconds), ``x`` and ``y``
(uint16, pixel column and row) and ``p`` (int8, 0 = OFF, 1 = ON), the layout the ``tonic``
library popularised.  The sensor geometry travels beside the array as a :class:`SensorSize`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

EVENT_DTYPE = np.dtype([("t", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "i1")])


class EventFileError(ValueError):
    """A recording that cannot be read: the message names the file and the problem."""

    def __init__(self, path, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        where = "<memory>" if path is None else str(path)
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class SensorSize:
    """Sensor geometry in pixels: ``width`` (x range) and ``height`` (y range)."""

    width: int
    height: int

    def __post_init__(self):
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"sensor size must be positive, got {self.width}x{self.height}")

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the order of image arrays."""
        return (int(self.height), int(self.width))


@dataclass
class Recording:
    """What a recording file holds: events, sensor size and, when present, intensity frames.

    ``frames`` is ``[F, H, W]`` (grey) or ``[F, H, W, 3]`` (RGB) uint8 with ``frame_times``
    (int64 µs, one per frame, the exposure mid-point or the frame timestamp as the file gives it).
    """

    events: np.ndarray
    sensor_size: SensorSize | None
    frames: np.ndarray | None = None
    frame_times: np.ndarray | None = None
    source: Path | None = None
    metadata: dict = field(default_factory=dict)


def empty_events(n: int = 0) -> np.ndarray:
    """A zeroed event array of length ``n`` in the project layout."""
    return np.zeros(n, dtype=EVENT_DTYPE)


def make_events(t, x, y, p) -> np.ndarray:
    """Pack column arrays into the project layout (no validation; see ``validate_events``)."""
    t = np.asarray(t)
    out = np.empty(t.shape[0], dtype=EVENT_DTYPE)
    out["t"] = t
    out["x"] = np.asarray(x)
    out["y"] = np.asarray(y)
    out["p"] = np.asarray(p)
    return out


def time_index(events: np.ndarray, times, side: str = "left"):
    """Where ``times`` (µs) fall in time-sorted ``events``: ``numpy.searchsorted(events["t"], times, side)``.

    ``events["t"]`` of the structured layout is a strided view, and ``numpy.searchsorted`` copies a
    strided array whole before it searches (tens of milliseconds per query on a long recording,
    whatever the query).  Bisecting the view reads about log2(N) timestamps per query and copies
    nothing.  A scalar gives an ``int``, an array of times an int64 array of the same shape.
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    search = bisect.bisect_left if side == "left" else bisect.bisect_right
    t = events["t"]
    if np.ndim(times) == 0:
        return search(t, np.asarray(times).item())
    flat = [search(t, v) for v in np.asarray(times).ravel().tolist()]
    return np.asarray(flat, dtype=np.int64).reshape(np.shape(times))
