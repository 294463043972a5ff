"""On-line labels: person oracles (detectors run on the RGB frames), label maps, labelling of sequences.

The paper supervises the learner with a pre-trained YOLOv3 run on the RGB frames recorded beside the
DVS data (section ``wherethresh``).  Every oracle implements :class:`PersonOracle`: a frame in, person
boxes ``(x1, y1, x2, y2, score)`` in that frame's pixels out.  Boxes are
:mod:`snn_cl.boxes`' scored form (``check_boxes`` / ``empty_boxes`` here).

Layering (:mod:`snn_cl`): labels sits above ``data`` (labelling reads and returns a
:class:`~snn_cl.data.Sequence`) and above ``nn`` (label maps are defined on the network's patch
grid, :func:`snn_cl.nn.patch_grid`); neither imports labels.  Putting labels on the benchmark's
sequences is :mod:`snn_cl.pipeline`'s job.  Public names are imported lazily so
that ``import snn_cl.labels`` stays cheap (OpenCV DNN and torchvision load only when used).
"""

from __future__ import annotations

from snn_cl._lazy import lazy_dir, lazy_getattr

# public name -> submodule that defines it
_LAZY = {
    "PersonOracle": "base",
    "as_rgb": "base",
    "check_boxes": "base",
    "empty_boxes": "base",
    "YOLOOracle": "yolo",
    "TorchvisionOracle": "torchvision_oracle",
    "SSDLiteOracle": "ssdlite",
    "HOGOracle": "hog",
    "GroundTruthOracle": "ground_truth",
    "TiledOracle": "tiling",
    "tile_windows": "tiling",
    "ORACLES": "registry",
    "make_oracle": "registry",
    "default_oracle": "registry",
    "oracle_names": "registry",
    "GEOMETRIES": "maps",
    "cell_centres": "maps",
    "LABEL_RULES": "maps",
    "label_map": "maps",
    "boxes_without_cells": "maps",
    "attention_to_input": "maps",
    "GridGeometry": "maps",
    "through_grid": "maps",
    "scale_boxes": "maps",
    "LABEL_CODE_VERSION": "labelling",
    "VideoLabels": "labelling",
    "default_label_cache_dir": "labelling",
    "label_cache_key": "labelling",
    "label_sequence": "labelling",
    "label_video": "labelling",
    "resolve_oracle": "labelling",
    "sequence_identity": "labelling",
}

__all__ = list(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY, globals())
__dir__ = lazy_dir(_LAZY, globals())
