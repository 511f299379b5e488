"""The rope-specific half of the planner: grasp points on the rope, goal costs.

The planner as a whole: docs/design.md, Planner.

The generic optimiser in `cem` sees only two things from here: `GraspOnRope`, its
`SampleConstraint`, and a cost from `make_goal_cost`, its `cost_fn`. No model code is imported;
the caller passes the predictor in, already closed over the current mask.

Costs (`COSTS`) of a predicted final mask p (probabilities) against the binary goal g:
- `bce`: the paper's, binary cross-entropy per pixel. On thin ropes it goes nearly flat: a
  prediction one pixel off the goal costs about as much as one ten pixels off.
- `blur`: BCE to the goal blurred by a Gaussian of `BLUR_SIGMA_PX`, so near misses cost less.
- `chamfer`: a Chamfer-like distance in pixels: the mean distance of the predicted mass to the
  goal (p weighted by the goal's distance transform) plus the mean distance of the goal's
  pixels to the predicted rope (p > 0.5), averaged. It grows with the distance of a miss.
- `latent`: squared distance between the predicted final latent state and the encoded goal,
  or the model's own distance between latent states where it has one (`latent_distance`: the
  `centreline` model's mean vertex distance, in the better of the goal's two orderings); it
  needs no decoding (the planner hands it latents, `COST_INPUT`).
- `mixed`: `latent` plus `chamfer`, each divided by its value for doing nothing (the current
  state against the goal), so each term is the fraction of the way still to go.

Actions follow `ropedyn.actions`: u = (x, y, l, theta) with the grasp point (x, y) in pixel
coordinates, pixel (row r, column c) covering [c, c + 1) x [r, r + 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from ropedyn.actions import IMAGE_SIZE
from ropedyn.evaluation.metrics import EMPTY_CHAMFER_PENALTY, squared_distance_to_mask
from ropedyn.masks import as_mask, as_mask_batch, gaussian_blur, pixel_bce

COSTS = ("bce", "blur", "chamfer", "latent", "mixed")
COST_INPUT = {"bce": "mask", "blur": "mask", "chamfer": "mask", "latent": "latent"}
COST_INPUT["mixed"] = "both"
# Chosen by closed-loop results (docs/planning-study.md): `latent` plans as well as any other
# cost, one-step and multi-step, in far less time per plan, as it decodes nothing.
DEFAULT_COST = "latent"
# Floors of the `mixed` cost's no-op scales: a current state already at the goal must not
# divide by zero (a quarter pixel of Chamfer distance; latent states are O(1) per unit).
_MIN_CHAMFER_SCALE, _MIN_LATENT_SCALE = 0.25, 1e-6
BLUR_SIGMA_PX = 1.5

# Jitter stays this far inside the pixel's edges: in float32, 49 + (1 - 2^-24) rounds to 50.0,
# which would floor onto the next pixel.
_EDGE_MARGIN = 1e-3


def rope_pixels(mask: Tensor) -> Tensor:
    """Centres (x, y) = (col + 0.5, row + 0.5) of the pixels > 0.5; shape P x 2, float32."""
    rows, cols = torch.nonzero(as_mask(mask) > 0.5, as_tuple=True)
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
    on = as_mask(mask) > 0.5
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


def uniform_on_rope(n: int, mask: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """n grasp points (x, y), shape n x 2: a rope pixel uniformly at random, then a uniform
    point inside it (kept 1e-3 inside its edges). Every rope pixel has probability 1 / P."""
    on = as_mask(mask) > 0.5
    rows, cols = torch.nonzero(on, as_tuple=True)
    if rows.numel() == 0:
        raise ValueError("uniform_on_rope: the mask is empty, no rope pixel to grasp")
    device = mask.device
    pick = torch.randint(rows.numel(), (n,), generator=generator, device=device)
    inside = torch.rand(n, 2, generator=generator, device=device) * (1 - 2 * _EDGE_MARGIN)
    corner = torch.stack([cols[pick], rows[pick]], dim=1).to(torch.float32)
    return corner + _EDGE_MARGIN + inside


class GraspOnRope:
    """The planner's `SampleConstraint`: the first action's grasp point lies on the rope.

    mask: the current mask, 50 x 50. The first CEM iteration draws grasp points uniformly over
    rope pixels (`uniform_on_rope`); later draws that miss are redrawn by the optimiser, and the
    few that still miss are snapped (`snap_to_rope`). Steps 2..H keep their grasp points: the
    masks they act on are predictions, not the current mask.
    """

    def __init__(self, mask: Tensor) -> None:
        self.mask = as_mask(mask) > 0.5
        if not self.mask.any():
            raise ValueError("the current mask is empty: there is no rope pixel to grasp")

    def initial(self, uniform: Tensor, generator: torch.Generator | None) -> Tensor:
        out = uniform.clone()
        mask = self.mask.to(uniform.device)
        out[:, 0, :2] = uniform_on_rope(len(out), mask, generator).to(out)
        return out

    def feasible(self, candidates: Tensor) -> Tensor:
        return _on_rope(candidates[:, 0, :2], self.mask.to(candidates.device))

    def repair(self, candidates: Tensor, generator: torch.Generator | None) -> Tensor:
        return snap_to_rope(candidates, self.mask.float(), generator)


def bce_to_goal(pred: Tensor, goal: Tensor, eps: float = 1e-6) -> Tensor:
    """Mean over the 2500 pixels of the binary cross-entropy of each prediction to the goal.

    pred: probabilities, shape N x 1 x 50 x 50 or N x 50 x 50; goal: binary, shape 50 x 50.
    Returns shape N. The reference planner sums instead; the sum is 2500 times the mean, so
    both rank candidates identically. pred is clamped to [eps, 1 - eps] to stay finite.
    """
    pred = as_mask_batch(pred, "pred", single=False)
    return pixel_bce(pred, as_mask(goal, "goal"), eps)  # goal broadcasts over N


def blurred(goal: Tensor, sigma: float = BLUR_SIGMA_PX) -> Tensor:
    """The goal (50 x 50) convolved with a normalised Gaussian of `sigma` px, then scaled so
    that its maximum is 1 (a rope pixel stays a rope pixel); shape 50 x 50."""
    g = gaussian_blur(as_mask(goal, "goal").float(), sigma)
    return g / g.max().clamp_min(1e-12)


def chamfer_cost(pred: Tensor, goal: Tensor) -> Tensor:
    """The `chamfer` cost (pixels) of predictions N x (1 x) 50 x 50 against a binary goal.

    0.5 * (sum p * D_goal / sum p + mean over goal pixels of D_pred), D_goal the distance to the
    nearest goal pixel, D_pred that to the nearest predicted pixel (p > 0.5). A prediction with
    no pixel above 0.5 gets EMPTY_CHAMFER_PENALTY for the second term; one with no mass at all
    gets it for both. Returns shape N.
    """
    pred = as_mask_batch(pred, "pred", single=False)
    g = as_mask(goal, "goal") > 0.5
    if not g.any():
        raise ValueError("chamfer cost: the goal mask is empty")
    d_goal = squared_distance_to_mask(g[None].to(pred.device))[0].sqrt()  # shape 50 x 50
    mass = pred.sum(dim=(-2, -1))
    forward = (pred * d_goal).sum(dim=(-2, -1)) / mass.clamp_min(1e-6)
    forward = torch.where(mass > 1e-6, forward, torch.full_like(forward, EMPTY_CHAMFER_PENALTY))
    at = g.to(pred.device)
    d_pred = squared_distance_to_mask(pred > 0.5, at=at)  # inf where a prediction is empty
    backward = d_pred.sqrt()[:, at].mean(dim=1)
    backward = torch.nan_to_num(backward, posinf=EMPTY_CHAMFER_PENALTY).clamp_max(
        EMPTY_CHAMFER_PENALTY
    )
    value = 0.5 * (forward + backward)
    bad = torch.isnan(pred).flatten(1).any(dim=1)  # NaN from the model must rank worst
    return torch.where(bad, torch.full_like(value, float("nan")), value)


def latent_cost(g_pred: Tensor, g_goal: Tensor) -> Tensor:
    """Squared Euclidean distance of latent states N x p to the goal's latent (p or 1 x p)."""
    return (g_pred - g_goal.reshape(1, -1)).pow(2).sum(dim=-1)


