"""Action inputs and their loss: theta as (cos, sin), the normalised action loss, the linear
latent (no ReLU on the state), and which of them each preset takes."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from ropedyn.actions import ACTION_LOW, ACTION_SCALE
from ropedyn.config import ModelConfig, SkipConfig, get_preset
from ropedyn.models import MODEL_NAMES, build_model
from ropedyn.models.losses import action_loss
from ropedyn.models.networks import StateEncoder

from .conftest import TINY, TINY_IMAGE, perturbed, random_actions, random_masks, seeded

# the models whose action networks take the action's numbers as input (theta_as_trig applies);
# the centreline model turns theta into a direction on the table itself (tests/models/
# test_centreline.py checks its continuity across theta = 0)
ACTION_INPUT_MODELS = [name for name in MODEL_NAMES if name != "centreline"]

TWO_PI = 2 * math.pi
TRIG = replace(TINY, theta_as_trig=True)


# -- 1. theta as (cos theta, sin theta) ---------------------------------------------------


@pytest.mark.parametrize("normalize", [True, False])
def test_trig_action_input_columns_and_round_trip(normalize: bool) -> None:
    cfg = replace(TRIG, normalize_action_input=normalize)
    model = build_model("lld", cfg)
    u = random_actions(64, seed=3)
    u[0, 3], u[1, 3], u[2, 3] = 0.0, 1e-4, TWO_PI - 1e-3  # both sides of the seam
    u_in = model.action_input(u)
    assert u_in.shape == (64, 5)
    low = torch.tensor(ACTION_LOW, dtype=torch.float32)
    scale = torch.tensor(ACTION_SCALE, dtype=torch.float32)
    xyl = (u[:, :3] - low[:3]) / scale[:3] if normalize else u[:, :3]
    torch.testing.assert_close(u_in[:, :3], xyl)
    torch.testing.assert_close(u_in[:, 3], torch.cos(u[:, 3]))
    torch.testing.assert_close(u_in[:, 4], torch.sin(u[:, 3]))
    back = model.action_from_input(u_in)
    assert back.shape == (64, 4)
    torch.testing.assert_close(back[:, :3], u[:, :3], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(back[:, 3], u[:, 3], rtol=0, atol=1e-5)
    assert (back[:, 3] >= 0).all() and (back[:, 3] <= TWO_PI + 1e-6).all()
    # theta = 2 pi comes back as its canonical 0
    edge = torch.tensor([[10.0, 20.0, 0.05, TWO_PI]])
    assert abs(float(model.action_from_input(model.action_input(edge))[0, 3])) < 1e-5


def test_without_trig_action_input_stays_four_columns() -> None:
    model = build_model("lld", TINY)
    u = random_actions(8)
    assert model.action_input(u).shape == (8, 4)
    torch.testing.assert_close(model.action_from_input(model.action_input(u)), u)


@pytest.mark.parametrize("name", ACTION_INPUT_MODELS)
def test_every_model_runs_with_trig_theta(name: str) -> None:
    model = seeded(name, TRIG)
    assert model.action_input(random_actions(1)).shape == (1, 5)
    if getattr(model, "has_action_autoencoder", False):
        assert model.action_encoder.net[0].in_features == 5
    masks, actions = random_masks(2, 3), random_actions(2, 2)
    for stage in ("autoencoder", "dynamics", "joint"):
        terms = model.loss(masks, actions, stage)
        assert all(torch.isfinite(v) for v in terms.values())
        terms["total"].backward()
    x, us = random_masks(2), random_actions(2, 3)
    for mode in ("image", "latent"):
        out = model.rollout(x, us, mode)
        assert out.shape == (2, 3, 1, 50, 50) and ((out >= 0) & (out <= 1)).all()
    assert model.decode_action(model.encode_action(us[:, 0])).shape == (2, 4)


def test_trig_image_dynamics_and_noact_round_trip() -> None:
    model = seeded("lld", replace(TINY_IMAGE, theta_as_trig=True))
    assert model.dynamics.action_branch[0].in_features == 5
    x, us = random_masks(2), random_actions(2, 2)
    assert model.rollout(x, us, "latent").shape == (2, 2, 1, 50, 50)
    noact = seeded("lld-noact", TRIG)
    assert noact.latent_action == 5
    u = random_actions(6)
    back = noact.decode_action(noact.encode_action(u))  # a is the network input itself
    torch.testing.assert_close(back, u, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", ACTION_INPUT_MODELS)
def test_trig_makes_transitions_continuous_across_theta_zero(name: str) -> None:
    """theta just above 0 and just below 2 pi are almost the same drag: with (cos, sin) the
    latent step is almost the same; fed theta itself, the networks see 0 vs 1 (or 2 pi) and
    the step moves about as far as for an unrelated action."""
    x = random_masks(4, seed=5)
    lo, other = random_actions(4, seed=6), random_actions(4, seed=7)
    lo[:, 3] = 1e-4
    hi = lo.clone()
    hi[:, 3] = TWO_PI - 1e-4
    for cfg, low, high in ((TRIG, 0.0, 1e-2), (TINY, 0.3, math.inf)):
        model = perturbed(name, cfg).eval()  # at its start the dynamics ignore the action
        with torch.no_grad():
            g = model.encode(x)
            seam = model.transition(g, lo) - model.transition(g, hi)
            apart = model.transition(g, lo) - model.transition(g, other)
        ratio = seam.norm(dim=1) / apart.norm(dim=1)
        assert ((ratio >= low) & (ratio < high)).all(), (cfg.theta_as_trig, ratio)


# -- 2. the normalised action loss --------------------------------------------------------


def test_normalized_action_loss_wraps_theta_and_divides_by_ranges() -> None:
    u = torch.tensor([[25.0, 25.0, 0.08, 0.01]])
    u_hat = torch.tensor([[25.0, 25.0, 0.08, TWO_PI - 0.01]])
    got = float(action_loss(u_hat, u, "normalized"))
    assert got == pytest.approx((0.02 / TWO_PI) ** 2, rel=1e-3)
    assert float(action_loss(u_hat, u, "canonical")) == pytest.approx(
        (TWO_PI - 0.02) ** 2, rel=1e-5
    )
    # a whole range of error in one component costs 1, whichever component
    for j, err in enumerate((50.0, 50.0, 0.14)):
        off = u.clone()
        off[0, j] += err
        assert float(action_loss(off, u, "normalized")) == pytest.approx(1.0, rel=1e-5)
    # components add; the batch is summed; the sign of the theta error does not matter
    both = torch.tensor([[25.0 + 5.0, 25.0, 0.08 - 0.07, 0.01 + 0.5], [1.0, 2.0, 0.02, 6.0]])
    base = torch.tensor([[25.0, 25.0, 0.08, 0.01], [1.0, 2.0, 0.02, 6.0 + 0.5 - TWO_PI]])
    want = (5 / 50) ** 2 + (0.07 / 0.14) ** 2 + (0.5 / TWO_PI) ** 2 + (0.5 / TWO_PI) ** 2
    assert float(action_loss(both, base, "normalized")) == pytest.approx(want, rel=1e-4)


def test_canonical_action_loss_is_the_plain_sum_of_squares() -> None:
    u, u_hat = random_actions(5, seed=1), random_actions(5, seed=2)
    want = ((u_hat - u) ** 2).sum()
    torch.testing.assert_close(action_loss(u_hat, u, "canonical"), want)
    torch.testing.assert_close(action_loss(u_hat, u), want)  # the default


def test_bad_action_loss_units() -> None:
    u = random_actions(2)
    with pytest.raises(ValueError, match="'metres'"):
        action_loss(u, u, "metres")
    with pytest.raises(ValueError, match="action_loss_units"):
        ModelConfig(action_loss_units="metres")


@pytest.mark.parametrize("units", ["canonical", "normalized"])
def test_model_action_term_uses_the_configured_units(units: str) -> None:
    model = seeded("lld", replace(TINY, action_loss_units=units))
    masks, actions = random_masks(3, 2), random_actions(3, 1)
    got = model.loss(masks, actions, "autoencoder")["action"]
    u = actions[:, 0]
    want = action_loss(model.decode_action(model.encode_action(u)), u, units)
    torch.testing.assert_close(got, want)


# -- 3. the linear latent ---------------------------------------------------------------


def test_latent_activation_none_allows_negative_states() -> None:
    x = random_masks(8, seed=4)
    torch.manual_seed(0)
    linear = StateEncoder(TINY.encoder_channels, TINY.latent_state, "none")
    torch.manual_seed(0)
    relu = StateEncoder(TINY.encoder_channels, TINY.latent_state, "relu")
    g_lin, g_relu = linear(x), relu(x)
    assert (g_lin < 0).any()
    assert (g_relu >= 0).all()
    torch.testing.assert_close(g_relu, torch.relu(g_lin))  # same weights: only the last ReLU
    model = seeded("lld", replace(TINY, latent_activation="none"))
    assert (model.encode(x) < 0).any()
    assert (seeded("lld", TINY).encode(x) >= 0).all()
    with pytest.raises(ValueError, match="latent_activation"):
        ModelConfig(latent_activation="tanh")


def test_presets_latent_and_action_choices() -> None:
    paper = get_preset("paper").model_config
    assert paper.latent_activation == "relu"
    assert not paper.theta_as_trig
    assert paper.action_loss_units == "canonical" and paper.pred_rollout == "one-step"
    default = get_preset("default").model_config
    assert default.latent_activation == "none"
    assert default.theta_as_trig
    assert default.action_loss_units == "normalized" and default.pred_rollout == "latent"
    with pytest.raises(ValueError, match="pred_rollout"):
        ModelConfig(pred_rollout="teacher")
    with pytest.raises(ValueError, match="refiner_channels"):
        SkipConfig(refiner_channels=0)
