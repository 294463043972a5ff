"""The supervised loss of the readout: focal loss (eqs. ``foc1``, ``foc2``) with median frequency balancing.

Section ``wherethresh``: the per-entry focal loss ``L_i = -(1 - p_i)^gamma log p_i`` (``p_i`` the
readout's probability of the true class of entry ``i``) is weighted by ``w_i = f_m / N_class,i``,
``N_class,i`` the number of entries of the label map in the class of entry ``i`` and ``f_m`` the mean
of ``N_0`` and ``N_1``.  The pruning threshold theta_th = 0.2 of the same section compares with a
per-entry loss level, hence the default reduction ``"weighted_mean"``, ``sum_i w_i L_i / sum_i w_i``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = ["median_frequency_weights", "focal_loss", "REDUCTIONS"]

#: what :func:`focal_loss` can return
REDUCTIONS = ("none", "sum", "weighted_mean")


def _binary(where, target):
    if not isinstance(target, torch.Tensor):
        raise ValueError(f"{where}: expected target to be a torch.Tensor, got {type(target).__name__}")
    if target.dtype != torch.bool and bool(((target != 0) & (target != 1)).any()):
        raise ValueError(
            f"{where}: expected a binary target (label map of 0 and 1), got other values "
            f"(e.g. {target[(target != 0) & (target != 1)][0].item()})"
        )
    return target


def median_frequency_weights(target: torch.Tensor) -> torch.Tensor:
    """Median frequency balancing weights ``w_i = f_m / N_class,i`` (section ``wherethresh``), per map.

    ``target`` is ``[..., D_x, D_y]`` of 0/1: each ``[D_x, D_y]`` map (the last two dimensions) is
    balanced on its own.  With ``K = N_0 + N_1`` entries and ``f_m = K / 2``, a one is weighted
    ``K / (2 N_1)`` and a zero ``K / (2 N_0)``, so each class carries half of the map's total weight
    ``sum_i w_i = K``.  A map holding one class only (a frame without people, or a box covering the
    whole map) gets ``w_i = 1`` everywhere, the same total ``K``: its weighted mean is the plain mean
    (the formula read literally gives ``(K/2)/K = 1/2``: the same weighted mean, but half the total
    weight of a map with a person in a batch or under ``reduction="sum"``).
    Returns float32 (float64 for a float64 target), the target's shape.
    """
    target = _binary("median_frequency_weights", target)
    if target.ndim < 2:
        raise ValueError(
            f"median_frequency_weights: expected target of shape [..., D_x, D_y], got {list(target.shape)}"
        )
    dtype = target.dtype if target.dtype in (torch.float32, torch.float64) else torch.float32
    ones = target.to(dtype)
    entries = target.shape[-1] * target.shape[-2]
    n_ones = ones.sum(dim=(-2, -1), keepdim=True)
    n_zeros = entries - n_ones
    f_m = entries / 2.0
    weights = torch.where(ones > 0, f_m / n_ones.clamp_min(1), f_m / n_zeros.clamp_min(1))  # clamp: unused 0/0
    one_class = (n_ones == 0) | (n_zeros == 0)
    return torch.where(one_class, torch.ones_like(weights), weights)


def focal_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    gamma: float = 0.5,
    weights: torch.Tensor | None = None,
    reduction: str = "weighted_mean",
) -> torch.Tensor:
    """Focal loss (eqs. ``foc1``, ``foc2``) of readout logits against a binary label map.

    ``L_i = -(1 - p_i)^gamma log p_i`` with ``p_i = sigmoid(z_i)`` where ``y_i = 1`` and
    ``1 - sigmoid(z_i)`` where ``y_i = 0``.  Computed from the logits without forming ``p``: with the
    sign ``s = 2 y - 1``, ``log p_i = logsigmoid(s z_i)`` and ``(1 - p_i)^gamma =
    exp(gamma logsigmoid(-s z_i))``, finite with finite gradients at any logit (forming
    ``(1 - p)^gamma`` directly has an infinite derivative where ``p`` rounds to 1 and ``gamma < 1``).
    ``gamma = 0`` is the binary cross-entropy.

    Args:
        logits: readout logits ``z`` (e.g. ``[B, 1, D_x, D_y]``).
        target: the label map ``y`` (0/1, bool or float), the same shape.
        gamma: the focusing parameter (0.5, section ``choosegamma``), >= 0.
        weights: per-entry weights ``w_i`` of the same shape (typically
            :func:`median_frequency_weights` of ``target``); None weights every entry 1.
        reduction: ``"none"``: ``w_i L_i`` per entry; ``"sum"``: ``sum_i w_i L_i``;
            ``"weighted_mean"``: ``sum_i w_i L_i / sum_i w_i`` (a per-entry loss level, what
            theta_th = 0.2 is compared with; with median-frequency weights, the mean of the ones' mean
            loss and the zeros' mean loss, averaged over the maps).
    """
    where = "focal_loss"
    if not isinstance(logits, torch.Tensor) or not logits.is_floating_point():
        raise ValueError(
            f"{where}: expected floating-point logits, got "
            f"{logits.dtype if isinstance(logits, torch.Tensor) else type(logits).__name__}"
        )
    target = _binary(where, target)
    if target.shape != logits.shape:
        raise ValueError(
            f"{where}: expected target of the logits' shape {list(logits.shape)}, got {list(target.shape)}"
        )
    if weights is not None and (not isinstance(weights, torch.Tensor) or weights.shape != logits.shape):
        got = list(weights.shape) if isinstance(weights, torch.Tensor) else type(weights).__name__
        raise ValueError(f"{where}: expected weights of the logits' shape {list(logits.shape)}, got {got}")
    if not (isinstance(gamma, (int, float)) and not isinstance(gamma, bool) and math.isfinite(gamma) and gamma >= 0):
        raise ValueError(f"{where}: expected a finite gamma >= 0, got {gamma!r}")
    if reduction not in REDUCTIONS:
        raise ValueError(f"{where}: expected reduction 'none', 'sum' or 'weighted_mean', got {reduction!r}")
    signed = torch.where(target.to(torch.bool), logits, -logits)  # s z
    loss = -F.logsigmoid(signed)  # -log p
    if gamma:
        loss = loss * torch.exp(gamma * F.logsigmoid(-signed))  # (1 - p)^gamma
    if weights is not None:
        loss = loss * weights.to(loss.dtype)
    if reduction == "none":
        return loss
    if reduction == "sum":
        return loss.sum()
    total_weight = weights.to(loss.dtype).sum() if weights is not None else loss.new_tensor(float(loss.numel()))
    return loss.sum() / total_weight
