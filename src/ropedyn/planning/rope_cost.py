"""The rope-specific half of the planner (SPEC section 6): grasp points on the rope, BCE to goal.

The generic optimiser in `cem` sees only two closures from here: `make_snap_transform`, its
`sample_transform`, and `make_rope_cost`, its `cost_fn`. No model code is imported; the caller
passes the predictor in, already closed over the current mask.

Actions follow `ropedyn.actions`: u = (x, y, l, theta) with the grasp point (x, y) in pixel
coordinates, pixel (row r, column c) covering [c, c + 1) x [r, r + 1).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from ropedyn.actions import IMAGE_SIZE

# Jitter stays this far inside the pixel's edges: in float32, 49 + (1 - 2^-24) rounds to 50.0,
# which would floor onto the next pixel.
_EDGE_MARGIN = 1e-3


def _as_mask(mask: Tensor, name: str = "mask") -> Tensor:
    """A single mask of shape 50 x 50 or 1 x 50 x 50 (or 1 x 1 x 50 x 50) -> 50 x 50."""
    m = mask.reshape(mask.shape[-2:]) if mask.numel() == IMAGE_SIZE**2 else mask
    if m.shape != (IMAGE_SIZE, IMAGE_SIZE):
        raise ValueError(f"{name} must be one 50 x 50 mask, got shape {tuple(mask.shape)}")
    return m


def rope_pixels(mask: Tensor) -> Tensor:
    """Centres (x, y) = (col + 0.5, row + 0.5) of the pixels > 0.5; shape P x 2, float32."""
    rows, cols = torch.nonzero(_as_mask(mask) > 0.5, as_tuple=True)
    return torch.stack([cols, rows], dim=1).to(torch.float32) + 0.5


def _on_rope(points: Tensor, on: Tensor) -> Tensor:
    """points: shape N x 2 as (x, y); on: bool 50 x 50. Returns bool N: the pixel under each."""
    idx = points.floor().long().clamp(0, IMAGE_SIZE - 1)  # x = 50 belongs to the last column
    return on[idx[:, 1], idx[:, 0]]


def snap_to_rope(actions: Tensor, mask: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Move every first-step grasp point that misses the rope onto the nearest rope pixel.

    actions: shape N x H x A (A >= 2, (x, y) first); mask: shape 50 x 50. Returns a new tensor
    of shape N x H x A. A point already on a rope pixel is left exactly as it is; any other goes
    to the nearest rope pixel centre (Euclidean; ties to the first in row-major order) plus a
    uniform jitter of up to +-0.5 px (kept 1e-3 inside the pixel), drawn from `generator`; with
    generator None there is no jitter. Algorithm 1 resamples until the point lands on the rope;
    snapping gives the same support in one bounded, vectorised step. Steps 2..H keep their
    grasp points: the masks they act on are predictions, not the current mask.
    """
    on = _as_mask(mask) > 0.5
    pixels = rope_pixels(mask).to(actions.device)  # shape P x 2
    if pixels.shape[0] == 0:
        raise ValueError("snap_to_rope: the current mask is empty, no rope pixel to grasp")
    out = actions.clone()
    grasp = actions[:, 0, :2]  # shape N x 2
    miss = ~_on_rope(grasp, on.to(actions.device))
    if not miss.any():
        return out
    nearest = torch.cdist(grasp.float(), pixels).argmin(dim=1)  # shape N
    target = pixels[nearest]
    if generator is not None:
        u = torch.rand(target.shape, generator=generator, device=target.device)
        target = target + (u - 0.5) * (1.0 - 2 * _EDGE_MARGIN)
    out[:, 0, :2] = torch.where(miss[:, None], target.to(actions.dtype), grasp)
    return out


def make_snap_transform(
    mask: Tensor, generator: torch.Generator | None = None
) -> Callable[[Tensor], Tensor]:
    """`sample_transform` for CEMOptimizer.optimize: N x H x A -> N x H x A onto this mask."""
    if rope_pixels(mask).shape[0] == 0:
        raise ValueError("make_snap_transform: the current mask is empty, no rope pixel to grasp")

    def transform(actions: Tensor) -> Tensor:
        return snap_to_rope(actions, mask, generator)

    return transform


def bce_to_goal(pred: Tensor, goal: Tensor, eps: float = 1e-6) -> Tensor:
    """Mean over the 2500 pixels of the binary cross-entropy of each prediction to the goal.

    pred: probabilities, shape N x 1 x 50 x 50 or N x 50 x 50; goal: binary, shape 50 x 50.
    Returns shape N. The reference planner sums instead; the sum is 2500 times the mean, so
    both rank candidates identically. pred is clamped to [eps, 1 - eps] to stay finite.
    """
    if pred.ndim == 4 and pred.shape[1] == 1:
        pred = pred[:, 0]
    if pred.ndim != 3 or pred.shape[-2:] != (IMAGE_SIZE, IMAGE_SIZE):
        raise ValueError(
            f"pred must have shape N x 50 x 50 or N x 1 x 50 x 50, got {tuple(pred.shape)}"
        )
    g = _as_mask(goal, "goal").to(pred)
    p = pred.clamp(eps, 1.0 - eps)
    bce = -(g * torch.log(p) + (1.0 - g) * torch.log1p(-p))  # goal broadcasts over N
    return bce.mean(dim=(-2, -1))


def make_rope_cost(
    predict_final: Callable[[Tensor], Tensor], goal: Tensor
) -> Callable[[Tensor], Tensor]:
    """`cost_fn` for CEMOptimizer.optimize: BCE of the predicted final mask to the goal.

    predict_final: action sequences shape N x H x 4 -> final predicted masks shape N x 50 x 50
    (or N x 1 x 50 x 50), already closed over the current mask. goal: shape 50 x 50. The
    returned function maps N x H x 4 -> costs shape N and runs without autograd; NaN from the
    model is passed through, and the optimiser ranks it worst.
    """
    goal = _as_mask(goal, "goal")

    def cost(actions: Tensor) -> Tensor:
        with torch.no_grad():
            return bce_to_goal(predict_final(actions), goal)

    return cost
