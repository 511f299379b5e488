"""Bad input to the public model methods gives a ValueError that names the problem."""

from __future__ import annotations

import pytest
import torch

from ropedyn.models import build_model
from ropedyn.models.registry import register_model

from .conftest import TINY, TINY_IMAGE, random_actions, random_masks


@pytest.fixture
def model():
    return build_model("lld", TINY)


@pytest.mark.parametrize("shape", [(2, 1, 64, 64), (2, 50, 50), (2, 3, 50, 50)])
def test_wrong_mask_size(model, shape) -> None:
    with pytest.raises(
        ValueError, match=r"x must have shape B x 1 x 50 x 50, got \(" + str(shape[0])
    ):
        model.encode(torch.zeros(shape))
    with pytest.raises(ValueError, match="x must have shape"):
        model.step(torch.zeros(shape), random_actions(2))


def test_nan_action(model) -> None:
    u = random_actions(3)
    u[1, 2] = float("nan")
    with pytest.raises(ValueError, match=r"non-finite value nan at index \(1, 2\)"):
        model.step(random_masks(3), u)
    us = random_actions(3, 4)
    us[2, 3, 0] = float("inf")
    with pytest.raises(ValueError, match="non-finite"):
        model.rollout(random_masks(3), us)


def test_wrong_action_shape(model) -> None:
    with pytest.raises(
        ValueError, match=r"u must have shape B x 4 as \(x, y, l, theta\), got \(3, 5\)"
    ):
        model.encode_action(torch.zeros(3, 5))
    with pytest.raises(ValueError, match="u must have shape B x H x 4"):
        model.rollout(random_masks(3), random_actions(3))


def test_loss_shape_disagreement(model) -> None:
    with pytest.raises(ValueError, match="disagree"):
        model.loss(random_masks(2, 3), random_actions(2, 1))
    with pytest.raises(ValueError, match=r"masks must have shape B x k\+1 x 1 x 50 x 50"):
        model.loss(random_masks(2), random_actions(2, 1))
    with pytest.raises(ValueError, match="stage='train'"):
        model.loss(random_masks(2, 2), random_actions(2, 1), stage="train")


def test_other_bad_inputs(model) -> None:
    with pytest.raises(ValueError, match="mode='pixels'"):
        model.rollout(random_masks(1), random_actions(1, 2), mode="pixels")
    with pytest.raises(ValueError, match=f"g must have shape B x {TINY.latent_state}"):
        model.decode(torch.zeros(2, TINY.latent_state + 1))
    with pytest.raises(TypeError, match="torch.Tensor"):
        model.encode([[0.0]])
    with pytest.raises(ValueError, match="needs the mask x"):
        build_model("lld", TINY_IMAGE).transition(
            torch.zeros(1, TINY_IMAGE.latent_state), random_actions(1)
        )


def test_registry_names_and_errors() -> None:
    from ropedyn.models import MODEL_NAMES

    assert {"lld", "global", "lld-noact"} <= set(MODEL_NAMES)
    with pytest.raises(ValueError, match="model='nope': must be one of lld, global, lld-noact"):
        build_model("nope", TINY)
    with pytest.raises(ValueError, match="already registered"):
        register_model("lld")(lambda cfg: None)
