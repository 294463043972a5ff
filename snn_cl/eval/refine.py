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

``refine="sequence_logit"`` calibrates each test sequence on its own, causally: every frame's
logits (``log(a / (1 - a))``, the readout's sigmoid undone) are standardised by the mean and the
standard deviation of all logits of that sequence's frames up to and including it, and put back
through the sigmoid.  A learned readout's output level moves between acquisitions (the frozen
scaler meets other event rates; on the tuning split one fold's maps sit near 1 where the others'
median is 0.2), so the folds peak at different d_th and one threshold for all of them loses what
each fold's own peak had (docs/eval.md, "each test sequence calibrated on its own").  The
standardisation removes a sequence's affine shift of the logits and keeps the ranking within each
frame and, as far as the running statistics move slowly, between frames; it uses nothing a
deployed detector would not have seen by then (no labels, no future frames).

``refine="reference"`` is ``"events"`` with *the reference* (``EvalSettings.reference``, the events
blurred at the people's scale, :mod:`snn_cl.eval.references`) in place of the naive density: the
product scores above the reference only where the learned map adds something the blurred events do
not have (it is scored paired with the reference, seed by seed).

Why they are options and not the SNN's figure: a map that contains the reference can score well
only because the reference does; the raw SNN is always reported beside it (issue "A learner that
clearly beats the detector that learns nothing", item 2).
"""

from __future__ import annotations

import numpy as np

__all__ = ["REFINEMENTS", "refine_maps"]

REFINEMENTS = ("none", "events", "frame_max", "sequence_logit", "reference")


def _per_frame_max_normalised(maps: np.ndarray) -> np.ndarray:
    peak = maps.reshape(maps.shape[0], -1).max(axis=1)
    return maps / np.where(peak > 0, peak, 1.0)[:, None, None]


def _sequence_logit_standardised(maps: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Each frame's logits standardised by the mean and spread of all logits of the frames up to it
    (probabilities clipped to ``[eps, 1 - eps]``, so that a zero is a large negative logit, not -inf)."""
    p = np.clip(maps, eps, 1 - eps).astype(np.float64)
    logits = np.log(p) - np.log1p(-p)
    flat = logits.reshape(logits.shape[0], -1)
    count = np.cumsum(np.full(flat.shape[0], flat.shape[1], np.float64))
    mean = np.cumsum(flat.sum(axis=1)) / count
    var = np.cumsum((flat**2).sum(axis=1)) / count - mean**2
    sd = np.sqrt(np.maximum(var, 1e-12))
    z = (logits - mean[:, None, None]) / sd[:, None, None]
    return 1.0 / (1.0 + np.exp(-z))


def refine_maps(
    attention: np.ndarray, density: np.ndarray, refine: str = "none", reference: np.ndarray | None = None
) -> np.ndarray:
    """``attention`` ``[F, H, W]`` as scored under ``refine`` (``"none"``: unchanged; ``"events"``:
    the per-frame-normalised product with ``density`` (same shape), renormalised to a maximum of 1;
    ``"frame_max"``: each frame divided by its own maximum, ``density`` unused;
    ``"sequence_logit"``: each frame's logits standardised by the running mean and standard deviation
    of the sequence's logits so far, through the sigmoid again, ``density`` unused; ``attention`` must
    then be probabilities, at most 1; ``"reference"``: as ``"events"`` with the ``reference`` maps,
    same shape, in place of ``density``).

    Negative attention (the readout is signed before the map's floor) counts as none: a product of
    two negatives must not become attention.
    """
    if refine not in REFINEMENTS:
        raise ValueError(f"refine: expected one of {REFINEMENTS}, got {refine!r}")
    attention = np.asarray(attention, np.float32)
    if refine == "none":
        return attention
    if refine == "sequence_logit":
        if attention.size and attention.max() > 1.0:
            raise ValueError(
                f"refine='sequence_logit': expected attention in [0, 1] (a sigmoid's), got a maximum of {attention.max():g}"
            )
        return _sequence_logit_standardised(attention).astype(np.float32)
    if refine == "frame_max":
        return _per_frame_max_normalised(np.clip(attention, 0, None)).astype(np.float32)
    if refine == "reference":
        if reference is None:
            raise ValueError("refine='reference': expected the reference's maps (reference=...), got None")
        density = reference
    density = np.asarray(density, np.float32)
    if density.shape != attention.shape:
        raise ValueError(f"refine={refine!r}: its maps {density.shape} and attention {attention.shape} differ")
    product = _per_frame_max_normalised(np.clip(attention, 0, None)) * _per_frame_max_normalised(
        np.clip(density, 0, None)
    )
    return _per_frame_max_normalised(product).astype(np.float32)
