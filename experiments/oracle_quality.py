"""Oracle quality on real frames: recall and precision against a hand-made reference (issue 7).

The learner is only as good as the labels its oracle gives it (paper section ``wherethresh``), so
each person oracle of :mod:`snn_cl.labels` is measured against ``tests/data/vtest_person_centres.json``:
person centres marked by hand in 9 frames of ``vtest.avi`` spread over the clip (how they were
made: ``tests/data/README.md``).  Two views of each frame:

* **full**: the 768×576 source frame;
* **crop**: the frame the vtest-drone benchmark gives its oracle for that source frame, the crop
  window of the drone's trajectory resized to the sequence's ``rgb_size``
  (:func:`snn_cl.data.vtest_drone.build_vtest_drone_sequence`); the windows depend only on the
  trajectory seed and the source frame range, so they are recomputed here without emulating events.
  Reference centres are mapped into crop pixels and only those inside the crop count.

Scores (:func:`score_boxes`), summed over the frames of a view:

* recall = reference centres inside at least one box / reference centres;
* precision = boxes holding at least one reference centre / boxes.  A box that holds two centres
  counts once as a hit (it also finds both people for recall; such merged boxes are counted
  apart, ``merged``); two boxes on one person both count as hits (duplicates are not penalised:
  the label map is the union of the boxes, so a duplicate changes no label).

Command line (one OpenCV thread and one torch thread, so that the times compare)::

    python experiments/oracle_quality.py [--oracles yolov3-tiny ssdlite hog] [--tilings none 2x2 3x3]
                                         [--json out.json]

prints a Markdown table (docs/labels.md, "Oracle quality"): oracle, tiling, view, recall,
precision, the counts behind them, boxes per frame and ms per frame.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from snn_cl._atomic import write_json
from snn_cl.data.trajectory import crop_window, smooth_crop_trajectory
from snn_cl.data.vtest_drone import (
    SOURCE_SIZE,
    VTEST_DRONE_SEEDS,
    VTEST_DRONE_SPLITS,
    VtestDroneParams,
    _mean_window_size,
)

REFERENCE_PATH = Path(__file__).resolve().parents[1] / "tests" / "data" / "vtest_person_centres.json"


# ------------------------------------------------------------------------------ reference
@dataclass(frozen=True)
class ReferenceFrame:
    """The hand-marked person centres of one source frame: ``centres`` is ``[n, 2]`` (x, y), frame pixels."""

    frame: int
    centres: np.ndarray


def load_reference(path=REFERENCE_PATH) -> list[ReferenceFrame]:
    """The reference frames of ``path`` (a JSON file in the layout of ``tests/data/vtest_person_centres.json``)."""
    path = Path(path)
    doc = json.loads(path.read_text())
    width, height = doc.get("frame_size", SOURCE_SIZE)
    frames = doc.get("frames")
    if not isinstance(frames, list) or not frames:
        raise ValueError(f"{path}: expected a non-empty list 'frames', got {type(frames).__name__}")
    out = []
    for entry in frames:
        index = entry.get("frame")
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise ValueError(f"{path}: each frame needs an integer 'frame' >= 0, got {index!r}")
        centres = np.asarray(entry.get("centres", []), dtype=np.float64).reshape(-1, 2)
        outside = (centres[:, 0] < 0) | (centres[:, 0] >= width) | (centres[:, 1] < 0) | (centres[:, 1] >= height)
        if outside.any():
            raise ValueError(
                f"{path}: frame {index} has centres outside the {width}x{height} frame: {centres[outside].tolist()}"
            )
        out.append(ReferenceFrame(index, centres))
    indices = [r.frame for r in out]
    if len(set(indices)) != len(indices):
        raise ValueError(f"{path}: frame indices must be unique, got {indices}")
    return out


def read_frames(video, indices) -> dict[int, np.ndarray]:
    """RGB uint8 frames ``indices`` of ``video``, decoded sequentially (exact frame numbers, as the builder
    reads them)."""
    wanted = sorted({int(i) for i in indices})
    capture = cv2.VideoCapture(str(video))
    if not capture.isOpened():
        raise ValueError(f"{video}: OpenCV cannot open the video")
    frames = {}
    try:
        index = 0
        while index <= wanted[-1]:
            if index in wanted:
                ok, bgr = capture.read()
                if ok:
                    frames[index] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            else:
                ok = capture.grab()  # no colour conversion for the frames in between
            if not ok:
                raise ValueError(f"{video}: the video ended at frame {index}, frame {wanted[-1]} was asked for")
            index += 1
    finally:
        capture.release()
    return frames


def video_fps(video) -> float:
    """The frame rate the vtest-drone builder uses for ``video`` (10 when the container gives none)."""
    capture = cv2.VideoCapture(str(video))
    fps = capture.get(cv2.CAP_PROP_FPS) or 10.0
    capture.release()
    return fps


# ------------------------------------------------------------------------------ drone crops
def drone_crop_windows(frame_range, seed: int, params: VtestDroneParams | None = None, fps: float = 10.0):
    """The oracle frames' crop windows of a vtest-drone sequence, without building it.

    Reproduces :func:`snn_cl.data.vtest_drone.build_vtest_drone_sequence`: its trajectory over
    ``frame_range`` with ``seed``, sampled at the original frames' times.  Returns
    ``(windows, rgb_size)``: ``[n, 4]`` windows ``(x0, y0, w, h)`` in source pixels (the sequence's
    ``metadata["frame_windows_source_px"]``) and the ``(width, height)`` every crop is resized to.
    """
    params = VtestDroneParams() if params is None else params
    start, stop = (int(v) for v in frame_range)
    sensor = params.sensor_size
    frame_period_us = int(round(1e6 / fps))
    frame_times_s = np.arange(stop - start, dtype=np.int64) * frame_period_us * 1e-6
    trajectory = smooth_crop_trajectory(
        float(frame_times_s[-1]),
        SOURCE_SIZE,
        (sensor.width, sensor.height),
        pan_speed_px_s=params.pan_speed_px_s,
        zoom_range=params.zoom_range,
        speed_modulation=params.speed_modulation,
        seed=seed,
    )
    windows = trajectory.window_at(frame_times_s)
    rgb_size = (
        tuple(params.rgb_size) if params.rgb_size is not None else _mean_window_size(trajectory, frame_times_s, sensor)
    )
    return windows, rgb_size


def benchmark_crop_windows(indices, params: VtestDroneParams | None = None, fps: float = 10.0) -> dict:
    """``{source frame: (window, rgb_size)}`` of the three benchmark sequences for the source frames ``indices``."""
    out = {}
    for (start, stop), seed in zip(VTEST_DRONE_SPLITS, VTEST_DRONE_SEEDS):
        inside = [int(i) for i in indices if start <= int(i) < stop]
        if inside:
            windows, rgb_size = drone_crop_windows((start, stop), seed, params, fps)
            out.update({i: (windows[i - start], rgb_size) for i in inside})
    missing = sorted(set(int(i) for i in indices) - set(out))
    if missing:
        raise ValueError(f"source frames {missing} lie in no vtest-drone sequence {VTEST_DRONE_SPLITS}")
    return out


def centres_in_crop(centres: np.ndarray, window, rgb_size) -> np.ndarray:
    """Centres ``[n, 2]`` (source pixels) mapped into the crop's pixels, only those inside the crop."""
    x0, y0, w, h = (float(v) for v in window)
    out_w, out_h = rgb_size
    mapped = (np.asarray(centres, dtype=np.float64).reshape(-1, 2) - (x0, y0)) * (out_w / w, out_h / h)
    inside = (mapped[:, 0] >= 0) & (mapped[:, 0] < out_w) & (mapped[:, 1] >= 0) & (mapped[:, 1] < out_h)
    return mapped[inside]


