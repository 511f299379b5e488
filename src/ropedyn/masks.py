"""Rope masks as tensors: the one place their shapes are checked, and the per-pixel BCE.

Three ways a mask argument is taken, each raising an error that names the argument:

- `check_masks(x, name, lead)`: exactly (lead dims..., 1, 50, 50), the models' input.
- `as_mask(mask, name)`: one mask, 50 x 50 (or 1 x 50 x 50, 1 x 1 x 50 x 50) -> 50 x 50.
- `as_mask_batch(x, name)`: B x 50 x 50 or B x 1 x 50 x 50 (and, with `single`, one 50 x 50
  mask as B = 1) -> float B x 50 x 50, what the metrics and the planning costs take.

`gaussian_blur` smooths masks, for the planner's `blur` cost and `lld-warp`'s blurred term.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ropedyn.actions import IMAGE_SIZE

MASK_SHAPE = (1, IMAGE_SIZE, IMAGE_SIZE)
"""One mask with its channel, as the models take and return it."""
_SIDE = (IMAGE_SIZE, IMAGE_SIZE)


def check_masks(x: Tensor, name: str, lead: int) -> Tensor:
    """x must be a tensor of shape (lead dims..., 1, 50, 50) of masks or probabilities, every
    value in [0, 1]; returns it as a float tensor."""
    if not isinstance(x, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.ndim != lead + 3 or tuple(x.shape[-3:]) != MASK_SHAPE:
        want = " x ".join(["B", "k+1"][:lead] + ["1", "50", "50"])
        raise ValueError(f"{name} must have shape {want}, got {tuple(x.shape)}")
    if x.is_complex():
        raise TypeError(f"{name} must be real, got {x.dtype}")
    x = x if x.is_floating_point() else x.float()
    if x.numel() and not bool(((x >= 0) & (x <= 1)).all()):  # NaN fails both
        bad = ~((x >= 0) & (x <= 1))
        idx = tuple(int(i) for i in bad.nonzero()[0])
        raise ValueError(
            f"{name} must hold masks or probabilities in [0, 1]; {x[idx].item()} at index {idx}"
        )
    return x


def as_mask(mask: Tensor, name: str = "mask") -> Tensor:
    """One mask, 50 x 50 with any number of leading 1-sized dims -> 50 x 50, dtype kept.

    Anything torch.as_tensor takes (a numpy array too) is accepted."""
    m = torch.as_tensor(mask)
    if m.ndim < 2 or tuple(m.shape[-2:]) != _SIDE or m.numel() != IMAGE_SIZE**2:
        raise ValueError(f"{name} must be one 50 x 50 mask, got shape {tuple(m.shape)}")
    return m.reshape(_SIDE)


def as_mask_batch(x: Tensor, name: str, single: bool = True) -> Tensor:
    """Masks B x 50 x 50 or B x 1 x 50 x 50 (with `single`, also one 50 x 50 mask as B = 1)
    -> float tensor B x 50 x 50."""
    if not isinstance(x, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.ndim == 2 and single:
        x = x.unsqueeze(0)
    elif x.ndim == 4 and x.shape[1] == 1:
        x = x[:, 0]
    if x.ndim != 3 or tuple(x.shape[-2:]) != _SIDE:
        shapes = "50 x 50, B x 50 x 50" if single else "B x 50 x 50"
        raise ValueError(
            f"{name} must have shape {shapes} or B x 1 x 50 x 50, got {tuple(x.shape)}"
        )
    return x if x.is_floating_point() else x.float()


def pixel_bce(pred: Tensor, target: Tensor, eps: float = 1e-6) -> Tensor:
    """Mean over the last two (pixel) dims of the binary cross-entropy of probabilities `pred`
    to `target`; shape pred.shape[:-2]. target broadcasts against pred (one goal for N
    predictions) and is cast to pred's dtype and device. pred is clamped to [eps, 1 - eps]
    first, so predictions of exactly 0 or 1 give a finite score (at most -log(eps) per pixel).
    Shapes are the caller's to check (`as_mask_batch`, `as_mask`)."""
    t = target.to(pred)
    p = pred.clamp(eps, 1.0 - eps)
    bce = -(t * torch.log(p) + (1.0 - t) * torch.log1p(-p))
    return bce.mean(dim=(-2, -1))


def gaussian_blur(x: Tensor, sigma: float) -> Tensor:
    """Masks ... x H x W convolved with a normalised Gaussian of `sigma` pixels (separable,
    truncated at 3 sigma rounded, zero outside the image); same shape, x's dtype."""
    radius = max(1, int(3 * sigma + 0.5))
    t = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    k = k / k.sum()
    h = x.reshape(-1, 1, *x.shape[-2:])
    h = torch.nn.functional.conv2d(h, k.view(1, 1, 1, -1), padding=(0, radius))
    h = torch.nn.functional.conv2d(h, k.view(1, 1, -1, 1), padding=(radius, 0))
    return h.reshape(x.shape)
