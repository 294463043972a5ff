"""Previews of a :class:`~snn_cl.data.Sequence` for a person to look at.

* :func:`event_frame`: events of a time window as an RGB image, ON events red, OFF events
  blue (a pixel with both: the majority's colour, ties white) on a dark background.
* :func:`render_strip`: an image strip (PNG), one column per chosen RGB frame: the event frame
  of the window before that frame's time on top, the RGB frame (resized to the sensor width)
  below, ground-truth boxes drawn in green and oracle boxes in yellow with their score on both,
  the time written on top.
* :func:`render_video`: the event frames and the latest RGB frame side by side as a video
  (``.mp4`` with OpenCV's ``mp4v`` writer, or ``.gif`` with Pillow).

Command line (:mod:`snn_cl.cli.preview`)::

    snn-cl preview PATH_OR_NAME --out preview.png [--video preview.mp4]

``PATH_OR_NAME`` is a saved sequence folder, ``synthetic`` (a seeded synthetic scene; see
``--seed``, ``--people``, ``--duration``) or ``vtest-drone:K`` (K = 0, 1, 2; built, labelled by
``--oracle`` and cached if needed).  A missing folder or a bad name ends with a one-line error
and exit code 2.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from snn_cl._atomic import atomic_path, fresh_sibling
from snn_cl._optional import require
from snn_cl.events.types import SensorSize

from .sequence import Sequence

cv2 = require("cv2", "snn_cl.data.preview")

__all__ = [
    "ON_COLOUR",
    "OFF_COLOUR",
    "BACKGROUND",
    "BOX_COLOUR",
    "ORACLE_BOX_COLOUR",
    "event_frame",
    "render_strip",
    "render_video",
]

ON_COLOUR = (255, 70, 50)
OFF_COLOUR = (60, 140, 255)
BOTH_COLOUR = (255, 255, 255)
BACKGROUND = (24, 24, 24)
BOX_COLOUR = (40, 255, 80)  # exact ground-truth boxes
ORACLE_BOX_COLOUR = (255, 215, 0)  # the oracle's boxes: yellow, apart from the event colours and green


def event_frame(events: np.ndarray, sensor_size: SensorSize) -> np.ndarray:
    """RGB uint8 ``[H, W, 3]`` of the given events: ON red, OFF blue, ties white, else dark."""
    width, height = sensor_size.width, sensor_size.height
    index = events["y"].astype(np.int64) * width + events["x"].astype(np.int64)
    on = np.bincount(index[events["p"] == 1], minlength=width * height).reshape(height, width)
    off = np.bincount(index[events["p"] == 0], minlength=width * height).reshape(height, width)
    image = np.empty((height, width, 3), np.uint8)
    image[:] = BACKGROUND
    image[on > off] = ON_COLOUR
    image[off > on] = OFF_COLOUR
    image[(on == off) & (on > 0)] = BOTH_COLOUR
    return image


def _draw_boxes(
    image: np.ndarray,
    boxes,
    scale_x: float = 1.0,
    scale_y: float = 1.0,
    thickness: int = 1,
    colour=BOX_COLOUR,
    scores=None,
):
    """Rectangles around ``[k, 4]`` boxes (continuous pixel edges, scaled); ``scores`` written above them."""
    for i, (x1, y1, x2, y2) in enumerate(np.asarray(boxes, dtype=np.float64).reshape(-1, 4)):
        p1 = (int(round(x1 * scale_x)), int(round(y1 * scale_y)))
        p2 = (int(round(x2 * scale_x)) - 1, int(round(y2 * scale_y)) - 1)
        cv2.rectangle(image, p1, p2, colour, thickness)
        if scores is not None:
            text = f"{scores[i]:.2f}"
            (text_width, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.3, 1)
            # above the box, inside its top edge when there is no room above; shifted left at the right border
            origin = (max(min(p1[0] + 1, image.shape[1] - text_width - 1), 0), p1[1] - 2 if p1[1] >= 10 else p1[1] + 9)
            cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.3, colour, 1, cv2.LINE_AA)
    return image


def _draw_sequence_boxes(image: np.ndarray, sequence: Sequence, k: int, to_panel=None, thickness: int = 1):
    """Frame ``k``'s ground-truth (green) and oracle boxes (yellow, with scores) on an image;
    ``to_panel(boxes)`` maps sensor-pixel boxes to the image (default: the image is the sensor)."""
    to_panel = (lambda b: b) if to_panel is None else to_panel
    if sequence.boxes is not None and len(sequence.boxes[k]):
        _draw_boxes(image, to_panel(sequence.boxes[k]), thickness=thickness)
    if sequence.oracle_boxes is not None and len(sequence.oracle_boxes[k]):
        found = sequence.oracle_boxes[k]
        _draw_boxes(image, to_panel(found[:, :4]), thickness=thickness, colour=ORACLE_BOX_COLOUR, scores=found[:, 4])
    return image


def _rgb_panel(sequence: Sequence, k: int, width: int) -> np.ndarray:
    """RGB frame ``k`` resized to ``width`` (aspect kept), its boxes mapped from sensor pixels."""
    frame = sequence.frames[k]
    fh, fw = frame.shape[:2]
    height = int(round(fh * width / fw))
    panel = np.ascontiguousarray(cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA))
    scale = np.array([width / fw, height / fh, width / fw, height / fh])
    return _draw_sequence_boxes(panel, sequence, k, lambda b: sequence.sensor_boxes_to_frame(b, k) * scale, thickness=2)


def _default_window(sequence: Sequence) -> int:
    if sequence.n_frames >= 2:
        return int(min(np.median(np.diff(sequence.frame_times)), 50_000))
    return 50_000


def _label(image: np.ndarray, text: str):
    cv2.putText(image, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)


def _write_image_atomic(path: Path, image_rgb: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(path.suffix or ".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"{path}: OpenCV cannot write images with suffix {path.suffix!r}")
    with atomic_path(path) as tmp, open(tmp, "xb") as f:
        f.write(buf.tobytes())
    return path


def strip_image(sequence: Sequence, n_columns: int = 6, window_us: int | None = None, frame_indices=None) -> np.ndarray:
    """The image :func:`render_strip` writes, as RGB uint8."""
    if sequence.frames is None or sequence.n_frames == 0:
        raise ValueError(f"sequence {sequence.name!r} has no RGB frames to preview")
    window_us = _default_window(sequence) if window_us is None else int(window_us)
    if window_us <= 0:
        raise ValueError(f"window_us must be a positive number of µs, got {window_us}")
    if frame_indices is None:
        n_columns = max(1, min(int(n_columns), sequence.n_frames))
        # skip frame 0 where possible: no events precede it
        first = 1 if sequence.n_frames > n_columns else 0
        frame_indices = np.unique(np.linspace(first, sequence.n_frames - 1, n_columns).round().astype(int))
    sensor = sequence.sensor_size
    columns = []
    for k in frame_indices:
        t = int(sequence.frame_times[k])
        top = _draw_sequence_boxes(event_frame(sequence.events_between(t - window_us, t), sensor), sequence, k)
        _label(top, f"#{k} t={t / 1e6:.2f}s ev {window_us / 1e3:.0f}ms")
        bottom = _rgb_panel(sequence, k, sensor.width)
        columns.append(np.vstack([top, np.full((3, sensor.width, 3), 255, np.uint8), bottom]))
    height = max(c.shape[0] for c in columns)
    gap = np.full((height, 4, 3), 255, np.uint8)
    padded = [np.pad(c, ((0, height - c.shape[0]), (0, 0), (0, 0)), constant_values=255) for c in columns]
    parts = []
    for c in padded:
        parts += [c, gap]
    return np.hstack(parts[:-1])


def render_strip(sequence: Sequence, out, n_columns: int = 6, window_us: int | None = None, frame_indices=None) -> Path:
    """Write an image strip of ``sequence`` to ``out`` (PNG; written atomically).

    Column ``k``: events in ``[t_k - window_us, t_k)`` (default: the frame period, at most
    50 ms) over the RGB frame ``k``; ground-truth boxes in green, oracle boxes in yellow with
    their score.
    """
    return _write_image_atomic(Path(out), strip_image(sequence, n_columns, window_us, frame_indices))


def render_video(
    sequence: Sequence,
    out,
    fps: float = 20.0,
    window_us: int | None = None,
    slowdown: float = 1.0,
    progress: bool = True,
) -> Path:
    """Write a video of ``sequence``: event frames (left) and the latest RGB frame (right).

    Each video frame shows the events of the last ``window_us`` (default ``1e6 / fps``) of
    sequence time; ``slowdown`` > 1 plays slower than real time.  ``.mp4`` (OpenCV ``mp4v``)
    or ``.gif`` (Pillow); written to a temporary file, then renamed.
    """
    from tqdm.auto import tqdm

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif", ".avi"):
        raise ValueError(f"{out}: video suffix must be .mp4, .avi or .gif, got {out.suffix!r}")
    step_us = int(round(1e6 / fps / slowdown))
    window_us = step_us if window_us is None else int(window_us)
    t0 = int(sequence.frame_times[0]) if sequence.n_frames else 0
    t1 = t0 + sequence.duration_us
    sensor = sequence.sensor_size
    frames = []
    times = range(t0 + step_us, t1 + 1, step_us)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = str(fresh_sibling(out, suffix))  # the writers pick the format from the suffix
    writer = None
    try:
        for t in tqdm(times, disable=not progress, desc=f"preview {sequence.name}", unit="frame"):
            left = event_frame(sequence.events_between(t - window_us, t), sensor)
            _label(left, f"t={t / 1e6:.2f}s")
            panels = [left]
            if sequence.frames is not None and sequence.n_frames:
                k = max(int(np.searchsorted(sequence.frame_times, t, "right")) - 1, 0)
                _draw_sequence_boxes(left, sequence, k)
                rgb = _rgb_panel(sequence, k, sensor.width)
                rgb = cv2.resize(rgb, (int(round(rgb.shape[1] * sensor.height / rgb.shape[0])), sensor.height))
                panels.append(rgb)
            image = np.hstack(panels)
            image = image[: image.shape[0] // 2 * 2, : image.shape[1] // 2 * 2]  # even sizes for codecs
            if suffix == ".gif":
                frames.append(image)
                continue
            if writer is None:
                fourcc = cv2.VideoWriter_fourcc(*("mp4v" if suffix == ".mp4" else "MJPG"))
                writer = cv2.VideoWriter(tmp, fourcc, float(fps), (image.shape[1], image.shape[0]))
                if not writer.isOpened():
                    raise RuntimeError(f"{out}: OpenCV could not open a video writer for {suffix}")
            writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        if writer is not None:
            writer.release()
            writer = None
        if suffix == ".gif":
            Image = require("PIL.Image", "GIF previews (snn_cl.data.preview)")

            if not frames:
                raise ValueError(f"sequence {sequence.name!r} is too short for a video at {fps} fps")
            images = [Image.fromarray(f) for f in frames]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        os.replace(tmp, out)
    finally:
        if writer is not None:
            writer.release()
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out