# ------------------------------------------------------------------------------ scores
@dataclass(frozen=True)
class Counts:
    """Counts behind recall and precision (summed over frames with ``+``).

    Attributes:
        centres: reference centres; found: those inside at least one box.
        boxes: oracle boxes; hits: those holding at least one centre; merged: those holding two or more.
    """

    centres: int = 0
    found: int = 0
    boxes: int = 0
    hits: int = 0
    merged: int = 0

    def __add__(self, other: "Counts") -> "Counts":
        return Counts(*(a + b for a, b in zip(self.as_tuple(), other.as_tuple())))

    def as_tuple(self) -> tuple:
        return self.centres, self.found, self.boxes, self.hits, self.merged

    @property
    def recall(self) -> float:
        return self.found / self.centres if self.centres else float("nan")

    @property
    def precision(self) -> float:
        return self.hits / self.boxes if self.boxes else float("nan")


def score_boxes(boxes, centres) -> Counts:
    """Match oracle boxes ``[k, >=4]`` (x1, y1, x2, y2, ...) against reference centres ``[n, 2]``.

    A centre is inside a box when ``x1 <= x <= x2`` and ``y1 <= y <= y2`` (edges included: the
    reference is placed to about 3 px, far coarser than the half-open pixel convention).
    """
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.size == 0:
        boxes = boxes.reshape(0, 5)
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    if boxes.ndim != 2 or boxes.shape[1] < 4:
        raise ValueError(f"score_boxes: boxes must be [k, 4] or [k, 5] (x1, y1, x2, y2[, score]), got {boxes.shape}")
    x, y = centres[None, :, 0], centres[None, :, 1]
    inside = (boxes[:, 0:1] <= x) & (x <= boxes[:, 2:3]) & (boxes[:, 1:2] <= y) & (y <= boxes[:, 3:4])  # [k, n]
    held = inside.sum(axis=1)
    return Counts(
        centres=len(centres),
        found=int(inside.any(axis=0).sum()),
        boxes=len(boxes),
        hits=int((held >= 1).sum()),
        merged=int((held >= 2).sum()),
    )


