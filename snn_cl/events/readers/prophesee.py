"""Prophesee recordings: ``.raw`` (EVT 2.0, EVT 3.0) and ``.dat`` (CD events, version 2).

The ASCII header (lines starting with ``%``, optionally closed by ``% end``) names the encoding
(``% evt 3.0`` or ``% format EVT3;height=720;width=1280``) and the geometry (``% format ...``,
``% geometry 1280x720``, or ``% Width``/``% Height`` in .dat files).

* EVT 2.0 and .dat are decoded by the maintained ``expelliarmus`` library (``Wizard.read`` for a
  whole file, ``Wizard.read_chunk`` for streaming).
* EVT 3.0 is decoded here, vectorised in numpy, following Prophesee's EVT 3.0 specification
  (docs.prophesee.ai, "EVT 3.0 Format"), because expelliarmus 1.1.12 mis-decodes EVT 3.0 time:
  it adds 4096 µs every time EVT_TIME_LOW decreases, even right after a new EVT_TIME_HIGH, so
  every real recording drifts (expelliarmus issue #19, "Different duration compared to
  metavision_studio"); its own EVT 3.0 writer depends on that reading (it never writes
  EVT_TIME_HIGH after the first event), so its files are not spec EVT 3.0 either.
  ``tests/test_events_io.py`` shows the drift and checks this decoder against expelliarmus where
  the two must agree.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np

from ..types import EventFileError, SensorSize
from . import RawHeader, RawRecording, columns_of, concat_columns

_HEADER_LINE_MAX = 1 << 16

# EVT 2.0 word types (4 MSBs of a little-endian uint32), per Prophesee's EVT 2.0 specification
_EVT2_TYPES = {0x0: "CD_OFF", 0x1: "CD_ON", 0x8: "EVT_TIME_HIGH", 0xA: "EXT_TRIGGER", 0xE: "OTHERS", 0xF: "CONTINUED"}

# EVT 3.0 word types (4 MSBs of a little-endian uint16)
EVT_ADDR_Y, EVT_ADDR_X, VECT_BASE_X, VECT_12, VECT_8 = 0x0, 0x2, 0x3, 0x4, 0x5
EVT_TIME_LOW, CONTINUED_4, EVT_TIME_HIGH, EXT_TRIGGER, OTHERS, CONTINUED_12 = 0x6, 0x7, 0x8, 0xA, 0xE, 0xF
_POPCOUNT_12 = np.array([bin(v).count("1") for v in range(4096)], dtype=np.int64)
_EVT3_KNOWN = np.zeros(16, dtype=bool)
_EVT3_KNOWN[
    [
        EVT_ADDR_Y,
        EVT_ADDR_X,
        VECT_BASE_X,
        VECT_12,
        VECT_8,
        EVT_TIME_LOW,
        CONTINUED_4,
        EVT_TIME_HIGH,
        EXT_TRIGGER,
        OTHERS,
        CONTINUED_12,
    ]
] = True


@dataclass
class PropheseeHeader:
    encoding: str  # "evt2", "evt3" or "dat"
    data_offset: int  # first byte of event data
    word_bytes: int  # size of one data word / event record
    sensor_size: SensorSize | None
    lines: list


def parse_header(path, suffix: str) -> PropheseeHeader:
    lines = []
    with open(path, "rb") as fh:
        # header lines start with '%'; a closing '% end' line is authoritative (a data byte may be 0x25)
        while True:
            pos = fh.tell()
            if fh.read(1) != b"%":
                break
            line = fh.readline(_HEADER_LINE_MAX)
            if not line.endswith(b"\n"):
                raise EventFileError(path, "Prophesee header line is not terminated (truncated header?)")
            lines.append(line.decode("latin-1").strip())
            if lines[-1].lower() == "end":
                pos = fh.tell()
                break
        fh.seek(pos)
        after_header = fh.read(2)
    text = {}
    for line in lines:
        key, _, value = line.partition(" ")
        text.setdefault(key.lower(), value.strip())

    sensor = None
    fmt = text.get("format", "")
    geometry = dict(kv.split("=", 1) for kv in fmt.split(";")[1:] if "=" in kv)
    try:
        if "width" in geometry and "height" in geometry:
            sensor = SensorSize(int(geometry["width"]), int(geometry["height"]))
        elif re.fullmatch(r"\d+\s*x\s*\d+", text.get("geometry", "")):
            w, h = re.split(r"\s*x\s*", text["geometry"])
            sensor = SensorSize(int(w), int(h))
        elif text.get("width", "").isdigit() and text.get("height", "").isdigit():
            sensor = SensorSize(int(text["width"]), int(text["height"]))
    except ValueError as exc:
        raise EventFileError(path, f"Prophesee header gives an invalid geometry: {exc}") from None

    if suffix == ".dat":
        if len(after_header) < 2:
            raise EventFileError(path, "DAT file ends inside its header (no event type/size bytes)")
        event_type, event_size = after_header[0], after_header[1]
        if event_size != 8:
            raise EventFileError(
                path,
                f"DAT event size is {event_size} bytes; only 8-byte CD events (type 0x{event_type:02x}) are supported",
            )
        return PropheseeHeader("dat", pos + 2, 8, sensor, lines)

    version = text.get("evt", "")
    name = fmt.split(";")[0].strip().upper()
    if version.startswith("3") or name == "EVT3":
        encoding, word = "evt3", 2
    elif version in ("2.0", "2") or name == "EVT2":
        encoding, word = "evt2", 4
    elif version or name:
        raise EventFileError(
            path, f"Prophesee RAW encoding {(name or 'evt ' + version)!r} is not supported (EVT 2.0 and EVT 3.0 are)"
        )
    else:
        raise EventFileError(
            path, "RAW header names no encoding: expected a '% evt 2.0', '% evt 3.0' or '% format EVT3;...' line"
        )
    return PropheseeHeader(encoding, pos, word, sensor, lines)


def _check_length(path, header: PropheseeHeader) -> int:
    size = os.path.getsize(path) - header.data_offset
    extra = size % header.word_bytes
    if extra:
        raise EventFileError(
            path,
            f"{header.encoding.upper()} data ends with {extra} stray bytes "
            f"({size} bytes is not a multiple of the {header.word_bytes}-byte "
            f"word): truncated file",
        )
    return size // header.word_bytes


def _open(path) -> tuple[PropheseeHeader, int, RawHeader]:
    """The parsed header, the number of data words, and what the header states for io."""
    suffix = os.fspath(path).lower().rsplit(".", 1)[-1]
    header = parse_header(path, "." + suffix)
    n_words = _check_length(path, header)
    return header, n_words, RawHeader(header.sensor_size, {"format": header.encoding, "header": header.lines})


# ----------------------------------------------------------------------------------- EVT 2.0/DAT
def _scan_evt2_types(path, header: PropheseeHeader, n_words: int, block: int = 1 << 18):
    """Refuse unknown EVT 2.0 word types: expelliarmus stops at one and returns what it had."""
    if n_words == 0:
        return
    words = np.memmap(path, dtype="<u4", mode="r", offset=header.data_offset, shape=(n_words,))
    known = np.zeros(16, dtype=bool)
    known[list(_EVT2_TYPES)] = True
    for start in range(0, n_words, block):
        types = words[start : start + block] >> 28
        bad = ~known[types]
        if bad.any():
            first = start + int(np.argmax(bad))
            raise EventFileError(
                path,
                f"{int(bad.sum())} EVT 2.0 words in a block of {len(types)} have "
                f"unknown type (first 0x{int(words[first] >> 28):x} at byte "
                f"{header.data_offset + 4 * first}): corrupt data",
            )
    del words


def _wizard(path, encoding, **kwargs):
    from expelliarmus import Wizard

    return Wizard(encoding=encoding, fpath=os.fspath(path), **kwargs)


def _read_expelliarmus(path, header, n_words):
    if header.encoding == "evt2":
        _scan_evt2_types(path, header, n_words)
    if n_words == 0:
        return concat_columns([])
    array = _wizard(path, header.encoding).read()
    if array is None:
        if header.encoding == "evt2":
            # only time-high / trigger words: a valid file without CD events
            return concat_columns([])
        raise EventFileError(path, "expelliarmus decoded no events from a non-empty DAT data section")
    return columns_of(array)


# --------------------------------------------------------------------------------------- EVT 3.0
class Evt3Decoder:
    """Vectorised EVT 3.0 decoder with the state carried from one block of words to the next.

    Event time is ``(time_high << 12) | time_low`` (24 bits) plus ``2**24`` per wrap of the
    12-bit EVT_TIME_HIGH, a wrap being a decrease of EVT_TIME_HIGH.  CD events come from
    EVT_ADDR_X (one event at the last EVT_ADDR_Y, time and its own x, polarity) and from VECT_12 /
    VECT_8 (one event per set bit, at x = current base + bit, the base set by VECT_BASE_X and
    advanced by 12 / 8 after each vector word).  Events before the first EVT_TIME_HIGH or
    EVT_ADDR_Y (or a vector before any VECT_BASE_X) have no defined time/address and are counted
    in ``dropped``, as Prophesee's decoder skips them.
    """

    def __init__(self, path=None):
        self.path = path
        self.time_high = -1  # last EVT_TIME_HIGH payload, -1 = none seen yet
        self.loops = 0  # wraps of the 24-bit time
        self.time_low = 0
        self.y = -1
        self.base_x = -1  # next vector's base x, -1 = none
        self.base_p = 0
        self.dropped = 0
        self.words_done = 0

    def decode(self, words: np.ndarray) -> dict:
        words = np.asarray(words, dtype=np.uint16)
        n = words.shape[0]
        types = words >> 12
        payload = (words & 0x0FFF).astype(np.int32)
        known = _EVT3_KNOWN[types]
        if not known.all():
            first = int(np.argmin(known))
            raise EventFileError(
                self.path,
                f"{int((~known).sum())} EVT 3.0 words have unknown type (first "
                f"0x{int(types[first]):x} at word {self.words_done + first}): "
                f"corrupt data or not EVT 3.0",
            )
        # positions of the state-setting words; each event-carrying word looks up the last one
        # before it (searchsorted over the carriers only: no per-word state arrays)
        pos_high = np.flatnonzero(types == EVT_TIME_HIGH)
        pos_low = np.flatnonzero(types == EVT_TIME_LOW)
        pos_y = np.flatnonzero(types == EVT_ADDR_Y)
        pos_base = np.flatnonzero(types == VECT_BASE_X)
        carriers = np.flatnonzero((types == EVT_ADDR_X) | (types == VECT_12) | (types == VECT_8))
        c_types = types[carriers]
        c_payload = payload[carriers]

        # time: wraps counted on decreases of EVT_TIME_HIGH, carried from the previous block
        highs = payload[pos_high].astype(np.int64)
        previous = np.concatenate(([self.time_high], highs[:-1]))
        wraps = np.cumsum((highs < previous) & (previous >= 0)) + self.loops
        high_full = (wraps << 12) + highs
        state_high = ((self.loops << 12) + self.time_high) if self.time_high >= 0 else -1
        i_high = np.searchsorted(pos_high, carriers, side="right") - 1
        i_low = np.searchsorted(pos_low, carriers, side="right") - 1
        high = np.where(i_high >= 0, high_full[np.maximum(i_high, 0)] if highs.size else -1, state_high)
        last_high_pos = np.where(i_high >= 0, pos_high[np.maximum(i_high, 0)] if highs.size else -1, -1)
        last_low_pos = np.where(i_low >= 0, pos_low[np.maximum(i_low, 0)] if pos_low.size else -1, -1)
        # a new EVT_TIME_HIGH starts its 4096 µs period at low = 0 until the next EVT_TIME_LOW
        # (the sensor sends one right after, so this only matters for damaged streams)
        low = np.where(
            last_low_pos > last_high_pos,
            payload[np.maximum(last_low_pos, 0)],
            np.where(last_high_pos >= 0, 0, self.time_low),
        )
        time = np.where(high >= 0, (high << 12) + low, -1)

        i_y = np.searchsorted(pos_y, carriers, side="right") - 1
        y_c = np.where(i_y >= 0, payload[pos_y[np.maximum(i_y, 0)]] & 0x7FF if pos_y.size else -1, self.y)

        # vectors: base x from the last VECT_BASE_X, advanced by 12 / 8 per vector word since
        width = np.where(c_types == VECT_12, 12, np.where(c_types == VECT_8, 8, 0))
        width_before = np.concatenate(([0], np.cumsum(width)))  # over carriers, exclusive
        i_base = np.searchsorted(pos_base, carriers, side="right") - 1
        if pos_base.size:
            base_vals = payload[pos_base] & 0x7FF
            base_ps = payload[pos_base] >> 11
            width_at_base = width_before[np.searchsorted(carriers, pos_base)]
            safe = np.maximum(i_base, 0)
            has_base = i_base >= 0
            base_x = np.where(has_base, base_vals[safe], self.base_x)
            base_p = np.where(has_base, base_ps[safe], self.base_p)
            since = width_before[:-1] - np.where(has_base, width_at_base[safe], 0)
        else:
            base_x = np.full(carriers.size, self.base_x)
            base_p = np.full(carriers.size, self.base_p)
            since = width_before[:-1]
        vector_x = np.where(base_x >= 0, base_x + since, -1)

        # events in stream order without a sort: each carrier word (EVT_ADDR_X: 1 event, vector:
        # one per set bit) owns a slice of the output that starts at the running event count
        c_is_x = c_types == EVT_ADDR_X
        mask = np.where(c_is_x, 1, np.where(c_types == VECT_12, c_payload, c_payload & 0xFF))
        counts = _POPCOUNT_12[mask]
        first_out = np.cumsum(counts) - counts
        total = int(counts.sum())
        t = np.empty(total, dtype=np.int64)
        x = np.empty(total, dtype=np.int64)
        y = np.empty(total, dtype=np.int64)
        p = np.empty(total, dtype=np.int64)
        at = first_out[c_is_x]
        t[at] = time[c_is_x]
        y[at] = y_c[c_is_x]
        x[at] = c_payload[c_is_x] & 0x7FF
        p[at] = c_payload[c_is_x] >> 11
        vector_rows = np.flatnonzero(~c_is_x)
        if vector_rows.size:
            rows, bit = np.nonzero((mask[vector_rows, None] >> np.arange(12)) & 1)
            owner = vector_rows[rows]
            # rank of each set bit inside its word = position in nonzero order - the word's first
            rank = np.arange(rows.size) - (np.cumsum(counts[vector_rows]) - counts[vector_rows])[rows]
            at_v = first_out[owner] + rank
            t[at_v] = time[owner]
            y[at_v] = y_c[owner]
            x[at_v] = np.where(vector_x[owner] >= 0, vector_x[owner] + bit, -1)
            p[at_v] = base_p[owner]
        defined = (t >= 0) & (y >= 0) & (x >= 0)
        if not defined.all():
            self.dropped += int((~defined).sum())
            t, x, y, p = t[defined], x[defined], y[defined], p[defined]

        # carry the state to the next block
        if highs.size:
            self.time_high = int(highs[-1])
            self.loops = int(wraps[-1])
        if pos_low.size and (not pos_high.size or pos_low[-1] > pos_high[-1]):
            self.time_low = int(payload[pos_low[-1]])
        elif pos_high.size:
            self.time_low = 0
        if pos_y.size:
            self.y = int(payload[pos_y[-1]] & 0x7FF)
        if pos_base.size:
            self.base_x = int(base_vals[-1] + width_before[-1] - width_at_base[-1])
            self.base_p = int(base_ps[-1])
        elif self.base_x >= 0:
            self.base_x += int(width_before[-1])
        self.words_done += n
        return {"t": t, "x": x, "y": y, "p": p}


def _evt3_blocks(path, header: PropheseeHeader, n_words: int, block_words: int):
    decoder = Evt3Decoder(path)
    if n_words == 0:
        return decoder, iter(())
    words = np.memmap(path, dtype="<u2", mode="r", offset=header.data_offset, shape=(n_words,))

    def blocks():
        for start in range(0, n_words, block_words):
            yield decoder.decode(np.array(words[start : start + block_words]))

    return decoder, blocks()


# ---------------------------------------------------------------------------------- public entry
def read_all(path):
    header, n_words, raw = _open(path)
    if header.encoding == "evt3":
        decoder, blocks = _evt3_blocks(path, header, n_words, 1 << 20)
        columns = concat_columns(list(blocks))
        raw.metadata["evt3_dropped_undefined"] = decoder.dropped
    else:
        columns = _read_expelliarmus(path, header, n_words)
    return RawRecording(columns, raw)


def open_stream(path, chunk_events: int):
    header, n_words, raw = _open(path)
    if header.encoding == "evt3":
        # a CD event costs ~1-3 words (vectors pack up to 12 per word): blocks of
        # chunk_events / 2 words keep the decoder's per-word temporaries near one chunk's size
        _, blocks = _evt3_blocks(path, header, n_words, max(int(chunk_events) // 2, 4096))
        return raw, blocks
    if header.encoding == "evt2":
        _scan_evt2_types(path, header, n_words)

    def chunks():
        if n_words == 0:
            return
        wizard = _wizard(path, header.encoding, chunk_size=int(max(chunk_events, 12)))
        for array in wizard.read_chunk():
            yield columns_of(array)

    return raw, chunks()
