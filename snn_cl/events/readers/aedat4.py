"""AEDAT 4 (iniVation DV: DAVIS, DVXplorer) through the maintained ``aedat`` decoder.

``aedat.Decoder`` iterates the file packet by packet (each packet one stream's LZ4/zstd
compressed flatbuffer), so streaming costs one packet of memory.  The stream table
(``id_to_stream``) gives the event stream's sensor size.  Timestamps are kept as the file gives
them: absolute microseconds since the Unix epoch on a DV recording.
"""

from __future__ import annotations

import numpy as np

from ..types import EventFileError, SensorSize
from . import FATAL, FIELDS, RawHeader, RawRecording, columns_of, concat_columns


def _decoder_error(path, exc: BaseException, where: str) -> EventFileError:
    # The Rust decoder signals damage as RuntimeError("failed to fill whole buffer"), flatbuffer
    # or LZ4 errors, or a pyo3 PanicException (a BaseException); all mean "corrupt or truncated".
    name = type(exc).__name__
    return EventFileError(path, f"aedat4 decoder failed {where} (truncated or corrupt file?): {name}: {exc}")


_MAGIC = b"#!AER-DAT4.0\r\n"


def _check_header(path):
    """Check the AEDAT 4 header before the Rust decoder sees it.

    aedat 2.3.0 aborts the whole process (a pyo3 panic inside a destructor, not catchable) on
    some descriptions that are not valid UTF-8, so the header is checked here first: the magic,
    the IOHeader flatbuffer's bounds, and its ``infoNode`` description, which must be UTF-8 XML.
    """
    import struct
    import xml.etree.ElementTree as ElementTree

    with open(path, "rb") as fh:
        start = fh.read(len(_MAGIC) + 4)
        if len(start) < len(_MAGIC) + 4 or not start.startswith(_MAGIC):
            raise EventFileError(path, "not an AEDAT 4 file (no '#!AER-DAT4.0' magic)")
        size = struct.unpack_from("<I", start, len(_MAGIC))[0]
        if size > (64 << 20):
            raise EventFileError(path, f"aedat4 header claims {size} bytes (corrupt)")
        header = fh.read(size)
    if len(header) < size:
        raise EventFileError(path, f"aedat4 file ends inside its {size}-byte header (truncated)")

    def u32(offset, fmt="<I"):
        if offset < 0 or offset + 4 > size:
            raise EventFileError(path, "aedat4 header flatbuffer points outside the header (corrupt)")
        return struct.unpack_from(fmt, header, offset)[0]

    root = u32(0)
    vtable = root - u32(root, "<i")
    if vtable < 0 or vtable + 4 > size:
        raise EventFileError(path, "aedat4 header flatbuffer points outside the header (corrupt)")
    vtable_size = struct.unpack_from("<H", header, vtable)[0]
    if vtable_size < 10 or vtable + vtable_size > size:
        return  # no description field: the decoder reports what it misses
    field = struct.unpack_from("<H", header, vtable + 8)[0]  # field 2: infoNode (string)
    if field == 0:
        return
    at = root + field
    text_at = at + u32(at)
    length = u32(text_at)
    if text_at + 4 + length > size:
        raise EventFileError(path, "aedat4 header description runs past the header (corrupt)")
    try:
        ElementTree.fromstring(header[text_at + 4 : text_at + 4 + length].decode("utf-8"))
    except (UnicodeDecodeError, ElementTree.ParseError) as exc:
        raise EventFileError(path, f"aedat4 header description is not UTF-8 XML (corrupt): {exc}") from None


def _open(path):
    import aedat

    _check_header(path)
    try:
        decoder = aedat.Decoder(str(path))
        streams = decoder.id_to_stream()
    except BaseException as exc:  # noqa: BLE001 - PanicException derives from BaseException
        if isinstance(exc, FATAL):
            raise
        raise _decoder_error(path, exc, "reading the file header") from None
    return decoder, streams


def _header(streams: dict) -> tuple[RawHeader, int | None, set]:
    event_ids = sorted(i for i, s in streams.items() if s.get("type") == "events")
    frame_ids = {i for i, s in streams.items() if s.get("type") == "frame"}
    metadata = {"format": "aedat4", "streams": {int(i): dict(s) for i, s in streams.items()}}
    sensor = None
    event_id = event_ids[0] if event_ids else None
    if event_id is not None:
        info = streams[event_id]
        if "width" in info and "height" in info:
            sensor = SensorSize(int(info["width"]), int(info["height"]))
        if len(event_ids) > 1:
            # several event streams (e.g. a stereo rig) would interleave two sensors: read the first
            metadata["ignored_event_streams"] = event_ids[1:]
    return RawHeader(sensor, metadata), event_id, frame_ids


