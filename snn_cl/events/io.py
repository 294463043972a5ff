"""Event-camera files in and out, checked at the boundary, whole or streamed.

Reading (the format is chosen by the file extension):

=================  ==========================================================  ==============
extension          what is read                                                library
=================  ==========================================================  ==============
``.aedat4``        DAVIS / DVXplorer events, APS frames and their timestamps   ``aedat``
``.aedat``         AEDAT 2.0 (jAER: DVS128, DAVIS) / 3.1 (polarity packets);   numpy
                   an AEDAT 4.0 file is read as ``.aedat4``
``.raw``           Prophesee EVT 2.0 / EVT 3.0 (encoding from the header)      ``expelliarmus``
                                                                               (EVT 3.0: numpy)
``.dat``           Prophesee DAT CD events                                     ``expelliarmus``
``.h5 .hdf5``      datasets t, x, y, p (root or ``events/``)                   ``h5py``
``.npz .npy``      columns t, x, y, p / a structured array / an N x 4 array    ``numpy``
``.csv .txt``      one event per line, t x y p                                 ``numpy``
=================  ==========================================================  ==============

Every reader ends in :func:`validate_events`, which gives the one event layout
(:data:`~snn_cl.events.types.EVENT_DTYPE`) and refuses, with an
:class:`~snn_cl.events.types.EventFileError` naming the file and the problem: coordinates
outside the sensor, polarities other than 0/1 (``-1/+1`` and bool are mapped), negative or
non-finite timestamps, and timestamps going backwards (unless ``sort=True``).  Nothing is
clipped or dropped silently.  Formats, defaults and the reasons for them: ``docs/events.md``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from snn_cl._atomic import atomic_path

from .readers import FATAL as _FATAL
from .readers import FIELDS as _FIELDS
from .readers import one_length_1d
from .types import EVENT_DTYPE, EventFileError, Recording, SensorSize, event_field_names

__all__ = [
    "read_events",
    "read_recording",
    "iter_events",
    "validate_events",
    "write_events",
    "write_npz",
    "write_hdf5",
    "SUFFIXES",
]

#: extension -> reader kind (the key of the reader tables in _open_stream and _read_all)
SUFFIXES = {
    ".aedat4": "aedat4",
    ".aedat": "aedat",
    ".raw": "prophesee",
    ".dat": "prophesee",
    ".h5": "hdf5",
    ".hdf5": "hdf5",
    ".npz": "npz",
    ".npy": "npy",
    ".csv": "text",
    ".txt": "text",
}

_U16_MAX = np.iinfo(np.uint16).max


# ------------------------------------------------------------------------------------ validation
def _as_sensor_size(sensor_size, source) -> SensorSize | None:
    if sensor_size is None or isinstance(sensor_size, SensorSize):
        return sensor_size
    try:
        width, height = (int(v) for v in tuple(sensor_size)[:2])
        if len(tuple(sensor_size)) not in (2, 3):
            raise ValueError
        return SensorSize(width, height)
    except (TypeError, ValueError):
        raise EventFileError(
            source, f"sensor_size must be a SensorSize or (width, height), got {sensor_size!r}"
        ) from None


def _columns(events, source) -> dict:
    """The columns ``t, x, y, p`` of a structured array or a dict of columns, each found under its own
    name or an alias (:data:`~snn_cl.events.types.FIELD_ALIASES`: tonic's ``on``, dv-processing's
    ``timestamp`` / ``polarity``); a dv-processing ``EventStore`` is read through its ``numpy()``."""
    if not isinstance(events, (dict, np.ndarray)) and callable(getattr(events, "numpy", None)):
        events = events.numpy()  # dv_processing.EventStore
    if isinstance(events, dict):
        names = tuple(events)
        source_columns = events
    else:
        array = np.asarray(events)
        names = array.dtype.names or ()
        if not names:
            raise EventFileError(
                source, f"events must be a structured array with fields t, x, y, p, got dtype {array.dtype}"
            )
        source_columns = array
    found, missing = event_field_names(names)
    if missing:
        raise EventFileError(
            source, f"events lack the fields {missing} (expected t, x, y, p; their fields are {list(names)})"
        )
    columns = {f: np.asarray(source_columns[found[f]]) for f in _FIELDS}
    shapes = {f: c.shape for f, c in columns.items()}
    if not one_length_1d(shapes):
        raise EventFileError(source, f"event columns must be 1-D of one length, got shapes {shapes}")
    return columns


def _integer_column(name, column, source, offset) -> np.ndarray:
    kind = column.dtype.kind
    if kind == "b":
        return column.astype(np.int64)
    if kind in "iu":
        return column
    if kind == "f":
        finite = np.isfinite(column)
        if not finite.all():
            raise EventFileError(
                source,
                f"{int((~finite).sum())} events have NaN or infinite {name} "
                f"(first at event {offset + int(np.argmin(finite))})",
            )
        whole = column == np.floor(column)
        if not whole.all():
            first = int(np.argmin(whole))
            hint = " (t is read as integer microseconds)" if name == "t" else ""
            raise EventFileError(
                source,
                f"{int((~whole).sum())} events have a non-integer {name}{hint} "
                f"(first at event {offset + first}: {column[first]!r})",
            )
        if np.abs(column).max(initial=0) >= 2.0**63:
            raise EventFileError(source, f"{name} values overflow int64")
        return column.astype(np.int64)
    raise EventFileError(source, f"event field {name} has dtype {column.dtype}, expected numbers")


def _check_coordinate(name, column, limit, source, offset, what):
    if column.size == 0:
        return
    if column.dtype.kind == "i":
        negative = column < 0
        if negative.any():
            raise EventFileError(
                source,
                f"{int(negative.sum())} events have negative {name} "
                f"(first at event {offset + int(np.argmax(negative))}: "
                f"{int(column[np.argmax(negative)])})",
            )
    high = column.max()
    if high >= limit:
        over = column >= limit
        raise EventFileError(
            source,
            f"{int(over.sum())} events have {name} >= {what} {limit} "
            f"(max {name} {int(high)}, first at event {offset + int(np.argmax(over))})",
        )


def _polarity(column, source, offset, stream_state=None) -> np.ndarray:
    """Polarity as int8 0/1; ``-1/+1`` is mapped (OFF = -1).

    ``stream_state`` (a dict shared by the chunks of one stream) remembers the convention once a
    chunk shows it (a 0, or a -1): a chunk of only OFF events in a -1/+1 file is mapped like the
    rest, and a stream that switches convention is refused, as a whole-file read refuses it.  A
    chunk of only 1s fits either convention.
    """
    if column.dtype.kind == "b" or column.size == 0:
        return column.astype(np.int8)
    low, high = column.min(), column.max()
    if low >= 0 and high <= 1:
        convention, mapped = ("0/1" if low == 0 else None), column.astype(np.int8)
    elif low == -1 and high <= 1 and not (column == 0).any():
        # -1/+1 convention (e.g. many text datasets): OFF = -1
        convention, mapped = "-1/+1", (column > 0).astype(np.int8)
    else:
        values = np.unique(column)
        shown = ", ".join(str(v) for v in values[:8]) + (" ..." if values.size > 8 else "")
        bad = ~np.isin(column, (0, 1))
        raise EventFileError(
            source,
            f"{int(bad.sum())} events have polarity outside 0/1 (values found: {shown}; "
            f"first at event {offset + int(np.argmax(bad))}); expected 0/1, -1/+1 or bool",
        )
    if stream_state is not None and convention is not None:
        seen = stream_state.setdefault("polarity", convention)
        if seen != convention:
            first = offset + int(np.argmax(column == (0 if convention == "0/1" else -1)))
            raise EventFileError(
                source,
                f"polarity convention changes inside the file: events before event "
                f"{offset} use {seen}, later ones {convention} (first at event {first}); "
                f"expected one of 0/1, -1/+1 or bool throughout",
            )
    return mapped


_SORT_HINT = "pass sort=True to sort them (stable)"


def _validate(
    events,
    sensor: SensorSize | None,
    source,
    sort: bool,
    *,
    previous_t=None,
    offset=0,
    sort_hint: str = _SORT_HINT,
    stream_state=None,
):
    columns = _columns(events, source)
    t = _integer_column("t", columns["t"], source, offset)
    x = _integer_column("x", columns["x"], source, offset)
    y = _integer_column("y", columns["y"], source, offset)
    p = columns["p"]
    if p.dtype.kind == "f":
        p = _integer_column("p", p, source, offset)
    elif p.dtype.kind not in "biu":
        raise EventFileError(source, f"event field p has dtype {p.dtype}, expected numbers or bool")
    n = t.shape[0]
    if n and t.dtype.kind == "u" and t.max() > np.iinfo(np.int64).max:
        raise EventFileError(source, "t values overflow int64 microseconds")
    if n and t.dtype.kind == "i":
        negative = t < 0
        if negative.any():
            first = int(np.argmax(negative))
            raise EventFileError(
                source,
                f"{int(negative.sum())} events have negative t (first at event {offset + first}: {int(t[first])} µs)",
            )
    if sensor is not None:
        _check_coordinate("x", x, sensor.width, source, offset, "sensor width")
        _check_coordinate("y", y, sensor.height, source, offset, "sensor height")
    else:
        _check_coordinate("x", x, _U16_MAX + 1, source, offset, "the uint16 limit")
        _check_coordinate("y", y, _U16_MAX + 1, source, offset, "the uint16 limit")
    polarity = _polarity(p, source, offset, stream_state)

    out = np.empty(n, dtype=EVENT_DTYPE)
    out["t"], out["x"], out["y"], out["p"] = t, x, y, polarity
    if n:
        steps = np.diff(out["t"])
        backwards = steps < 0
        if backwards.any():
            if not sort:
                first = int(np.argmax(backwards))
                raise EventFileError(
                    source,
                    f"timestamps go backwards at {int(backwards.sum())} places (first at "
                    f"event {offset + first + 1}: t={int(out['t'][first + 1])} after "
                    f"{int(out['t'][first])}); {sort_hint}",
                )
            out = out[np.argsort(out["t"], kind="stable")]
        if previous_t is not None and out["t"][0] < previous_t:
            raise EventFileError(
                source,
                f"timestamps go backwards across a chunk border (event {offset}: "
                f"t={int(out['t'][0])} after {int(previous_t)})"
                + ("; sort=True sorts within chunks only" if sort else ""),
            )
    return out


def validate_events(events, sensor_size=None, source=None, sort: bool = False) -> np.ndarray:
    """Check events and return them in the project layout (:data:`EVENT_DTYPE`), a new array.

    ``events`` is a structured array (or a dict of columns) with fields ``t, x, y, p`` of any
    numeric dtype.  ``t`` is integer µs (whole-valued floats are accepted), ``x < width`` and
    ``y < height`` when ``sensor_size`` (a :class:`SensorSize` or ``(width, height)``) is given,
    ``p`` in {0, 1} (``-1/+1`` and bool are mapped to 0/1).  Timestamps must not decrease; with
    ``sort=True`` they are stably sorted instead.  Any violation raises :class:`EventFileError`
    (a ``ValueError``) whose message starts with ``source`` (a path, or ``<memory>``) and says
    how many events are wrong, where the first one is and what was expected.
    """
    return _validate(events, _as_sensor_size(sensor_size, source), source, sort)


# -------------------------------------------------------------------------------------- readers
def _check_path(path) -> tuple[Path, str]:
    try:
        path = Path(os.fspath(path)).expanduser()
    except TypeError:
        raise EventFileError(None, f"path must be a str or os.PathLike, got {type(path).__name__}") from None
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise EventFileError(
            path, f"unknown event file extension {path.suffix!r}; known: {', '.join(sorted(SUFFIXES))}"
        )
    if not path.exists():
        raise EventFileError(path, "file does not exist")
    if not path.is_file():
        raise EventFileError(path, "is not a regular file")
    if not os.access(path, os.R_OK):
        raise EventFileError(path, "file is not readable (permission denied)")
    return path, SUFFIXES[suffix]


def _library_error(path, kind: str, exc: BaseException) -> EventFileError:
    return EventFileError(path, f"cannot read as {kind} (truncated or corrupt file?): {type(exc).__name__}: {exc}")


def _guarded(path, kind, call, *args):
    """Run a reader call, turning library exceptions into :class:`EventFileError`."""
    try:
        return call(*args)
    except EventFileError:
        raise
    except BaseException as exc:  # noqa: BLE001 - the Rust decoder panics with a BaseException
        if isinstance(exc, _FATAL):
            raise
        raise _library_error(path, kind, exc) from None


def _guarded_iter(path, kind, iterator):
    while True:
        try:
            item = next(iterator)
        except StopIteration:
            return
        except EventFileError:
            raise
        except BaseException as exc:  # noqa: BLE001 - see _guarded
            if isinstance(exc, _FATAL):
                raise
            raise _library_error(path, kind, exc) from None
        yield item


def _open_stream(path, kind, chunk_events):
    from .readers import aedat4, aedat_legacy, hdf5, numpy_files, prophesee, text

    openers = {
        "aedat4": aedat4.open_stream,
        "aedat": aedat_legacy.open_stream,
        "prophesee": prophesee.open_stream,
        "hdf5": hdf5.open_stream,
        "npz": numpy_files.open_npz_stream,
        "npy": numpy_files.open_npy_stream,
        "text": text.open_stream,
    }
    header, chunks = _guarded(path, kind, openers[kind], path, chunk_events)
    return header, _guarded_iter(path, kind, chunks)


def _read_all(path, kind):
    from .readers import RawRecording, aedat4, aedat_legacy, concat_columns, numpy_files, prophesee

    whole = {
        "aedat4": aedat4.read_all,
        "aedat": aedat_legacy.read_all,
        "prophesee": prophesee.read_all,
        "npz": numpy_files.read_npz,
        "npy": numpy_files.read_npy,
    }
    if kind in whole:
        return _guarded(path, kind, whole[kind], path)
    header, chunks = _open_stream(path, kind, 1 << 22)
    return RawRecording(concat_columns(list(chunks)), header)


def _resolve_sensor(stated: SensorSize | None, given: SensorSize | None, metadata: dict) -> SensorSize | None:
    if given is not None:
        if stated is not None and stated != given:
            # the caller knows best (a header may be wrong); keep what the file said
            metadata["sensor_size_in_file"] = stated
        return given
    return stated


def read_recording(path, *, sensor_size=None, sort: bool = False) -> Recording:
    """Read a whole event file: events, sensor size and (aedat4) intensity frames.

    Args:
        path: the file; its extension picks the format (see the module docstring).
        sensor_size: overrides the file's sensor size (a :class:`SensorSize` or ``(width,
            height)``); events are checked against it.  When neither the file nor the caller
            states a size, it is inferred as ``(max x + 1, max y + 1)`` and
            ``metadata["sensor_size_inferred"]`` is set to ``True``.
        sort: stably sort events that go backwards in time instead of refusing them.

    Returns:
        :class:`Recording` with ``events`` in :data:`EVENT_DTYPE` (timestamps as the file gives
        them, in µs), ``frames`` ``[F, H, W]`` / ``[F, H, W, 3]`` uint8 and ``frame_times``
        int64 µs for aedat4 files with an APS stream (else ``None``).

    Raises:
        EventFileError: (a ``ValueError``) missing / unreadable file, unknown extension, truncated or
            corrupt data, or events that fail :func:`validate_events`.
    """
    path, kind = _check_path(path)
    given = _as_sensor_size(sensor_size, path)
    raw = _read_all(path, kind)
    metadata = dict(raw.header.metadata)
    sensor = _resolve_sensor(raw.header.sensor_size, given, metadata)
    events = _validate(raw.columns, sensor, path, sort)
    if sensor is None:
        metadata["sensor_size_inferred"] = True
        if events.size:
            sensor = SensorSize(int(events["x"].max()) + 1, int(events["y"].max()) + 1)
    else:
        metadata.setdefault("sensor_size_inferred", False)
    frames, frame_times = raw.frames, raw.frame_times
    if frame_times is not None and frame_times.size > 1 and (np.diff(frame_times) < 0).any():
        if not sort:
            raise EventFileError(path, "frame timestamps go backwards; pass sort=True to sort frames by time")
        order = np.argsort(frame_times, kind="stable")
        frames, frame_times = frames[order], frame_times[order]
    return Recording(
        events=events, sensor_size=sensor, frames=frames, frame_times=frame_times, source=path, metadata=metadata
    )


def read_events(path, *, sensor_size=None, sort: bool = False) -> np.ndarray:
    """The events of :func:`read_recording` (a structured :data:`EVENT_DTYPE` array)."""
    return read_recording(path, sensor_size=sensor_size, sort=sort).events


def iter_events(
    path, *, chunk_us: int | None = None, chunk_events: int = 1_000_000, sensor_size=None, sort: bool = False
) -> Iterator[np.ndarray]:
    """Stream a file's events in order, in chunks, with memory bounded by the chunk size.

    With ``chunk_us`` set, chunk k holds the events in ``[t0 + k*chunk_us, t0 + (k+1)*chunk_us)``,
    ``t0`` the first event's timestamp; windows without events are skipped (each chunk's
    window follows from its timestamps).  Otherwise every chunk holds ``chunk_events`` events
    (the last one fewer).  The concatenated chunks equal :func:`read_events` exactly.

    Each chunk is validated like :func:`read_events` does, including timestamps that go
    backwards across chunk borders.  ``sort=True`` sorts within each chunk as it is read; a
    backward step across a chunk border is still refused (sorting an unbounded stream would
    need it all in memory).  Without a stated sensor size, coordinates are only checked against
    the uint16 range (a size cannot be inferred before the end of the stream).
    """
    if chunk_us is not None and (int(chunk_us) != chunk_us or chunk_us <= 0):
        raise ValueError(f"chunk_us must be a positive integer (µs), got {chunk_us!r}")
    if int(chunk_events) != chunk_events or chunk_events <= 0:
        raise ValueError(f"chunk_events must be a positive integer, got {chunk_events!r}")
    path, kind = _check_path(path)
    given = _as_sensor_size(sensor_size, path)
    return _iter_validated(path, kind, given, int(chunk_events), None if chunk_us is None else int(chunk_us), sort)


def _joined(pieces: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(pieces) if len(pieces) > 1 else pieces[0]


def _iter_validated(path, kind, given, chunk_events, chunk_us, sort):
    header, chunks = _open_stream(path, kind, chunk_events)
    sensor = _resolve_sensor(header.sensor_size, given, {})
    previous_t, offset = None, 0
    stream_state: dict = {}
    pending: list[np.ndarray] = []
    pending_count = 0
    t0, current_window = None, 0
    for raw in chunks:
        events = _validate(raw, sensor, path, sort, previous_t=previous_t, offset=offset, stream_state=stream_state)
        if events.size == 0:
            continue
        offset += events.size
        previous_t = int(events["t"][-1])
        if chunk_us is None:
            pending.append(events)
            pending_count += events.size
            if pending_count >= chunk_events:
                merged = _joined(pending)
                cut = (merged.size // chunk_events) * chunk_events
                for start in range(0, cut, chunk_events):
                    yield merged[start : start + chunk_events]
                rest = merged[cut:]
                pending, pending_count = ([rest] if rest.size else []), rest.size
            continue
        if t0 is None:
            t0 = int(events["t"][0])
        pending.append(events)
        if (int(events["t"][-1]) - t0) // chunk_us == current_window:
            continue
        merged = _joined(pending)
        # window index of each event; all windows before the last event's are complete
        window = (merged["t"] - t0) // chunk_us
        current_window = int(window[-1])
        complete = int(np.searchsorted(window, current_window, side="left"))
        borders = np.flatnonzero(np.diff(window[:complete])) + 1
        start = 0
        for stop in (*borders.tolist(), complete):
            if stop > start:
                yield merged[start:stop]
            start = stop
        rest = merged[complete:]
        pending = [rest] if rest.size else []
    if pending:  # only non-empty arrays are ever pending
        yield _joined(pending)


# -------------------------------------------------------------------------------------- writers
@contextmanager
def _atomic_write(path: Path):
    """Yield a temp file beside ``path``; it replaces ``path`` on success and is removed on failure."""
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise EventFileError(path, f"cannot write: folder {directory} does not exist")
    with atomic_path(path) as temp:
        yield temp


def _prepare(path, events, sensor_size):
    path = Path(os.fspath(path)).expanduser()
    sensor = _as_sensor_size(sensor_size, path)
    if sensor is None:
        raise EventFileError(path, "cannot write events without a sensor size (width, height)")
    hint = "sort them before writing, e.g. events[np.argsort(events['t'], kind='stable')]"
    return path, sensor, _validate(events, sensor, path, sort=False, sort_hint=hint)


def write_npz(path, events, sensor_size, *, compressed: bool = False) -> Path:
    """Write events to ``.npz`` (columns ``t, x, y, p`` in the project dtypes + ``sensor_size``).

    Events are validated against ``sensor_size`` first (no invalid file is ever written); the
    file appears atomically (temp file, then ``os.replace``).  :func:`read_recording` gives back
    the same array and sensor size.
    """
    path, sensor, events = _prepare(path, events, sensor_size)
    save = np.savez_compressed if compressed else np.savez
    with _atomic_write(path) as temp, open(temp, "wb") as fh:
        save(
            fh,
            t=events["t"],
            x=events["x"],
            y=events["y"],
            p=events["p"],
            sensor_size=np.array([sensor.width, sensor.height], dtype=np.int64),
        )
    return path


def write_hdf5(path, events, sensor_size, *, compression: str | None = "gzip", chunk_events: int = 1 << 16) -> Path:
    """Write events to HDF5: datasets ``events/{t,x,y,p}`` and root attributes ``width``, ``height``.

    ``compression`` is an h5py filter (``"gzip"``, ``"lzf"`` or ``None``); datasets are chunked
    by ``chunk_events`` so :func:`iter_events` reads them a slice at a time.  Validated first,
    written atomically; reads back exactly.
    """
    import h5py

    path, sensor, events = _prepare(path, events, sensor_size)
    with _atomic_write(path) as temp, h5py.File(temp, "w") as fh:
        fh.attrs["width"] = sensor.width
        fh.attrs["height"] = sensor.height
        group = fh.create_group("events")
        chunks = (max(1, min(int(chunk_events), events.size)),) if events.size else None
        for name in _FIELDS:
            group.create_dataset(
                name, data=events[name], compression=compression if events.size else None, chunks=chunks
            )
    return path


def write_events(path, events, sensor_size, **options) -> Path:
    """Write events in the format of ``path``'s extension: ``.npz`` or ``.h5``/``.hdf5``.

    ``options`` go to :func:`write_npz` or :func:`write_hdf5`.  Other extensions are refused
    (formats without a sensor size field or with lossy encodings are not written).
    """
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix == ".npz":
        return write_npz(path, events, sensor_size, **options)
    if suffix in (".h5", ".hdf5"):
        return write_hdf5(path, events, sensor_size, **options)
    raise EventFileError(path, f"cannot write {suffix!r} files; write_events writes .npz, .h5 and .hdf5")
