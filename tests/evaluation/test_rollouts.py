"""Batched rollouts: the two modes agree at one step, chunking changes nothing."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from ropedyn.config import get_preset
from ropedyn.evaluation import predict_windows, step_metrics
from ropedyn.models import build_model


def tiny_model(name: str = "lld", dynamics: str = "latent"):
    torch.manual_seed(0)
    config = get_preset("tiny").model_config
    if dynamics != config.dynamics:
        config = dataclasses.replace(config, dynamics=dynamics)
    return build_model(name, config).eval()


def windows(b: int, k: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random binary masks B x (k+1) x 1 x 50 x 50 and in-bounds actions B x k x 4."""
    g = torch.Generator().manual_seed(seed)
    masks = (torch.rand(b, k + 1, 1, 50, 50, generator=g) > 0.9).float()
    low = torch.tensor([0.0, 0.0, 0.01, 0.0])
    scale = torch.tensor([50.0, 50.0, 0.14, 6.28])
    return masks, low + scale * torch.rand(b, k, 4, generator=g)


@pytest.mark.parametrize(
    ("name", "dynamics"), [("lld", "latent"), ("lld", "image"), ("global", "latent")]
)
def test_modes_agree_at_one_step(name: str, dynamics: str) -> None:
    model = tiny_model(name, dynamics)
    masks, actions = windows(5, 1)
    image = predict_windows(model, masks, actions, mode="image")
    latent = predict_windows(model, masks, actions, mode="latent")
    assert image.shape == (5, 1, 1, 50, 50)
    torch.testing.assert_close(image, latent, atol=1e-5, rtol=0)
    with torch.no_grad():  # and both are the model's one-step prediction
        torch.testing.assert_close(image[:, 0], model.step(masks[:, 0], actions[:, 0]))


@pytest.mark.parametrize("mode", ["image", "latent"])
def test_chunking_matches_one_batch(mode: str) -> None:
    model = tiny_model()
    masks, actions = windows(7, 3, seed=1)
    whole = predict_windows(model, masks, actions, mode=mode, batch_size=256)
    chunked = predict_windows(model, masks, actions, mode=mode, batch_size=3)
    assert whole.shape == (7, 3, 1, 50, 50) and not whole.requires_grad
    torch.testing.assert_close(chunked, whole, atol=1e-6, rtol=0)
    # only x(0) is used: the later true masks do not change the prediction
    torch.testing.assert_close(predict_windows(model, masks[:, :1], actions, mode=mode), whole)


def test_training_mode_restored_and_errors() -> None:
    model = tiny_model().train()
    masks, actions = windows(2, 2)
    predict_windows(model, masks, actions)
    assert model.training
    with pytest.raises(ValueError, match="mode='pixels'"):
        predict_windows(model, masks, actions, mode="pixels")
    with pytest.raises(ValueError, match="disagree"):
        predict_windows(model, masks[:1], actions)
    with pytest.raises(ValueError, match="batch_size"):
        predict_windows(model, masks, actions, batch_size=0)


def test_step_metrics_shapes() -> None:
    masks, _ = windows(3, 4)
    scores = step_metrics(masks[:, 1:], masks[:, 1:])
    assert set(scores) == {"iou", "chamfer_px", "mse", "bce"}
    assert all(v.shape == (3, 4) for v in scores.values())
    assert torch.all(scores["iou"] == 1) and torch.all(scores["chamfer_px"] == 0)
