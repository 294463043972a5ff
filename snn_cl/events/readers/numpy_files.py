"""``.npy`` and ``.npz`` event files.

* ``.npy``: a structured array with fields ``t, x, y, p`` (any numeric dtypes), or an ``N x 4``
  array with columns in ``t, x, y, p`` order.  Streaming memory-maps the file
  (``np.load(mmap_mode="r")``) and slices it.
* ``.npz``: arrays ``t, x, y, p`` or a structured array ``events``; optional ``sensor_size``
  (width, height) or scalars ``width``/``height``.  Streaming reads each member's ``.npy``
  bytes sequentially from the zip (stored or deflated), a chunk at a time, so memory stays at
  one chunk per column even for compressed files.
Pickled object arrays are never loaded (``allow_pickle=False``).
"""

from __future__ import annotations

import zipfile

import numpy as np

from ..types import EventFileError, SensorSize
from . import FIELDS, RawHeader, RawRecording, columns_of, concat_columns, one_length_1d


def _columns_from_array(path, array: np.ndarray) -> dict:
    if array.dtype.names:
        missing = [f for f in FIELDS if f not in array.dtype.names]
        if missing:
            raise EventFileError(path, f"structured array has fields {array.dtype.names}, missing {missing}")
        if array.ndim != 1:
            raise EventFileError(path, f"structured event array must be 1-D, got shape {array.shape}")
        return columns_of(array)
    if array.ndim == 2 and array.shape[1] == 4:
        return {key: array[:, i] for i, key in enumerate(FIELDS)}
    raise EventFileError(
        path,
        f"array of dtype {array.dtype} and shape {array.shape} is not events: expected "
        f"a structured array with fields t, x, y, p or an N x 4 array (t, x, y, p)",
    )


# ------------------------------------------------------------------------------------------ npy
def open_npy_stream(path, chunk_events: int):
    array = np.load(path, mmap_mode="r", allow_pickle=False)
    columns = _columns_from_array(path, array)
    n = len(columns["t"])

    def chunks():
        for start in range(0, n, chunk_events):
            # np.array copies out of the map so chunks do not pin the whole file
            yield {key: np.array(col[start : start + chunk_events]) for key, col in columns.items()}

    return RawHeader(None, {"format": "npy"}), chunks()


def read_npy(path) -> RawRecording:
    # memory-map first: numpy checks the declared shape against the file size before reading
    array = np.array(np.load(path, mmap_mode="r", allow_pickle=False))
    return RawRecording(_columns_from_array(path, array), RawHeader(None, {"format": "npy"}))


# ------------------------------------------------------------------------------------------ npz
def _npz_sensor(path, members: dict):
    try:
        if "sensor_size" in members:
            size = np.asarray(members["sensor_size"]()).ravel()
            if size.size < 2:
                raise ValueError(f"sensor_size has {size.size} values, expected (width, height)")
            return SensorSize(int(size[0]), int(size[1]))
        if "width" in members and "height" in members:
            return SensorSize(int(np.asarray(members["width"]()).item()), int(np.asarray(members["height"]()).item()))
    except (ValueError, TypeError, IndexError) as exc:
        raise EventFileError(path, f"npz sensor size is invalid: {exc}") from None
    return None


def read_npz(path) -> RawRecording:
    # the streaming path in one chunk: same checks, and sizes are verified before allocation
    header, chunks = open_npz_stream(path, None)
    return RawRecording(concat_columns(list(chunks)), header)


class _MemberReader:
    """Sequential reader of one ``.npy`` member inside a zip: header first, then rows on demand."""

    def __init__(self, path, archive: zipfile.ZipFile, name: str):
        self.path = path
        self.handle = archive.open(name)
        version = np.lib.format.read_magic(self.handle)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(self.handle)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(self.handle)
        else:  # format 3.0 (utf-8 field names) has no public header reader
            shape, fortran, dtype = np.lib.format._read_array_header(self.handle, version)
        if dtype.hasobject:
            raise EventFileError(path, f"npz member {name!r} holds Python objects; refused (pickle)")
        self.shape, self.dtype = shape, dtype
        self.fortran = fortran
        # check the declared size against the member before allocating anything: a damaged
        # header must not ask for terabytes
        declared = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        stored = archive.getinfo(name).file_size - self.handle.tell()
        if declared != stored:
            raise EventFileError(
                path, f"npz member {name!r} declares {declared} bytes of data but holds {stored}: truncated or corrupt"
            )

    def read(self, count: int) -> np.ndarray:
        want = count * self.dtype.itemsize
        data = self.handle.read(want)
        if len(data) != want:
            raise EventFileError(
                self.path, f"npz member ends early: wanted {want} bytes, got {len(data)} (truncated file)"
            )
        return np.frombuffer(data, dtype=self.dtype, count=count)


def open_npz_stream(path, chunk_events: int):
    archive = zipfile.ZipFile(path)
    whole = None  # columns of an 'events' array read whole
    try:
        names = {n[:-4] if n.endswith(".npy") else n: n for n in archive.namelist()}
        members = {
            key: (lambda n=name: _load_small(path, archive, n))
            for key, name in names.items()
            if key in ("sensor_size", "width", "height")
        }
        sensor = _npz_sensor(path, members)
        if all(key in names for key in FIELDS):
            readers = {key: _MemberReader(path, archive, names[key]) for key in FIELDS}
            shapes = {key: r.shape for key, r in readers.items()}
            if not one_length_1d(shapes):
                raise EventFileError(path, f"npz columns t, x, y, p must be 1-D of one length, got {shapes}")
            structured = None
        elif "events" in names:
            structured = _MemberReader(path, archive, names["events"])
            if not structured.dtype.names or structured.fortran or len(structured.shape) != 1:
                # an N x 4 plain array: read it whole (column slicing of a row-major stream
                # needs whole rows anyway) via the non-streaming path
                whole = _columns_from_array(path, np.load(path, allow_pickle=False)["events"])
            else:
                _columns_from_array(path, np.zeros(0, dtype=structured.dtype))
            readers = None
            shapes = {"events": structured.shape}
        else:
            raise EventFileError(path, f"npz has arrays {sorted(names)}; expected t, x, y, p or 'events'")
    except BaseException:
        archive.close()
        raise
    n = next(iter(shapes.values()))[0]
    step = max(1, n if chunk_events is None else int(chunk_events))

    def chunks():
        with archive:
            if readers is not None:
                for start in range(0, n, step):
                    count = min(step, n - start)
                    yield {key: reader.read(count) for key, reader in readers.items()}
            elif whole is not None:
                for start in range(0, n, step):
                    yield {key: col[start : start + step] for key, col in whole.items()}
            else:
                for start in range(0, n, step):
                    yield columns_of(structured.read(min(step, n - start)))

    return RawHeader(sensor, {"format": "npz"}), chunks()


def _load_small(path, archive, name):
    reader = _MemberReader(path, archive, name)
    with reader.handle:
        return reader.read(int(np.prod(reader.shape, dtype=np.int64))).reshape(reader.shape)