# ------------------------------------------------------------------------------ evaluation
VIEWS = ("full", "crop")


def reference_views(reference, frames: dict, crop_windows: dict | None = None, antialias: bool = True) -> dict:
    """``{"full": [...], "crop": [...]}``, each a list of ``(source frame, RGB image, centres in its pixels)``.

    The crop of a source frame is rendered as the vtest-drone builder renders its oracle frame
    (:func:`~snn_cl.data.trajectory.crop_window` of the RGB frame, ``antialias`` as the build's).
    """
    views = {"full": [(r.frame, frames[r.frame], r.centres) for r in reference]}
    if crop_windows is not None:
        views["crop"] = []
        for r in reference:
            window, rgb_size = crop_windows[r.frame]
            image = crop_window(frames[r.frame], window, rgb_size, antialias=antialias)
            views["crop"].append((r.frame, image, centres_in_crop(r.centres, window, rgb_size)))
    return views


@dataclass(frozen=True)
class ViewScore:
    """One oracle on one view: the summed :class:`Counts`, frames seen and the oracle's wall time."""

    counts: Counts
    frames: int
    seconds: float

    @property
    def boxes_per_frame(self) -> float:
        return self.counts.boxes / self.frames

    @property
    def ms_per_frame(self) -> float:
        return 1e3 * self.seconds / self.frames


def score_oracle(oracle, views: dict) -> dict:
    """``{view: ViewScore}`` of ``oracle`` (``detect(rgb) -> [k, 5]``) on :func:`reference_views` output."""
    out = {}
    for view, items in views.items():
        counts, seconds = Counts(), 0.0
        for _, image, centres in items:
            start = time.perf_counter()
            boxes = oracle.detect(image)
            seconds += time.perf_counter() - start
            counts = counts + score_boxes(boxes, centres)
        out[view] = ViewScore(counts, len(items), seconds)
    return out


