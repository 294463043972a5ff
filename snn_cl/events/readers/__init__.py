"""Format readers behind :mod:`snn_cl.events.io`.

Each reader module turns one file format into *raw* event columns and leaves all checking to
:func:`snn_cl.events.io.validate_events`, so every format is refused for the same reasons with
the same messages.  A reader module offers

* ``open_stream(path, chunk_events) -> (RawHeader, Iterator[dict])``: what the file says about
  itself (sensor size, metadata) and a generator of raw chunks, each a dict of the columns
  ``t, x, y, p`` (numpy arrays of any numeric dtype), read incrementally with bounded memory;
* optionally ``read_all(path) -> RawRecording`` when the whole file can be read faster than by
  concatenating chunks, or holds more than events (aedat4 frames).

Readers raise :class:`~snn_cl.events.types.EventFileError` for what they detect themselves
(truncation, bad headers); :mod:`snn_cl.events.io` converts anything else a library raises.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..types import SensorSize

FIELDS = ("t", "x", "y", "p")

#: exceptions never turned into EventFileError when a decoder's failure (which may be any
#: BaseException: the Rust decoders panic with one) is translated
FATAL = (KeyboardInterrupt, SystemExit, GeneratorExit, MemoryError)


@dataclass
class RawHeader:
    """What a file states about itself before any event is read."""

    sensor_size: SensorSize | None = None
    metadata: dict = field(default_factory=dict)


@dataclass
class RawRecording:
    """A whole file, events still unchecked (a dict of columns)."""

    columns: dict
    header: RawHeader
    frames: np.ndarray | None = None
    frame_times: np.ndarray | None = None


def one_length_1d(shapes: dict) -> bool:
    """Whether the column shapes ``{name: shape}`` are all 1-D and of one length."""
    return all(len(s) == 1 for s in shapes.values()) and len({s[0] for s in shapes.values()}) == 1


def columns_of(array: np.ndarray, names=FIELDS) -> dict:
    """Views of the fields ``names`` of a structured array, keyed by the project's names."""
    return {key: array[name] for key, name in zip(FIELDS, names)}


def concat_columns(chunks: list[dict]) -> dict:
    """Concatenate raw chunks column by column (an empty list gives empty int64 columns)."""
    if not chunks:
        return {key: np.zeros(0, dtype=np.int64) for key in FIELDS}
    if len(chunks) == 1:
        return chunks[0]
    return {key: np.concatenate([chunk[key] for chunk in chunks]) for key in FIELDS}
