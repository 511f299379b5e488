"""Per-mask metrics between predicted and true rope masks (docs/design.md, Evaluation).

Every metric takes a prediction and a target of shape B x 50 x 50, B x 1 x 50 x 50 or 50 x 50
(a single mask counts as B = 1) and returns one value per sample, shape B. Predictions are
probabilities in [0, 1]; targets are binary. Shapes must match after the channel is dropped.

Scale of the pixel scores: `pixel_mse` is the mean of the squared error over the 2500 pixels and
`pixel_sse` the sum (2500 times larger). The paper's Table I state score (0.59 +- 0.27) is called
an "MSE over the 2500 pixels" without its scale: as a mean it would be a 59 % squared error per
pixel, as a sum less than one wrong pixel; the mean times 100 (a sum near 15) would be plausible,
but the paper does not say, so neither function claims to reproduce that number.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ropedyn import masks
from ropedyn.actions import IMAGE_SIZE

# Chamfer distance when exactly one of the two masks is empty: nothing to match against, so
# charge the largest distance two pixels of the image can be apart (its diagonal).
EMPTY_CHAMFER_PENALTY = IMAGE_SIZE * math.sqrt(2.0)
# Chunks of the distance transform's column pass: masks when every pixel is asked (buffers
# of 16 x 50 x 50 x 50 floats, 8 MB), pixels when some are (40,000 x 50 floats, 8 MB).
_MASKS = 16
_PIXELS = 40_000
# Above this fraction of the pixels asked, every pixel's distance is cheaper than the pixels'
# (benchmarks/chamfer.py: a blurry prediction lights 70% of them).
_DENSE = 0.3


def _pair(pred: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
    """pred and target as float B x 50 x 50 of one shape, target in pred's dtype."""
    p, t = masks.as_mask_batch(pred, "pred"), masks.as_mask_batch(target, "target")
    if p.shape != t.shape:
        raise ValueError(f"pred and target shapes differ: {tuple(p.shape)} vs {tuple(t.shape)}")
    return p, t.to(p.dtype)


def pixel_mse(pred: Tensor, target: Tensor) -> Tensor:
    """Mean over the 2500 pixels of (pred - target)^2; shape B."""
    p, t = _pair(pred, target)
    return (p - t).pow(2).mean(dim=(-2, -1))


def pixel_sse(pred: Tensor, target: Tensor) -> Tensor:
    """Sum over the 2500 pixels of (pred - target)^2, i.e. 2500 * pixel_mse; shape B."""
    p, t = _pair(pred, target)
    return (p - t).pow(2).sum(dim=(-2, -1))


def pixel_bce(pred: Tensor, target: Tensor, eps: float = 1e-6) -> Tensor:
    """Mean over the pixels of the binary cross-entropy; shape B.

    pred is clamped to [eps, 1 - eps] first, so predictions of exactly 0 or 1 give a finite
    score (at most -log(eps) per pixel).
    """
    p, t = _pair(pred, target)
    return masks.pixel_bce(p, t, eps)


def iou(pred: Tensor, target: Tensor, threshold: float = 0.5) -> Tensor:
    """Intersection over union of the masks binarised at value > threshold; shape B.

    Both masks empty -> 1.0 (they agree perfectly); exactly one empty -> 0.0 (the union is
    non-empty and the intersection empty, so this is also what the formula gives).
    """
    p, t = _pair(pred, target)
    pb, tb = p > threshold, t > threshold
    inter = (pb & tb).sum(dim=(-2, -1)).to(p.dtype)
    union = (pb | tb).sum(dim=(-2, -1)).to(p.dtype)
    return torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union))


