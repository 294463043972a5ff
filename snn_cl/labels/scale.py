"""The people's scale: the oracle's box sizes on a learning sequence, and a network sized to them.

The paper's sizes (coding kernel l = 30, stride d = 5, readout kernel r = 12: an 85-pixel readout
field) suit one walker filling an indoor frame.  Where people are a few pixels wide, a coding patch
spans several of them and the attention map learns places, not people (docs/model.md, "A network
sized to the people").  :func:`network_for_people` derives the three sizes from a person's median
width and height at the network's input:

* coding kernel ``l``: one person wide and a pixel of margin (``round(w) + 1``, at least 4): a patch
  sees a body and its outline, not a crowd;
* stride ``d``: ``round(l / 3)`` (at least 1): three cells across a person, so neighbours get cells of
  their own and every person holds a cell centre;
* readout kernel ``r``: ``round((h - l) / d)`` (at least 1): the readout's field ``(r - 1) d + l`` spans
  about a person's height less one stride, so it reads one standing person and little around them.

On the vtest-drone tuning flights (median boxes 9.0 x 25.4 pixels of the 173 x 130 input) this gives
``l = 10, d = 3, r = 5`` (a 22-pixel readout field).  The rule knows nothing of the data beyond the two medians, so a user's own
footage gets a network at its people's scale without tuning; the constants were chosen on the
tuning split (docs/lab/decisions.md, "A network sized to the people").
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["person_size", "network_for_people"]


def person_size(boxes_per_frame) -> tuple[float, float]:
    """The median ``(width, height)`` of every box of every frame (``[k, 4+]`` arrays, x1 y1 x2 y2).

    Raises ``ValueError`` when there is no box at all (no people to size a network to)."""
    boxes = [np.asarray(b, dtype=np.float64) for b in boxes_per_frame]
    boxes = [b.reshape(-1, b.shape[-1])[:, :4] for b in boxes if b.size]
    if not boxes:
        raise ValueError("person_size: the sequence holds no person box to size the network to")
    all_boxes = np.concatenate(boxes)
    width, height = all_boxes[:, 2] - all_boxes[:, 0], all_boxes[:, 3] - all_boxes[:, 1]
    return float(np.median(width)), float(np.median(height))


def network_for_people(width: float, height: float, input_size: tuple[int, int]) -> dict:
    """``{"kernel_size", "stride", "readout_kernel"}`` for people ``width`` x ``height`` pixels at an
    input of ``input_size = (H, W)`` (module docstring); the kernel is capped at the input's smaller side."""
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value < math.inf):
            raise ValueError(f"network_for_people: expected a positive person {name} in pixels, got {value!r}")
    kernel = min(max(4, round(width) + 1), min(int(input_size[0]), int(input_size[1])))
    stride = max(1, round(kernel / 3))
    readout = max(1, round((height - kernel) / stride))
    return {"kernel_size": int(kernel), "stride": int(stride), "readout_kernel": int(readout)}
