"""The paper's loss terms (docs/design.md, The method), reduced as the reference code reduces
them.

Every term is summed over the batch (not averaged), so with the reference batch of 32 the
weights l1=450, l2=900, l3=10 mean what they meant there. The dynamics term is the L2 norm
(not its square) of the whole batch's latent residual, as in the reference code.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ropedyn.actions import ACTION_SCALE


def image_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    kind: str,
    dice_weight: float = 0.0,
    pos_weight: float = 1.0,
) -> torch.Tensor:
    """Summed image loss of predicted logits against target masks (..., 1, 50, 50).

    'bce': binary cross-entropy of sigmoid(logits), computed from the logits for numerical
    stability (same value as the reference's BCE on probabilities, without its log clamp).
    'mse': squared error of sigmoid(logits), as the paper writes it.
    pos_weight: each rope pixel's term (target 1) counts that many times, a background
    pixel's once (1: the plain sum; the masks are about 97% background).
    dice_weight > 0 adds that many times the soft Dice loss of each mask, summed
    (`dice_loss`)."""
    if not pos_weight > 0:  # also rejects NaN
        raise ValueError(f"pos_weight must be positive, got {pos_weight}")
    weight = None if pos_weight == 1 else 1 + (pos_weight - 1) * target
    if kind == "bce":
        loss = F.binary_cross_entropy_with_logits(logits, target, weight, reduction="sum")
    elif kind == "mse":
        err = (torch.sigmoid(logits) - target).square()
        loss = (err if weight is None else weight * err).sum()
    else:
        raise ValueError(f"image_loss={kind!r}: must be 'bce' or 'mse'")
    if dice_weight > 0:
        loss = loss + dice_weight * dice_loss(torch.sigmoid(logits), target).sum()
    return loss


def dice_loss(p: torch.Tensor, target: torch.Tensor, smooth: float = 1.0) -> torch.Tensor:
    """1 - soft Dice coefficient of each mask (..., 1, 50, 50) -> (...,), in [0, 1].

    1 - (2 sum(p t) + s) / (sum p + sum t + s): a soft IoU-like score that, unlike summed BCE,
    counts a faded rope (p < 0.5 on its pixels) as a miss in proportion to the rope's size."""
    inter = (p * target).sum(dim=(-3, -2, -1))
    total = p.sum(dim=(-3, -2, -1)) + target.sum(dim=(-3, -2, -1))
    return 1 - (2 * inter + smooth) / (total + smooth)


def action_loss(u_hat: torch.Tensor, u: torch.Tensor, units: str = "canonical") -> torch.Tensor:
    """Summed squared error of reconstructed actions (B x 4 each, canonical order and units).

    'canonical': in the action's own units (the reference code). 'normalized': each component
    divided by its range (50 px, 50 px, 0.14 m, 2 pi), theta's error wrapped to [-pi, pi]
    first, so that 0.01 rad and 2 pi - 0.01 rad count as close."""
    if units == "canonical":
        return (u_hat - u).square().sum()
    if units != "normalized":
        raise ValueError(f"action_loss units={units!r}: must be 'canonical' or 'normalized'")
    d = u_hat - u
    theta = torch.remainder(d[..., 3:] + math.pi, 2 * math.pi) - math.pi
    scale = torch.tensor(ACTION_SCALE, dtype=d.dtype, device=d.device)
    return (torch.cat([d[..., :3], theta], dim=-1) / scale).square().sum()


def dynamics_loss(g_pred: torch.Tensor, g_next: torch.Tensor) -> torch.Tensor:
    """L2 norm of the batch's latent residual K g + L a - g(t+1), N x p each."""
    return torch.linalg.vector_norm(g_pred - g_next)
