"""YOLOv3 through OpenCV's DNN module: the paper's oracle (section ``wherethresh``).

torchvision has no YOLOv3, so the official Darknet files run in ``cv2.dnn.readNetFromDarknet``
(any ``.cfg`` / ``.weights`` pair: YOLOv3-tiny, the default, or the full YOLOv3), or an ONNX export in
``cv2.dnn.readNetFromONNX``.  Only COCO class 0, *person*, is kept (its index is looked up in the
class-names file when one is given).

Pipeline of :meth:`YOLOOracle.detect`, and the choices made:

* **Input**: the RGB frame is resized to the network input (default 608 x 608) with
  ``cv2.resize(INTER_LINEAR)`` and scaled to [0, 1].  ``resize="stretch"`` (default) resizes each
  axis on its own, like ``cv2.dnn.blobFromImage`` and AlexeyAB's Darknet; it reproduces the
  reference measurement of the vtest-drone design (docs/labels.md) (vtest frame 200 at 608: 7 people with boxes 52-96 px
  tall, one false alarm).  ``resize="letterbox"`` keeps the aspect ratio and pads with grey 0.5,
  centred, as the original Darknet ``test_detector`` does.
* **Decoding** is OpenCV's ``Region`` layer: each row of a ``[yolo]`` output is
  ``(cx, cy, w, h, objectness, class scores...)`` with the box normalised to the input and the class
  scores already multiplied by the objectness.  The **score** of a person box is therefore
  ``objectness x P(person | object)``, Darknet's own detection probability, whether or not another
  class scores higher (Darknet thresholds every class on its own).
* **Thresholds and NMS are ours alone.**  OpenCV's importer gives every ``[yolo]`` layer an internal
  class-score cut (``thresh``, 0.2) and a per-layer NMS (``nms_threshold``, 0.4) that
  ``readNetFromDarknet`` cannot turn off; the cfg is read as text and every ``[yolo]`` section gets
  ``thresh = 0`` and ``nms_threshold = 0`` appended (later keys win in OpenCV's parser), so that
  ``conf_threshold`` (score >= it) and one ``cv2.dnn.NMSBoxes`` over all output scales at
  ``nms_threshold`` (IoU) are the only filters.
* **Mapping back** is exact in continuous pixel coordinates: ``cv2.resize`` maps frame coordinate
  ``x`` to ``x * nw / w``, so ``x_frame = (x_input - pad_x) * w / nw`` (same for y).  Boxes are
  clipped to the frame (``clip=True``): a label map cannot hold the part outside.

``cv2.dnn.readNetFromDarknet`` reads a truncated or mismatched weights file without a word (the
missing values stay uninitialised), so the file size is checked against what the cfg needs: a
header of 16 or 20 bytes (major, minor, revision int32 and ``seen``, int64 from version 0.2 on,
else int32) followed by one float32 per value of every convolutional / batch-norm / connected blob.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from snn_cl._optional import require

from .base import PersonOracle, empty_boxes

cv2 = require("cv2", "snn_cl.labels.yolo")

__all__ = ["YOLOOracle", "RESIZE_MODES", "read_class_names"]

#: how a frame is brought to the network input size
RESIZE_MODES = ("stretch", "letterbox")
#: letterbox padding value (Darknet's grey)
_LETTERBOX_FILL = 0.5
# the detection head's total stride: a YOLOv3 input side must be a multiple of it
_STRIDE = 32
# what is appended to every [yolo] section (see the module docstring)
_YOLO_OVERRIDES = ("thresh = 0", "nms_threshold = 0")
_SECTION = re.compile(r"^\s*\[([^\]]*)\]\s*$")


def read_class_names(path) -> list[str]:
    """Class names, one a line (``coco.names``); blank lines are dropped."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"YOLOOracle: class-names file {path} not found")
    names = [line.strip() for line in path.read_text(encoding="utf-8", errors="replace").splitlines()]
    names = [n for n in names if n]
    if not names:
        raise ValueError(f"YOLOOracle: class-names file {path} holds no names (expected one class a line)")
    return names


