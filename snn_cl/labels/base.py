"""The oracle interface: an RGB (or grey) frame in, person boxes ``(x1, y1, x2, y2, score)`` out.

The paper labels the DVS stream on line with a pre-trained detector run on the RGB frames recorded
beside it (section ``wherethresh``: YOLOv3).  Every detector here implements :class:`PersonOracle`:

* ``oracle(frame)`` / ``oracle.detect(frame)`` takes ``[h, w, 3]`` RGB uint8 (or ``[h, w]`` grey) and
  returns a float64 ``[k, 5]`` array of person boxes in that frame's **continuous pixel coordinates**
  (pixel ``(i, j)`` covers ``[i, i + 1) x [j, j + 1)``, the convention of :class:`snn_cl.data.Sequence`),
  sorted by descending score, after the oracle's confidence threshold and NMS.
* ``oracle.identity()`` is a JSON-able dict naming the oracle, its parameters and the sha256 of
  its weights: the key under which its outputs are cached (a changed threshold or weights file
  never reuses old boxes).
"""

from __future__ import annotations

import abc

import numpy as np

from snn_cl.boxes import check_scored_boxes, empty_scored_boxes

__all__ = ["PersonOracle", "as_rgb", "empty_boxes", "check_boxes"]


# the scored box form lives in snn_cl.boxes (shared with data and eval); these names are the
# oracles' own spelling of it and stay importable from here
empty_boxes = empty_scored_boxes
check_boxes = check_scored_boxes


def as_rgb(frame) -> np.ndarray:
    """A frame as RGB uint8 ``[h, w, 3]``: grey ``[h, w]`` (or ``[h, w, 1]``) is repeated to 3 channels."""
    f = np.asarray(frame)
    if f.ndim == 3 and f.shape[2] == 1:
        f = f[..., 0]
    if f.ndim == 2:
        f = np.repeat(f[..., None], 3, axis=2)
    if f.ndim != 3 or f.shape[2] != 3:
        raise ValueError(f"an oracle frame must be RGB [h, w, 3] or grey [h, w], got shape {f.shape}")
    if f.dtype != np.uint8:
        raise ValueError(f"an oracle frame must be uint8, got {f.dtype}")
    if f.shape[0] < 1 or f.shape[1] < 1:
        raise ValueError(f"an oracle frame must not be empty, got shape {f.shape}")
    return np.ascontiguousarray(f)


class PersonOracle(abc.ABC):
    """A person detector used as the on-line labeller (paper section ``wherethresh``).

    Subclasses implement :meth:`_detect` on an RGB uint8 frame and :meth:`config`.
    """

    #: short name, e.g. ``"yolov3-tiny"``
    name: str = "oracle"
    #: True for oracles that read a Sequence (``boxes_for(sequence, k)``) instead of a frame
    needs_sequence: bool = False

    def __call__(self, frame) -> np.ndarray:
        return self.detect(frame)

    def detect(self, frame) -> np.ndarray:
        """Person boxes ``[k, 5]`` (x1, y1, x2, y2, score), frame pixels, descending score."""
        boxes = check_boxes(self._detect(as_rgb(frame)), f"{self.name} output")
        return boxes[np.argsort(-boxes[:, 4], kind="stable")] if len(boxes) else boxes

    @abc.abstractmethod
    def _detect(self, rgb: np.ndarray) -> np.ndarray:
        """Boxes for one RGB uint8 frame."""

    @abc.abstractmethod
    def config(self) -> dict:
        """The JSON-able parameters that change the output (threshold, NMS, input size, tiling...)."""

    def weights_sha256(self) -> str | None:
        """sha256 of the weights file(s) (None for oracles without weights)."""
        return None

    def _file_sha256(self, path) -> str:
        """sha256 of one of this oracle's files, read once per oracle (the loaded network does not
        change if the file does)."""
        digests = self.__dict__.setdefault("_file_digests", {})
        key = str(path)
        if key not in digests:
            from snn_cl.assets import file_sha256

            digests[key] = file_sha256(path)
        return digests[key]

    def identity(self) -> dict:
        """The cache key of this oracle's outputs: name, parameters and weights checksum."""
        return {"oracle": self.name, "config": self.config(), "weights_sha256": self.weights_sha256()}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config()})"
