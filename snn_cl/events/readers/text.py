"""``.csv`` / ``.txt`` event files: one event per line, columns t, x, y, p.

Rules (also in ``docs/events.md``):

* separator: a comma if the first data line has one, else ``;`` if it has one, else whitespace;
* lines starting with ``#`` or ``%`` are comments; a comment may state the sensor size as
  ``sensor_size 346 260``, ``width=346 height=260`` or ``geometry 346x260``;
* an optional header line (the first non-comment line, if it is not numeric) names the columns:
  ``t``/``ts``/``time``/``timestamp``, ``x``, ``y``, ``p``/``pol``/``polarity``, in any order;
  other columns are ignored.  A unit may follow the time name: ``t_us``, ``t[s]``, ``time(ms)``,
  ``t_ns`` ...; without a header the columns are t, x, y, p;
* time unit without a header unit: **seconds if any of the first 1000 time values is written with
  a decimal point or an exponent** (the Event-Camera Dataset's ``0.003811000 96 133 0``), else
  integer microseconds.  Seconds are converted to µs exactly from the decimal text (no float
  rounding), rounded half-up to the µs.  A fractional value in a file read as integer µs is an
  error that says to add a unit to the header.
Reading goes in blocks of lines (``np.loadtxt`` on each block), so streaming memory is one block.
"""

from __future__ import annotations

import itertools
import re
import warnings

import numpy as np

from ..types import EventFileError, SensorSize
from . import FIELDS, RawHeader

_SNIFF_LINES = 1000
_UNIT_POW10 = {"s": 6, "ms": 3, "us": 0, "µs": 0, "ns": -3}
_TIME_NAMES = ("t", "ts", "time", "timestamp", "timestamps")
_NAME = {"x": "x", "y": "y", "p": "p", "pol": "p", "polarity": "p"}
_TIME_RE = re.compile(r"^(t|ts|time|timestamp|timestamps)(?:[_\s]*[\[\(]?\s*(s|ms|us|µs|ns)\s*[\]\)]?)?$")
_SIZE_RES = (
    re.compile(r"(?:sensor[_ ]?size|resolution|geometry)\s*[:=]?\s*\(?\s*(\d+)\s*[x,\s]\s*(\d+)", re.I),
    re.compile(r"width\s*[:=]?\s*(\d+).*?height\s*[:=]?\s*(\d+)", re.I),
)


def _is_comment(line: str) -> bool:
    stripped = line.lstrip()
    return not stripped or stripped[0] in "#%"


def _sensor_from_comment(line: str):
    for pattern in _SIZE_RES:
        match = pattern.search(line)
        if match:
            return SensorSize(int(match.group(1)), int(match.group(2)))
    return None


def _split(line: str, delimiter):
    return [tok.strip() for tok in (line.split(delimiter) if delimiter else line.split())]


def _looks_numeric(tokens) -> bool:
    try:
        for tok in tokens:
            float(tok)
    except ValueError:
        return False
    return True


class _Layout:
    def __init__(self, path, delimiter, columns, unit_pow10, n_columns):
        self.path, self.delimiter, self.columns = path, delimiter, columns
        self.unit_pow10, self.n_columns = unit_pow10, n_columns


def _parse_header_line(path, tokens):
    columns, unit = {}, None
    for i, tok in enumerate(tokens):
        name = tok.strip().strip("\"'").lower()
        match = _TIME_RE.match(name)
        if match:
            columns["t"] = i
            unit = match.group(2)
        elif name in _NAME:
            columns[_NAME[name]] = i
    missing = [f for f in FIELDS if f not in columns]
    if missing:
        raise EventFileError(
            path,
            f"text header {tokens} lacks columns {missing}: expected names "
            f"t (or ts/time/timestamp), x, y, p (or pol/polarity)",
        )
    return columns, unit


