"""OpenCV's HOG + linear-SVM people detector (Dalal and Triggs) as a person oracle.

``cv2.HOGDescriptor`` with ``cv2.HOGDescriptor_getDefaultPeopleDetector()`` scans a 64 x 128 window
over an image pyramid (``detectMultiScale``).  Choices:

* **Upscaling** (``upscale``, default 1.5): the detector was trained on people about 96 px tall in
  its 128 px window and finds nobody much smaller; vtest's people are 60-100 px tall.  Measured on
  vtest frame 200 (7 people; win stride 8, scale 1.05, NMS 0.3, margin >= 0.3): at 1.0, 4 boxes on
  4 people (one around a pair); at 1.5, 7 boxes on 6 people and one false alarm (margin >= 0: two
  more false alarms, margins 0.07 and 0.05, hence the default 0.3).  The frame is resized by
  ``cv2.resize`` and the boxes mapped back by the exact per-axis ratio.
* **Grouping and NMS**: ``detectMultiScale``'s own rectangle grouping (``group_threshold``) is off
  by default (0) and the raw windows go through ``cv2.dnn.NMSBoxes`` at ``nms_threshold`` (IoU),
  so the score of a kept box is one window's SVM margin.
* **Scores** are SVM margins (``hit_threshold`` and above, not probabilities; typically 0-4).
* **Boxes fit the person** (``person_inset=True``): the training windows have a 16 px margin
  around the person on every side (16 of 64 px across, 16 of 128 px down), so each window is
  shrunk by those fractions; ``person_inset=False`` returns the windows themselves.

A window ``(x, y, w, h)`` covers pixels ``x .. x + w - 1``, i.e. the continuous box
``[x, x + w) x [y, y + h)``.
"""

from __future__ import annotations

import numpy as np

from snn_cl._optional import require

from .base import PersonOracle, empty_boxes

cv2 = require("cv2", "snn_cl.labels.hog")

__all__ = ["HOGOracle"]

# margin around the person in the 64 x 128 training window, as fractions of its width / height
_INSET_X = 16 / 64
_INSET_Y = 16 / 128


def _pair(name: str, value) -> tuple[int, int]:
    pair = tuple(int(v) for v in value)
    if len(pair) != 2 or min(pair) < 0:
        raise ValueError(f"HOGOracle: {name} must be a pair of non-negative ints, got {value!r}")
    return pair


class HOGOracle(PersonOracle):
    """Person boxes from OpenCV's default HOG people detector.

    Args:
        upscale: resize factor applied to the frame first (default 1.5; see the module docstring).
        win_stride: window stride in pixels of the (upscaled) frame (default (8, 8)).
        padding: ``detectMultiScale`` padding (default (8, 8)).
        scale: pyramid scale step (default 1.05).
        hit_threshold: SVM margin a window needs (default 0.3, >= 0).
        nms_threshold: IoU of the NMS over the windows (default 0.3).
        group_threshold: ``detectMultiScale``'s rectangle grouping (default 0: off).
        person_inset: shrink each window to the person inside it (default True).
    """

    name = "hog"

    def __init__(
        self,
        *,
        upscale: float = 1.5,
        win_stride=(8, 8),
        padding=(8, 8),
        scale: float = 1.05,
        hit_threshold: float = 0.3,
        nms_threshold: float = 0.3,
        group_threshold: int = 0,
        person_inset: bool = True,
    ):
        if not float(upscale) > 0:
            raise ValueError(f"HOGOracle: upscale must be > 0, got {upscale!r}")
        if not float(scale) > 1:
            raise ValueError(f"HOGOracle: scale (the pyramid step) must be > 1, got {scale!r}")
        if not float(hit_threshold) >= 0:
            raise ValueError(f"HOGOracle: hit_threshold must be >= 0 (an SVM margin), got {hit_threshold!r}")
        if not 0.0 <= float(nms_threshold) <= 1.0:
            raise ValueError(f"HOGOracle: nms_threshold must be in [0, 1], got {nms_threshold!r}")
        if isinstance(group_threshold, bool) or int(group_threshold) != group_threshold or group_threshold < 0:
            raise ValueError(f"HOGOracle: group_threshold must be an int >= 0, got {group_threshold!r}")
        self.upscale = float(upscale)
        self.win_stride = _pair("win_stride", win_stride)
        self.padding = _pair("padding", padding)
        self.scale = float(scale)
        self.hit_threshold = float(hit_threshold)
        self.nms_threshold = float(nms_threshold)
        self.group_threshold = int(group_threshold)
        self.person_inset = bool(person_inset)
        self.hog = cv2.HOGDescriptor()
        self.hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())

    def _detect(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        image = rgb
        if self.upscale != 1.0:
            size = (max(1, round(w * self.upscale)), max(1, round(h * self.upscale)))
            image = cv2.resize(rgb, size, interpolation=cv2.INTER_LINEAR)
        rects, margins = self.hog.detectMultiScale(
            image,
            hitThreshold=self.hit_threshold,
            winStride=self.win_stride,
            padding=self.padding,
            scale=self.scale,
            groupThreshold=self.group_threshold,
        )
        if len(rects) == 0:
            return empty_boxes()
        rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
        margins = np.asarray(margins, dtype=np.float64).reshape(-1)
        kept = np.asarray(
            cv2.dnn.NMSBoxes(rects.tolist(), margins.tolist(), 0.0, self.nms_threshold), dtype=np.int64
        ).reshape(-1)
        rects, margins = rects[kept], margins[kept]
        if self.person_inset:
            rects += np.column_stack(
                [
                    _INSET_X * rects[:, 2],
                    _INSET_Y * rects[:, 3],
                    -2 * _INSET_X * rects[:, 2],
                    -2 * _INSET_Y * rects[:, 3],
                ]
            )
        sx, sy = image.shape[1] / w, image.shape[0] / h
        x1, y1 = rects[:, 0] / sx, rects[:, 1] / sy
        x2, y2 = (rects[:, 0] + rects[:, 2]) / sx, (rects[:, 1] + rects[:, 3]) / sy
        out = np.column_stack([x1.clip(0, w), y1.clip(0, h), x2.clip(0, w), y2.clip(0, h), margins])
        return out[(out[:, 2] > out[:, 0]) & (out[:, 3] > out[:, 1])]

    def config(self) -> dict:
        return {
            "upscale": self.upscale,
            "win_stride": list(self.win_stride),
            "padding": list(self.padding),
            "scale": self.scale,
            "hit_threshold": self.hit_threshold,
            "nms_threshold": self.nms_threshold,
            "group_threshold": self.group_threshold,
            "person_inset": self.person_inset,
        }
