"""torch ``Dataset``\\ s over a user's recordings and sequences, and a tonic-style transform to spikes.

* :class:`ToSpikeTensor` -- a transform in tonic's style (a callable on a structured event array, so
  it composes with ``tonic.transforms.Compose`` and tonic's datasets): events -> the network's bool
  spikes ``[T, 2, H, W]`` (:func:`snn_cl.events.downsample_events` + :func:`snn_cl.events.bin_events`).
* :class:`EventFileDataset` -- one item per event file (any format :func:`snn_cl.events.read_recording`
  reads): the events, or ``transform(events)``.
* :class:`SequenceDataset` -- one item per :class:`~snn_cl.data.Sequence` (in memory or a saved folder):
  the spikes at the network's input size with the label frames' steps and person boxes, what a loop
  of ``detector.step`` needs (:class:`SequenceItem`).

Each item is a whole recording: the continual learner sees a sequence once, in order, so the
datasets do not cut recordings into random windows (tonic's slicers do, where that is wanted).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np
import torch
from torch.utils.data import Dataset

from snn_cl.events.binning import bin_events, downsample_events
from snn_cl.events.io import read_recording
from snn_cl.events.types import Recording, SensorSize

from .sequence import LABEL_SOURCES, Sequence, load_sequence

__all__ = ["ToSpikeTensor", "EventFileDataset", "SequenceDataset", "SequenceItem"]


@dataclass(frozen=True)
class ToSpikeTensor:
    """Events -> bool spikes ``[T, 2, H // downsample, W // downsample]``, a tonic-style transform.

    Args:
        sensor_size: the events' sensor: a :class:`~snn_cl.events.SensorSize`, ``(width, height)`` or
            tonic's ``(width, height, 2)``.
        dt_us: the simulation step in µs (5000: the paper's 5 ms); step ``k`` covers
            ``[t_start + k dt, t_start + (k + 1) dt)``.
        downsample: pool ``downsample x downsample`` pixels into one (2: DAVIS346 -> the paper's 173 x 130).
        t_start: the window's first µs (default: the first event's), as in :func:`~snn_cl.events.bin_events`.
        n_steps: the window's length in steps (default: up to the last event), as in
            :func:`~snn_cl.events.bin_events`.

    Channel 0 is OFF, 1 is ON.  Against tonic's ``ToFrame(sensor_size, time_window=dt)``:
    ``ToSpikeTensor(...)(events) == (ToFrame(...)(events) > 0)`` for events that start at ``t_start``
    and whose last bin tonic keeps (tested with tonic itself); tonic's frames are count frames,
    :func:`~snn_cl.events.spikes_from_counts` turns them into these spikes.
    """

    sensor_size: object
    dt_us: int = 5000
    downsample: int = 1
    t_start: int | None = None
    n_steps: int | None = None

    def __call__(self, events) -> torch.Tensor:
        if self.downsample != 1:
            events, sensor = downsample_events(events, self.sensor_size, self.downsample)
        else:
            sensor = self.sensor_size
        return bin_events(events, sensor, self.dt_us, t_start=self.t_start, n_steps=self.n_steps)


class EventFileDataset(Dataset):
    """A torch ``Dataset`` of event files: item ``i`` is the events of ``paths[i]`` (the project layout,
    :data:`~snn_cl.events.EVENT_DTYPE`), or ``transform(events)`` with a transform (e.g.
    :class:`ToSpikeTensor`, tonic's transforms, their ``Compose``).

    Files are read when an item is asked for (``read_recording``: every format it reads, checked at
    the boundary); :meth:`recording` gives the whole :class:`~snn_cl.events.Recording` (sensor size,
    APS frames).  ``sensor_size`` overrides the files' own; ``sort`` sorts events that go backwards.
    """

    def __init__(self, paths, transform: Callable | None = None, *, sensor_size=None, sort: bool = False):
        if isinstance(paths, (str, os.PathLike)):
            raise TypeError(f"EventFileDataset: expected a list of paths, got one path {os.fspath(paths)!r}")
        self.paths = [Path(os.fspath(p)) for p in paths]
        if not self.paths:
            raise ValueError("EventFileDataset: expected at least one path")
        missing = [str(p) for p in self.paths if not p.is_file()]
        if missing:
            raise FileNotFoundError(
                f"EventFileDataset: no such file {missing[0]}"
                + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
            )
        self.transform, self.sensor_size, self.sort = transform, sensor_size, bool(sort)

    def __len__(self) -> int:
        return len(self.paths)

    def recording(self, index: int) -> Recording:
        """The whole recording of file ``index`` (events, sensor size, frames)."""
        return read_recording(self.paths[index], sensor_size=self.sensor_size, sort=self.sort)

    def __getitem__(self, index: int):
        events = self.recording(index).events
        return events if self.transform is None else self.transform(events)


class SequenceItem(NamedTuple):
    """One sequence as the network sees it (:class:`SequenceDataset`)."""

    spikes: torch.Tensor  #: bool ``[T, 2, H, W]`` at the network's input size
    label_steps: np.ndarray  #: int64 ``[F]``: the step of each label frame that falls inside the spikes
    boxes: list  #: one float64 ``[k, 4]`` array per label step: person boxes (x1, y1, x2, y2) in input pixels
    frames: np.ndarray  #: int64 ``[F]``: the index of each of those label frames in the sequence
    name: str


class SequenceDataset(Dataset):
    """A torch ``Dataset`` of :class:`~snn_cl.data.Sequence`\\ s (objects, or folders saved by
    :func:`~snn_cl.data.save_sequence`, loaded when asked for): item ``i`` is a :class:`SequenceItem`.

    The spikes are the sequence's events downsampled by ``downsample`` and binned at ``dt_us``
    from its first event; each label frame (``frame_times``) gives the step it falls in and its boxes
    (``label_source``: ``"oracle"`` or ``"ground_truth"``, :meth:`Sequence.label_boxes`) in input
    pixels, so a loop gives ``detector.label_from_boxes(boxes[j])`` at step ``label_steps[j]``.
    """

    def __init__(self, sequences, *, dt_us: int = 5000, downsample: int = 2, label_source: str = "oracle"):
        if label_source not in LABEL_SOURCES:
            raise ValueError(f"SequenceDataset: expected label_source in {LABEL_SOURCES}, got {label_source!r}")
        self.sequences = list(sequences)
        if not self.sequences:
            raise ValueError("SequenceDataset: expected at least one sequence")
        for s in self.sequences:
            if not isinstance(s, (Sequence, str, os.PathLike)):
                raise TypeError(f"SequenceDataset: expected Sequence objects or saved folders, got {type(s).__name__}")
        self.dt_us, self.downsample, self.label_source = int(dt_us), int(downsample), label_source

    def __len__(self) -> int:
        return len(self.sequences)

    def sequence(self, index: int) -> Sequence:
        item = self.sequences[index]
        return item if isinstance(item, Sequence) else load_sequence(item)

    def __getitem__(self, index: int) -> SequenceItem:
        sequence = self.sequence(index)
        events, sensor = downsample_events(sequence.events, sequence.sensor_size, self.downsample)
        t_start = int(sequence.events["t"][0]) if sequence.events.size else 0
        spikes = bin_events(events, sensor, self.dt_us, t_start=t_start)
        steps = (np.asarray(sequence.frame_times, np.int64) - t_start) // self.dt_us
        inside = (steps >= 0) & (steps < spikes.shape[0])
        boxes = sequence.label_boxes(self.label_source)
        frames = np.flatnonzero(inside)
        scaled = [np.asarray(boxes[j], np.float64) / self.downsample for j in frames]
        return SequenceItem(spikes, steps[inside], scaled, frames.astype(np.int64), sequence.name)

    def input_size(self, index: int = 0) -> SensorSize:
        """The network input (width, height) of sequence ``index``: its sensor downsampled."""
        sensor = self.sequence(index).sensor_size
        return SensorSize(sensor.width // self.downsample, sensor.height // self.downsample)
