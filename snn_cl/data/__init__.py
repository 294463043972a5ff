"""Data sources: the :class:`Sequence` type, the vtest-drone benchmark, synthetic scenes, previews.

This room builds and caches sequences (events, RGB frames, exact boxes) and never labels them: it
imports only the infrastructure, ``snn_cl.events`` and ``snn_cl.boxes``, never ``snn_cl.labels``
or anything above (see :mod:`snn_cl`).  Labelled sequences of every data kind come from
:mod:`snn_cl.pipeline`.  Public names are imported lazily so that ``import snn_cl.data`` stays cheap.
"""

from __future__ import annotations

from snn_cl._lazy import lazy_dir, lazy_getattr

# public name -> submodule that defines it
_LAZY = {
    "CODE_VERSION": "sequence",
    "FORMAT_VERSION": "sequence",
    "LABEL_SOURCES": "sequence",
    "Sequence": "sequence",
    "SequenceFileError": "sequence",
    "concatenate_sequences": "sequence",
    "content_hash": "sequence",
    "canonical_json": "sequence",
    "default_cache_dir": "sequence",
    "load_or_build": "sequence",
    "load_sequence": "sequence",
    "save_sequence": "sequence",
    "read_header": "sequence",
    "CropTrajectory": "trajectory",
    "smooth_crop_trajectory": "trajectory",
    "crop_window": "trajectory",
    "VtestDroneParams": "vtest_drone",
    "VTEST_DRONE_SPLITS": "vtest_drone",
    "VTEST_DRONE_SEEDS": "vtest_drone",
    "vtest_drone_figures": "vtest_drone",
    "bins_set_fraction": "vtest_drone",
    "build_vtest_drone_sequence": "vtest_drone",
    "load_unlabelled_vtest_drone": "vtest_drone",
    "SyntheticParams": "synthetic",
    "SyntheticScene": "synthetic",
    "Walker": "synthetic",
    "make_room_canvas": "synthetic",
    "make_synthetic_sequence": "synthetic",
    "load_synthetic_sequence": "synthetic",
    "ToSpikeTensor": "datasets",
    "EventFileDataset": "datasets",
    "SequenceDataset": "datasets",
    "SequenceItem": "datasets",
    "event_frame": "preview",
    "render_strip": "preview",
    "strip_image": "preview",
    "render_video": "preview",
}

__all__ = list(_LAZY)


# the labelled benchmark needs snn_cl.labels, which sits above this room
_MOVED = {
    "load_vtest_drone": "snn_cl.pipeline.load_vtest_drone (snn_cl.data.load_unlabelled_vtest_drone has no oracle boxes)",
    "build_vtest_drone": "snn_cl.pipeline.build_vtest_drone",
}

__getattr__ = lazy_getattr(__name__, _LAZY, globals(), _MOVED)
__dir__ = lazy_dir(_LAZY, globals())
