"""What the training stages see of a window: the dynamics stage's pred_rollout (one-step or
from the model's own latent states) and the autoencoder stage's first frame and action."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from ropedyn.config import ModelConfig
from ropedyn.models import MODEL_NAMES, build_model
from ropedyn.models.losses import action_loss

from .conftest import TINY, TINY_IMAGE, bce, perturbed, random_actions, random_masks, seeded

# the models whose action networks take the action's numbers as input (theta_as_trig applies);
# the centreline model turns theta into a direction on the table itself (tests/models/
# test_centreline.py checks its continuity across theta = 0)
ACTION_INPUT_MODELS = [name for name in MODEL_NAMES if name != "centreline"]

TWO_PI = 2 * math.pi
TRIG = replace(TINY, theta_as_trig=True)


def twin(name: str, model, cfg: ModelConfig):
    """A `name` model with `model`'s weights, built with another config."""
    other = build_model(name, cfg)
    other.load_state_dict(model.state_dict())
    return other


# -- 4. pred_rollout --------------------------------------------------------------------


@pytest.mark.parametrize(
    "case", ["lld", "global", "lld-noact", "lld-image", "lld-skip", "lld-warp"]
)
def test_pred_rollouts_agree_for_one_step_windows(case: str) -> None:
    name, cfg = ("lld", TINY_IMAGE) if case == "lld-image" else (case, TINY)
    one = perturbed(name, replace(cfg, pred_rollout="one-step"))
    latent = twin(name, one, replace(cfg, pred_rollout="latent"))
    masks, actions = random_masks(3, 2, seed=7), random_actions(3, 1, seed=8)
    a, b = one.loss(masks, actions, "dynamics"), latent.loss(masks, actions, "dynamics")
    assert set(a) == set(b)
    for key in a:
        torch.testing.assert_close(a[key], b[key])


@pytest.mark.parametrize("dynamics", ["latent", "image"])
def test_pred_rollouts_over_three_steps(dynamics: str) -> None:
    cfg = TINY if dynamics == "latent" else TINY_IMAGE
    one = perturbed("lld", replace(cfg, pred_rollout="one-step"))
    latent = twin("lld", one, replace(cfg, pred_rollout="latent"))
    masks, u = random_masks(2, 4, seed=9), random_actions(2, 3, seed=10)
    with torch.no_grad():
        got_one = one.loss(masks, u, "dynamics")
        got_lat = latent.loss(masks, u, "dynamics")
        g_true = [one.encode(masks[:, t]) for t in range(4)]
        # one-step: every step from the true mask
        res, pred = [], 0.0
        for t in range(3):
            g = one.transition(g_true[t], u[:, t], masks[:, t])
            res.append(g - g_true[t + 1])
            pred = pred + bce(one.decode_logits(g), masks[:, t + 1])
        torch.testing.assert_close(got_one["pred"], pred, rtol=1e-5, atol=1e-3)
        torch.testing.assert_close(got_one["dyn"], torch.linalg.vector_norm(torch.stack(res)))
        # latent: from x(0) only, carrying the predicted state (and, for K, L from the image,
        # the decoded prediction) forward
        g, x, res, pred = g_true[0], masks[:, 0], [], 0.0
        for t in range(3):
            g = latent.transition(g, u[:, t], x if dynamics == "image" else None)
            logits = latent.decode_logits(g)
            x = torch.sigmoid(logits)
            res.append(g - g_true[t + 1])
            pred = pred + bce(logits, masks[:, t + 1])
        torch.testing.assert_close(got_lat["pred"], pred, rtol=1e-5, atol=1e-3)
        torch.testing.assert_close(got_lat["dyn"], torch.linalg.vector_norm(torch.stack(res)))
    # the two rollouts differ by far more than the tolerances above
    assert abs(float(got_one["dyn"]) - float(got_lat["dyn"])) > 0.2 * float(got_one["dyn"])
    assert abs(float(got_one["pred"]) - float(got_lat["pred"])) > 1e-5 * float(got_one["pred"])
    w = latent.config
    want_total = w.w_dyn * got_lat["dyn"] + w.w_pred * got_lat["pred"]
    torch.testing.assert_close(got_lat["total"], want_total)


def test_latent_pred_rollout_gradients_reach_the_dynamics() -> None:
    model = perturbed("lld", replace(TINY, pred_rollout="latent"))
    masks, u = random_masks(2, 4, seed=11), random_actions(2, 3, seed=12)
    model.loss(masks, u, "dynamics")["total"].backward()
    assert all(p.grad is not None for p in model.dynamics.parameters())
    assert all(p.grad is None for p in model.state_encoder.parameters())  # frozen stage


# -- 5. the autoencoder stage sees each window's first frame ------------------------------


@pytest.mark.parametrize("name", ["lld", "global", "lld-noact", "lld-skip", "lld-warp"])
def test_autoencoder_loss_uses_first_frame_and_action_only(name: str) -> None:
    model = seeded(name, TINY)
    masks, u = random_masks(3, 4, seed=13), random_actions(3, 3, seed=14)
    with torch.no_grad():
        long = model.loss(masks, u, "autoencoder")
        short = model.loss(masks[:, :2], u[:, :1], "autoencoder")
        later = model.loss(masks[:, 1:3], u[:, 1:2], "autoencoder")  # windows from frame 1
        assert set(long) == set(short)
        for key in long:
            torch.testing.assert_close(long[key], short[key])
        x0, u0 = masks[:, 0], u[:, 0]
        state = bce(model.decode_logits(model.encode(x0)), x0)
        torch.testing.assert_close(long["state"], state, rtol=1e-5, atol=1e-3)
        if model.has_action_autoencoder:
            want = action_loss(model.decode_action(model.encode_action(u0)), u0)
            torch.testing.assert_close(long["action"], want)
    assert abs(float(later["state"]) - float(long["state"])) > 1e-3
