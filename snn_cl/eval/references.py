"""Detectors that learn nothing: the event density, and the event density blurred at a spatial scale.

A learned detector is judged against the strongest of these (docs/eval.md, "References that learn
nothing").  Each reference is named by a short spec string and turns the test sequence's event-density
maps (``[F, H, W]``: input spikes per pixel over the rate window's N_s steps, summed over polarities,
each frame divided by its maximum; :class:`snn_cl.learn.loop.EventWindow`) into maps in ``[0, 1]``
that the same post-processing and scorer read:

=================  =========================================================================
spec               map
=================  =========================================================================
``density``        the density itself (the naive reference)
``box:K``          a K x K box filter (mean over the box, zero beyond the image), then each
                   frame divided by its maximum
``box:WxH``        a W-wide, H-tall box (a person-shaped window), the same way
``gaussian:S``     a Gaussian of standard deviation S pixels (``gaussian:SXxSY``: one per axis)
=================  =========================================================================

Dividing each frame by its maximum makes d_th a fraction of the frame's peak, as for the naive
density, so that one threshold sweep covers every frame.  The filters are OpenCV's (``boxFilter``,
``GaussianBlur``) with zero padding: no events beyond the sensor's edge.  Which scale is "the
reference" of a run is a setting (:class:`~snn_cl.eval.EvalSettings` ``reference``), chosen on the
tuning split and fixed for the reported folds.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

__all__ = ["ReferenceSpec", "parse_reference", "reference_maps", "reference_label", "REFERENCE_KINDS"]

REFERENCE_KINDS = ("density", "box", "gaussian")
_SPEC = re.compile(r"^(density|box|gaussian)(?::(\d+(?:\.\d+)?)(?:x(\d+(?:\.\d+)?))?)?$")


@dataclass(frozen=True)
class ReferenceSpec:
    """A parsed reference: ``kind`` and its window ``(width, height)`` in pixels (box side or Gaussian
    standard deviation; ``None`` for the plain density)."""

    kind: str
    size: tuple[float, float] | None = None

    @property
    def name(self) -> str:
        if self.size is None:
            return self.kind
        w, h = (f"{v:g}" for v in self.size)
        return f"{self.kind}:{w}" if w == h else f"{self.kind}:{w}x{h}"


def parse_reference(spec) -> ReferenceSpec:
    """``"density"``, ``"box:10"``, ``"box:6x16"``, ``"gaussian:3"``, ``"gaussian:2x5"`` as a
    :class:`ReferenceSpec`; a ``ValueError`` naming the spec otherwise."""
    match = _SPEC.match(str(spec).strip()) if isinstance(spec, str) else None
    if match is None:
        raise ValueError(
            f"reference: expected 'density', 'box:K', 'box:WxH', 'gaussian:S' or 'gaussian:SXxSY' "
            f"(positive sizes in pixels), got {spec!r}"
        )
    kind, w, h = match.groups()
    if kind == "density":
        if w is not None:
            raise ValueError(f"reference: 'density' takes no size, got {spec!r}")
        return ReferenceSpec("density")
    if w is None:
        raise ValueError(f"reference: {kind!r} needs a size ('{kind}:K' or '{kind}:WxH'), got {spec!r}")
    width = float(w)
    height = width if h is None else float(h)
    if width <= 0 or height <= 0 or (kind == "box" and (width != int(width) or height != int(height))):
        raise ValueError(f"reference: expected positive sizes (whole pixels for a box), got {spec!r}")
    return ReferenceSpec(kind, (width, height))


def reference_label(spec) -> str:
    """A legend label: ``"event density"``, ``"events, box 6x16 px"``, ``"events, Gaussian 3 px"``."""
    ref = parse_reference(spec) if not isinstance(spec, ReferenceSpec) else spec
    if ref.kind == "density":
        return "event density"
    w, h = (f"{v:g}" for v in ref.size)
    size = w if w == h else f"{w}x{h}"
    return f"events, {'box' if ref.kind == 'box' else 'Gaussian'} {size} px"


def _frame_max_normalised(maps: np.ndarray) -> np.ndarray:
    peak = maps.reshape(maps.shape[0], -1).max(axis=1) if maps.size else np.zeros(0)
    return (maps / np.where(peak > 0, peak, 1.0)[:, None, None]).astype(np.float32)


def reference_maps(density, spec) -> np.ndarray:
    """The reference ``spec`` (a string or :class:`ReferenceSpec`) of ``density`` maps ``[F, H, W]``
    (non-negative), as ``[F, H, W]`` float32 maps in ``[0, 1]``."""
    import cv2

    ref = parse_reference(spec) if not isinstance(spec, ReferenceSpec) else spec
    density = np.asarray(density, np.float32)
    if density.ndim != 3:
        raise ValueError(f"reference_maps: expected density maps [F, H, W], got shape {density.shape}")
    if ref.kind == "density":
        return density
    out = np.empty_like(density)
    w, h = ref.size
    for i, frame in enumerate(density):
        if ref.kind == "box":
            out[i] = cv2.boxFilter(frame, -1, (int(w), int(h)), normalize=True, borderType=cv2.BORDER_CONSTANT)
        else:
            out[i] = cv2.GaussianBlur(frame, (0, 0), sigmaX=w, sigmaY=h, borderType=cv2.BORDER_CONSTANT)
    np.clip(out, 0.0, None, out=out)  # the filters' rounding must not make negative attention
    return _frame_max_normalised(out)
