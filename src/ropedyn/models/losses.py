"""The loss terms of SPEC section 1, reduced as the reference code reduces them.

Every term is summed over the batch (not averaged), so with the reference batch of 32 the
weights l1=450, l2=900, l3=10 mean what they meant there. The dynamics term is the L2 norm
(not its square) of the whole batch's latent residual, as in the reference code.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def image_loss(logits: torch.Tensor, target: torch.Tensor, kind: str) -> torch.Tensor:
    """Summed image loss of predicted logits against target masks, any matching shapes.

    'bce': binary cross-entropy of sigmoid(logits), computed from the logits for numerical
    stability (same value as the reference's BCE on probabilities, without its log clamp).
    'mse': squared error of sigmoid(logits), as the paper writes it (SPEC 1)."""
    if kind == "bce":
        return F.binary_cross_entropy_with_logits(logits, target, reduction="sum")
    if kind == "mse":
        return (torch.sigmoid(logits) - target).square().sum()
    raise ValueError(f"image_loss={kind!r}: must be 'bce' or 'mse'")


def action_loss(u_hat: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Summed squared error of reconstructed actions, canonical units (B x 4 each)."""
    return (u_hat - u).square().sum()


def dynamics_loss(g_pred: torch.Tensor, g_next: torch.Tensor) -> torch.Tensor:
    """L2 norm of the batch's latent residual K g + L a - g(t+1), N x p each."""
    return torch.linalg.vector_norm(g_pred - g_next)
