"""A tiny model fits a small batch: each stage's losses fall substantially."""

from __future__ import annotations

import pytest
import torch

from ropedyn.models import build_model
from ropedyn.models.base import LatentDynamicsModel

from .conftest import TINY, random_actions


def moving_blocks(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Windows of an 8 x 8 block that the action drags along x: masks n x 2 x 1 x 50 x 50."""
    g = torch.Generator().manual_seed(seed)
    masks = torch.zeros(n, 2, 1, 50, 50)
    u = random_actions(n, 1, seed=seed)
    for i in range(n):
        r, c = (int(v) for v in torch.randint(5, 26, (2,), generator=g))
        shift = int(u[i, 0, 2] * 100)  # 1..15 pixels with the drag length
        masks[i, 0, 0, r : r + 8, c : c + 8] = 1
        masks[i, 1, 0, r : r + 8, c + shift : c + shift + 8] = 1
        u[i, 0, :2] = torch.tensor([c + 4.0, r + 4.0])
    return masks, u


def iou(p: torch.Tensor, t: torch.Tensor) -> float:
    """Mean intersection over union of masks binarised at 0.5."""
    p, t = p > 0.5, t > 0.5
    return float(((p & t).sum((1, 2, 3)) / (p | t).sum((1, 2, 3)).clamp(min=1)).mean())


def fit(model: LatentDynamicsModel, stage: str, masks, u, steps: int) -> tuple[dict, dict]:
    opt = torch.optim.Adam(model.trainable_parameters(stage), lr=3e-3)
    with torch.no_grad():
        first = {k: float(v) for k, v in model.loss(masks, u, stage).items()}
    for _ in range(steps):
        loss = model.loss(masks, u, stage)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        last = {k: float(v) for k, v in model.loss(masks, u, stage).items()}
    return first, last


@pytest.mark.slow
def test_tiny_model_fits_a_small_batch() -> None:
    torch.manual_seed(0)
    model = build_model("lld", TINY)
    masks, u = moving_blocks(8)
    first, last = fit(model, "autoencoder", masks, u, steps=300)
    # a blank image already gets about 0.1 of the initial state loss: ask for shapes too
    assert last["state"] < 0.05 * first["state"]
    assert last["action"] < 0.2 * first["action"]
    with torch.no_grad():
        assert iou(model.decode(model.encode(masks[:, 0])), masks[:, 0]) > 0.4
    # both losses are under their bounds from about step 175 on
    first, last = fit(model, "dynamics", masks, u, steps=200)
    assert last["total"] < 0.7 * first["total"]
    assert last["dyn"] < 0.3 * first["dyn"]
    assert last["pred"] < first["pred"]