@dataclass(frozen=True)
class MixedGoal:
    """The `mixed` cost's goal: the goal's latent state and mask, and the no-op's two costs."""

    latent: Tensor  # shape p
    mask: Tensor  # shape 50 x 50
    latent_scale: float
    chamfer_scale: float

    @classmethod
    def from_current(
        cls,
        g_goal: Tensor,
        goal: Tensor,
        g0: Tensor,
        current: Tensor,
        latent_distance: Callable[[Tensor, Tensor], Tensor] | None = None,
    ):
        """Scales from the current state (latent g0, mask 50 x 50): the cost of doing nothing."""
        distance = latent_cost if latent_distance is None else latent_distance
        latent_scale = float(distance(g0.reshape(1, -1), g_goal)[0])
        chamfer_scale = float(chamfer_cost(current.reshape(1, IMAGE_SIZE, IMAGE_SIZE), goal)[0])
        return cls(
            g_goal,
            goal,
            max(latent_scale, _MIN_LATENT_SCALE),
            max(chamfer_scale, _MIN_CHAMFER_SCALE),
        )


def make_goal_cost(
    name: str,
    predict_final: Callable[[Tensor], Tensor],
    goal,
    latent_distance: Callable[[Tensor, Tensor], Tensor] | None = None,
) -> Callable[[Tensor], Tensor]:
    """`cost_fn` for CEMOptimizer.optimize: the cost `name` (see `COSTS`) of each final prediction.

    predict_final: action sequences shape N x H x 4 -> the final prediction, already closed over
    the current mask: masks N x (1 x) 50 x 50 for the mask costs, latent states N x p for
    `latent`, both as a pair for `mixed` (see `COST_INPUT`). goal: a 50 x 50 mask, for
    `latent` the goal's latent state, for `mixed` a `MixedGoal`. latent_distance: (latent
    states N x p, goal's latent) -> N, replacing `latent_cost` in `latent` and `mixed`.
    The returned function maps N x H x 4 -> costs shape N, without autograd; NaN from the model
    is passed through, and the optimiser ranks it worst.
    """
    if name not in COSTS:
        raise ValueError(f"unknown planning cost {name!r}: choose one of {', '.join(COSTS)}")
    distance = latent_cost if latent_distance is None else latent_distance
    if name == "latent":
        score = lambda pred: distance(pred, goal)  # noqa: E731
    elif name == "mixed":

        def score(pred):
            g, mask = pred
            latent = distance(g, goal.latent) / goal.latent_scale
            return latent + chamfer_cost(mask, goal.mask) / goal.chamfer_scale

    else:
        goal = as_mask(goal, "goal")
        if name == "bce":
            score = lambda pred: bce_to_goal(pred, goal)  # noqa: E731
        elif name == "blur":
            soft = blurred(goal)
            score = lambda pred: bce_to_goal(pred, soft)  # noqa: E731
        else:
            score = lambda pred: chamfer_cost(pred, goal)  # noqa: E731

    def cost(actions: Tensor) -> Tensor:
        with torch.no_grad():
            return score(predict_final(actions))

    return cost


def make_rope_cost(
    predict_final: Callable[[Tensor], Tensor], goal: Tensor
) -> Callable[[Tensor], Tensor]:
    """The paper's cost, BCE of the predicted final mask to the goal (`make_goal_cost("bce")`)."""
    return make_goal_cost("bce", predict_final, goal)
