"""The loss terms of `lld-warp`: the blurred prediction term and the term of the rope's true
motion (both weighted like the prediction term)."""

from __future__ import annotations

import torch

from ropedyn.masks import gaussian_blur


def blurred_error(p: torch.Tensor, target: torch.Tensor, sigma: float) -> torch.Tensor:
    """Summed squared difference of the two masks after a Gaussian blur of `sigma` pixels.

    A thin rope placed a few pixels off overlaps its target nowhere, so a per-pixel loss of the
    sharp masks says nothing about which way it should move; blurred, the two overlap and the
    difference falls as they approach (a coarse scale beside the sharp one, as in the
    multi-scale losses of optical flow)."""
    return (gaussian_blur(p, sigma) - gaussian_blur(target, sigma)).square().sum()


def motion_error(flow: torch.Tensor, motion: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Summed squared distance (pixels squared) of a predicted field from the rope's true
    motion, each pixel weighted by `weight`: flow and motion (..., 2, H, W), weight
    (..., 1, H, W) (the mask at t+1: where rope arrives, the field says where it came from).
    Where `motion` is NaN (unknown) nothing is added and no gradient flows."""
    known = torch.isfinite(motion).all(dim=-3, keepdim=True)
    target = torch.where(known, motion, torch.zeros_like(motion))
    error = (flow - target).square().sum(dim=-3, keepdim=True)
    return torch.where(known, weight * error, torch.zeros_like(error)).sum()
