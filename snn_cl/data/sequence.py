"""The :class:`Sequence` type: one recording ready for continual learning and evaluation.

A sequence bundles what the paper's pipeline consumes (sec. ``expres``): the DVS events in the
project layout, the sensor size, the RGB frames the oracle detector labels, with their
timestamps, optional exact ground-truth person boxes per frame (synthetic data), optional
oracle boxes per frame (the on-line labels of sec. ``wherethresh``, made by
:func:`snn_cl.labels.label_sequence`), the mapping from frame pixels to sensor pixels, and
metadata (source, build parameters, seed, trajectory, emulator parameters, oracle identity).

On disk a sequence is one folder::

    sequence.json     format version, name, sensor size, counts, metadata (JSON)
    events.npz        columns t, x, y, p and the sensor size (``snn_cl.events.write_events``)
    arrays.npz        frame_times, frame_to_sensor, boxes and oracle_boxes (flattened + per-frame counts)
    frames/000000.png RGB frames, one lossless PNG each (a person can open them)

written into a temporary sibling folder and renamed into place, so a reader never sees half a
sequence.  :func:`content_hash` and :func:`load_or_build` make a cache that is reused only when
the build parameters and :data:`CODE_VERSION` are identical.

Coordinates: boxes (and oracle boxes, which add a score column) are ``x1, y1, x2, y2`` in
continuous **sensor** pixel coordinates, where
pixel ``(i, j)`` covers ``[i, i + 1) × [j, j + 1)``; a box holding pixel columns ``a..b`` has
``x1 = a, x2 = b + 1``.  ``frame_to_sensor[k]`` is the 2×3 affine map from frame ``k``'s
continuous pixel coordinates to sensor coordinates (for vtest-drone a pure scale).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from snn_cl._atomic import fresh_sibling
from snn_cl._optional import require
from snn_cl.boxes import check_scored_boxes
from snn_cl.events.types import EVENT_DTYPE, EventFileError, Recording, SensorSize, time_index

log = logging.getLogger(__name__)

__all__ = [
    "CODE_VERSION",
    "FORMAT_VERSION",
    "LABEL_SOURCES",
    "Sequence",
    "SequenceFileError",
    "WALL_CLOCK_KEYS",
    "canonical_json",
    "comparable_metadata",
    "concatenate_sequences",
    "content_hash",
    "default_cache_dir",
    "load_or_build",
    "load_sequence",
    "read_header",
    "save_sequence",
]

#: Version of the builders' code: part of every content hash, bump it whenever a builder
#: (vtest-drone, synthetic) would produce different output for the same parameters.
CODE_VERSION = "snn_cl.data-2"
#: Version of the on-disk folder layout written (2 added ``oracle_boxes``).
FORMAT_VERSION = 2
#: Layout versions this code reads (a version-1 folder has no oracle boxes).
READABLE_FORMAT_VERSIONS = (1, 2)
#: What :meth:`Sequence.label_boxes` can return.
LABEL_SOURCES = ("oracle", "ground_truth")
#: Metadata entries that are wall-clock measurements (how long a build or an oracle took): kept for
#: the record, never part of what :meth:`Sequence.content_digest` and ``==`` compare
WALL_CLOCK_KEYS = frozenset({"build_time_s", "ms_per_frame"})


def comparable_metadata(value):
    """``value`` (metadata) without its :data:`WALL_CLOCK_KEYS`, at any depth."""
    if isinstance(value, dict):
        return {k: comparable_metadata(v) for k, v in value.items() if k not in WALL_CLOCK_KEYS}
    if isinstance(value, list):
        return [comparable_metadata(v) for v in value]
    return value


class SequenceFileError(EventFileError):
    """A sequence folder that cannot be read: the message names the path and the problem."""


def _to_jsonable(value):
    """Plain JSON types from numpy scalars/arrays, tuples, dataclasses, paths and sensor sizes."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
                key = str(int(key))  # JSON object keys are strings
            if not isinstance(key, str):
                raise TypeError(f"metadata keys must be strings (or integers), got {key!r}")
            out[key] = _to_jsonable(item)
        return out
    if isinstance(value, (list, tuple)):
        return [_to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"metadata must hold finite numbers, got {value!r}")
        return value
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, str):
        return value
    raise TypeError(f"cannot store a {type(value).__name__} in sequence metadata (JSON): {value!r}")