def squared_distance_to_mask(mask: Tensor, at: Tensor | None = None) -> Tensor:
    """Exact squared Euclidean distance (pixels) from every pixel to the nearest True pixel.

    mask: bool, shape B x 50 x 50. Returns float32, shape B x 50 x 50; inf where the mask is
    empty. at: bool, B x 50 x 50 or 50 x 50 (the same pixels for every mask): only those
    pixels' distances are needed, the others are 0; a sharp rope lights a few per cent of the
    image, and its distances cost a third of every pixel's (benchmarks/chamfer.py).

    The squared distance transform is separable: min over (r', c') of (r - r')^2 + (c - c')^2
    = min over c' of [(c - c')^2 + g(r, c')], with g(r, c') the squared distance to the
    nearest True pixel in column c'. g comes from a sweep down and up the rows (the nearest
    True row above and below); the second pass is a brute-force min over the 50 columns, for
    each pixel asked.
    """
    b, n, _ = mask.shape
    dev = mask.device
    rows = torch.arange(n, device=dev, dtype=torch.float32)
    sq = (rows[:, None] - rows[None, :]).pow(2)  # shape 50 x 50: (c - c')^2
    far = float(4 * n)  # farther than any real row offset; its square still adds up exactly
    # g by one sweep down and one up the rows (each a B x 50 step: far faster than cummax)
    g = torch.empty(b, n, n, device=dev)
    nearest = torch.full((b, n), -far, device=dev)  # the nearest True row at or above
    for i in range(n):
        nearest = torch.where(mask[:, i], rows[i], nearest)
        g[:, i] = rows[i] - nearest
    nearest = torch.full((b, n), 2 * far, device=dev)  # ... and at or below
    for i in reversed(range(n)):
        nearest = torch.where(mask[:, i], rows[i], nearest)
        g[:, i] = torch.minimum(g[:, i], nearest - rows[i])
    g = g.pow(2)  # shape B x R x Col'
    if at is not None and at.shape != mask.shape[-2:] and at.shape != mask.shape:
        raise ValueError(
            f"at has shape {tuple(at.shape)}; it must be {tuple(mask.shape)} or 50 x 50"
        )
    if at is None or at.expand(mask.shape).sum() > _DENSE * mask.numel():
        # every pixel: chunks of masks, buffers _MASKS x 50 x 50 x 50 floats
        parts = [(c[:, :, None, :] + sq[None, None]).amin(dim=3) for c in g.split(_MASKS)]
        dist = torch.cat(parts) if parts else torch.zeros(b, n, n, device=dev)
        if at is not None:
            dist = torch.where(at, dist, torch.zeros_like(dist))
    else:
        picked = at.expand(mask.shape).nonzero(as_tuple=True)  # (mask, row, column) of each
        dist = torch.zeros(b, n, n, device=dev)
        for i in range(0, len(picked[0]), _PIXELS):  # buffers _PIXELS x 50 floats
            bi, ri, ci = (p[i : i + _PIXELS] for p in picked)
            dist[bi, ri, ci] = (g[bi, ri, :] + sq[ci, :]).amin(dim=1)
    empty = ~mask.reshape(b, -1).any(dim=1)
    return dist.masked_fill(empty[:, None, None], float("inf"))


def chamfer_px(pred: Tensor, target: Tensor, threshold: float = 0.5) -> Tensor:
    """Symmetric Chamfer distance in pixels between the binarised rope pixel sets; shape B.

    Convention: the average of the two directed means, i.e. 0.5 * (mean over pred pixels of the
    distance to the nearest target pixel + mean over target pixels of the distance to the
    nearest pred pixel). Distances are between pixel centres, so a mask shifted by one column
    scores 1.0. Both masks empty -> 0.0; exactly one empty -> EMPTY_CHAMFER_PENALTY
    (50 * sqrt(2), the image diagonal). Cost is O(50) per rope pixel of either mask.
    """
    p, t = _pair(pred, target)
    pb, tb = p > threshold, t > threshold
    d_to_t = squared_distance_to_mask(tb, at=pb).sqrt()  # shape B x 50 x 50, 0 off pred
    d_to_p = squared_distance_to_mask(pb, at=tb).sqrt()
    n_p = pb.sum(dim=(-2, -1))
    n_t = tb.sum(dim=(-2, -1))
    # Zero out non-member pixels before summing so inf (empty other mask) never leaks in.
    p_to_t = torch.where(pb, d_to_t, torch.zeros_like(d_to_t)).sum(dim=(-2, -1))
    t_to_p = torch.where(tb, d_to_p, torch.zeros_like(d_to_p)).sum(dim=(-2, -1))
    both = (n_p > 0) & (n_t > 0)
    value = 0.5 * (p_to_t / n_p.clamp_min(1) + t_to_p / n_t.clamp_min(1))
    one_empty = (n_p > 0) ^ (n_t > 0)
    value = torch.where(both, value, torch.zeros_like(value))
    value = torch.where(one_empty, torch.full_like(value, EMPTY_CHAMFER_PENALTY), value)
    return value.to(p.dtype)


def empty_masks(pred: Tensor, threshold: float = 0.5) -> Tensor:
    """True where a predicted mask has no pixel above threshold (nothing predicted); shape B.

    Such a prediction scores IoU 0 and Chamfer EMPTY_CHAMFER_PENALTY against a non-empty target,
    and has no centreline error (NaN in `centreline_error_m`)."""
    p = masks.as_mask_batch(pred, "pred")
    return ~(p > threshold).reshape(p.shape[0], -1).any(dim=1)


def summarise(values: Tensor) -> dict[str, float]:
    """Mean and standard deviation of per-sample values (any shape, flattened).

    The std is the population one (divide by n), so a single value has std 0 rather than NaN.
    """
    v = torch.as_tensor(values).detach().reshape(-1).double()
    if v.numel() == 0:
        raise ValueError("summarise needs at least one value, got an empty tensor")
    return {"mean": float(v.mean()), "std": float(v.std(correction=0))}