def parse_tiling(text: str):
    """``"none"`` -> ``None`` (untiled), ``"CxR"`` -> ``(C, R)``: the ``tile=`` argument of ``make_oracle``."""
    if text == "none":
        return None
    columns, sep, rows = text.partition("x")
    if not (sep and columns.isdigit() and rows.isdigit() and int(columns) >= 1 and int(rows) >= 1):
        raise argparse.ArgumentTypeError(f"a tiling is 'none' or COLUMNSxROWS (e.g. 3x3), got {text!r}")
    return int(columns), int(rows)


def _fmt(value: float) -> str:
    return "–" if value != value else f"{value:.2f}"  # NaN: no centres / no boxes in that view


def markdown_table(rows: list[dict]) -> str:
    lines = [
        "| oracle | tiling | view | recall | precision | found / centres | hits / boxes | merged | "
        "boxes per frame | ms per frame |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        c = row["score"].counts
        lines.append(
            f"| {row['oracle']} | {row['tiling']} | {row['view']} | {_fmt(c.recall)} | {_fmt(c.precision)} | "
            f"{c.found} / {c.centres} | {c.hits} / {c.boxes} | {c.merged} | "
            f"{row['score'].boxes_per_frame:.1f} | {row['score'].ms_per_frame:.0f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--oracles",
        nargs="+",
        default=["yolov3-tiny", "ssdlite", "hog"],
        help="names for snn_cl.labels.registry.make_oracle",
    )
    parser.add_argument(
        "--tilings",
        nargs="+",
        type=parse_tiling,
        default=[None, (2, 2), (3, 3)],
        help="'none' or COLUMNSxROWS (TiledOracle's other defaults: overlap 0.25, with the full frame)",
    )
    parser.add_argument("--reference", type=Path, default=REFERENCE_PATH)
    parser.add_argument("--json", type=Path, default=None, help="also write the counts to this JSON file")
    args = parser.parse_args(argv)

    import torch

    from snn_cl.assets import asset_path
    from snn_cl.labels.registry import make_oracle

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    video = asset_path("vtest.avi")
    reference = load_reference(args.reference)
    frames = read_frames(video, [r.frame for r in reference])
    params = VtestDroneParams()
    crops = benchmark_crop_windows([r.frame for r in reference], params, video_fps(video))
    views = reference_views(reference, frames, crops, antialias=params.antialias)
    rows = []
    for name in args.oracles:
        for tiling in args.tilings:
            oracle = make_oracle(name, tile=tiling)
            oracle.detect(views["full"][0][1])  # the first call loads the network: keep it out of the timing
            for view, score in score_oracle(oracle, views).items():
                label = "none" if tiling is None else f"{tiling[0]}x{tiling[1]}"
                rows.append({"oracle": name, "tiling": label, "view": view, "score": score})
                print(
                    f"{name:12s} {label:5s} {view:5s} recall {_fmt(score.counts.recall)} precision "
                    f"{_fmt(score.counts.precision)} {score.boxes_per_frame:.1f} boxes/frame "
                    f"{score.ms_per_frame:.0f} ms/frame",
                    file=sys.stderr,
                    flush=True,
                )
    print(
        f"Reference: {sum(len(c) for _, _, c in views['full'])} people in {len(reference)} frames "
        f"({', '.join(str(r.frame) for r in reference)}); {sum(len(c) for _, _, c in views['crop'])} of them "
        "inside the vtest-drone crops.\n"
    )
    print(markdown_table(rows))
    if args.json is not None:
        document = [
            {
                "oracle": r["oracle"],
                "tiling": r["tiling"],
                "view": r["view"],
                **dict(zip(("centres", "found", "boxes", "hits", "merged"), r["score"].counts.as_tuple())),
                "frames": r["score"].frames,
                "seconds": r["score"].seconds,
            }
            for r in rows
        ]
        args.json.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.json, document)
    return 0


if __name__ == "__main__":
    sys.exit(main())
