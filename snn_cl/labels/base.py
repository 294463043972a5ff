"""The oracle interface: an RGB (or grey) frame in, person boxes ``(x1, y1, x2, y2, score)`` out.

The paper labels the DVS stream on line with a pre-trained detector run on the RGB frames recorded
beside it (section ``wherethresh``: YOLOv3).  Every detector here implements :class:`PersonOracle`:

* ``oracle.boxes_for(sequence, k)`` -- what the labelling (:func:`snn_cl.labels.label_sequence`)
  asks every oracle -- returns a float64 ``[k, 5]`` array of person boxes ``(x1, y1, x2, y2,
  score)`` of frame ``k`` of a :class:`snn_cl.data.Sequence`, in that frame's **continuous pixel
  coordinates** (pixel ``(i, j)`` covers ``[i, i + 1) x [j, j + 1)``, the convention of
  :class:`snn_cl.data.Sequence`), sorted by descending score, after the oracle's confidence
  threshold and NMS.  By default it is ``detect(sequence.frames[k])``: an oracle that reads frames
  implements only :meth:`~PersonOracle._detect`; one that reads something else of the sequence
  (the ground-truth oracle: its exact boxes) overrides :meth:`~PersonOracle.boxes_for`, sets
  ``reads = "sequence"`` and names what it reads in :meth:`~PersonOracle.input_identity`.
* ``oracle(frame)`` / ``oracle.detect(frame)`` takes ``[h, w, 3]`` RGB uint8 (or ``[h, w]`` grey) and
  returns the same boxes for a bare frame (a video's, :func:`snn_cl.labels.label_video`): an
  oracle that reads frames only (``reads == "frames"``).
* ``oracle.identity()`` is a JSON-able dict naming the oracle, its parameters and the sha256 of
  its weights: the key under which its outputs are cached (a changed threshold or weights file
  never reuses old boxes).
"""

from __future__ import annotations

import abc
import hashlib

import numpy as np

from snn_cl.boxes import check_scored_boxes, empty_scored_boxes

__all__ = ["PersonOracle", "as_rgb", "empty_boxes", "check_boxes"]


# the scored box form lives in snn_cl.boxes (shared with data and eval); these names are the
# oracles' own spelling of it and stay importable from here
empty_boxes = empty_scored_boxes
check_boxes = check_scored_boxes


def arrays_sha256(*arrays) -> str:
    """sha256 (hex) of arrays' dtypes, shapes and bytes, in order (a label cache key's parts)."""
    digest = hashlib.sha256()
    for array in arrays:
        array = np.ascontiguousarray(array)
        digest.update(f"{array.dtype.str}{array.shape}".encode("ascii"))
        digest.update(array.tobytes())
    return digest.hexdigest()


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

    Subclasses implement :meth:`config` and either :meth:`_detect` on an RGB uint8 frame (an oracle
    that reads frames: ``boxes_for`` runs it on the sequence's frame) or :meth:`boxes_for` with
    ``reads = "sequence"`` (an oracle that reads something else of the sequence).
    """

    #: short name, e.g. ``"yolov3-tiny"``
    name: str = "oracle"
    #: what the oracle reads of a sequence: ``"frames"`` (its RGB frames: the oracle can label a bare
    #: frame or a video too) or ``"sequence"`` (something else of it, e.g. its exact boxes)
    reads: str = "frames"

    @property
    def needs_sequence(self) -> bool:
        """Whether the oracle reads more of a sequence than its frames (``reads != "frames"``)."""
        return self.reads != "frames"

    def __call__(self, frame) -> np.ndarray:
        return self.detect(frame)

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("needs_sequence") is True:  # the earlier spelling of reads = "sequence"
            cls.reads = "sequence"

    def check_sequence(self, sequence) -> None:
        """Raise a ``ValueError`` naming the sequence when it lacks what this oracle reads (called
        once, before any frame is labelled): by default its RGB frames."""
        if self.reads == "frames" and sequence.frames is None:
            raise ValueError(
                f"sequence {sequence.name!r} has no RGB frames for the oracle {self.name!r} to label "
                "(frames=None); a sequence with exact boxes can use the ground-truth oracle"
            )

    def boxes_for(self, sequence, k: int) -> np.ndarray:
        """Person boxes ``[k, 5]`` of frame ``k`` of ``sequence``, in that frame's pixels, descending
        score: by default :meth:`detect` on ``sequence.frames[k]``."""
        return self.detect(sequence.frames[k])

    def input_identity(self, sequence) -> dict:
        """What this oracle's outputs on ``sequence`` depend on beyond its frames and frame times
        (part of the label cache key: :func:`snn_cl.labels.labelling.sequence_identity`): nothing for
        an oracle that reads frames; the sha256 of the exact boxes for one that reads the sequence
        (override to name what else it reads)."""
        if self.reads == "frames":
            return {}
        boxes = sequence.boxes
        return {"boxes_sha256": None if boxes is None else arrays_sha256(np.array([len(b) for b in boxes]), *boxes)}

    def detect(self, frame) -> np.ndarray:
        """Person boxes ``[k, 5]`` (x1, y1, x2, y2, score), frame pixels, descending score."""
        boxes = check_boxes(self._detect(as_rgb(frame)), f"{self.name} output")
        return boxes[np.argsort(-boxes[:, 4], kind="stable")] if len(boxes) else boxes

    def _detect(self, rgb: np.ndarray) -> np.ndarray:
        """Boxes for one RGB uint8 frame: what an oracle that reads frames implements (one that reads
        the sequence implements :meth:`boxes_for` instead)."""
        raise NotImplementedError(
            f"{type(self).__name__} labels no bare frame: implement _detect(rgb) for an oracle that reads "
            f"frames, or boxes_for(sequence, k) with reads = 'sequence' (it reads {self.reads!r})"
        )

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
