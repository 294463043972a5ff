"""Labelling: run a person oracle over a sequence's RGB frames (or a video), with a cache.

The paper supervises the learner on line with a detector run on the RGB frames recorded beside
the DVS data (section ``wherethresh``); its test-sequence ground truth is the same detector
(section ``expres``).  :func:`label_sequence` runs a :class:`~snn_cl.labels.PersonOracle` on every
RGB frame of a :class:`~snn_cl.data.Sequence`, maps the boxes from frame pixels to sensor pixels
(``Sequence.frame_boxes_to_sensor``), clips them to the sensor and returns a new sequence with
``oracle_boxes`` and ``metadata["oracle"]``.  Every oracle is asked the same:
``oracle.boxes_for(sequence, k)`` (:class:`~snn_cl.labels.PersonOracle`: by default its detector on
frame ``k``; the ground-truth oracle reads the sequence's exact boxes).

Cache: the oracle's raw outputs (frame pixels, before mapping) are stored per (sequence, oracle)
as one npz ``<cache>/labels/<name>-<key[:16]>.npz``, written atomically, with

    key = sha256(canonical JSON of {sequence identity, oracle.identity(), LABEL_CODE_VERSION})

where the sequence identity is its ``build_hash`` with the sha256 of its frame times (a slice of
a built sequence is another input) when the sequence came from a builder's cache, else the sha256
of its frames' bytes and frame times, with what the oracle reads beyond them
(:meth:`~snn_cl.labels.PersonOracle.input_identity`: the ground-truth oracle's exact boxes' sha256).  A rerun with the same key never runs the oracle; a changed oracle parameter or
weights checksum is another key.

Command line (``snn-cl label``, :mod:`snn_cl.cli.label`)::

    snn-cl label vtest-drone:K | SEQUENCE_FOLDER | VIDEO --oracle NAME [--tile [C R]] [--out PATH]
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from snn_cl._atomic import atomic_path
from snn_cl._optional import require

from .base import PersonOracle, check_boxes, empty_boxes
from .base import arrays_sha256 as _sha256

log = logging.getLogger(__name__)

__all__ = [
    "LABEL_CODE_VERSION",
    "VideoLabels",
    "default_label_cache_dir",
    "label_cache_key",
    "label_sequence",
    "label_sequence_with_cache_file",
    "label_video",
    "resolve_oracle",
    "sequence_identity",
]

#: Version of the labelling code: part of every label cache key; bump it whenever the same oracle
#: on the same frames would give other stored outputs.
LABEL_CODE_VERSION = "snn_cl.labels.labelling-1"


def default_label_cache_dir() -> Path:
    """``snn_cl.assets.cache_dir() / "labels"`` (``$SNN_CL_CACHE/labels``, ...): beside the sequences."""
    from snn_cl.assets import cache_dir

    return Path(cache_dir()) / "labels"


def resolve_oracle(oracle, **params) -> PersonOracle | None:
    """``"default"`` -> :func:`snn_cl.labels.registry.default_oracle` (with ``params``: the default
    oracle's name through ``make_oracle``), another name -> ``make_oracle(name, **params)``, a
    :class:`PersonOracle` as it is, ``None`` -> ``None``."""
    if oracle is None or isinstance(oracle, PersonOracle):
        if params:
            raise ValueError(f"oracle parameters {sorted(params)} need an oracle name, got {oracle!r}")
        return oracle
    if not isinstance(oracle, str):
        raise TypeError(f"oracle must be a name, a PersonOracle or None, got {type(oracle).__name__}")
    from .registry import DEFAULT_ORACLE, default_oracle, make_oracle

    if oracle == "default":
        return make_oracle(DEFAULT_ORACLE, **params) if params else default_oracle()
    return make_oracle(oracle, **params)


def sequence_identity(sequence, oracle: PersonOracle | None = None) -> dict:
    """What the oracle's outputs on ``sequence`` depend on (see the module docstring)."""
    build_hash = sequence.metadata.get("build_hash")
    if build_hash:
        identity = {"build_hash": build_hash, "frame_times_sha256": _sha256(sequence.frame_times)}
    else:
        frames = np.zeros((0,), np.uint8) if sequence.frames is None else sequence.frames
        identity = {"frames_sha256": _sha256(frames, sequence.frame_times)}
    if oracle is not None:
        identity.update(oracle.input_identity(sequence))
    return identity


def label_cache_key(sequence, oracle: PersonOracle) -> str:
    """sha256 (hex) of the canonical JSON of the sequence identity, oracle identity and code version."""
    from snn_cl.data.sequence import canonical_json

    text = canonical_json(
        {
            "sequence": sequence_identity(sequence, oracle),
            "oracle": oracle.identity(),
            "code_version": LABEL_CODE_VERSION,
        }
    )
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def _check_oracle(oracle) -> PersonOracle:
    if not isinstance(oracle, PersonOracle):
        raise TypeError(
            f"oracle must be a snn_cl.labels.PersonOracle, got {type(oracle).__name__} "
            "(snn_cl.labels.registry.make_oracle(name) makes one)"
        )
    return oracle


def _run_oracle(sequence, oracle: PersonOracle, progress: bool) -> tuple[list, float]:
    """Frame-pixel boxes ``[k, 5]`` per frame, and the oracle's mean ms per frame."""
    from tqdm.auto import tqdm

    boxes = []
    spent = 0.0
    bar = tqdm(
        range(sequence.n_frames), disable=not progress, unit="frame", desc=f"labelling {sequence.name} ({oracle.name})"
    )
    for k in bar:
        start = time.perf_counter()
        found = oracle.boxes_for(sequence, k)
        spent += time.perf_counter() - start
        boxes.append(check_boxes(found, f"{oracle.name} boxes of frame {k}"))
        bar.set_postfix(people=len(boxes[-1]), refresh=False)
    return boxes, 1e3 * spent / max(sequence.n_frames, 1)


def _cache_file(cache_dir: Path, sequence, key: str) -> Path:
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", sequence.name).strip("._") or "sequence"
    return cache_dir / f"{stem}-{key[:16]}.npz"


def _damaged(path: Path, why: str) -> None:
    log.warning(f"labels: the cached boxes {path} are damaged ({why}): labelling again")


def _read_cache(path: Path, key: str, n_frames: int):
    """``(frame boxes, ms per frame)`` from a cache entry with this exact key, else ``None``."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["key"]) != key:
                return None
            counts, flat, ms = data["counts"], data["boxes"], float(data["ms_per_frame"])
    except Exception as exc:  # a damaged or foreign file: recomputed and replaced
        _damaged(path, f"{type(exc).__name__}: {str(exc)[:100]}")
        return None
    if counts.shape != (n_frames,) or int(counts.sum()) != flat.shape[0] or flat.shape[1:] != (5,):
        _damaged(path, "its boxes do not fit the sequence's frames")
        return None
    return (np.split(flat, np.cumsum(counts)[:-1]) if n_frames else []), ms


def _write_npz(path: Path, **arrays) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "xb") as handle:
        np.savez(handle, **arrays)


def _flat(boxes: list) -> tuple[np.ndarray, np.ndarray]:
    counts = np.array([len(b) for b in boxes], dtype=np.int64)
    return counts, (np.concatenate(boxes) if counts.sum() else empty_boxes())


def _to_sensor(sequence, frame_boxes: np.ndarray, k: int) -> np.ndarray:
    """Frame-pixel boxes of frame ``k`` -> sensor pixels, clipped to the sensor; boxes left
    without area (wholly outside it) are dropped; the score column is kept."""
    if len(frame_boxes) == 0:
        return empty_boxes()
    mapped = sequence.frame_boxes_to_sensor(frame_boxes[:, :4], k)
    width, height = sequence.sensor_size.width, sequence.sensor_size.height
    mapped[:, [0, 2]] = np.clip(mapped[:, [0, 2]], 0.0, width)
    mapped[:, [1, 3]] = np.clip(mapped[:, [1, 3]], 0.0, height)
    keep = (mapped[:, 2] > mapped[:, 0]) & (mapped[:, 3] > mapped[:, 1])
    return np.column_stack([mapped[keep], frame_boxes[keep, 4]])


def label_sequence_with_cache_file(sequence, oracle, cache_dir=None, progress: bool = True, refresh: bool = False):
    """:func:`label_sequence`, also returning the cache file and whether the boxes were read from it:
    ``(labelled sequence, cache file, from_cache)`` (what ``snn-cl label`` reports)."""
    from snn_cl.data.sequence import Sequence, canonical_json

    if not isinstance(sequence, Sequence):
        raise TypeError(f"sequence must be a snn_cl.data.Sequence, got {type(sequence).__name__}")
    oracle = _check_oracle(oracle)
    oracle.check_sequence(sequence)  # what the oracle reads is there, before any work
    key = label_cache_key(sequence, oracle)
    path = _cache_file(Path(cache_dir) if cache_dir is not None else default_label_cache_dir(), sequence, key)
    cached = None if refresh else _read_cache(path, key, sequence.n_frames)
    if cached is None:
        frame_boxes, ms_per_frame = _run_oracle(sequence, oracle, progress)
        counts, flat = _flat(frame_boxes)
        _write_npz(
            path,
            key=np.array(key),
            counts=counts,
            boxes=flat,
            ms_per_frame=np.array(ms_per_frame),
            oracle=np.array(canonical_json(oracle.identity())),
        )
    else:
        frame_boxes, ms_per_frame = cached
    sensor_boxes = [_to_sensor(sequence, b, k) for k, b in enumerate(frame_boxes)]
    metadata = dict(sequence.metadata)
    metadata["oracle"] = {
        "identity": oracle.identity(),
        "input": oracle.reads,
        "coordinates": "sensor pixels, clipped to the sensor; boxes without area after clipping dropped",
        "cache_key": key,
        "code_version": LABEL_CODE_VERSION,
        # measured when the boxes were computed (a cached rerun reports the same figure)
        "ms_per_frame": ms_per_frame,
    }
    return replace(sequence, oracle_boxes=sensor_boxes, metadata=metadata), path, cached is not None


def label_sequence(sequence, oracle: PersonOracle, cache_dir=None, progress: bool = True, refresh: bool = False):
    """``sequence`` with ``oracle_boxes`` from ``oracle`` (paper sec. ``wherethresh``), cached.

    Args:
        sequence: a :class:`~snn_cl.data.Sequence` holding what the oracle reads (RGB frames; the
            exact boxes for the ground-truth oracle: :meth:`~snn_cl.labels.PersonOracle.check_sequence`).
        oracle: a :class:`~snn_cl.labels.PersonOracle`.
        cache_dir: folder of the label cache; default :func:`default_label_cache_dir`.
        progress: a tqdm bar over the frames, showing the people found in each.
        refresh: run the oracle even when the cache holds its outputs (and replace them).

    Returns a new sequence (arrays shared with ``sequence``): ``oracle_boxes`` has one float64
    ``[k, 5]`` array (x1, y1, x2, y2, score) per frame in sensor pixels, clipped to the sensor;
    ``metadata["oracle"]`` holds the oracle's ``identity()``, the cache key, the label code
    version and the oracle's mean ms per frame measured when the boxes were computed.
    """
    return label_sequence_with_cache_file(sequence, oracle, cache_dir, progress, refresh)[0]


# ----------------------------------------------------------------------------------- plain videos
@dataclass
class VideoLabels:
    """The oracle's boxes on a video: one float64 ``[k, 5]`` array (x1, y1, x2, y2, score; frame
    pixels) per frame read, the frames' source indices and times (µs), the oracle's identity and
    mean ms per frame."""

    video: str
    boxes: list
    frame_indices: np.ndarray
    frame_times_us: np.ndarray
    oracle: dict
    ms_per_frame: float


def _video_frames(path: Path, start: int, stop: int | None):
    """``(index, time µs, RGB frame)`` of frames ``start .. stop - 1`` (sequential decode)."""
    cv2 = require("cv2", "labelling a video (snn_cl.labels.labelling)")

    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise ValueError(f"{path}: OpenCV cannot open this file as a video")
    try:
        fps = capture.get(cv2.CAP_PROP_FPS)
        index = 0
        while stop is None or index < stop:
            ok, bgr = capture.read()
            if not ok:
                break
            if index >= start:
                t_us = round(index * 1e6 / fps) if fps > 0 else round(capture.get(cv2.CAP_PROP_POS_MSEC) * 1e3)
                yield index, int(t_us), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            index += 1
    finally:
        capture.release()


#: the file kinds :func:`label_video` writes its boxes to
VIDEO_OUTPUTS = (".npz", ".json")


def label_video(path, oracle: PersonOracle, out=None, progress: bool = True, frame_range=None) -> VideoLabels:
    """Run ``oracle`` on every frame of a video file (or the frames ``frame_range = (start, stop)``).

    Boxes stay in frame pixels.  With ``out`` (``.npz`` or ``.json``), they are written there
    atomically: the npz holds ``boxes`` (stacked ``[N, 5]``), ``counts`` (boxes per frame),
    ``frame_indices``, ``frame_times_us``, ``oracle`` (identity, JSON text), ``ms_per_frame``;
    the JSON holds ``video``, ``oracle``, ``ms_per_frame`` and ``frames`` (one
    ``{"index", "t_us", "boxes"}`` per frame).  Nothing is cached.
    """
    from tqdm.auto import tqdm

    from snn_cl.data.sequence import canonical_json

    oracle = _check_oracle(oracle)
    if oracle.reads != "frames":  # a video is frames only
        raise ValueError(f"the oracle {oracle.name!r} reads boxes from a sequence, not from video frames")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such video file")
    if out is not None and Path(out).suffix.lower() not in VIDEO_OUTPUTS:
        raise ValueError(f"{out}: the output must be a .npz or .json file, got suffix {Path(out).suffix!r}")
    start, stop = (0, None) if frame_range is None else (int(frame_range[0]), int(frame_range[1]))
    if start < 0 or (stop is not None and stop <= start):
        raise ValueError(f"frame_range must be (start, stop) with 0 <= start < stop, got {frame_range!r}")
    boxes, indices, times = [], [], []
    spent = 0.0
    bar = tqdm(
        _video_frames(path, start, stop),
        disable=not progress,
        unit="frame",
        total=None if stop is None else stop - start,
        desc=f"labelling {path.name} ({oracle.name})",
    )
    for index, t_us, rgb in bar:
        began = time.perf_counter()
        boxes.append(oracle.detect(rgb))
        spent += time.perf_counter() - began
        indices.append(index)
        times.append(t_us)
        bar.set_postfix(people=len(boxes[-1]), refresh=False)
    if not boxes:
        raise ValueError(f"{path}: no frames read (frame_range {frame_range!r})")
    labels = VideoLabels(
        str(path),
        boxes,
        np.array(indices, np.int64),
        np.array(times, np.int64),
        json.loads(canonical_json(oracle.identity())),
        1e3 * spent / len(boxes),
    )
    if out is not None:
        _write_video_labels(Path(out), labels)
    return labels


def _write_video_labels(out: Path, labels: VideoLabels) -> None:
    if out.suffix.lower() == ".npz":
        counts, flat = _flat(labels.boxes)
        _write_npz(
            out,
            boxes=flat,
            counts=counts,
            frame_indices=labels.frame_indices,
            frame_times_us=labels.frame_times_us,
            oracle=np.array(json.dumps(labels.oracle, sort_keys=True)),
            ms_per_frame=np.array(labels.ms_per_frame),
            video=np.array(labels.video),
        )
        return
    document = {
        "video": labels.video,
        "coordinates": "frame pixels: x1, y1, x2, y2, score",
        "oracle": labels.oracle,
        "ms_per_frame": labels.ms_per_frame,
        # Python's float repr round-trips exactly
        "frames": [
            {"index": int(i), "t_us": int(t), "boxes": b.tolist()}
            for i, t, b in zip(labels.frame_indices, labels.frame_times_us, labels.boxes)
        ],
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp, open(tmp, "x") as handle:
        json.dump(document, handle, indent=1)
