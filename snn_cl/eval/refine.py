"""Attention refined at input resolution with the events: an option beyond the paper, never a silent default.

The readout's map lives on the 21 x 29 cell grid (stride 5, 30 x 30 receptive fields) and is
interpolated back to the 130 x 173 input; its blobs are as coarse as the cells.  The event-density
reference has the input's resolution but no notion of people.  ``refine="events"`` multiplies the
two, frame by frame: each map is first divided by its own maximum (so neither scale wins), their
product is divided by its maximum again, so that the d_th sweep over [0, 1] covers it as it covers
the raw maps.  A pixel then needs both the learned attention *and* recent events to be detected.

``refine="frame_max"`` only divides each frame's attention by its own maximum, the normalisation the
event-density reference gets: d_th then means a fraction of the frame's peak, not a fixed logit.  It
adds no events; it asks whether the raw map fails at one threshold across frames and acquisitions
(calibration) rather than in ranking places within a frame.

Why they are options and not the SNN's figure: a map that contains the reference can score well
only because the reference does; the raw SNN is always reported beside it (issue "A learner that
clearly beats the detector that learns nothing", item 2).
"""

from __future__ import annotations

import numpy as np

__all__ = ["REFINEMENTS", "refine_maps"]

REFINEMENTS = ("none", "events", "frame_max")


def _per_frame_max_normalised(maps: np.ndarray) -> np.ndarray:
    peak = maps.reshape(maps.shape[0], -1).max(axis=1)
    return maps / np.where(peak > 0, peak, 1.0)[:, None, None]


def refine_maps(attention: np.ndarray, density: np.ndarray, refine: str = "none") -> np.ndarray:
    """``attention`` ``[F, H, W]`` as scored under ``refine`` (``"none"``: unchanged; ``"events"``:
    the per-frame-normalised product with ``density`` (same shape), renormalised to a maximum of 1;
    ``"frame_max"``: each frame divided by its own maximum, ``density`` unused).

    Negative attention (the readout is signed before the map's floor) counts as none: a product of
    two negatives must not become attention.
    """
    if refine not in REFINEMENTS:
        raise ValueError(f"refine: expected one of {REFINEMENTS}, got {refine!r}")
    attention = np.asarray(attention, np.float32)
    if refine == "none":
        return attention
    if refine == "frame_max":
        return _per_frame_max_normalised(np.clip(attention, 0, None)).astype(np.float32)
    density = np.asarray(density, np.float32)
    if density.shape != attention.shape:
        raise ValueError(f"refine='events': density {density.shape} and attention {attention.shape} differ")
    product = _per_frame_max_normalised(np.clip(attention, 0, None)) * _per_frame_max_normalised(
        np.clip(density, 0, None)
    )
    return _per_frame_max_normalised(product).astype(np.float32)
