"""The learned detector as a small inference file: the weights and statistics inference needs, nothing else.

A resume checkpoint (:meth:`ContinualDetector.checkpoint_state`, ``checkpoint.pt`` of a run) holds the
whole learning state so that a run continues bit for bit: the error layer's membranes and currents,
the STDP and TD traces, the rate window, Adam's moments -- about 23 MB at the paper's sizes for a
514 KB model.  Inference needs only Phi, W~, the readout and the scaler's statistics
(:meth:`ContinualDetector.inference_state_dict`): :func:`save_inference` writes those with the
learner config (about 0.5 MB at the paper's sizes), :func:`load_inference` rebuilds the
inference-only network (:meth:`ContinualDetector.export_inference`'s) from it.

The file is a ``torch.save`` of tensors and plain values, read back with ``torch.load(...,
weights_only=True)``: loading it never unpickles code.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from snn_cl._atomic import atomic_path

from .detector import ContinualDetector, LearnerConfig

__all__ = ["INFERENCE_FORMAT", "save_inference", "load_inference"]

#: the ``format`` entry of an inference file (a version suffix changes when its layout does)
INFERENCE_FORMAT = "snn_cl.inference/1"


def save_inference(detector: ContinualDetector, path) -> Path:
    """Write ``detector``'s inference state (learned weights, scaler statistics) and config to ``path``
    (atomically: a temp file, then a rename); returns the path.  ``detector`` may be a learner or an
    inference-only network; its dynamics (membranes, traces, window) are not saved: a loaded network
    starts at rest."""
    if not isinstance(detector, ContinualDetector):
        raise TypeError(f"save_inference: expected a ContinualDetector, got {type(detector).__name__}")
    path = Path(os.fspath(path))
    from snn_cl._version import __version__

    payload = {
        "format": INFERENCE_FORMAT,
        "snn_cl_version": __version__,
        "config": detector.config.to_dict(),
        "streams": detector.n_streams,  # an inference network of B streams keeps B scalers' statistics
        "state": {k: v.detach().cpu() for k, v in detector.inference_state_dict().items()},
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_inference(path, *, map_location="cpu", **test_time) -> ContinualDetector:
    """The inference-only network saved by :func:`save_inference`, in ``eval()`` mode.

    ``test_time``: learner fields that act at test time and may differ from the stored config
    (e.g. ``scaler_adapts_in_eval=True``).  A file that is not an inference file is refused with one
    line naming it."""
    path = Path(os.fspath(path))
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such inference file")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same one line
        raise ValueError(f"{path}: not a snn_cl inference file ({type(exc).__name__}: {exc})") from None
    if not isinstance(payload, dict) or payload.get("format") != INFERENCE_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        hint = " (a resume checkpoint? load it with ContinualDetector.load_checkpoint_state)" if found is None else ""
        raise ValueError(f"{path}: expected an inference file of format {INFERENCE_FORMAT!r}, got {found!r}{hint}")
    config = LearnerConfig(**{**payload["config"], **test_time})
    net = ContinualDetector(config, learning_state=False, streams=int(payload.get("streams", 1)))
    missing, unexpected = net.load_state_dict(payload["state"], strict=False)
    learned = ("snn.phi", "snn.w_tilde", "readout.", "scaler.")
    bad = [k for k in missing if k.startswith(learned)]
    if bad or unexpected:
        raise ValueError(
            f"{path}: the inference state does not fit its config (missing {bad}, unexpected {unexpected})"
        )
    return net.eval()
