"""Any torchvision detection model as a person oracle, loaded from a local state-dict file.

The model is built by its torchvision builder with ``weights=None, weights_backbone=None`` (so
nothing is ever downloaded from a hub) and its parameters come from a file the user names, e.g.
one saved with ``torch.save(model.state_dict(), path)``.  Faster R-CNN, RetinaNet, SSD, SSDLite,
FCOS, Mask / Keypoint R-CNN all return ``{"boxes", "labels", "scores"}`` per image, boxes
``(x1, y1, x2, y2)`` in the input image's continuous pixel coordinates (the model resizes
internally and maps its boxes back), so no coordinate mapping is needed here.

Only COCO *person* is kept: label 1 in torchvision's 91-entry COCO category list (index 0 is the
background).  The models apply their own per-class NMS; ``nms_threshold`` adds
``torchvision.ops.nms`` over the kept person boxes (off by default).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from .base import PersonOracle, empty_boxes

__all__ = ["TorchvisionOracle", "COCO_PERSON_LABEL", "detection_models"]

#: torchvision's COCO category index of "person" (0 is the background)
COCO_PERSON_LABEL = 1


def detection_models() -> list[str]:
    """Names of torchvision's detection model builders (``torchvision.models.detection``)."""
    import torchvision

    return torchvision.models.list_models(module=torchvision.models.detection)


class TorchvisionOracle(PersonOracle):
    """Person boxes from a torchvision detection model with weights from a local file.

    Args:
        model: a builder name of :func:`detection_models`, e.g. ``"fasterrcnn_resnet50_fpn"``.
        weights: path of a ``state_dict`` saved with ``torch.save`` (loaded with
            ``weights_only=True``, strictly: every key must match the built model).
        num_classes: the model's class count (91 for torchvision's COCO models).
        person_label: the label kept (default 1, COCO person).
        score_threshold: keep boxes with score >= this (default 0.5).
        nms_threshold: optional IoU for an extra ``torchvision.ops.nms`` over the person boxes.
        model_kwargs: further builder arguments (e.g. ``{"min_size": 600}``), part of the identity.
        device: where the model runs (default ``"cpu"``).
    """

    name = "torchvision"

    def __init__(
        self,
        model: str,
        weights,
        *,
        num_classes: int = 91,
        person_label: int = COCO_PERSON_LABEL,
        score_threshold: float = 0.5,
        nms_threshold: float | None = None,
        model_kwargs: dict | None = None,
        device: str = "cpu",
    ):
        import torchvision

        known = detection_models()
        if model not in known:
            raise ValueError(f"TorchvisionOracle: unknown detection model {model!r}; expected one of {known}")
        if not 0 <= person_label < num_classes:
            raise ValueError(
                f"TorchvisionOracle: person_label must be in [0, num_classes={num_classes}), got {person_label}"
            )
        if not 0.0 <= float(score_threshold) <= 1.0:
            raise ValueError(f"TorchvisionOracle: score_threshold must be in [0, 1], got {score_threshold!r}")
        if nms_threshold is not None and not 0.0 <= float(nms_threshold) <= 1.0:
            raise ValueError(f"TorchvisionOracle: nms_threshold must be None or in [0, 1], got {nms_threshold!r}")
        self.model_name = model
        self.weights_path = Path(weights)
        self.num_classes = int(num_classes)
        self.person_label = int(person_label)
        self.score_threshold = float(score_threshold)
        self.nms_threshold = None if nms_threshold is None else float(nms_threshold)
        self.model_kwargs = dict(model_kwargs or {})
        self.device = torch.device(device)
        builder = torchvision.models.get_model_builder(model)
        net = builder(weights=None, weights_backbone=None, num_classes=self.num_classes, **self.model_kwargs)
        net.load_state_dict(self._read_state_dict(net))
        self.model = net.eval().to(self.device)

    def _read_state_dict(self, net) -> Mapping:
        path = self.weights_path
        if not path.is_file():
            raise FileNotFoundError(f"TorchvisionOracle: weights file {path} not found")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises several types for a file that is not a checkpoint
            raise ValueError(f"TorchvisionOracle: cannot read {path} as a torch state dict: {exc}") from None
        if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise ValueError(
                f"TorchvisionOracle: {path} must hold a state_dict (name -> tensor), as written by "
                f"torch.save(model.state_dict(), path); got {type(state).__name__}"
            )
        expected = net.state_dict()
        missing = sorted(set(expected) - set(state))
        unexpected = sorted(set(state) - set(expected))
        wrong = sorted(k for k in set(expected) & set(state) if expected[k].shape != state[k].shape)
        if missing or unexpected or wrong:
            raise ValueError(
                f"TorchvisionOracle: {path} is not a state dict of {self.model_name}(num_classes={self.num_classes}"
                f"{''.join(f', {k}={v!r}' for k, v in self.model_kwargs.items())}): "
                f"{len(missing)} missing keys {missing[:3]}, {len(unexpected)} unexpected keys {unexpected[:3]}, "
                f"{len(wrong)} shape mismatches {wrong[:3]}"
            )
        return state

    def _detect(self, rgb: np.ndarray) -> np.ndarray:
        image = torch.from_numpy(rgb).to(self.device).permute(2, 0, 1).float().div_(255)
        with torch.inference_mode():
            result = self.model([image])[0]
        keep = (result["labels"] == self.person_label) & (result["scores"] >= self.score_threshold)
        boxes, scores = result["boxes"][keep], result["scores"][keep]
        if self.nms_threshold is not None and len(boxes):
            from torchvision.ops import nms

            kept = nms(boxes, scores, self.nms_threshold)
            boxes, scores = boxes[kept], scores[kept]
        if not len(boxes):
            return empty_boxes()
        return torch.cat([boxes, scores[:, None]], dim=1).double().cpu().numpy()

    def weights_sha256(self) -> str:
        return self._file_sha256(self.weights_path)

    def config(self) -> dict:
        return {
            "model": self.model_name,
            "num_classes": self.num_classes,
            "person_label": self.person_label,
            "score_threshold": self.score_threshold,
            "nms_threshold": self.nms_threshold,
            "model_kwargs": self.model_kwargs,
        }
