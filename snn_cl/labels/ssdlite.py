"""The SSDLite-MobileNetV2 person detector (TensorFlow frozen graph) in OpenCV DNN.

``cv2.dnn.readNetFromTensorflow(pb, pbtxt)`` needs, beside the frozen graph of a TensorFlow
Object-Detection-API SSD, a *text graph* that OpenCV's ``tf_text_graph_ssd.py`` writes from the graph
and the model's training pipeline config::

    python tf_text_graph_ssd.py --input graph.pb --config pipeline.config --output graph.pbtxt

Both OpenCV scripts are assets (``tf_text_graph_ssd.py`` imports ``tf_text_graph_common.py``).
:func:`ssd_text_graph` runs the script once per (graph, config) and keeps its output in the user
cache, ``<cache>/ssd-text-graphs/<graph sha256[:16]>-<key[:16]>.pbtxt`` where the key hashes the
graph's and the scripts' sha256 with the config text; it is written atomically
(``snn_cl._atomic.atomic_path``), so concurrent first uses never see half a file.

**The pipeline config.**  The person graph ships without one.  The script reads only these fields;
the values are those of the standard ``ssdlite_mobilenet_v2_coco`` config of the TF
Object-Detection API, checked against the graph where the graph shows them:

* ``num_classes: 1`` -- the class predictors have 2 outputs per anchor (background + person);
* ``fixed_shape_resizer 300 x 300`` (``input_size``; the prior boxes are made for it);
* ``ssd_anchor_generator``: ``num_layers 6`` (the graph has ``BoxPredictor_0..5``), ``min_scale 0.2``,
  ``max_scale 0.95``, aspect ratios ``1, 2, 0.5, 3, 0.3333`` with the lowest layer reduced to 3
  boxes -- the box predictors have 3 anchors (12 box outputs) in layer 0 and 6 (24) above, i.e.
  5 ratios + 1;
* ``faster_rcnn_box_coder`` scales ``y 10, x 10, height 5, width 5``;
* ``batch_non_max_suppression``: score threshold 1e-8, IoU 0.6, 100 detections per class and in all.

The graph holds its own preprocessing (``Preprocessor/mul``, ``sub``), so the blob is the RGB frame
resized to the input (``cv2.dnn.blobFromImage``, plain resize, values 0..255).  Its output is
``[1, 1, N, 7]`` rows ``(image, label, score, x1, y1, x2, y2)`` with the box normalised to the input,
so ``x_frame = x * frame_width`` exactly.  Label 1 is the person.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from snn_cl._optional import require

from .base import PersonOracle, empty_boxes

cv2 = require("cv2", "snn_cl.labels.ssdlite")

__all__ = ["SSDLiteOracle", "ssd_text_graph", "ssdlite_pipeline_config"]

_PIPELINE_TEMPLATE = """\
model {{
  ssd {{
    num_classes: 1
    image_resizer {{ fixed_shape_resizer {{ height: {size} width: {size} }} }}
    box_coder {{ faster_rcnn_box_coder {{ y_scale: 10.0 x_scale: 10.0 height_scale: 5.0 width_scale: 5.0 }} }}
    anchor_generator {{
      ssd_anchor_generator {{
        num_layers: 6
        min_scale: 0.2
        max_scale: 0.95
        aspect_ratios: 1.0
        aspect_ratios: 2.0
        aspect_ratios: 0.5
        aspect_ratios: 3.0
        aspect_ratios: 0.3333
      }}
    }}
    box_predictor {{ convolutional_box_predictor {{ }} }}
    post_processing {{
      batch_non_max_suppression {{
        score_threshold: 1e-8
        iou_threshold: 0.6
        max_detections_per_class: 100
        max_total_detections: 100
      }}
      score_converter: SIGMOID
    }}
  }}
}}
"""


def ssdlite_pipeline_config(input_size: int = 300) -> str:
    """The pipeline-config text that ``tf_text_graph_ssd.py`` needs for the person graph (module docstring)."""
    return _PIPELINE_TEMPLATE.format(size=int(input_size))


def ssd_text_graph(graph, config_text: str) -> Path:
    """The OpenCV text graph of the TF SSD ``graph`` for ``config_text``, generated once into the cache."""
    from snn_cl._atomic import atomic_path
    from snn_cl.assets import asset_path, file_sha256
    from snn_cl.assets import cache_dir as user_cache

    graph = Path(graph)
    script = asset_path("tf_text_graph_ssd.py")
    common = asset_path("tf_text_graph_common.py")
    graph_sha = file_sha256(graph)
    key = hashlib.sha256(
        "\n".join([graph_sha, file_sha256(script), file_sha256(common), config_text]).encode()
    ).hexdigest()
    folder = user_cache() / "ssd-text-graphs"
    target = folder / f"{graph_sha[:16]}-{key[:16]}.pbtxt"
    if target.is_file():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="snn_cl_ssd_") as tmp:
        config = Path(tmp) / "pipeline.config"
        config.write_text(config_text)
        with atomic_path(target, ".pbtxt") as out:
            # An isolated interpreter (-I: no PYTHON* variables, no user site, neither the working
            # directory nor the script's folder on sys.path) in an environment of its own, so that
            # nothing of the caller's (an argparse.py in the working directory, PYTHONPATH, a
            # PYTHONSTARTUP file) runs inside it; sys.path gets exactly the two verified scripts'
            # folders (the script imports tf_text_graph_common from beside itself; both may sit apart).
            launcher = (
                "import runpy, sys; sys.path[:0] = sys.argv[1:3]; sys.argv = sys.argv[3:]; "
                "runpy.run_path(sys.argv[0], run_name='__main__')"
            )
            args = ["--input", str(graph), "--config", str(config), "--output", str(out)]
            run = subprocess.run(
                [
                    sys.executable,
                    "-I",
                    "-B",
                    "-c",
                    launcher,
                    str(common.parent),
                    str(script.parent),
                    str(script),
                    *args,
                ],
                env={"PATH": os.defpath, "LC_ALL": "C.UTF-8"},
                cwd=tmp,
                capture_output=True,
                text=True,
            )
            if run.returncode != 0 or not out.is_file() or out.stat().st_size == 0:
                raise RuntimeError(
                    f"ssd_text_graph: {script} could not write the text graph of {graph} "
                    f"(exit status {run.returncode}); it said:\n{(run.stdout + run.stderr)[-2000:]}"
                )
    return target


class SSDLiteOracle(PersonOracle):
    """Person boxes from a TF Object-Detection-API SSD graph in OpenCV DNN (default: the person SSDLite).

    Args:
        graph: the frozen graph ``.pb`` (default: the asset
            ``ssdlite_pedestrian_frozen_inference_graph.pb``).
        text_graph: its OpenCV text graph; default: generated once by :func:`ssd_text_graph` from
            ``pipeline_config``.
        pipeline_config: the config text for ``tf_text_graph_ssd.py`` (default:
            :func:`ssdlite_pipeline_config` at ``input_size``).
        input_size: the square network input (default 300, the training size).
        score_threshold: keep boxes with score >= this (default 0.5).
        person_label: the output label kept (1: the graph's only class).
        nms_threshold: optional IoU of an extra ``cv2.dnn.NMSBoxes`` (the graph already applies NMS at
            IoU 0.6; default None, none added).
    """

    name = "ssdlite"

    def __init__(
        self,
        graph=None,
        text_graph=None,
        *,
        pipeline_config: str | None = None,
        input_size: int = 300,
        score_threshold: float = 0.5,
        person_label: int = 1,
        nms_threshold: float | None = None,
    ):
        from snn_cl.assets import asset_path

        if isinstance(input_size, bool) or not isinstance(input_size, (int, np.integer)) or input_size < 32:
            raise ValueError(f"SSDLiteOracle: input_size must be an int >= 32, got {input_size!r}")
        if not 0.0 <= float(score_threshold) <= 1.0:
            raise ValueError(f"SSDLiteOracle: score_threshold must be in [0, 1], got {score_threshold!r}")
        if nms_threshold is not None and not 0.0 <= float(nms_threshold) <= 1.0:
            raise ValueError(f"SSDLiteOracle: nms_threshold must be None or in [0, 1], got {nms_threshold!r}")
        self.graph_path = (
            Path(graph) if graph is not None else asset_path("ssdlite_pedestrian_frozen_inference_graph.pb")
        )
        if not self.graph_path.is_file():
            raise FileNotFoundError(f"SSDLiteOracle: frozen graph {self.graph_path} not found")
        self.input_size = int(input_size)
        self.score_threshold = float(score_threshold)
        self.person_label = int(person_label)
        self.nms_threshold = None if nms_threshold is None else float(nms_threshold)
        if text_graph is None:
            self.pipeline_config = (
                pipeline_config if pipeline_config is not None else ssdlite_pipeline_config(input_size)
            )
            self.text_graph_path = ssd_text_graph(self.graph_path, self.pipeline_config)
        else:
            self.pipeline_config = None
            self.text_graph_path = Path(text_graph)
            if not self.text_graph_path.is_file():
                raise FileNotFoundError(f"SSDLiteOracle: text graph {self.text_graph_path} not found")
        try:
            self.net = cv2.dnn.readNetFromTensorflow(str(self.graph_path), str(self.text_graph_path))
        except cv2.error as exc:
            raise ValueError(
                f"SSDLiteOracle: OpenCV cannot read the TF graph {self.graph_path} with the text graph "
                f"{self.text_graph_path}: {str(exc).strip()}"
            ) from None

    def _detect(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        size = (self.input_size, self.input_size)
        self.net.setInput(cv2.dnn.blobFromImage(rgb, 1.0, size, swapRB=False, crop=False))
        rows = np.asarray(self.net.forward(), dtype=np.float64).reshape(-1, 7)
        rows = rows[(rows[:, 1] == self.person_label) & (rows[:, 2] >= self.score_threshold)]
        if not len(rows):
            return empty_boxes()
        boxes = rows[:, 3:7] * np.array([w, h, w, h], dtype=np.float64)
        boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, w)
        boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, h)
        out = np.column_stack([boxes, rows[:, 2]])
        out = out[(out[:, 2] > out[:, 0]) & (out[:, 3] > out[:, 1])]
        if self.nms_threshold is not None and len(out):
            xywh = np.column_stack([out[:, :2], out[:, 2:4] - out[:, :2]])
            kept = cv2.dnn.NMSBoxes(xywh.tolist(), out[:, 4].tolist(), 0.0, self.nms_threshold)
            out = out[np.asarray(kept, dtype=np.int64).reshape(-1)]
        return out

    def weights_sha256(self) -> str:
        return self._file_sha256(self.graph_path)

    def config(self) -> dict:
        return {
            "input_size": self.input_size,
            "score_threshold": self.score_threshold,
            "person_label": self.person_label,
            "nms_threshold": self.nms_threshold,
            "text_graph_sha256": self._file_sha256(self.text_graph_path),
        }
