"""Batched rollouts: the two modes agree at one step, chunking changes nothing; empty counts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from ropedyn.config import get_preset
from ropedyn.data.format import load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation import (
    EMPTY_CHAMFER_PENALTY,
    evaluate_windows,
    predict_windows,
    step_metrics,
)
from ropedyn.evaluation.centreline import empty_centreline_penalty_m
from ropedyn.evaluation.metrics import empty_masks
from ropedyn.evaluation.protocol import summarise_steps
from ropedyn.models import build_model
from ropedyn.sim.camera import Camera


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


class BlankAfterFirstStep(nn.Module):
    """Predicts x(0) at step 1, then nothing (an empty mask) at every later step."""

    def rollout(self, x0: torch.Tensor, u: torch.Tensor, mode: str = "image") -> torch.Tensor:
        pred = torch.zeros(x0.shape[0], u.shape[1], *x0.shape[1:])
        pred[:, 0] = x0
        return pred


def test_empty_predictions_counted_and_charged(camera_rope_file) -> None:
    data = load_dataset(camera_rope_file)
    windows = RopeWindows(data, k=10, split="all")
    camera = Camera.from_dict(data.camera)
    indices = np.arange(0, 30, 6)  # 5 windows
    scores, _ = evaluate_windows(BlankAfterFirstStep(), windows, indices, camera=camera)
    assert scores["empty"].shape == (5, 10)
    assert torch.all(scores["empty"][:, 0] == 0) and torch.all(scores["empty"][:, 1:] == 1)
    assert torch.isnan(scores["centreline_m"][:, 1:]).all()
    penalty = empty_centreline_penalty_m(camera)
    assert torch.all(scores["centreline_m_all"][:, 1:] == penalty)
    torch.testing.assert_close(scores["centreline_m_all"][:, 0], scores["centreline_m"][:, 0])
    assert torch.allclose(scores["chamfer_px"][:, 1:], torch.tensor(EMPTY_CHAMFER_PENALTY))
    summary = summarise_steps(scores)
    assert summary["empty"] == [0] + [5] * 9
    assert summary["empty_fraction"] == [0.0] + [1.0] * 9
    line = summary["centreline_m"]
    assert line["empty_predictions"] == summary["empty"]
    assert line["mean"][0] is not None and line["mean"][1:] == [None] * 9
    assert summary["centreline_m_all"]["mean"][1:] == pytest.approx([penalty] * 9)
    assert summary["centreline_m_all"]["mean"][0] == pytest.approx(line["mean"][0])


def test_empty_counts_of_constructed_predictions() -> None:
    """Two of three windows empty at step 1, one at step 2: counts by hand."""
    masks, _ = windows(3, 2)
    pred = masks[:, 1:].clone()
    pred[0, 0] = 0.0
    pred[1, 0] = 0.5  # not above 0.5: empty
    pred[2, 1] = 0.0
    pred[0, 1, 0, 3, 4] = 0.9  # one pixel is enough not to be empty
    empty = empty_masks(pred.flatten(0, 1)).view(3, 2).float()
    assert empty.tolist() == [[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
    summary = summarise_steps({**step_metrics(pred, masks[:, 1:]), "empty": empty})
    assert summary["empty"] == [2, 1]
    assert summary["empty_fraction"] == pytest.approx([2 / 3, 1 / 3])
