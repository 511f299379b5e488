"""A tiny model fits a small batch: each stage's losses fall substantially."""

from __future__ import annotations

import torch

from ropedyn.models import build_model
from ropedyn.models.base import LatentDynamicsModel

from .conftest import TINY, random_actions


def moving_blocks(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Windows of a 6 x 6 block that the action drags along x: masks n x 2 x 1 x 50 x 50."""
    g = torch.Generator().manual_seed(seed)
    masks = torch.zeros(n, 2, 1, 50, 50)
    u = random_actions(n, 1, seed=seed)
    for i in range(n):
        r, c = (int(v) for v in torch.randint(5, 30, (2,), generator=g))
        shift = int(u[i, 0, 2] * 100)  # 1..15 pixels with the drag length
        masks[i, 0, 0, r : r + 6, c : c + 6] = 1
        masks[i, 1, 0, r : r + 6, c + shift : c + shift + 6] = 1
        u[i, 0, :2] = torch.tensor([c + 3.0, r + 3.0])
    return masks, u


def fit(model: LatentDynamicsModel, stage: str, masks, u, steps: int) -> tuple[dict, dict]:
    params = model.trainable_parameters(stage)
    opt = torch.optim.Adam(params, lr=1e-2)
    first = {k: float(v) for k, v in model.loss(masks, u, stage).items()}
    for _ in range(steps):
        loss = model.loss(masks, u, stage)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        last = {k: float(v) for k, v in model.loss(masks, u, stage).items()}
    return first, last


def test_tiny_model_fits_a_small_batch() -> None:
    torch.manual_seed(0)
    model = build_model("lld", TINY)
    masks, u = moving_blocks(16)
    first, last = fit(model, "autoencoder", masks, u, steps=150)
    assert last["state"] < 0.2 * first["state"]
    assert last["action"] < 0.2 * first["action"]
    first, last = fit(model, "dynamics", masks, u, steps=150)
    assert last["dyn"] < 0.5 * first["dyn"]
    assert last["pred"] < 0.8 * first["pred"]
