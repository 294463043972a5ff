"""AEDAT 2.0 (jAER) and AEDAT 3.1 (cAER, DV's predecessor): ``.aedat`` files, decoded in numpy.

No maintained library on PyPI reads these formats in general: ``aedat`` and dv-processing read
AEDAT 4 only, and tonic's ``tonic.io.get_aer_events_from_file`` reads every AEDAT 3.1 packet as if
it held polarity events (a DAVIS file's frame and IMU packets become noise) and leaves AEDAT 2.0's
chip-specific addresses to one function per dataset.  So the formats are decoded here, following
their specifications (inivation.com, "AEDAT file formats"), and checked against tonic where tonic
is right (``tests/test_events_io.py``).  An ``.aedat`` file whose header says AEDAT 4.0 is read by
the AEDAT 4 reader.

* **AEDAT 3.1**: ``#`` header lines from ``#!AER-DAT3.1`` to ``#!END-HEADER``, then packets, each
  a 28-byte little-endian header (event type, source, event size, timestamp offset, timestamp
  overflow, capacity, number, valid) and ``capacity x size`` bytes.  Polarity packets (type 1) hold
  8-byte events: a uint32 (bit 0 valid, bit 1 polarity, bits 2-16 y, bits 17-31 x) and an int32
  timestamp; the time is ``overflow << 31 | timestamp`` µs.  Events not marked valid are dropped
  (counted in ``metadata["aedat_invalid_events"]``); other packets (frames, IMU, special events)
  are skipped and counted by type (``metadata["aedat_skipped_packets"]``).  Coordinates have their
  origin at the top left, as in AEDAT 4.
* **AEDAT 2.0**: ``#`` header lines, then big-endian (uint32 address, int32 timestamp µs) pairs.
  The address layout is the chip's, named by the header's ``# AEChip:`` line (jAER's extractors):
  DVS128 (x bits 1-7, y bits 8-14, raw polarity 0 = ON, bit 15: a special event) and DAVIS240 /
  346 / 640 (bit 31: an APS or IMU sample, bit 10: an external event, y bits 22-30, x bits 12-21,
  bit 11: ON).  jAER puts the origin at the bottom left and flips x; both are turned here to the
  top-left origin of the sensor's image (x = W-1-raw x for DAVIS, y = H-1-raw y), so DAVIS events
  are tonic's ``read_davis_346``'s.  Samples and special events are skipped and counted
  (``metadata["aedat_skipped_samples"]``); 32-bit timestamp wraps are unwrapped.  Other chips
  are refused by name.

The sensor size comes from the chip (AEDAT 2.0) or the source's name (AEDAT 3.1: ``#Source 1:
DAVIS346``); otherwise, as for other formats, from the caller or the events.
"""

from __future__ import annotations

import os
import re
import struct

import numpy as np

from ..types import EventFileError, SensorSize
from . import RawHeader, RawRecording, concat_columns

_HEADER_LINE_MAX = 1 << 16
_HEADER_LINES_MAX = 1 << 16

#: sensor sizes by the chip or camera name a header gives (case-insensitive prefix of the name)
_SENSORS = (
    ("dvs128", SensorSize(128, 128)),
    ("tmpdiff128", SensorSize(128, 128)),
    ("davis240", SensorSize(240, 180)),
    ("davis346", SensorSize(346, 260)),
    ("davis640", SensorSize(640, 480)),
    ("dvxplorer", SensorSize(640, 480)),
)

_PACKET_HEADER = struct.Struct("<hhiiiiii")  # type, source, size, ts offset, ts overflow, capacity, number, valid
_POLARITY = 1
_PACKET_TYPES = {0: "special", 1: "polarity", 2: "frame", 3: "imu6", 4: "imu9", 5: "sample", 6: "ear", 7: "config"}


def _sensor_of(name: str) -> SensorSize | None:
    simple = name.strip().rsplit(".", 1)[-1].lower()
    for prefix, sensor in _SENSORS:
        if simple.startswith(prefix):
            return sensor
    return None


