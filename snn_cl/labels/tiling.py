"""Tiling: run any oracle on overlapping tiles of the frame (each tile enlarged), boxes merged.

A detector resizes its input to a fixed network size (YOLOv3-tiny 608, SSDLite 300), so a person
60 px tall in a 768 x 576 frame is ~25 px tall at SSDLite's input: too small.  Run on a tile, the
same person fills several times more of the input (docs/labels.md: 3 x 3 tiles with overlap + NMS
with the full frame found ~4.5 people per vtest-drone frame where the whole crop gave half).

Geometry (:func:`tile_windows`): along an axis of ``L`` pixels with ``n`` tiles and overlap
fraction ``f``, a tile is ``t = L / (n - (n - 1) f)`` long and tile ``k`` starts at ``k t (1 - f)``;
both ends are rounded to whole pixels (the last ends at ``L``), so a tile is an exact crop and its
boxes map back by adding its origin.  ``upscale`` (default 1) additionally resizes each tile with
``cv2.resize`` before the inner oracle (for oracles without a fixed input size, e.g. HOG or a
torchvision model with ``min_size``); the boxes come back through the exact per-axis ratio.

Merging, in frame pixels, of the boxes of all tiles and (``full_frame=True``) of the whole frame:

1. **Cut boxes first.**  A person across a tile border is seen *cut* by both tiles: two partial
   boxes whose IoU with each other, or with the whole box from another view, can be anywhere
   around the NMS threshold, so NMS would keep one half, or two or three boxes, for one person.
   A tile box is marked *cut* when one of its sides lies within ``edge_margin`` pixels of a tile
   side that is inside the frame (not the frame's own border).  In descending score order, each
   remaining box absorbs the boxes that overlap it by ``intersection / smaller area >=
   merge_threshold`` where at least one of the two is cut: a whole box just swallows the cut
   views of its person (the whole view is the better box); a cut box is replaced by the union of
   its group, which reassembles a person from its halves.  Two whole boxes are never merged this
   way, so a box around a group cannot swallow the individual people found in the tiles.
2. **NMS** (``torchvision.ops.nms``, IoU > ``nms_threshold`` suppressed): a person seen whole in
   two overlapping tiles (or in a tile and the full frame) becomes one box, the higher-scored one.
"""

from __future__ import annotations

import numpy as np
import torch
from torchvision.ops import nms

from snn_cl._optional import require

from .base import PersonOracle, empty_boxes

cv2 = require("cv2", "snn_cl.labels.tiling")

__all__ = ["TiledOracle", "tile_windows"]


def _axis_windows(length: int, n: int, overlap: float) -> list[tuple[int, int]]:
    tile = length / (n - (n - 1) * overlap)
    step = tile * (1 - overlap)
    return [(round(k * step), length if k == n - 1 else min(length, round(k * step + tile))) for k in range(n)]


def tile_windows(width: int, height: int, grid=(3, 3), overlap: float = 0.25) -> list[tuple[int, int, int, int]]:
    """Tile windows ``(x0, y0, x1, y1)`` (pixel ranges ``[x0, x1) x [y0, y1)``), row by row.

    ``grid`` is ``(columns, rows)``; neighbouring tiles share the fraction ``overlap`` of a tile.
    """
    columns, rows = grid
    xs = _axis_windows(int(width), int(columns), float(overlap))
    ys = _axis_windows(int(height), int(rows), float(overlap))
    return [(x0, y0, x1, y1) for y0, y1 in ys for x0, x1 in xs]


def _intersection_over_smaller(box: np.ndarray, others: np.ndarray) -> np.ndarray:
    iw = (np.minimum(box[2], others[:, 2]) - np.maximum(box[0], others[:, 0])).clip(0)
    ih = (np.minimum(box[3], others[:, 3]) - np.maximum(box[1], others[:, 1])).clip(0)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (others[:, 2] - others[:, 0]) * (others[:, 3] - others[:, 1])
    return iw * ih / np.maximum(np.minimum(area, areas), 1e-12)


