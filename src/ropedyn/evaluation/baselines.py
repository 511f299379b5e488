"""Reference predictors that need no training, scored by `ropedyn evaluate` beside the runs.

A baseline is an `nn.Module` with the one method the rollout code calls,
`rollout(x0, u, mode)`, so `predict_windows` and `evaluate_windows` treat it like a model. It has
no parameters and no autoencoder (no reconstruction, no latent units).

- `copy`: x_pred(t + i) = x(t) for every step i = 1..k, the rope assumed not to move. A model
  that does not beat it at step i has learnt nothing about the actions' effect up to step i.
"""

from __future__ import annotations

import torch
from torch import nn

from ropedyn.actions import check_action_tensor
from ropedyn.masks import check_masks


class CopyBaseline(nn.Module):
    """Predicts that nothing moves: the first mask repeated for every action."""

    name = "copy"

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


BASELINES: dict[str, type[nn.Module]] = {CopyBaseline.name: CopyBaseline}
"""Every baseline `ropedyn evaluate` scores, by the name it reports it under."""