def _read_cfg(path: Path) -> str:
    """The cfg's text, checked to be a Darknet network with at least one ``[yolo]`` layer."""
    if not path.is_file():
        raise FileNotFoundError(f"YOLOOracle: Darknet cfg {path} not found")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(
            f"YOLOOracle: {path} is not a Darknet cfg (not UTF-8 text; did you swap cfg and weights?)"
        ) from None
    sections = [m.group(1).strip() for m in map(_SECTION.match, text.splitlines()) if m]
    if not sections or sections[0] not in ("net", "network"):
        raise ValueError(
            f"YOLOOracle: {path} is not a Darknet cfg: expected a first section [net], "
            f"found {'[' + sections[0] + ']' if sections else 'no [section] at all'}"
        )
    if "yolo" not in sections:
        raise ValueError(
            f"YOLOOracle: {path} has no [yolo] layer (sections: {sorted(set(sections))}); "
            "expected a YOLOv3-style Darknet cfg"
        )
    return text


def _yolo_classes(text: str, path: Path) -> int:
    """The ``classes`` of the cfg's ``[yolo]`` layers (all must agree)."""
    counts, section = set(), None
    for line in text.splitlines():
        header = _SECTION.match(line)
        if header:
            section = header.group(1).strip()
        elif section == "yolo":
            key, sep, value = line.partition("=")
            if sep and key.strip() == "classes":
                counts.add(int(value.split("#")[0]))
    if len(counts) != 1:
        raise ValueError(
            f"YOLOOracle: the [yolo] layers of {path} must all give one 'classes' value, got {sorted(counts) or 'none'}"
        )
    return counts.pop()


def _opencv_cfg(text: str) -> str:
    """``text`` with :data:`_YOLO_OVERRIDES` at the end of every ``[yolo]`` section."""
    out, in_yolo = [], False
    for line in text.splitlines():
        header = _SECTION.match(line)
        if header:
            if in_yolo:
                out.extend(_YOLO_OVERRIDES)
            in_yolo = header.group(1).strip() == "yolo"
        out.append(line)
    if in_yolo:
        out.extend(_YOLO_OVERRIDES)
    return "\n".join(out) + "\n"


def _darknet_values(net) -> int:
    """Number of float32 values the loaded network's weight blobs hold (what the weights file stores)."""
    total = 0
    for name in net.getLayerNames():
        layer = net.getLayer(name)
        if layer.type in ("Convolution", "BatchNorm", "InnerProduct"):
            total += sum(int(blob.size) for blob in layer.blobs)
    return total


def _weights_header_bytes(path: Path) -> int:
    with open(path, "rb") as f:
        head = f.read(8)
    if len(head) < 8:
        raise ValueError(f"YOLOOracle: weights file {path} has {len(head)} bytes, too short for a Darknet header")
    major, minor = np.frombuffer(head, dtype="<i4")
    return 20 if major * 10 + minor >= 2 else 16


def _input_size(value) -> tuple[int, int]:
    size = (value, value) if isinstance(value, (int, np.integer)) and not isinstance(value, bool) else tuple(value)
    if len(size) != 2 or not all(
        isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s > 0 and s % _STRIDE == 0 for s in size
    ):
        raise ValueError(
            f"YOLOOracle: input_size must be a positive multiple of {_STRIDE} or a (width, height) "
            f"pair of them, got {value!r}"
        )
    return int(size[0]), int(size[1])


def _fraction(name: str, value) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"YOLOOracle: {name} must be in [0, 1], got {value!r}")
    return value


