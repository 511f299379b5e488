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