class TiledOracle(PersonOracle):
    """``inner`` run on overlapping tiles (and the full frame), boxes mapped back and merged.

    Args:
        inner: any :class:`PersonOracle` that labels frames (not the ground-truth oracle).
        grid: ``(columns, rows)`` of tiles (default (3, 3)).
        overlap: fraction of a tile shared with its neighbour, in [0, 1) (default 0.25).
        upscale: resize factor of each tile before ``inner`` (default 1: the inner oracle's own
            resize to its network input does the enlarging).
        full_frame: also run ``inner`` on the whole frame and merge its boxes (default True).
        nms_threshold: IoU of the NMS over all boxes (default 0.45).
        merge_threshold: intersection over the smaller box at which cut boxes merge (default 0.5).
        edge_margin: a tile box within this many frame pixels of an inner tile side is cut (default 4).
    """

    def __init__(
        self,
        inner: PersonOracle,
        grid=(3, 3),
        overlap: float = 0.25,
        upscale: float = 1.0,
        full_frame: bool = True,
        nms_threshold: float = 0.45,
        merge_threshold: float = 0.5,
        edge_margin: float = 4.0,
    ):
        if not isinstance(inner, PersonOracle):
            raise TypeError(f"TiledOracle: inner must be a PersonOracle, got {type(inner).__name__}")
        if inner.reads != "frames":
            raise ValueError(f"TiledOracle: {type(inner).__name__} reads a sequence, not frames; it cannot be tiled")
        grid = tuple(grid)
        if len(grid) != 2 or not all(
            isinstance(g, (int, np.integer)) and not isinstance(g, bool) and g >= 1 for g in grid
        ):
            raise ValueError(f"TiledOracle: grid must be (columns, rows) of ints >= 1, got {grid!r}")
        if not 0.0 <= float(overlap) < 1.0:
            raise ValueError(f"TiledOracle: overlap must be in [0, 1), got {overlap!r}")
        if not float(upscale) > 0:
            raise ValueError(f"TiledOracle: upscale must be > 0, got {upscale!r}")
        for what, value in (("nms_threshold", nms_threshold), ("merge_threshold", merge_threshold)):
            if not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"TiledOracle: {what} must be in [0, 1], got {value!r}")
        if not float(edge_margin) >= 0:
            raise ValueError(f"TiledOracle: edge_margin must be >= 0, got {edge_margin!r}")
        self.inner = inner
        self.name = f"tiled-{inner.name}"
        self.grid = (int(grid[0]), int(grid[1]))
        self.overlap = float(overlap)
        self.upscale = float(upscale)
        self.full_frame = bool(full_frame)
        self.nms_threshold = float(nms_threshold)
        self.merge_threshold = float(merge_threshold)
        self.edge_margin = float(edge_margin)

    def _tile_boxes(self, rgb: np.ndarray, window) -> tuple[np.ndarray, np.ndarray]:
        """The inner oracle's boxes on one tile, in frame pixels, and which of them are cut."""
        h, w = rgb.shape[:2]
        x0, y0, x1, y1 = window
        tile = rgb[y0:y1, x0:x1]
        fx = fy = 1.0
        if self.upscale != 1.0:
            size = (max(1, round((x1 - x0) * self.upscale)), max(1, round((y1 - y0) * self.upscale)))
            tile = cv2.resize(tile, size, interpolation=cv2.INTER_LINEAR)
            fx, fy = (x1 - x0) / size[0], (y1 - y0) / size[1]
        boxes = self.inner.detect(tile).copy()
        boxes[:, [0, 2]] = boxes[:, [0, 2]] * fx + x0
        boxes[:, [1, 3]] = boxes[:, [1, 3]] * fy + y0
        m = self.edge_margin
        cut = (
            ((x0 > 0) & (boxes[:, 0] <= x0 + m))
            | ((x1 < w) & (boxes[:, 2] >= x1 - m))
            | ((y0 > 0) & (boxes[:, 1] <= y0 + m))
            | ((y1 < h) & (boxes[:, 3] >= y1 - m))
        )
        return boxes, cut

    def _detect(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        views = [(self.inner.detect(rgb), None)] if self.full_frame else []
        views += [self._tile_boxes(rgb, window) for window in tile_windows(w, h, self.grid, self.overlap)]
        boxes = np.concatenate([b for b, _ in views])
        cut = np.concatenate([np.zeros(len(b), bool) if c is None else c for b, c in views])
        if not len(boxes):
            return empty_boxes()
        order = np.argsort(-boxes[:, 4], kind="stable")
        boxes, cut = boxes[order], cut[order]
        alive = np.ones(len(boxes), bool)
        merged = []
        for i in range(len(boxes)):
            if not alive[i]:
                continue
            group = alive & (cut[i] | cut) & (_intersection_over_smaller(boxes[i], boxes) >= self.merge_threshold)
            group[i] = True
            alive[group] = False
            box = boxes[i].copy()
            if cut[i]:
                box[:2] = boxes[group, :2].min(axis=0)
                box[2:4] = boxes[group, 2:4].max(axis=0)
            merged.append(box)
        merged = np.array(merged)
        # torchvision's NMS keeps every score (cv2.dnn.NMSBoxes drops scores <= its threshold >= 0)
        kept = nms(torch.from_numpy(merged[:, :4]), torch.from_numpy(merged[:, 4]), self.nms_threshold).numpy()
        return merged[kept]

    def weights_sha256(self) -> str | None:
        return self.inner.weights_sha256()

    def config(self) -> dict:
        return {
            "grid": list(self.grid),
            "overlap": self.overlap,
            "upscale": self.upscale,
            "full_frame": self.full_frame,
            "nms_threshold": self.nms_threshold,
            "merge_threshold": self.merge_threshold,
            "edge_margin": self.edge_margin,
            "inner": {"oracle": self.inner.name, "config": self.inner.config()},
        }
