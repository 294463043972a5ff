"""The ground-truth oracle: the exact person boxes a synthetic :class:`~snn_cl.data.Sequence` carries.

Synthetic scenes know where their person is (``sequence.boxes[k]``, float64 ``[k, 4]`` in *sensor*
pixels).  Used as the oracle, these boxes make label noise zero, which separates what the learner
can do from what a detector's mistakes cost it.  It implements the oracles' contract,
:meth:`~snn_cl.labels.PersonOracle.boxes_for` (what :func:`snn_cl.labels.label_sequence` asks every
oracle), on the sequence's boxes: it reads the sequence, not its frames (``reads = "sequence"``),
so it cannot label a bare frame or a video (:meth:`detect` says so).  Boxes are mapped into the frame's pixels with
``Sequence.sensor_boxes_to_frame`` (like every oracle's output) and scored 1; they are not clipped:
they are exact, and the labelling clips them to the sensor anyway.
"""

from __future__ import annotations

import numpy as np

from .base import PersonOracle, empty_boxes

__all__ = ["GroundTruthOracle"]


class GroundTruthOracle(PersonOracle):
    """Person boxes read from a sequence's exact ground truth (synthetic data), score 1."""

    name = "ground-truth"
    reads = "sequence"

    def detect(self, frame) -> np.ndarray:
        raise NotImplementedError(
            "GroundTruthOracle cannot label a bare frame: it reads the exact boxes of a synthetic Sequence. "
            "Call boxes_for(sequence, frame_index) (snn_cl.labels.label_sequence does), or choose a detector "
            "oracle (make_oracle('yolov3-tiny'))"
        )

    def check_sequence(self, sequence) -> None:
        """A sequence without exact boxes is refused, naming it."""
        if sequence.boxes is None:
            raise ValueError(
                f"GroundTruthOracle: sequence {sequence.name!r} has no exact boxes (Sequence.boxes is "
                "None; only synthetic sequences carry them): choose a detector oracle"
            )

    def boxes_for(self, sequence, frame_index: int) -> np.ndarray:
        """Boxes ``[k, 5]`` (x1, y1, x2, y2, 1.0) of frame ``frame_index`` of ``sequence``, in its pixels."""
        self.check_sequence(sequence)
        if (
            isinstance(frame_index, bool)
            or not isinstance(frame_index, (int, np.integer))
            or not (0 <= frame_index < sequence.n_frames)
        ):
            raise IndexError(
                f"GroundTruthOracle: frame_index must be an int in [0, {sequence.n_frames}), got {frame_index!r}"
            )
        sensor_boxes = sequence.boxes[frame_index]
        if len(sensor_boxes) == 0:
            return empty_boxes()
        boxes = sequence.sensor_boxes_to_frame(sensor_boxes, int(frame_index))
        return np.column_stack([boxes, np.ones(len(boxes))])

    def config(self) -> dict:
        return {}
