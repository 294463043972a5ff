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

#: the names other libraries give the fields, accepted wherever events are taken in: tonic's arrays
#: (``t, x, y, p``; its AEDAT 4 reader names the polarity ``on``), dv-processing's
#: ``EventStore.numpy()`` (``timestamp, x, y, polarity``), loris / Prophesee tools (``ts``)
FIELD_ALIASES = {"t": ("t", "timestamp", "ts"), "x": ("x",), "y": ("y",), "p": ("p", "polarity", "on")}


class EventFileError(ValueError):
    """A recording that cannot be read: the message names the file and the problem."""

    def __init__(self, path, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        where = "<memory>" if path is None else str(path)
        super().__init__(f"{where}: {problem}")

    def __reduce__(self):  # picklable: a worker process's error reaches its parent whole
        return (type(self), (self.path, self.problem))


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

    @property
    def tonic(self) -> tuple[int, int, int]:
        """``(width, height, 2)``: tonic's ``sensor_size`` (two polarities), which snn_cl's functions
        also accept."""
        return (int(self.width), int(self.height), 2)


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


def event_field_names(names) -> tuple[dict, list]:
    """``({field: name in the array}, missing fields)`` for the field ``names`` of a structured array,
    each field found under its own name or one of :data:`FIELD_ALIASES`."""
    found, missing = {}, []
    for key, aliases in FIELD_ALIASES.items():
        name = next((a for a in aliases if a in names), None)
        if name is None:
            missing.append(key)
        else:
            found[key] = name
    return found, missing


def as_event_layout(events, name: str = "events") -> np.ndarray:
    """A structured event array with the fields ``t, x, y, p`` (p in {0, 1}) from what other libraries give.

    Accepted as they come: the project layout (returned as it is, no copy); tonic's arrays (fields in
    any order and dtype, ``p`` bool or int); dv-processing's ``EventStore`` (its ``numpy()``) and
    ``EventStore.numpy()`` arrays (``timestamp``, ``polarity``); the aliases of :data:`FIELD_ALIASES`;
    polarity in {0, 1}, {-1, +1} (OFF = -1) or bool.  Renamed fields are a view of the caller's array;
    a polarity that must be mapped gives a new :data:`EVENT_DTYPE` array.  Coordinates and times are
    checked where the events are used (against the sensor size; :func:`snn_cl.events.validate_events`
    checks everything at once).
    """
    if not isinstance(events, np.ndarray) and callable(getattr(events, "numpy", None)):
        events = events.numpy()  # dv_processing.EventStore
    if not isinstance(events, np.ndarray) or events.dtype.names is None:
        raise TypeError(
            f"{name} must be a structured numpy array with fields t, x, y, p "
            f"(snn_cl.events.EVENT_DTYPE, or tonic's / dv-processing's layout), got {type(events).__name__}"
            + (f" of dtype {events.dtype}" if isinstance(events, np.ndarray) else "")
        )
    found, missing = event_field_names(events.dtype.names)
    if missing:
        wanted = "; ".join(f"{f}: {' or '.join(FIELD_ALIASES[f])}" for f in missing)
        raise ValueError(
            f"{name} lacks the field(s) {missing} (looked for {wanted}); its fields are {list(events.dtype.names)}"
        )
    if any(found[f] != f for f in found):
        fields = events.dtype.fields
        chosen = {found[f]: f for f in found}
        names = [chosen.get(n, n) for n in events.dtype.names]
        renamed = np.dtype(
            {
                "names": names,
                "formats": [fields[n][0] for n in events.dtype.names],
                "offsets": [fields[n][1] for n in events.dtype.names],
                "itemsize": events.dtype.itemsize,
            }
        )
        events = events.view(renamed)
    p = events["p"]
    if p.dtype.kind == "b":
        return _with_polarity(events, p.astype(np.int8))
    if p.dtype.kind not in "iu" or p.size == 0:
        if p.dtype.kind == "f" and p.size and np.isin(p, (-1.0, 0.0, 1.0)).all():
            p = p.astype(np.int8)
        elif p.size:
            raise ValueError(f"{name}: polarity p has dtype {p.dtype}; expected integers (0/1 or -1/+1) or bool")
        else:
            return events
    lo, hi = (int(p.min()), int(p.max())) if p.size else (0, 0)
    if lo >= 0 and hi <= 1:
        return events if events["p"].dtype.kind in "iu" else _with_polarity(events, p)
    if lo == -1 and hi <= 1 and not (p == 0).any():
        return _with_polarity(events, (p > 0).astype(np.int8))
    values = np.unique(p)
    shown = ", ".join(str(v) for v in values[:8]) + (" ..." if values.size > 8 else "")
    raise ValueError(f"{name}: polarity p takes the values {shown}; expected 0 (OFF) / 1 (ON), -1 / +1 or bool")


def _with_polarity(events: np.ndarray, p: np.ndarray) -> np.ndarray:
    out = np.empty(events.shape[0], dtype=EVENT_DTYPE)
    out["t"], out["x"], out["y"], out["p"] = events["t"], events["x"], events["y"], p
    return out