def canonical_json(value) -> str:
    """The canonical JSON text of ``value``: sorted keys, no spaces, ASCII, finite floats."""
    return json.dumps(_to_jsonable(value), sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def content_hash(params, code_version: str = CODE_VERSION) -> str:
    """sha256 (hex) of the canonical JSON of ``{"code_version", "params"}``.

    Two builds share a hash only when every parameter (key order aside) and the code version
    are identical, so a cached sequence is reused only for an identical build.
    """
    text = canonical_json({"code_version": code_version, "params": params})
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def default_cache_dir() -> Path:
    """Where built sequences are cached: ``snn_cl.assets.cache_dir() / "sequences"``, i.e.
    ``$SNN_CL_CACHE``, else ``$XDG_CACHE_HOME/snn_cl``, else ``~/.cache/snn_cl``."""
    from snn_cl.assets import cache_dir

    return Path(cache_dir()) / "sequences"


def _check_events(events) -> np.ndarray:
    events = np.asarray(events)
    if events.dtype != EVENT_DTYPE:
        raise ValueError(
            f"Sequence.events must be a structured array with dtype {EVENT_DTYPE.descr} "
            f"(snn_cl.events.EVENT_DTYPE), got dtype {events.dtype}"
        )
    if events.ndim != 1:
        raise ValueError(f"Sequence.events must be 1-D, got shape {events.shape}")
    return events


@dataclass(eq=False)
class Sequence:
    """Events, sensor size, oracle RGB frames with timestamps, optional exact boxes, metadata.

    Attributes:
        events: structured array in :data:`snn_cl.events.EVENT_DTYPE`, sorted by ``t`` (µs).
        sensor_size: the event sensor's :class:`~snn_cl.events.SensorSize`.
        frames: RGB uint8 ``[F, h, w, 3]`` for the oracle, or ``None``; ``h × w`` may differ
            from the sensor (vtest-drone keeps the crop at the source's native resolution).
        frame_times: int64 µs, one per frame (the time of the label), strictly increasing.
        boxes: ``None`` or a list with one float64 ``[k, 4]`` array (x1, y1, x2, y2, sensor
            pixels) per frame: the exact ground-truth person boxes (synthetic data).
        frame_to_sensor: float64 ``[F, 2, 3]`` affine maps from frame to sensor coordinates;
            defaults to the scale ``sensor / frame`` size (identity when the sizes agree).
        metadata: JSON-able dict (source, params, seed, build hash, emulator params,
            trajectory); normalised to plain JSON types on construction so that save/load
            round-trips it exactly (tuples become lists).
        name: a short name, used for cache folders and previews.
        oracle_boxes: ``None`` or a list with one float64 ``[k, 5]`` array (x1, y1, x2, y2,
            score; sensor pixels) per frame: what the oracle detector found on the RGB frames
            (paper sec. ``wherethresh``); ``metadata["oracle"]`` then holds the oracle's
            identity and the labelling parameters (:func:`snn_cl.labels.label_sequence`).
    """

    events: np.ndarray
    sensor_size: SensorSize
    frames: np.ndarray | None
    frame_times: np.ndarray
    boxes: list | None = None
    frame_to_sensor: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    name: str = "sequence"
    oracle_boxes: list | None = None

    def __post_init__(self):
        self.events = _check_events(self.events)
        if not isinstance(self.sensor_size, SensorSize):
            if isinstance(self.sensor_size, (tuple, list)) and len(self.sensor_size) == 2:
                self.sensor_size = SensorSize(int(self.sensor_size[0]), int(self.sensor_size[1]))
            else:
                raise ValueError(f"sensor_size must be a SensorSize(width, height), got {self.sensor_size!r}")
        width, height = self.sensor_size.width, self.sensor_size.height
        if self.events.size:
            if int(self.events["x"].max()) >= width or int(self.events["y"].max()) >= height:
                raise ValueError(
                    f"events lie outside the {width}x{height} sensor: max x {int(self.events['x'].max())}, "
                    f"max y {int(self.events['y'].max())}"
                )
            if np.any(np.diff(self.events["t"]) < 0):
                raise ValueError("Sequence.events must be sorted by t (use np.sort(events, order='t', kind='stable'))")
        self.frame_times = np.asarray(self.frame_times)
        if self.frame_times.ndim != 1 or not np.issubdtype(self.frame_times.dtype, np.integer):
            raise ValueError(
                f"frame_times must be a 1-D integer array of µs, got dtype {self.frame_times.dtype} "
                f"shape {self.frame_times.shape}"
            )
        self.frame_times = self.frame_times.astype(np.int64)
        if np.any(np.diff(self.frame_times) <= 0):
            raise ValueError("frame_times must be strictly increasing")
        n = self.frame_times.shape[0]
        if self.frames is not None:
            self.frames = np.asarray(self.frames)
            if self.frames.dtype != np.uint8 or self.frames.ndim != 4 or self.frames.shape[3] != 3:
                raise ValueError(
                    f"frames must be RGB uint8 [F, h, w, 3], got dtype {self.frames.dtype} shape {self.frames.shape}"
                )
            if self.frames.shape[0] != n:
                raise ValueError(f"got {self.frames.shape[0]} frames but {n} frame_times; they must match one to one")
        if self.frame_to_sensor is None:
            if self.frames is not None:
                sx = width / self.frames.shape[2]
                sy = height / self.frames.shape[1]
            else:
                sx = sy = 1.0
            self.frame_to_sensor = np.tile(np.array([[sx, 0.0, 0.0], [0.0, sy, 0.0]]), (n, 1, 1))
        self.frame_to_sensor = np.asarray(self.frame_to_sensor, dtype=np.float64)
        if self.frame_to_sensor.shape != (n, 2, 3):
            raise ValueError(f"frame_to_sensor must be [F, 2, 3] = [{n}, 2, 3], got {self.frame_to_sensor.shape}")
        if self.boxes is not None:
            if len(self.boxes) != n:
                raise ValueError(f"boxes must be a list with one [k, 4] array per frame ({n}), got {len(self.boxes)}")
            checked = []
            for k, b in enumerate(self.boxes):
                b = np.asarray(b, dtype=np.float64).reshape(-1, 4) if np.size(b) else np.zeros((0, 4))
                if np.any(b[:, 2] < b[:, 0]) or np.any(b[:, 3] < b[:, 1]):
                    raise ValueError(f"boxes of frame {k} must be x1, y1, x2, y2 with x2 >= x1 and y2 >= y1")
                checked.append(b)
            self.boxes = checked
        if self.oracle_boxes is not None:
            if len(self.oracle_boxes) != n:
                raise ValueError(
                    f"oracle_boxes must be a list with one [k, 5] array per frame ({n}), got {len(self.oracle_boxes)}"
                )
            self.oracle_boxes = [
                check_scored_boxes(b, f"oracle_boxes of frame {k}") for k, b in enumerate(self.oracle_boxes)
            ]
        self.metadata = json.loads(canonical_json(self.metadata or {}))
        self.name = str(self.name)

    # ------------------------------------------------------------------ derived quantities
    @property
    def n_frames(self) -> int:
        return int(self.frame_times.shape[0])

    @property
    def duration_us(self) -> int:
        """Time from the first frame or event to the last frame or event (µs)."""
        times = []
        if self.n_frames:
            times += [int(self.frame_times[0]), int(self.frame_times[-1])]
        if self.events.size:
            times += [int(self.events["t"][0]), int(self.events["t"][-1])]
        return max(times) - min(times) if times else 0

    @property
    def events_per_second(self) -> float:
        d = self.duration_us
        return float(self.events.size) / (d * 1e-6) if d > 0 else 0.0

    def label_boxes(self, source: str = "oracle") -> list[np.ndarray]:
        """The person boxes to learn from or to score against: one float64 ``[k, 4]`` array
        (x1, y1, x2, y2, sensor pixels) per frame.

        ``source="oracle"``: the oracle's boxes (:attr:`oracle_boxes` without the score column),
        the paper's on-line labels (sec. ``wherethresh``) and its ground truth on a test sequence
        (sec. ``expres``); ``"ground_truth"``: the exact boxes (:attr:`boxes`, synthetic data).
        """
        if source not in LABEL_SOURCES:
            raise ValueError(f"source must be 'oracle' or 'ground_truth', got {source!r}")
        if source == "oracle":
            if self.oracle_boxes is None:
                raise ValueError(
                    f"sequence {self.name!r} has no oracle boxes: label it first with "
                    "snn_cl.labels.label_sequence(sequence, oracle) (vtest-drone: snn_cl.pipeline.load_vtest_drone(k, oracle=...)), "
                    "or ask for source='ground_truth' where exact boxes exist"
                )
            return [b[:, :4] for b in self.oracle_boxes]
        if self.boxes is None:
            raise ValueError(
                f"sequence {self.name!r} has no ground-truth boxes (exact boxes exist for synthetic scenes); "
                "ask for source='oracle' after labelling it with snn_cl.labels.label_sequence(sequence, oracle)"
            )
        return list(self.boxes)

    def frame_boxes_to_sensor(self, boxes, frame_index: int) -> np.ndarray:
        """Map ``[k, 4]`` boxes in frame ``frame_index``'s pixels to sensor pixels (for the oracle)."""
        return _map_boxes(np.asarray(boxes, dtype=np.float64).reshape(-1, 4), self.frame_to_sensor[frame_index])

    def sensor_boxes_to_frame(self, boxes, frame_index: int) -> np.ndarray:
        """Map ``[k, 4]`` sensor-pixel boxes into frame ``frame_index``'s pixels."""
        a = np.vstack([self.frame_to_sensor[frame_index], [0.0, 0.0, 1.0]])
        return _map_boxes(np.asarray(boxes, dtype=np.float64).reshape(-1, 4), np.linalg.inv(a)[:2])

    def events_between(self, t_start: int, t_end: int) -> np.ndarray:
        """Events with ``t_start <= t < t_end`` (a view; events are sorted)."""
        lo, hi = time_index(self.events, [t_start, t_end])
        return self.events[lo:hi]

    def slice(self, t_start: int, t_end: int) -> "Sequence":
        """The part of the sequence with ``t_start <= t < t_end`` (events and frames; times kept)."""
        if int(t_end) <= int(t_start):
            raise ValueError(f"slice needs t_end > t_start, got [{t_start}, {t_end})")
        keep = np.flatnonzero((self.frame_times >= t_start) & (self.frame_times < t_end))
        meta = dict(self.metadata)
        meta["slice_us"] = [int(t_start), int(t_end)]
        windows = meta.get("frame_windows_source_px")
        if isinstance(windows, list) and len(windows) == self.n_frames:
            meta["frame_windows_source_px"] = [windows[k] for k in keep]
        return Sequence(
            self.events_between(t_start, t_end).copy(),
            self.sensor_size,
            None if self.frames is None else self.frames[keep],
            self.frame_times[keep],
            None if self.boxes is None else [self.boxes[k] for k in keep],
            self.frame_to_sensor[keep],
            meta,
            f"{self.name}[{t_start / 1e6:g}-{t_end / 1e6:g}s]",
            None if self.oracle_boxes is None else [self.oracle_boxes[k] for k in keep],
        )

    def to_recording(self) -> Recording:
        """The events and frames as a :class:`~snn_cl.events.Recording`."""
        return Recording(self.events, self.sensor_size, self.frames, self.frame_times, None, dict(self.metadata))

    @classmethod
    def from_recording(cls, recording: Recording, name: str | None = None, rebase_time: bool = True) -> "Sequence":
        """A sequence from a recording (e.g. an aedat4 file with APS frames; grey frames become RGB).

        With ``rebase_time`` the earliest event or frame time becomes 0 (files often carry epoch
        µs); the subtracted offset is kept as ``metadata["time_offset_us"]``.
        """
        events = _check_events(recording.events)
        if events.size and np.any(np.diff(events["t"]) < 0):
            events = np.sort(events, order="t", kind="stable")
        frames = recording.frames
        times = recording.frame_times
        if frames is not None:
            frames = np.asarray(frames)
            if frames.ndim == 3:
                frames = np.repeat(frames[..., None], 3, axis=3)
            if frames.dtype != np.uint8:
                raise ValueError(f"recording frames must be uint8 to become oracle frames, got {frames.dtype}")
        if times is None:
            times = np.zeros(0, dtype=np.int64)
            frames = None
        times = np.asarray(times, dtype=np.int64)
        meta = {"source": None if recording.source is None else str(recording.source)}
        meta.update(_to_jsonable(recording.metadata or {}))
        offset = 0
        if rebase_time:
            starts = ([int(events["t"][0])] if events.size else []) + ([int(times[0])] if times.size else [])
            offset = min(starts) if starts else 0
            if offset:
                events = events.copy()
                events["t"] -= offset
                times = times - offset
        meta["time_offset_us"] = offset
        sensor = recording.sensor_size
        if sensor is None:
            raise ValueError("the recording has no sensor size; give Recording.sensor_size")
        return cls(
            events,
            sensor,
            frames,
            times,
            None,
            None,
            meta,
            name or (Path(recording.source).stem if recording.source else "recording"),
        )

    # ------------------------------------------------------------------ comparison and I/O
    def __eq__(self, other) -> bool:
        """Exact equality of every field (arrays compared by dtype, shape and value)."""
        if not isinstance(other, Sequence):
            return NotImplemented
        if (
            self.sensor_size != other.sensor_size
            or self.name != other.name
            or comparable_metadata(self.metadata) != comparable_metadata(other.metadata)
        ):
            return False
        if not _same_array(self.events, other.events) or not _same_array(self.frame_times, other.frame_times):
            return False
        if not _same_array(self.frame_to_sensor, other.frame_to_sensor):
            return False
        if (self.frames is None) != (other.frames is None) or (
            self.frames is not None and not _same_array(self.frames, other.frames)
        ):
            return False
        return _same_box_lists(self.boxes, other.boxes) and _same_box_lists(self.oracle_boxes, other.oracle_boxes)

    __hash__ = None

    def content_digest(self) -> str:
        """sha256 (hex) of what a learner and a scorer read: name, sensor size, events, frame times
        and frame maps, exact and oracle boxes, and the metadata less its wall-clock figures.

        The RGB frames are left out (their only use downstream is the oracle boxes, which are in);
        two builds of the same sequence with the same labels give the same digest.  About 0.1 s for
        a 26-s vtest-drone sequence (12 M events).
        """
        digest = hashlib.sha256()
        digest.update(
            canonical_json(
                {
                    "name": self.name,
                    "sensor": [self.sensor_size.width, self.sensor_size.height],
                    "metadata": comparable_metadata(self.metadata),
                }
            ).encode()
        )
        for array in (
            self.events,
            self.frame_times,
            self.frame_to_sensor,
            *_flat_boxes(self.boxes, 4),
            *_flat_boxes(self.oracle_boxes, 5),
        ):
            if array is None:
                digest.update(b"none")
                continue
            a = np.ascontiguousarray(array)
            digest.update(f"{a.dtype.descr}{a.shape}".encode())
            digest.update(a)  # the raw buffer, no copy
        return digest.hexdigest()

    def save(self, path) -> Path:
        """Write this sequence to the folder ``path`` atomically (see :func:`save_sequence`)."""
        return save_sequence(self, path)

    @classmethod
    def load(cls, path) -> "Sequence":
        """Read a sequence folder written by :meth:`save`."""
        return load_sequence(path)

    def __repr__(self) -> str:
        frames = "None" if self.frames is None else "x".join(map(str, self.frames.shape))
        return (
            f"Sequence(name={self.name!r}, events={self.events.size}, sensor={self.sensor_size.width}x"
            f"{self.sensor_size.height}, frames={frames}, duration={self.duration_us / 1e6:.3f}s, "
            f"boxes={'yes' if self.boxes is not None else 'no'}, "
            f"oracle_boxes={'yes' if self.oracle_boxes is not None else 'no'})"
        )


def _same_array(a, b) -> bool:
    a = np.asarray(a)
    b = np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and bool(np.array_equal(a, b))


def _same_box_lists(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return len(a) == len(b) and all(_same_array(x, y) for x, y in zip(a, b))


def _flat_boxes(boxes, n_columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(per-frame counts, boxes stacked [N, n_columns])`` of a box list, or empty ones for ``None``."""
    if boxes is None:
        return np.zeros(0, dtype=np.int64), np.zeros((0, n_columns))
    counts = np.array([len(b) for b in boxes], dtype=np.int64)
    flat = np.concatenate(boxes) if counts.sum() else np.zeros((0, n_columns))
    return counts, flat.astype(np.float64)


def _split_boxes(counts: np.ndarray, flat: np.ndarray, n_frames: int, file: Path, what: str) -> list:
    if counts.shape[0] != n_frames or int(counts.sum()) != flat.shape[0]:
        raise SequenceFileError(file, f"{what} counts do not match the stored {what}es")
    return np.split(flat, np.cumsum(counts)[:-1]) if n_frames else []


def _map_boxes(boxes: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """Map axis-aligned boxes through an affine map; the box around the mapped corners."""
    if boxes.size == 0:
        return np.zeros((0, 4))
    xs = boxes[:, [0, 2, 0, 2]]
    ys = boxes[:, [1, 1, 3, 3]]
    mx = affine[0, 0] * xs + affine[0, 1] * ys + affine[0, 2]
    my = affine[1, 0] * xs + affine[1, 1] * ys + affine[1, 2]
    return np.stack([mx.min(1), my.min(1), mx.max(1), my.max(1)], axis=1)


def save_sequence(sequence: Sequence, path) -> Path:
    """Write ``sequence`` to the folder ``path``: into a temporary sibling, then renamed in place.

    An existing folder at ``path`` is replaced only after the new one is complete.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = fresh_sibling(path, ".tmp")
    tmp.mkdir()
    try:
        from snn_cl.events.io import write_events

        ev = sequence.events
        # the project's event file (columns t, x, y, p + sensor_size): snn_cl.events.read_events reads it too
        write_events(tmp / "events.npz", ev, sequence.sensor_size)
        box_counts, boxes = _flat_boxes(sequence.boxes, 4)
        oracle_box_counts, oracle_boxes = _flat_boxes(sequence.oracle_boxes, 5)
        np.savez(
            tmp / "arrays.npz",
            frame_times=sequence.frame_times,
            frame_to_sensor=sequence.frame_to_sensor,
            has_boxes=np.array(sequence.boxes is not None),
            box_counts=box_counts,
            boxes=boxes,
            has_oracle_boxes=np.array(sequence.oracle_boxes is not None),
            oracle_box_counts=oracle_box_counts,
            oracle_boxes=oracle_boxes,
        )
        frame_shape = None
        if sequence.frames is not None:
            (tmp / "frames").mkdir()
            frame_shape = list(sequence.frames.shape)
            cv2 = require("cv2", "saving a Sequence's RGB frames (snn_cl.data.save_sequence)")
            for k, frame in enumerate(sequence.frames):
                ok, buf = cv2.imencode(".png", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 3])
                if not ok:
                    raise OSError(f"could not encode frame {k} as PNG")
                (tmp / "frames" / f"{k:06d}.png").write_bytes(buf.tobytes())
        header = {
            "format": "snn_cl.sequence",
            "format_version": FORMAT_VERSION,
            "name": sequence.name,
            "sensor_size": [sequence.sensor_size.width, sequence.sensor_size.height],
            "n_events": int(ev.size),
            "n_frames": sequence.n_frames,
            "frame_shape": frame_shape,
            "metadata": sequence.metadata,
            # every file as written: a reader refuses a file changed since (damaged, or rewritten)
            "files_sha256": {str(f.relative_to(tmp)): _file_sha256(f) for f in sorted(tmp.rglob("*")) if f.is_file()},
        }
        (tmp / "sequence.json").write_text(json.dumps(header, indent=1, sort_keys=True, allow_nan=False))
        if path.exists():
            old = fresh_sibling(path, ".old")
            old.mkdir()
            os.replace(path, old / "seq")
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _check_files(path: Path, header: dict) -> None:
    """Each file the header lists has the SHA-256 it was written with (folders written before the
    header listed them are not checked)."""
    listed = header.get("files_sha256")
    if listed is None:
        return
    if not isinstance(listed, dict):
        raise SequenceFileError(path / "sequence.json", "files_sha256 is not a mapping")
    for name, expected in listed.items():
        file = path / name
        if not file.is_file():
            raise SequenceFileError(file, "missing file (the sequence's header lists it)")
        actual = _file_sha256(file)
        if actual != expected:
            raise SequenceFileError(
                file,
                f"its content changed since it was written (sha256 {actual[:16]}..., written {str(expected)[:16]}...)",
            )


def _load_npz(path: Path, keys):
    if not path.is_file():
        raise SequenceFileError(path, "missing file (not a complete snn_cl sequence folder)")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise SequenceFileError(path, f"missing arrays {missing}")
            return {k: data[k] for k in keys}
    except SequenceFileError:
        raise
    except Exception as exc:  # zipfile / numpy errors on truncated or foreign files
        raise SequenceFileError(path, f"unreadable npz ({type(exc).__name__}: {exc})") from exc


def read_header(path) -> dict:
    """The ``sequence.json`` header of a sequence folder (cheap: no arrays are read)."""
    path = Path(path)
    header_path = path / "sequence.json"
    if not path.is_dir():
        raise SequenceFileError(path, "no such sequence folder")
    if not header_path.is_file():
        raise SequenceFileError(header_path, "missing file (not an snn_cl sequence folder)")
    try:
        header = json.loads(header_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SequenceFileError(header_path, f"invalid JSON ({exc})") from exc
    if not isinstance(header, dict) or header.get("format") != "snn_cl.sequence":
        raise SequenceFileError(header_path, "not an snn_cl sequence header (format != 'snn_cl.sequence')")
    if header.get("format_version") not in READABLE_FORMAT_VERSIONS:
        raise SequenceFileError(
            header_path,
            f"format_version {header.get('format_version')!r}, this code reads {list(READABLE_FORMAT_VERSIONS)}",
        )
    return header


def load_sequence(path, *, verify_files: bool = False) -> Sequence:
    """Read a sequence folder written by :func:`save_sequence` (layout version 1 or 2); exact round trip.

    ``verify_files``: also check each file against the SHA-256 the header recorded when it was
    written (what the cache does: :func:`load_or_build`), so a file damaged or rewritten since is
    refused naming it, even when its content would read as a valid sequence.

    The events get the checks :func:`snn_cl.events.read_events` applies (integer µs times,
    polarity 0/1, coordinates inside the sensor, sorted), failing with a
    :class:`SequenceFileError` that names ``events.npz``.
    """
    from snn_cl.events.io import validate_events

    path = Path(path)
    header = read_header(path)
    if verify_files:
        _check_files(path, header)
    width, height = (int(v) for v in header["sensor_size"])
    events_file = path / "events.npz"
    ev = _load_npz(events_file, ["t", "x", "y", "p", "sensor_size"])
    n_events = int(header["n_events"])
    if ev["t"].shape[0] != n_events:
        raise SequenceFileError(events_file, f"holds {ev['t'].shape[0]} events, the header says {n_events}")
    try:
        events = validate_events({k: ev[k] for k in ("t", "x", "y", "p")}, (width, height), source=events_file)
    except EventFileError as exc:
        raise SequenceFileError(events_file, exc.problem) from exc
    arrays_file = path / "arrays.npz"
    keys = ["frame_times", "frame_to_sensor", "has_boxes", "box_counts", "boxes"]
    if header["format_version"] >= 2:
        keys += ["has_oracle_boxes", "oracle_box_counts", "oracle_boxes"]
    arrays = _load_npz(arrays_file, keys)
    n = int(header["n_frames"])
    if arrays["frame_times"].shape[0] != n:
        raise SequenceFileError(arrays_file, f"holds {arrays['frame_times'].shape[0]} frame times, the header says {n}")
    boxes = None
    if bool(arrays["has_boxes"]):
        boxes = _split_boxes(arrays["box_counts"], arrays["boxes"], n, arrays_file, "box")
    oracle_boxes = None
    if bool(arrays.get("has_oracle_boxes", False)):
        oracle_boxes = _split_boxes(arrays["oracle_box_counts"], arrays["oracle_boxes"], n, arrays_file, "oracle box")
    frames = None
    if header.get("frame_shape") is not None:
        shape = tuple(header["frame_shape"])
        frames = np.empty(shape, dtype=np.uint8)
        cv2 = require("cv2", "reading a Sequence's RGB frames (snn_cl.data.load_sequence)")
        for k in range(shape[0]):
            file = path / "frames" / f"{k:06d}.png"
            if not file.is_file():
                raise SequenceFileError(file, f"missing frame {k} of {shape[0]}")
            img = cv2.imdecode(np.frombuffer(file.read_bytes(), np.uint8), cv2.IMREAD_COLOR)
            if img is None or img.shape != shape[1:]:
                got = None if img is None else img.shape
                raise SequenceFileError(file, f"not a PNG of shape {shape[1:]} (decoded {got})")
            frames[k] = img[..., ::-1]
    try:
        return Sequence(
            events,
            SensorSize(width, height),
            frames,
            arrays["frame_times"],
            boxes,
            arrays["frame_to_sensor"],
            header.get("metadata") or {},
            header.get("name", path.name),
            oracle_boxes,
        )
    except ValueError as exc:
        raise SequenceFileError(path, f"inconsistent contents ({exc})") from exc


def load_or_build(
    name: str,
    params: dict,
    build: Callable[[], Sequence],
    cache_dir=None,
    rebuild: bool = False,
) -> Sequence:
    """Load the cached sequence built with exactly ``params``, or ``build()`` it and cache it.

    The cache folder is ``cache_dir / f"{name}-{hash[:16]}"`` with ``hash =
    content_hash(params)``; it is reused only when its stored ``build_hash`` equals the full
    hash.  The built sequence's metadata gets ``build_hash`` and ``build_params``.
    """
    from snn_cl._locks import FolderLock

    digest = content_hash(params)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    folder = root / f"{name}-{digest[:16]}"
    # one writer per entry: a second process waits, then reads what the first built
    with FolderLock(root / f".{folder.name}.lock", f"the cache entry {folder}", wait=True, required=False):
        _remove_unfinished_writes(root, folder.name)
        if not rebuild and folder.is_dir():
            try:
                if read_header(folder).get("metadata", {}).get("build_hash") == digest:
                    return load_sequence(folder, verify_files=True)
                problem = "it holds another build"
            except SequenceFileError as exc:
                problem = str(exc)
            log.warning(f"{name}: the cached sequence {folder} cannot be used ({problem}): building it again")
        return _build_and_save(build, params, digest, folder)


def _remove_unfinished_writes(root: Path, entry: str) -> None:
    """The hidden temporary folders (``.<entry>.<pid>.<random>.tmp`` / ``.old``) that a process
    killed while writing ``entry`` left behind: removed, with one notice each."""
    import re

    from snn_cl._locks import process_alive

    for leftover in root.glob(f".{entry}.*"):
        found = re.fullmatch(rf"\.{re.escape(entry)}\.(\d+)\.[0-9a-f]{{12}}\.(tmp|old)", leftover.name)
        if found and leftover.is_dir() and not process_alive(int(found[1])):
            shutil.rmtree(leftover, ignore_errors=True)
            log.warning(f"{entry}: removed {leftover}, left by a write that did not finish")


def _build_and_save(build, params, digest: str, folder: Path) -> Sequence:
    sequence = build()
    if not isinstance(sequence, Sequence):
        raise TypeError(f"build() must return a Sequence, got {type(sequence).__name__}")
    meta = dict(sequence.metadata)
    meta["build_hash"] = digest
    meta["build_params"] = _to_jsonable(params)
    meta["code_version"] = CODE_VERSION
    sequence.metadata = json.loads(canonical_json(meta))
    save_sequence(sequence, folder)
    return sequence


def concatenate_sequences(sequences, name: str | None = None, gap_us: int | None = None) -> Sequence:
    """One sequence made of ``sequences`` played one after another, unshuffled, as one recording.

    Each part is shifted in time so that it starts ``gap_us`` after the previous (shifted) part
    ends, a part's start and end being its first and last frame or event; ``gap_us=None`` takes one
    frame period of the previous part (the median interval of its frame times), so the frame times
    keep the parts' frame rate across each cut and, for vtest-drone (10 fps, 26.4-s parts), every
    shift is a whole number of 100 ms, hence of the 5-ms step: each part's events fall into the same
    steps relative to its labels as when it is played alone.  Between the parts there are no events
    (the first frame of a built part only sets the emulator's references): with one frame period,
    the learner steps through 100 ms (20 steps at dt 5 ms) of silence at each vtest-drone cut, under
    the previous part's last label.

    Events, frame times and ``frame_to_sensor`` are joined in order; exact boxes and oracle boxes
    are joined per frame (each part keeps its own labels); the RGB frames are joined, each part's
    frames resized to the first part's frame size when they differ (vtest-drone gives each flight
    the mean size of its crop window), with the scale folded into that part's ``frame_to_sensor``
    so that frame-to-sensor mapping stays exact.  The frames are held in memory as the parts hold
    them (a :class:`Sequence` keeps its frames as one array): about 170 MB per vtest-drone part.

    ``metadata["parts"]`` records each part's name, content digest (:meth:`Sequence.content_digest`),
    time shift, frame and event counts and its metadata (trajectory seed, build hash, oracle), so
    the concatenation's own digest is stable and differs from every part's.  When every part was
    labelled by the same oracle its identity is ``metadata["oracle"]["identity"]``.

    Refused (``ValueError`` naming the parts): no parts, different sensor sizes, parts with and
    without RGB frames, exact boxes or oracle boxes, parts labelled by different oracles, a
    ``gap_us`` below 1 µs, or no ``gap_us`` when the previous part has fewer than two frames.
    """
    parts = list(sequences)
    if not parts:
        raise ValueError("concatenate_sequences needs at least one sequence")
    for k, part in enumerate(parts):
        if not isinstance(part, Sequence):
            raise TypeError(f"concatenate_sequences: part {k} is a {type(part).__name__}, not a Sequence")
    names = [part.name for part in parts]

    def listing(values) -> str:
        return ", ".join(f"{n!r} {v}" for n, v in zip(names, values))

    sensors = [part.sensor_size for part in parts]
    if len(set(sensors)) > 1:
        raise ValueError(
            "cannot concatenate sequences with different sensor sizes: "
            + listing(f"{s.width}x{s.height}" for s in sensors)
        )
    for what, has in (
        ("RGB frames", [part.frames is not None for part in parts]),
        ("exact boxes", [part.boxes is not None for part in parts]),
        ("oracle boxes", [part.oracle_boxes is not None for part in parts]),
    ):
        if len(set(has)) > 1:
            raise ValueError(
                f"cannot concatenate sequences of which some have {what} and some do not: "
                + listing("has them" if h else "has none" for h in has)
            )
    oracles = [(part.metadata.get("oracle") or {}).get("identity") for part in parts]
    if any(o != oracles[0] for o in oracles):
        raise ValueError(
            "cannot concatenate sequences labelled by different oracles: "
            + listing(o.get("oracle", o) if isinstance(o, dict) else o for o in oracles)
        )
    if gap_us is not None and (isinstance(gap_us, bool) or not isinstance(gap_us, (int, np.integer)) or gap_us < 1):
        raise ValueError(f"gap_us must be None or an integer >= 1 (µs), got {gap_us!r}")

    def span(part: Sequence) -> tuple[int, int]:
        times = []
        if part.n_frames:
            times += [int(part.frame_times[0]), int(part.frame_times[-1])]
        if part.events.size:
            times += [int(part.events["t"][0]), int(part.events["t"][-1])]
        return (min(times), max(times)) if times else (0, 0)

    shifts, gaps = [], []
    end = None
    for k, part in enumerate(parts):
        start, stop = span(part)
        if end is None:
            shift = 0
        else:
            gap = gap_us
            if gap is None:
                previous = parts[k - 1]
                if previous.n_frames < 2:
                    raise ValueError(
                        f"concatenate_sequences: part {names[k - 1]!r} has {previous.n_frames} frame(s), no frame "
                        "period to leave between it and the next part: give gap_us"
                    )
                gap = max(int(np.median(np.diff(previous.frame_times))), 1)
            gaps.append(int(gap))
            shift = end + int(gap) - start
        shifts.append(shift)
        end = stop + shift

    events = np.empty(sum(part.events.size for part in parts), dtype=EVENT_DTYPE)
    at = 0
    for part, shift in zip(parts, shifts):
        events[at : at + part.events.size] = part.events
        if shift:
            events["t"][at : at + part.events.size] += shift
        at += part.events.size
    frame_times = np.concatenate([part.frame_times + shift for part, shift in zip(parts, shifts)])

    frames = None
    maps = [part.frame_to_sensor.copy() for part in parts]
    if parts[0].frames is not None:
        height, width = parts[0].frames.shape[1:3]
        frames = np.empty((frame_times.size, height, width, 3), dtype=np.uint8)
        at = 0
        for k, part in enumerate(parts):
            h, w = part.frames.shape[1:3]
            if (h, w) == (height, width):
                frames[at : at + part.n_frames] = part.frames
            else:
                cv2 = require("cv2", "joining sequences with frames of other sizes (snn_cl.data.concatenate_sequences)")
                for i, frame in enumerate(part.frames):
                    frames[at + i] = cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA)
                # frame pixel u of the resized frame is u * w / width of the part's own frame
                maps[k][:, :, 0] *= w / width
                maps[k][:, :, 1] *= h / height
            at += part.n_frames

    def joined(boxes_of):
        return None if boxes_of(parts[0]) is None else [b for part in parts for b in boxes_of(part)]

    metadata = {
        "builder": "concatenation",
        "parts": [
            {
                "name": part.name,
                "content_digest": part.content_digest(),
                "time_shift_us": shift,
                "n_frames": part.n_frames,
                "n_events": int(part.events.size),
                "frame_shape": None if part.frames is None else list(part.frames.shape[1:]),
                "metadata": part.metadata,
            }
            for part, shift in zip(parts, shifts)
        ],
        "gaps_us": gaps,
        "notes": "the parts played one after another; each part's events, frames and labels are its own, "
        "shifted by time_shift_us (frames resized to the first part's frame size, frame_to_sensor adjusted)",
    }
    if oracles[0] is not None:
        # each part's own labelling record (cache key, input) stays in its metadata
        times = [part.metadata["oracle"].get("ms_per_frame") for part in parts]
        metadata["oracle"] = {"identity": oracles[0]}
        if all(isinstance(t, (int, float)) for t in times):
            metadata["oracle"]["ms_per_frame"] = float(np.mean(times))  # a wall-clock figure
    return Sequence(
        events,
        sensors[0],
        frames,
        frame_times,
        joined(lambda part: part.boxes),
        np.concatenate(maps),
        metadata,
        name if name is not None else "+".join(names),
        joined(lambda part: part.oracle_boxes),
    )