def parse_header(path) -> tuple[str, int, list[str]]:
    """``(version, data offset, header lines)``; the version is ``"2.0"``, ``"3.1"`` or ``"4.0"``."""
    lines = []
    with open(path, "rb") as fh:
        first = fh.readline(_HEADER_LINE_MAX)
        match = re.match(rb"#!AER-DAT(\d+\.\d+)\r?\n$", first)
        if not match:
            raise EventFileError(path, "not an AEDAT file (its first line is not '#!AER-DAT<version>')")
        version = match[1].decode()
        if version not in ("2.0", "3.1", "4.0"):
            raise EventFileError(path, f"AEDAT {version} is not supported (AEDAT 2.0, 3.1 and 4.0 are)")
        if version == "4.0":
            return version, 0, []
        while len(lines) < _HEADER_LINES_MAX:
            pos = fh.tell()
            if fh.read(1) != b"#":
                if version == "3.1":
                    raise EventFileError(path, "AEDAT 3.1 header has no '#!END-HEADER' line (truncated or corrupt)")
                return version, pos, lines  # AEDAT 2.0: the data starts at the first line without '#'
            line = fh.readline(_HEADER_LINE_MAX)
            if not line.endswith(b"\n"):
                raise EventFileError(path, f"AEDAT {version} header line is not terminated (truncated header?)")
            lines.append(line.decode("latin-1").strip())
            if version == "3.1" and lines[-1] == "!END-HEADER":
                return version, fh.tell(), lines
    raise EventFileError(path, f"AEDAT {version} header has more than {_HEADER_LINES_MAX} lines (corrupt)")


# ---------------------------------------------------------------------------------------- AEDAT 3.1
def _source_sensor(lines: list[str]) -> tuple[SensorSize | None, str | None]:
    for line in lines:
        match = re.match(r"Source\s+\d+:\s*(.+)$", line)
        if match:
            return _sensor_of(match[1]), match[1].strip()
    return None, None


def _aedat31_chunks(path, offset: int, chunk_events: int, metadata: dict):
    skipped = metadata.setdefault("aedat_skipped_packets", {})
    metadata.setdefault("aedat_invalid_events", 0)
    size = os.path.getsize(path)
    pending, count = [], 0
    with open(path, "rb") as fh:
        fh.seek(offset)
        while True:
            at = fh.tell()
            head = fh.read(_PACKET_HEADER.size)
            if not head:
                break
            if len(head) < _PACKET_HEADER.size:
                raise EventFileError(path, f"AEDAT 3.1 file ends inside a packet header at byte {at} (truncated)")
            kind, _source, event_size, ts_offset, overflow, capacity, number, _valid = _PACKET_HEADER.unpack(head)
            if event_size <= 0 or capacity < 0 or not 0 <= number <= capacity:
                raise EventFileError(
                    path,
                    f"AEDAT 3.1 packet at byte {at} is corrupt (event size {event_size}, capacity {capacity}, "
                    f"number {number})",
                )
            length = event_size * capacity
            if at + _PACKET_HEADER.size + length > size:
                raise EventFileError(
                    path, f"AEDAT 3.1 file ends inside a packet of {length} bytes at byte {at} (truncated)"
                )
            if kind != _POLARITY:
                fh.seek(length, os.SEEK_CUR)
                name = _PACKET_TYPES.get(kind, f"type {kind}")
                skipped[name] = skipped.get(name, 0) + 1
                continue
            if event_size != 8 or ts_offset != 4:
                raise EventFileError(
                    path,
                    f"AEDAT 3.1 polarity packet at byte {at} has {event_size}-byte events with the timestamp at "
                    f"byte {ts_offset}; expected 8 and 4",
                )
            events = np.frombuffer(fh.read(length), dtype=[("data", "<u4"), ("t", "<i4")])[:number]
            valid = (events["data"] & 1).astype(bool)
            metadata["aedat_invalid_events"] += int(valid.size - valid.sum())
            data, t = events["data"][valid], events["t"][valid]
            pending.append(
                {
                    "t": (np.int64(overflow) << 31) | t.astype(np.int64),
                    "x": (data >> 17) & 0x7FFF,
                    "y": (data >> 2) & 0x7FFF,
                    "p": (data >> 1) & 1,
                }
            )
            count += int(valid.sum())
            if count >= chunk_events:
                yield concat_columns(pending)
                pending, count = [], 0
    if pending:
        yield concat_columns(pending)


