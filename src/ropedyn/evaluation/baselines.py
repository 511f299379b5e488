"""Reference predictors that need no training, scored by `ropedyn evaluate` beside the runs.

A baseline is an `nn.Module` with the one method the rollout code calls,
`rollout(x0, u, mode)`, so `predict_windows` and `evaluate_windows` treat it like a model. It has
no parameters and no autoencoder (no reconstruction, no latent units).

- `copy`: x_pred(t + i) = x(t) for every step i = 1..k, the rope assumed not to move. A model
  that does not beat it at step i has learnt nothing about the actions' effect up to step i.
- `copy_calibrated`: the same copy given what a model's predictions get, a calibration on
  validation data: x(t) blurred by a Gaussian of `sigma` pixels and cut at `threshold`, both
  chosen by step-1 IoU on the training file's validation split (`calibration.calibrate_copy`,
  `studies/copy_calibrated/calibrate.py`). A model that beats `copy` only through its
  threshold (a thicker rope overlaps a moved one more) does not beat this one.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ropedyn.actions import check_action_tensor
from ropedyn.masks import check_masks


class CopyBaseline(nn.Module):
    """Predicts that nothing moves: the first mask repeated for every action."""

    name = "copy"
    threshold = 0.5
    """Where the evaluation cuts its predictions (binary: every threshold in (0, 1) alike)."""

    def cut(self) -> dict:
        """metrics.json's "threshold" entry: where its predictions were cut, and why there."""
        return {"value": self.threshold, "source": "binary"}

    def rollout(self, x0: torch.Tensor, u: torch.Tensor, mode: str = "image") -> torch.Tensor:
        """x0 repeated: B x H x 1 x 50 x 50 from x0 (B x 1 x 50 x 50) and u (B x H x 4).

        The actions are checked (shape, finite) but otherwise unused; both modes give the
        same prediction. The result is a new tensor (not a view of x0), as float."""
        if mode not in ("image", "latent"):
            raise ValueError(f"mode={mode!r}: must be 'image' or 'latent'")
        x0 = check_masks(x0, "x0", 1)
        u = check_action_tensor(u, "u", 2)
        if u.shape[0] != x0.shape[0]:
            raise ValueError(
                f"x0 B x 1 x 50 x 50 and u B x H x 4 disagree: {tuple(x0.shape)} and "
                f"{tuple(u.shape)}"
            )
        return x0[:, None].expand(-1, u.shape[1], -1, -1, -1).clone()


COPY_SIGMA = 0.5
COPY_THRESHOLD = 0.25
"""`copy_calibrated`'s blur (pixels) and threshold, chosen on the validation split of the
default training file (train20k.h5, seed 0): results/copy_calibrated/calibration.json, written
by studies/copy_calibrated/calibrate.py. `ropedyn evaluate --calibrate-copy FILE` chooses them
on another file's validation split."""
COPY_SOURCE = "shipped (train20k.h5 validation split)"
"""Where `COPY_SIGMA` and `COPY_THRESHOLD` were chosen, as metrics.json records it."""


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Masks ... x 50 x 50 blurred by a normalised Gaussian of `sigma` pixels (zero padded, so
    the rope near the border loses some mass); sigma 0 returns x unchanged (as float)."""
    x = x.float()
    if sigma == 0:
        return x.clone()
    radius = max(1, math.ceil(3 * sigma))
    t = torch.arange(-radius, radius + 1, dtype=torch.float32, device=x.device)
    kernel = torch.exp(-(t**2) / (2 * sigma**2))
    kernel = kernel / kernel.sum()
    shape = x.shape
    y = x.reshape(-1, 1, *shape[-2:])
    y = F.conv2d(y, kernel.view(1, 1, 1, -1), padding=(0, radius))
    y = F.conv2d(y, kernel.view(1, 1, -1, 1), padding=(radius, 0))
    return y.reshape(shape)


class CalibratedCopyBaseline(CopyBaseline):
    """The copy, blurred by `sigma` pixels; the evaluation cuts it at `threshold`."""

    name = "copy_calibrated"

    def __init__(
        self,
        sigma: float = COPY_SIGMA,
        threshold: float = COPY_THRESHOLD,
        source: str = COPY_SOURCE,
    ) -> None:
        super().__init__()
        if not (math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"copy_calibrated: sigma must be a number >= 0, got {sigma!r}")
        if not (math.isfinite(threshold) and 0 < threshold < 1):
            raise ValueError(f"copy_calibrated: threshold must lie in (0, 1), got {threshold!r}")
        self.sigma, self.threshold, self.source = float(sigma), float(threshold), source

    def cut(self) -> dict:
        return {"value": self.threshold, "source": self.source, "sigma": self.sigma}

    def rollout(self, x0: torch.Tensor, u: torch.Tensor, mode: str = "image") -> torch.Tensor:
        """x0 blurred, repeated for every action: B x H x 1 x 50 x 50 probabilities."""
        return gaussian_blur(super().rollout(x0, u, mode), self.sigma)


BASELINES: dict[str, type[nn.Module]] = {
    CopyBaseline.name: CopyBaseline,
    CalibratedCopyBaseline.name: CalibratedCopyBaseline,
}
"""Every baseline `ropedyn evaluate` scores, by the name it reports it under."""
