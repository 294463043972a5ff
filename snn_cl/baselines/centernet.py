"""CenterNet's head for the CNN baselines: targets, loss and decoding ("Objects as Points", Zhou et al. 2019).

Why a centre heatmap and not SqueezeDet's anchors: the scorer (sec. ``expres``, :func:`snn_cl.eval.pr_curve`)
turns an attention map into detections by thresholding it at d_th and clustering, and matches them
to people by their centroid.  A per-cell person-centre score is exactly such a map's source, needs
no anchor shapes tuned to a crowd of 10-40-pixel pedestrians, and gives each box a calibrated score
(the heatmap peak) to fill the box with, so that the d_th sweep traces a precision-recall curve
(:func:`snn_cl.eval.box_attention_map` with ``fill="score"``).

Per output cell (stride R = 8): a heatmap logit, the box's log width and height in cells, and the
centre's offset inside its cell.  Targets: a Gaussian bump per person at its centre cell, radius from
CenterNet's rule (the largest shift that keeps IoU >= 0.7 with the true box); the per-pixel maximum
where people overlap.  Loss: CenterNet's penalty-reduced focal loss on the heatmap (alpha = 2,
beta = 4, summed and divided by the number of people), plus L1 on log size and on offset at the
people's centre cells.  Log size instead of CenterNet's raw size (weighted 0.1 there): one weight
(1.0) then suits people of every height, the same reason YOLO regresses log scales.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["gaussian_radius", "centernet_targets", "centernet_loss", "decode"]

ALPHA, BETA = 2.0, 4.0  # CenterNet's focal exponents


def gaussian_radius(height: float, width: float, min_overlap: float = 0.7) -> float:
    """CenterNet's radius: the largest corner shift that keeps a box's IoU with the true one >= ``min_overlap``.

    The smallest of the three quadratic cases (both corners inside, both outside, one of each), as in
    the CornerNet / CenterNet reference code; ``height`` and ``width`` in output cells.
    """
    a1, b1 = 1.0, height + width
    c1 = width * height * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + math.sqrt(b1**2 - 4 * a1 * c1)) / 2
    a2, b2 = 4.0, 2 * (height + width)
    c2 = (1 - min_overlap) * width * height
    r2 = (b2 + math.sqrt(b2**2 - 4 * a2 * c2)) / 2
    a3, b3 = 4 * min_overlap, -2 * min_overlap * (height + width)
    c3 = (min_overlap - 1) * width * height
    r3 = (b3 + math.sqrt(b3**2 - 4 * a3 * c3)) / 2
    return min(r1, r2, r3)


def centernet_targets(boxes: np.ndarray, out_size: tuple[int, int], stride: int) -> dict[str, np.ndarray]:
    """Training targets of one frame: ``heatmap [h, w]``, ``size [2, h, w]`` (log w, log h in cells),
    ``offset [2, h, w]`` and ``mask [h, w]`` (1 at the centre cells).

    ``boxes``: ``[k, 4]`` (x1, y1, x2, y2) input pixels.  A centre outside the map is clamped to the
    border cell (a person cut by the image edge still has a cell); where two people share a centre
    cell, the later box's size and offset are kept (the heatmap keeps both peaks at 1).
    """
    h, w = out_size
    heat = np.zeros((h, w), np.float32)
    size = np.zeros((2, h, w), np.float32)
    offset = np.zeros((2, h, w), np.float32)
    mask = np.zeros((h, w), np.float32)
    rows, cols = np.arange(h, dtype=np.float32)[:, None], np.arange(w, dtype=np.float32)[None, :]
    for x1, y1, x2, y2 in np.asarray(boxes, np.float64).reshape(-1, 4)[:, :4]:
        bw, bh = max((x2 - x1) / stride, 1e-3), max((y2 - y1) / stride, 1e-3)
        cx = min(max((x1 + x2) / 2 / stride, 0.0), w - 1e-3)
        cy = min(max((y1 + y2) / 2 / stride, 0.0), h - 1e-3)
        ix, iy = int(cx), int(cy)
        radius = max(0, int(gaussian_radius(bh, bw)))
        sigma = (2 * radius + 1) / 6
        bump = np.exp(-((cols - ix) ** 2 + (rows - iy) ** 2) / (2 * sigma * sigma)).astype(np.float32)
        np.maximum(heat, bump, out=heat)
        heat[iy, ix] = 1.0
        size[:, iy, ix] = (math.log(bw), math.log(bh))
        offset[:, iy, ix] = (cx - ix, cy - iy)
        mask[iy, ix] = 1.0
    return {"heatmap": heat, "size": size, "offset": offset, "mask": mask}


def centernet_loss(
    output: torch.Tensor, heatmap: torch.Tensor, size: torch.Tensor, offset: torch.Tensor, mask: torch.Tensor
) -> dict[str, torch.Tensor]:
    """The loss of a batch: ``{"heatmap", "size", "offset", "total"}`` (see the module docstring).

    ``output [B, 5, h, w]`` from :class:`~snn_cl.baselines.squeezenet.SqueezeCenterNet`; targets as
    :func:`centernet_targets` gives them, stacked.  Heatmap terms are computed from the logit
    (``logsigmoid``), which stays finite where ``sigmoid`` would round to 0 or 1.
    """
    logit = output[:, 0]
    log_p, log_not_p = F.logsigmoid(logit), F.logsigmoid(-logit)
    p = log_p.exp()
    positive = heatmap.eq(1.0).float()
    n_people = positive.sum().clamp_min(1.0)
    pos = -((1 - p) ** ALPHA * log_p * positive).sum()
    neg = -((1 - heatmap) ** BETA * p**ALPHA * log_not_p * (1 - positive)).sum()
    heat_loss = (pos + neg) / n_people
    m = mask.unsqueeze(1)
    n_cells = mask.sum().clamp_min(1.0)
    size_loss = (F.l1_loss(output[:, 1:3], size, reduction="none") * m).sum() / n_cells
    offset_loss = (F.l1_loss(output[:, 3:5], offset, reduction="none") * m).sum() / n_cells
    return {
        "heatmap": heat_loss,
        "size": size_loss,
        "offset": offset_loss,
        "total": heat_loss + size_loss + offset_loss,
    }


def decode(
    output: torch.Tensor, stride: int, image_size: tuple[int, int], top_k: int = 20, min_score: float = 0.01
) -> list[np.ndarray]:
    """Boxes per image, ``[k, 5]`` float64 (x1, y1, x2, y2, score) in input pixels, best first.

    Peaks are the cells whose score is the maximum of their 3 x 3 neighbourhood (CenterNet's
    max-pool "NMS"); the ``top_k`` best with score >= ``min_score`` become boxes, clipped to the image
    (``image_size = (height, width)``).
    """
    scores = torch.sigmoid(output[:, 0])
    peaks = scores.eq(F.max_pool2d(scores.unsqueeze(1), 3, stride=1, padding=1).squeeze(1))
    scores = torch.where(peaks, scores, torch.zeros_like(scores))
    B, h, w = scores.shape
    k = min(top_k, h * w)
    best, index = scores.reshape(B, -1).topk(k, dim=1)
    H, W = image_size
    out = []
    for b in range(B):
        keep = best[b] >= min_score
        idx, sc = index[b][keep], best[b][keep]
        iy, ix = idx // w, idx % w
        cx = (ix.float() + output[b, 3].reshape(-1)[idx]) * stride
        cy = (iy.float() + output[b, 4].reshape(-1)[idx]) * stride
        bw = output[b, 1].reshape(-1)[idx].clamp(max=8.0).exp() * stride
        bh = output[b, 2].reshape(-1)[idx].clamp(max=8.0).exp() * stride
        boxes = torch.stack(
            [
                (cx - bw / 2).clamp(0, W),
                (cy - bh / 2).clamp(0, H),
                (cx + bw / 2).clamp(0, W),
                (cy + bh / 2).clamp(0, H),
                sc,
            ],
            dim=1,
        )
        out.append(boxes.double().numpy())
    return out
