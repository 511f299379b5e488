"""Tiny configs and random inputs shared by the model tests."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from ropedyn.actions import ACTION_LOW, ACTION_SCALE
from ropedyn.config import ModelConfig, get_preset

TINY = get_preset("tiny").model_config
# The paper's dynamics form at tiny widths (the real one has 115M parameters).
TINY_IMAGE = replace(TINY, dynamics="image", head_hidden=16, head_output_relu=True)


def random_actions(*shape: int, seed: int = 0) -> torch.Tensor:
    """Canonical actions (*shape, 4) uniform within the bounds."""
    g = torch.Generator().manual_seed(seed)
    low = torch.tensor(ACTION_LOW, dtype=torch.float32)
    return low + torch.rand(*shape, 4, generator=g) * torch.tensor(
        ACTION_SCALE, dtype=torch.float32
    )


def random_masks(*shape: int, seed: int = 0) -> torch.Tensor:
    """Binary masks (*shape, 1, 50, 50), about 10% on."""
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(*shape, 1, 50, 50, generator=g) > 0.9).float()


@pytest.fixture(params=["lld", "global", "lld-noact", "lld-image"])
def model_case(request: pytest.FixtureRequest) -> tuple[str, ModelConfig]:
    """(registry name, config): every model form at tiny size."""
    if request.param == "lld-image":
        return "lld", TINY_IMAGE
    return request.param, TINY


def seeded(name: str, cfg: ModelConfig, seed: int = 0):
    """A freshly built model from a fixed seed."""
    from ropedyn.models import build_model

    torch.manual_seed(seed)
    return build_model(name, cfg)


def bce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Summed binary cross-entropy of logits against a mask."""
    return torch.nn.functional.binary_cross_entropy_with_logits(logits, target, reduction="sum")


def perturbed(name: str, cfg: ModelConfig):
    """A model away from its start point, so that the terms under test tell rollouts apart:
    the latent dynamics start at "nothing moves" (U, P heads zero), and the initial decoder
    draws nearly the same blur from any latent state (its weights are scaled up here)."""
    model = seeded(name, cfg)
    with torch.no_grad():
        for p in model.dynamics.parameters():
            p.add_(0.1 * torch.randn_like(p))
        for name_, p in model.state_decoder.named_parameters():
            if name_.endswith("weight"):
                p.mul_(3.0)
    return model