class YOLOOracle(PersonOracle):
    """Person boxes from a YOLOv3 network in OpenCV DNN (see the module docstring for the pipeline).

    Args:
        cfg, weights: a Darknet ``.cfg`` / ``.weights`` pair (``cv2.dnn.readNetFromDarknet``).
        onnx: instead, an ONNX export (``cv2.dnn.readNetFromONNX``) with one output of rows
            ``(cx, cy, w, h, objectness, class probabilities...)``, boxes in *input pixels* and class
            probabilities not yet multiplied by the objectness: the layout of the common
            PyTorch YOLOv3 exports.  The score is their product, as for Darknet.
        names: optional class-names file (one a line); the person class is the line ``person``.
            Without it the person class is 0 (COCO).
        input_size: network input, a multiple of 32 or ``(width, height)`` (default 608).
        conf_threshold: keep boxes with score >= this (default 0.25, Darknet's usual threshold).
        nms_threshold: IoU above which ``cv2.dnn.NMSBoxes`` suppresses the lower-scored box (0.45,
            Darknet's).
        resize: ``"stretch"`` (default) or ``"letterbox"``.
        clip: clip boxes to the frame (default True).
        name: the oracle's name in its identity (``"yolov3-tiny"`` for the default files).
    """

    name = "yolo"

    def __init__(
        self,
        cfg=None,
        weights=None,
        *,
        onnx=None,
        names=None,
        input_size=608,
        conf_threshold: float = 0.25,
        nms_threshold: float = 0.45,
        resize: str = "stretch",
        clip: bool = True,
        name: str | None = None,
    ):
        if onnx is not None and (cfg is not None or weights is not None):
            raise ValueError("YOLOOracle: give either cfg and weights (Darknet) or onnx, not both")
        if onnx is None and (cfg is None or weights is None):
            raise ValueError(
                "YOLOOracle: give a Darknet cfg and weights pair, or onnx=PATH "
                "(make_oracle('yolov3-tiny') uses the default YOLOv3-tiny files)"
            )
        if resize not in RESIZE_MODES:
            raise ValueError(f"YOLOOracle: resize must be one of {RESIZE_MODES}, got {resize!r}")
        self.input_size = _input_size(input_size)
        self.conf_threshold = _fraction("conf_threshold", conf_threshold)
        self.nms_threshold = _fraction("nms_threshold", nms_threshold)
        self.resize = resize
        self.clip = bool(clip)
        if name is not None:
            self.name = str(name)
        self.class_names = None if names is None else read_class_names(names)
        if self.class_names is None:
            self.person_class = 0
        elif "person" in self.class_names:
            self.person_class = self.class_names.index("person")
        else:
            raise ValueError(
                f"YOLOOracle: class-names file {names} has no line 'person' (first names: {self.class_names[:5]})"
            )
        if onnx is not None:
            self.format = "onnx"
            self.weights_path = Path(onnx)
            self.cfg_path = None
            self.n_classes = None  # known after the first forward
            self.net = self._read_onnx(self.weights_path)
        else:
            self.format = "darknet"
            self.cfg_path, self.weights_path = Path(cfg), Path(weights)
            text = _read_cfg(self.cfg_path)
            self.n_classes = _yolo_classes(text, self.cfg_path)
            self.net = self._read_darknet(text)
        self._check_class_count(self.n_classes)
        self._output_names = list(self.net.getUnconnectedOutLayersNames())

    # ------------------------------------------------------------------ loading
    def _read_darknet(self, text: str):
        if not self.weights_path.is_file():
            raise FileNotFoundError(f"YOLOOracle: Darknet weights {self.weights_path} not found")
        header = _weights_header_bytes(self.weights_path)
        try:
            net = cv2.dnn.readNetFromDarknet(
                np.frombuffer(_opencv_cfg(text).encode("utf-8"), np.uint8),
                np.fromfile(self.weights_path, dtype=np.uint8),
            )
        except cv2.error as exc:
            raise ValueError(
                f"YOLOOracle: OpenCV cannot read the Darknet pair {self.cfg_path} / "
                f"{self.weights_path}: {str(exc).strip()}"
            ) from None
        expected = header + 4 * _darknet_values(net)
        actual = self.weights_path.stat().st_size
        if actual != expected:
            raise ValueError(
                f"YOLOOracle: weights file {self.weights_path} has {actual} bytes, but the cfg "
                f"{self.cfg_path} needs {expected} ({header}-byte header + 4 bytes per value); "
                "the files do not belong together or the weights are truncated"
            )
        return net

    @staticmethod
    def _read_onnx(path: Path):
        if not path.is_file():
            raise FileNotFoundError(f"YOLOOracle: ONNX model {path} not found")
        try:
            return cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            raise ValueError(f"YOLOOracle: OpenCV cannot read the ONNX model {path}: {str(exc).strip()}") from None

    def _check_class_count(self, n_classes):
        if n_classes is not None and self.class_names is not None and n_classes != len(self.class_names):
            raise ValueError(
                f"YOLOOracle: the network has {n_classes} classes but the names file lists {len(self.class_names)}"
            )
        if n_classes is not None and self.person_class >= n_classes:
            raise ValueError(
                f"YOLOOracle: person class {self.person_class} does not exist in a {n_classes}-class network"
            )

    # ------------------------------------------------------------------ inference
    def _blob(self, rgb: np.ndarray):
        """The network input and the map from it back to the frame: (blob, pad_x, pad_y, sx, sy)."""
        h, w = rgb.shape[:2]
        in_w, in_h = self.input_size
        if self.resize == "letterbox":
            scale = min(in_w / w, in_h / h)
            nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
        else:
            nw, nh = in_w, in_h
        pad_x, pad_y = (in_w - nw) // 2, (in_h - nh) // 2
        canvas = np.full((in_h, in_w, 3), _LETTERBOX_FILL, dtype=np.float32)
        resized = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
        canvas[pad_y : pad_y + nh, pad_x : pad_x + nw] = resized * np.float32(1 / 255)
        return cv2.dnn.blobFromImage(canvas), pad_x, pad_y, nw / w, nh / h

    def _person_candidates(self, outputs) -> tuple[np.ndarray, np.ndarray]:
        """Boxes ``(cx, cy, w, h)`` in input pixels and person scores, from the raw network outputs."""
        rows = np.concatenate([np.asarray(o, dtype=np.float64).reshape(-1, o.shape[-1]) for o in outputs])
        if self.n_classes is None:  # ONNX: the class count shows in the output width
            self.n_classes = rows.shape[1] - 5
            self._check_class_count(self.n_classes)
        if rows.shape[1] != 5 + self.n_classes:
            raise ValueError(f"YOLOOracle: expected output rows of 5 + {self.n_classes} values, got {rows.shape[1]}")
        boxes = rows[:, :4].copy()
        if self.format == "darknet":
            boxes *= np.array(self.input_size * 2, dtype=np.float64)  # (w, h, w, h)
            scores = rows[:, 5 + self.person_class]
        else:
            scores = rows[:, 4] * rows[:, 5 + self.person_class]
        return boxes, scores

    def _detect(self, rgb: np.ndarray) -> np.ndarray:
        blob, pad_x, pad_y, sx, sy = self._blob(rgb)
        self.net.setInput(blob)
        boxes, scores = self._person_candidates(self.net.forward(self._output_names))
        keep = scores >= self.conf_threshold
        if not np.any(keep):
            return empty_boxes()
        boxes, scores = boxes[keep], scores[keep]
        x1 = (boxes[:, 0] - boxes[:, 2] / 2 - pad_x) / sx
        y1 = (boxes[:, 1] - boxes[:, 3] / 2 - pad_y) / sy
        w, h = boxes[:, 2] / sx, boxes[:, 3] / sy
        kept = cv2.dnn.NMSBoxes(
            np.stack([x1, y1, w, h], axis=1).tolist(), scores.tolist(), 0.0, self.nms_threshold
        )  # scores are filtered already
        kept = np.asarray(kept, dtype=np.int64).reshape(-1)
        out = np.stack([x1, y1, x1 + w, y1 + h, scores], axis=1)[kept]
        if self.clip:
            frame_h, frame_w = rgb.shape[:2]
            out[:, [0, 2]] = out[:, [0, 2]].clip(0, frame_w)
            out[:, [1, 3]] = out[:, [1, 3]].clip(0, frame_h)
            out = out[(out[:, 2] > out[:, 0]) & (out[:, 3] > out[:, 1])]
        return out

    # ------------------------------------------------------------------ identity
    def weights_sha256(self) -> str:
        return self._file_sha256(self.weights_path)

    def config(self) -> dict:
        return {
            "format": self.format,
            "cfg_sha256": None if self.cfg_path is None else self._file_sha256(self.cfg_path),
            "person_class": self.person_class,
            "input_size": list(self.input_size),
            "conf_threshold": self.conf_threshold,
            "nms_threshold": self.nms_threshold,
            "resize": self.resize,
            "clip": self.clip,
        }