def _packets(path, decoder):
    """The decoder's packets, with its failures turned into :class:`EventFileError`."""
    index = 0
    while True:
        try:
            packet = next(decoder)
        except StopIteration:
            return
        except BaseException as exc:  # noqa: BLE001 - see _decoder_error
            if isinstance(exc, FATAL):
                raise
            raise _decoder_error(path, exc, f"at packet {index}") from None
        index += 1
        yield packet


def _event_columns(path, array) -> dict:
    names = array.dtype.names or ()
    if not all(name in names for name in ("t", "x", "y")) or len(names) < 4:
        raise EventFileError(path, f"aedat4 event packet has fields {names}, expected t, x, y, on")
    # aedat names the polarity field ('p', 'on'): a bool, True = ON
    polarity = "on" if "on" in names else ("p" if "p" in names else names[3])
    return columns_of(array, ("t", "x", "y", polarity))


def _frame_image(path, frame: dict, sensor: SensorSize | None) -> np.ndarray:
    pixels = np.asarray(frame["pixels"])
    fmt = str(frame.get("format", "L")).upper()
    if fmt in ("RGBA", "BGRA") and pixels.ndim == 3:
        pixels = pixels[..., :3]
    if fmt.startswith("BGR") and pixels.ndim == 3:
        pixels = pixels[..., ::-1]
    if pixels.dtype != np.uint8:
        raise EventFileError(path, f"aedat4 frame has pixel dtype {pixels.dtype}, expected uint8")
    if sensor is None:
        return pixels
    height, width = sensor.shape
    if pixels.shape[:2] == (height, width):
        return pixels
    # a region-of-interest frame: place it at its offset on a full-sensor canvas
    ox, oy = int(frame.get("offset_x", 0)), int(frame.get("offset_y", 0))
    h, w = pixels.shape[:2]
    if ox < 0 or oy < 0 or ox + w > width or oy + h > height:
        raise EventFileError(
            path, f"aedat4 frame of {w}x{h} at offset ({ox}, {oy}) does not fit the {width}x{height} sensor"
        )
    canvas = np.zeros((height, width) + pixels.shape[2:], dtype=np.uint8)
    canvas[oy : oy + h, ox : ox + w] = pixels
    return canvas


def read_all(path) -> RawRecording:
    decoder, streams = _open(path)
    header, event_id, frame_ids = _header(streams)
    frame_info = [streams[i] for i in sorted(frame_ids)]
    frame_sensor = header.sensor_size
    if frame_sensor is None and frame_info and "width" in frame_info[0]:
        frame_sensor = SensorSize(int(frame_info[0]["width"]), int(frame_info[0]["height"]))
    chunks, frames, frame_times, exposures = [], [], [], []
    first_frame_id = min(frame_ids) if frame_ids else None
    for packet in _packets(path, decoder):
        stream_id = packet.get("stream_id")
        if stream_id == event_id and "events" in packet:
            chunks.append(_event_columns(path, packet["events"]))
        elif stream_id == first_frame_id and "frame" in packet:
            frame = packet["frame"]
            frames.append(_frame_image(path, frame, frame_sensor))
            frame_times.append(int(frame["t"]))
            exposures.append(
                (int(frame.get("exposure_begin_t", frame["t"])), int(frame.get("exposure_end_t", frame["t"])))
            )
    if frames:
        shapes = {f.shape for f in frames}
        if len(shapes) > 1:
            raise EventFileError(path, f"aedat4 frames have different shapes {sorted(shapes)}")
        frames_array = np.stack(frames)
        times = np.asarray(frame_times, dtype=np.int64)
        header.metadata["frame_source"] = "frame stream timestamp 't' (exposure mid-point on DAVIS)"
        # [F, 2] exposure begin / end (µs): dv-processing's Frame.timestamp is the begin
        header.metadata["frame_exposure"] = np.asarray(exposures, dtype=np.int64)
    else:
        frames_array, times = None, None
    return RawRecording(concat_columns(chunks), header, frames_array, times)


def open_stream(path, chunk_events: int):
    decoder, streams = _open(path)
    header, event_id, _ = _header(streams)

    def chunks():
        pending, count = [], 0
        for packet in _packets(path, decoder):
            if packet.get("stream_id") != event_id or "events" not in packet:
                continue
            pending.append(_event_columns(path, packet["events"]))
            count += len(pending[-1]["t"])
            if count >= chunk_events:
                yield concat_columns(pending)
                pending, count = [], 0
        if pending:
            yield concat_columns(pending)

    return header, chunks()


__all__ = ["read_all", "open_stream", "FIELDS"]
