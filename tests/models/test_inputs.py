"""A model's rollout refuses inputs it cannot mean anything on, naming the argument and value."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedyn.actions import ActionError
from ropedyn.config import get_preset
from ropedyn.models import build_model
from ropedyn.sim import RopeEnv


@pytest.fixture(scope="module")
def model():
    config = get_preset("tiny")
    return build_model(config.model, config.model_config).eval()


def good() -> tuple[torch.Tensor, torch.Tensor]:
    x0 = torch.zeros(2, 1, 50, 50)
    x0[:, 0, 25, 10:40] = 1
    u = torch.tensor([25.5, 25.5, 0.05, 1.0]).repeat(2, 3, 1)
    return x0, u


def test_good_inputs_roll_out(model) -> None:
    x0, u = good()
    with torch.no_grad():
        assert model.rollout(x0, u).shape == (2, 3, 1, 50, 50)
        probabilities = torch.full_like(x0, 0.3)  # an earlier prediction fed back
        assert model.rollout(probabilities, u, mode="latent").shape == (2, 3, 1, 50, 50)
        assert model.rollout(x0, torch.zeros(2, 3, 4)).shape == (2, 3, 1, 50, 50)  # no drag


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (float("nan"), r"x0 must hold masks or probabilities in \[0, 1\]; nan at index"),
        (5.0, r"x0 must hold masks or probabilities in \[0, 1\]; 5.0 at index \(1, 0, 3, 4\)"),
        (-0.5, r"in \[0, 1\]; -0.5"),
    ],
)
def test_masks_outside_zero_one_are_refused(model, value, message) -> None:
    x0, u = good()
    x0[1, 0, 3, 4] = value
    with pytest.raises(ValueError, match=message):
        model.rollout(x0, u)


@pytest.mark.parametrize(
    ("index", "value", "message"),
    [
        (0, 60.0, r"u x=60 at index \(1, 2\) is outside \[0, 50\]"),
        (2, 0.5, r"u l=0.5 at index \(1, 2\) is outside \[0, 0.15\]"),
        (3, -1.0, r"u theta=-1 at index \(1, 2\) is outside \[0, 6.28319\]"),
        (1, float("inf"), r"u has a non-finite value inf"),
    ],
)
def test_actions_outside_the_box_are_refused(model, index, value, message) -> None:
    x0, u = good()
    u[1, 2, index] = value
    with pytest.raises(ValueError, match=message):
        model.rollout(x0, u)


def test_complex_inputs_are_refused(model) -> None:
    x0, u = good()
    with pytest.raises(TypeError, match="x0 must be real"):
        model.rollout(x0.to(torch.complex64), u)
    env = RopeEnv()
    env.reset(seed=0)
    with pytest.raises((ActionError, TypeError, ValueError), match="action"):
        env.step(np.array([25.5, 25.5, 0.05, 1.0]) + 1j)


@pytest.mark.parametrize(
    "g, error, message",
    [
        (
            torch.full((2, 16), float("nan")),
            ValueError,
            r"g0 must be finite; nan at index \(0, 0\)",
        ),
        (torch.zeros(2, 7), ValueError, r"g0 must have shape B x 16, got \(2, 7\)"),
        (torch.zeros(2, 16, dtype=torch.long), TypeError, r"g0 must hold floating-point"),
        ([[0.0] * 16] * 2, TypeError, r"g0 must be a torch.Tensor, got list"),
        (torch.zeros(3, 16), ValueError, r"g0 has 3 states for 2 action sequences"),
    ],
)
def test_latent_states_are_checked_by_name(model, g, error, message) -> None:
    """`latent_rollout`, `transition` and `decode` once took NaN or misshapen latent states
    and failed inside a matrix product, or not at all."""
    u = torch.tensor([[[25.0, 25.0, 0.05, 1.0]]] * 2)
    with pytest.raises(error, match=message):
        model.latent_rollout(g, u)
    if not isinstance(g, list) and g.shape[0] == 2:
        with pytest.raises(error, match=message.replace("g0", "g")):
            model.transition(g, u[:, 0])
        with pytest.raises(error, match=message.replace("g0", "g")):
            model.decode(g)
