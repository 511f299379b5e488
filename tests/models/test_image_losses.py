"""The image loss's options: the Dice term and the weight of rope pixels (pos_weight)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F

from ropedyn.models import MODEL_NAMES, build_model

from .conftest import TINY

# the models whose action networks take the action's numbers as input (theta_as_trig applies);
# the centreline model turns theta into a direction on the table itself (tests/models/
# test_centreline.py checks its continuity across theta = 0)
ACTION_INPUT_MODELS = [name for name in MODEL_NAMES if name != "centreline"]

TWO_PI = 2 * math.pi
TRIG = replace(TINY, theta_as_trig=True)


# -- Dice term ------------------------------------------------------------------------------


def test_dice_loss_values_and_weight() -> None:
    from ropedyn.models.losses import dice_loss, image_loss

    target = torch.zeros(2, 1, 50, 50)
    target[:, 0, 10, 5:15] = 1  # 10 rope pixels
    assert torch.allclose(dice_loss(target, target), torch.zeros(2))
    empty = torch.zeros_like(target)
    assert torch.allclose(dice_loss(empty, target), torch.full((2,), 1 - 1 / 11))
    half = target * 0.5  # a rope faded to 0.5: 1 - (10 + 1) / (15 + 1)
    assert torch.allclose(dice_loss(half, target), torch.full((2,), 1 - 11 / 16))
    logits = torch.randn(2, 1, 50, 50)
    plain = image_loss(logits, target, "bce")
    with_dice = image_loss(logits, target, "bce", dice_weight=7.0)
    expected = plain + 7.0 * dice_loss(torch.sigmoid(logits), target).sum()
    assert torch.allclose(with_dice, expected)
    assert torch.equal(image_loss(logits, target, "bce", dice_weight=0.0), plain)


@pytest.mark.parametrize(("field", "value"), [("dice_weight", 50.0), ("pos_weight", 4.0)])
def test_image_loss_options_reach_every_image_term(field: str, value: float) -> None:
    config = replace(TINY, **{field: value})
    torch.manual_seed(0)
    masks = (torch.rand(2, 3, 1, 50, 50) > 0.95).float()
    u = torch.tensor([[[10.0, 20.0, 0.05, 1.0], [30.0, 25.0, 0.1, 4.0]]] * 2)
    for name in ("lld", "lld-skip", "e2c++"):
        torch.manual_seed(1)
        plain = build_model(name, TINY)
        torch.manual_seed(1)
        changed = build_model(name, config)
        for stage in ("autoencoder", "dynamics"):
            torch.manual_seed(2)  # the same latent samples for E2C's terms
            a = plain.loss(masks, u, stage)
            torch.manual_seed(2)
            b = changed.loss(masks, u, stage)
            terms = set(a) & {"state", "pred", "pred_decoder", "recon", "recon_next"}
            assert terms, (name, stage)
            for term in terms:
                assert b[term] > a[term] + 1.0, (name, stage, term)


def test_pos_weight_counts_rope_pixels_that_many_times() -> None:

    from ropedyn.models.losses import image_loss

    torch.manual_seed(0)
    target = (torch.rand(2, 1, 50, 50) > 0.9).float()
    logits = torch.randn(2, 1, 50, 50)
    per_pixel = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    rope, background = per_pixel[target == 1].sum(), per_pixel[target == 0].sum()
    assert torch.allclose(image_loss(logits, target, "bce", pos_weight=3.0), 3 * rope + background)
    assert torch.equal(image_loss(logits, target, "bce", pos_weight=1.0), per_pixel.sum())
    err = (torch.sigmoid(logits) - target).square()
    expected = 3 * err[target == 1].sum() + err[target == 0].sum()
    assert torch.allclose(image_loss(logits, target, "mse", pos_weight=3.0), expected)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="pos_weight"):
            image_loss(logits, target, "bce", pos_weight=bad)


def test_pos_weight_must_be_positive() -> None:
    for bad in (0.0, -2.0, float("nan")):
        with pytest.raises(ValueError, match="pos_weight"):
            replace(TINY, pos_weight=bad)