def _time_ticks(path, tokens: np.ndarray, pow10: int, row0: int) -> np.ndarray:
    """Exact decimal text -> integer µs (``pow10`` = log10 of µs per file unit)."""
    tokens = np.char.strip(tokens.astype(str))
    lowered = np.char.lower(tokens)
    exotic = (np.char.find(lowered, "e") >= 0) | (np.char.find(lowered, "n") >= 0)
    negative = np.char.startswith(tokens, "-")
    if negative.any():
        first = int(np.argmax(negative))
        raise EventFileError(
            path, f"{int(negative.sum())} events have negative t (first at data row {row0 + first}: {tokens[first]!r})"
        )
    out = np.empty(tokens.shape[0], dtype=np.int64)
    if exotic.any():
        # exponent / nan / inf: the float path (µs resolution is kept for |t| < 2**53 / 1e6 units)
        try:
            values = tokens[exotic].astype(np.float64)
        except ValueError as exc:
            raise EventFileError(path, f"t column has a non-numeric value: {exc}") from None
        bad = ~np.isfinite(values)
        if bad.any():
            raise EventFileError(path, f"{int(bad.sum())} events have NaN or infinite t")
        out[exotic] = np.floor(values * 10.0**pow10 + 0.5).astype(np.int64)
    plain = ~exotic
    if plain.any():
        text = tokens[plain]
        whole, _, frac = (np.char.partition(text, ".")[:, k] for k in range(3))
        whole = np.where(np.char.str_len(whole) == 0, "0", whole)
        try:
            whole_int = np.char.lstrip(whole, "+").astype(np.int64)
        except (ValueError, OverflowError):
            raise EventFileError(path, "t column has a non-numeric value") from None
        frac = np.char.rstrip(frac, "0") if frac.size else frac
        has_frac = np.char.str_len(frac) > 0
        if pow10 == 0 and has_frac.any():
            first = int(np.argmax(has_frac))
            raise EventFileError(
                path,
                f"t has a fraction of a µs at data row {row0 + first} "
                f"({text[first]!r}) but the file's t column reads as integer µs; "
                f"name the unit in a header line (e.g. 't[s]')",
            )
        if pow10 >= 0:
            digits = np.char.ljust(frac, pow10 + 1, "0")
            # keep pow10 digits and one rounding digit (half-up)
            keep = _slice(digits, pow10 + 1)
            try:
                frac_int = keep.astype(np.int64) if keep.size else np.zeros(0, np.int64)
            except ValueError:
                raise EventFileError(path, "t column has a non-numeric value") from None
            out[plain] = whole_int * 10**pow10 + (frac_int + 5) // 10
        else:
            scale = 10 ** (-pow10)
            out[plain] = (whole_int + scale // 2) // scale
    return out


def _slice(strings: np.ndarray, width: int) -> np.ndarray:
    # fixed-width truncation of a str array without a Python loop: view as UCS4 code points
    if strings.size == 0:
        return strings.astype(f"<U{width}")
    wide = strings.astype(f"<U{max(width, strings.dtype.itemsize // 4)}")
    codes = wide.view(np.uint32).reshape(wide.shape[0], -1)[:, :width]
    return np.ascontiguousarray(codes).view(f"<U{width}").ravel()


def _int_column(path, name: str, tokens: np.ndarray, row0: int) -> np.ndarray:
    try:
        return tokens.astype(np.int64)
    except (ValueError, OverflowError):
        pass
    try:
        values = tokens.astype(np.float64)
    except ValueError:
        bad = next(i for i, tok in enumerate(tokens) if not _looks_numeric([tok]))
        raise EventFileError(
            path, f"{name} column has a non-numeric value at data row {row0 + bad}: {tokens[bad]!r}"
        ) from None
    finite = np.isfinite(values)
    if not finite.all():
        raise EventFileError(path, f"{int((~finite).sum())} events have NaN or infinite {name}")
    whole = values == np.round(values)
    if not whole.all():
        first = int(np.argmin(whole))
        raise EventFileError(
            path,
            f"{int((~whole).sum())} events have a non-integer {name} (first at data "
            f"row {row0 + first}: {tokens[first]!r})",
        )
    return values.astype(np.int64)


def open_stream(path, chunk_events: int):
    # utf-8-sig: a byte-order mark (Excel, some pandas exports) is not part of the first line
    handle = open(path, "r", encoding="utf-8-sig", newline=None)
    try:
        lines = handle  # iterated lazily; the sniffed head is put back in front
        head, sensor, header_tokens = [], None, None
        first_data = None
        for line in lines:
            if _is_comment(line):
                sensor = sensor or _sensor_from_comment(line)
                continue
            first_data = line
            break
        if first_data is None:
            layout = None
        else:
            delimiter = "," if "," in first_data else (";" if ";" in first_data else None)
            tokens = _split(first_data, delimiter)
            if _looks_numeric(tokens):
                columns, unit = {key: i for i, key in enumerate(FIELDS)}, None
                if len(tokens) < 4:
                    raise EventFileError(
                        path,
                        f"first data line has {len(tokens)} columns, expected 4 (t, x, y, p): {first_data.strip()!r}",
                    )
                head.append(first_data)
            else:
                header_tokens = tokens
                columns, unit = _parse_header_line(path, tokens)
            head.extend(itertools.islice(lines, _SNIFF_LINES))
            if unit is None:
                sniff = [ln for ln in head if not _is_comment(ln)][:_SNIFF_LINES]
                t_tokens = [(_split(ln, delimiter) + [""])[columns["t"]] for ln in sniff]
                decimal = any(("." in tok) or ("e" in tok.lower()) for tok in t_tokens)
                unit = "s" if decimal else "us"
            layout = _Layout(path, delimiter, columns, _UNIT_POW10[unit], max(columns.values()) + 1)
    except UnicodeDecodeError as exc:
        handle.close()
        raise EventFileError(path, f"not a text file (byte {exc.start} is not UTF-8)") from None
    except BaseException:
        handle.close()
        raise
    metadata = {"format": "text"}
    if layout is not None:
        metadata.update(
            time_unit={6: "s", 3: "ms", 0: "us", -3: "ns"}[layout.unit_pow10],
            delimiter=layout.delimiter or "whitespace",
            header=header_tokens,
        )

    def chunks():
        with handle:
            if layout is None:
                return
            source = itertools.chain(head, lines)
            row0 = 0
            while True:
                try:
                    block = list(itertools.islice(source, chunk_events))
                except UnicodeDecodeError as exc:
                    raise EventFileError(
                        path, f"not a text file (a byte after row {row0} is not UTF-8: {exc.reason})"
                    ) from None
                if not block:
                    return
                chunk = _parse_integer_block(layout, block) if layout.unit_pow10 == 0 else None
                if chunk is None:
                    table = _parse_block(layout, block, row0)
                    if table is None:
                        continue
                    chunk = {"t": _time_ticks(path, table[:, layout.columns["t"]], layout.unit_pow10, row0)}
                    for key in ("x", "y", "p"):
                        chunk[key] = _int_column(path, key, table[:, layout.columns[key]], row0)
                row0 += len(chunk["t"])
                if len(chunk["t"]):
                    yield chunk

    return RawHeader(sensor, metadata), chunks()


def _parse_integer_block(layout: _Layout, block: list):
    """Fast path for all-integer blocks (µs files): ``np.loadtxt`` straight to int64.

    Returns ``None`` when the block is not plain integers, so the exact text path can report
    what is wrong with it."""
    order = [layout.columns[key] for key in FIELDS]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            table = np.loadtxt(
                block, dtype=np.int64, delimiter=layout.delimiter, comments=("#", "%"), ndmin=2, encoding=None
            )
        except (ValueError, OverflowError):
            return None
    if table.size == 0:
        return {key: np.zeros(0, dtype=np.int64) for key in FIELDS}
    if table.shape[1] < layout.n_columns:
        return None
    return {key: table[:, i] for key, i in zip(FIELDS, order)}


def _parse_block(layout: _Layout, block: list, row0: int):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "input contained no data" for a comment-only block
        try:
            table = np.loadtxt(
                block, dtype=str, delimiter=layout.delimiter, comments=("#", "%"), ndmin=2, encoding=None
            )
        except ValueError as exc:
            raise EventFileError(layout.path, f"malformed text line after data row {row0}: {exc}") from None
    if table.size == 0:
        return None
    if table.shape[1] < layout.n_columns:
        raise EventFileError(
            layout.path, f"text lines have {table.shape[1]} columns, expected at least {layout.n_columns}"
        )
    return table
