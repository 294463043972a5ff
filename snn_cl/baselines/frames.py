"""The CNN baselines' inputs: RGB frames and DVS frames of a sequence at the network's input size.

Both are made at the SNN's input (173 x 130 for vtest-drone: the sensor halved, as
:func:`snn_cl.learn.prepare_input` halves the events), so the boxes are the very boxes the SNN
learns from and is scored against, with no rescaling:

* **RGB** (the paper's "CNN-RGB"): each oracle frame warped into input pixels by its
  ``frame_to_sensor`` map (vtest-drone's frames are the drone's crop at the video's native
  resolution) times the downsampling scale;
* **DVS** (the paper's "CNN-DVS", after its ref. ``ali``: "DVS data averaged over time into frames
  at 30 FPS"): per-polarity event counts of the halved events in the 33.3-ms window ending at each
  frame (:func:`snn_cl.events.binning.event_count_frames`), two channels.

:class:`Normaliser` holds per-channel mean and standard deviation measured on the *training*
sequence's frames and applies them to every sequence (the test sequence is never looked at).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snn_cl._optional import require

__all__ = ["FrameSet", "Normaliser", "rgb_frames", "dvs_frames", "frame_set", "MODALITIES"]

MODALITIES = ("rgb", "dvs")
DVS_WINDOW_US = 33_333  # one frame at 30 FPS


@dataclass
class FrameSet:
    """Frames of one sequence for a CNN: ``images [F, C, H, W]`` float32, one ``[k, 4]`` box array
    per frame (input pixels), the frames' times (µs) and what they are (``"rgb"`` or ``"dvs"``)."""

    name: str
    modality: str
    images: np.ndarray
    boxes: list
    frame_times: np.ndarray

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """``(height, width)`` of the frames."""
        return int(self.images.shape[2]), int(self.images.shape[3])


@dataclass
class Normaliser:
    """Per-channel ``(x - mean) / std`` with statistics from the training frames only."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, images: np.ndarray) -> "Normaliser":
        mean = images.mean(axis=(0, 2, 3), dtype=np.float64)
        std = images.std(axis=(0, 2, 3), dtype=np.float64)
        return cls(mean.astype(np.float32), np.maximum(std, 1e-6).astype(np.float32))

    def __call__(self, images: np.ndarray) -> np.ndarray:
        return ((images - self.mean[None, :, None, None]) / self.std[None, :, None, None]).astype(np.float32)

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Normaliser":
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))


def _input_geometry(sequence, downsample: int):
    from snn_cl.events import downsample_events

    events, sensor = (
        downsample_events(sequence.events, sequence.sensor_size, downsample)
        if downsample > 1
        else (sequence.events, sequence.sensor_size)
    )
    scale = np.array([sensor.width / sequence.sensor_size.width, sensor.height / sequence.sensor_size.height])
    return events, sensor, scale


def _boxes(sequence, scale: np.ndarray, label_source: str) -> list:
    if label_source == "auto":
        label_source = "oracle" if getattr(sequence, "oracle_boxes", None) is not None else "ground_truth"
    return [np.asarray(b, np.float64).reshape(-1, 4) * np.tile(scale, 2) for b in sequence.label_boxes(label_source)]


def rgb_frames(sequence, *, downsample: int = 2, label_source: str = "auto") -> FrameSet:
    """The sequence's RGB frames warped to the network input (sensor / ``downsample``), in [0, 1]."""
    cv2 = require("cv2", "the CNN baseline's RGB frames (snn_cl.baselines.frames)")

    if sequence.frames is None:
        raise ValueError(f"sequence {sequence.name!r} has no RGB frames: the CNN-RGB baseline needs them")
    _, sensor, scale = _input_geometry(sequence, downsample)
    to_input = np.diag(scale)
    images = np.empty((sequence.n_frames, 3, sensor.height, sensor.width), np.float32)
    for i, frame in enumerate(sequence.frames):
        matrix = to_input @ sequence.frame_to_sensor[i]
        warped = cv2.warpAffine(
            np.ascontiguousarray(frame),
            matrix,
            (sensor.width, sensor.height),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        images[i] = warped.transpose(2, 0, 1) / 255.0
    return FrameSet(
        sequence.name, "rgb", images, _boxes(sequence, scale, label_source), np.asarray(sequence.frame_times, np.int64)
    )


def dvs_frames(
    sequence, *, downsample: int = 2, window_us: int = DVS_WINDOW_US, label_source: str = "auto"
) -> FrameSet:
    """Per-polarity event counts of the halved events in the ``window_us`` ending at each frame."""
    from snn_cl.events.binning import event_count_frames

    events, sensor, scale = _input_geometry(sequence, downsample)
    images = event_count_frames(events, sensor, np.asarray(sequence.frame_times, np.int64), window_us)
    return FrameSet(
        sequence.name, "dvs", images, _boxes(sequence, scale, label_source), np.asarray(sequence.frame_times, np.int64)
    )


def frame_set(sequence, modality: str, *, downsample: int = 2, label_source: str = "auto") -> FrameSet:
    """:func:`rgb_frames` or :func:`dvs_frames` by name (``"rgb"`` / ``"dvs"``)."""
    if modality == "rgb":
        return rgb_frames(sequence, downsample=downsample, label_source=label_source)
    if modality == "dvs":
        return dvs_frames(sequence, downsample=downsample, label_source=label_source)
    raise ValueError(f"modality: expected one of {MODALITIES}, got {modality!r}")