# ---------------------------------------------------------------------------------------- AEDAT 2.0
def _chip(path, lines: list[str]) -> tuple[str, str, SensorSize]:
    """``(layout, chip name, sensor)`` from the ``# AEChip:`` line."""
    for line in lines:
        match = re.match(r"AEChip:\s*(\S+)", line)
        if match:
            name = match[1]
            sensor = _sensor_of(name)
            simple = name.rsplit(".", 1)[-1].lower()
            if sensor is not None and simple.startswith(("dvs128", "tmpdiff128")):
                return "dvs128", name, sensor
            if sensor is not None and simple.startswith("davis"):
                return "davis", name, sensor
            raise EventFileError(
                path,
                f"AEDAT 2.0 address layout of chip {name!r} is not known (DVS128 and DAVIS240 / 346 / 640 are read)",
            )
    raise EventFileError(path, "AEDAT 2.0 header names no chip ('# AEChip: ...' line): its address layout is unknown")


def _aedat2_columns(words: np.ndarray, layout: str, sensor: SensorSize) -> tuple[dict, int]:
    """Decode (address, timestamp) pairs; returns the columns and how many samples were skipped."""
    address = words["address"]
    if layout == "dvs128":
        keep = (address & 0x8000) == 0  # bit 15: a special (sync) event
        address = address[keep]
        x = sensor.width - 1 - ((address & 0xFE) >> 1).astype(np.int64)
        y = sensor.height - 1 - ((address & 0x7F00) >> 8).astype(np.int64)
        p = 1 - (address & 1)  # raw 0 is ON
    else:
        keep = (address & 0x80000400) == 0  # bit 31: an APS or IMU sample; bit 10: an external event
        address = address[keep]
        x = sensor.width - 1 - ((address >> 12) & 0x3FF).astype(np.int64)
        y = sensor.height - 1 - ((address >> 22) & 0x1FF).astype(np.int64)
        p = (address >> 11) & 1
    t = words["t"][keep].astype(np.int64)
    return {"t": t, "x": x, "y": y, "p": p}, int(keep.size - keep.sum())


def _aedat2_chunks(path, offset: int, layout: str, sensor: SensorSize, chunk_events: int, metadata: dict):
    n_bytes = os.path.getsize(path) - offset
    if n_bytes % 8:
        raise EventFileError(
            path, f"AEDAT 2.0 data ends with {n_bytes % 8} stray bytes ({n_bytes} is not a multiple of 8): truncated"
        )
    metadata.setdefault("aedat_skipped_samples", 0)
    n = n_bytes // 8
    if n == 0:
        return
    words = np.memmap(path, dtype=[("address", ">u4"), ("t", ">u4")], mode="r", offset=offset, shape=(n,))
    wraps, last = 0, None
    for start in range(0, n, max(int(chunk_events), 1)):
        columns, skipped = _aedat2_columns(words[start : start + chunk_events], layout, sensor)
        metadata["aedat_skipped_samples"] += skipped
        t = columns["t"]
        if t.size:
            # jAER's timestamps are 32-bit µs: a drop of more than half the range is a wrap
            previous = np.concatenate([[t[0] if last is None else last], t[:-1]])
            step = np.cumsum((t - previous) < -(1 << 31))
            last = int(t[-1])
            columns["t"] = t + ((wraps + step).astype(np.int64) << 32)
            wraps += int(step[-1])
        yield columns
    del words


# ------------------------------------------------------------------------------------------ readers
def _open(path, chunk_events: int):
    version, offset, lines = parse_header(path)
    metadata = {"format": f"aedat{version}", "header": lines}
    if version == "3.1":
        sensor, source = _source_sensor(lines)
        if source is not None:
            metadata["source"] = source
        return RawHeader(sensor, metadata), _aedat31_chunks(path, offset, chunk_events, metadata)
    layout, chip, sensor = _chip(path, lines)
    metadata["chip"] = chip
    return RawHeader(sensor, metadata), _aedat2_chunks(path, offset, layout, sensor, chunk_events, metadata)


def is_aedat4(path) -> bool:
    """Whether an ``.aedat`` file is AEDAT 4.0 (read by the AEDAT 4 reader)."""
    with open(path, "rb") as fh:
        return fh.readline(64).startswith(b"#!AER-DAT4.0")


def open_stream(path, chunk_events: int):
    if is_aedat4(path):
        from . import aedat4

        return aedat4.open_stream(path, chunk_events)
    return _open(path, chunk_events)


def read_all(path) -> RawRecording:
    if is_aedat4(path):
        from . import aedat4

        return aedat4.read_all(path)
    header, chunks = _open(path, 1 << 22)
    return RawRecording(concat_columns(list(chunks)), header)
