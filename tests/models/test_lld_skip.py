"""`lld-skip`: its step, its MaskRefiner on the previous mask, its checkpoints (format version
2), and its summary."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from ropedyn.config import get_preset
from ropedyn.models import MODEL_NAMES
from ropedyn.models.lld_skip import LocallyLinearSkipModel, MaskRefiner
from ropedyn.models.summary import summary_table
from ropedyn.planning import RopePlanner
from ropedyn.training.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)

from .conftest import TINY, bce, perturbed, random_actions, random_masks, seeded

# the models whose action networks take the action's numbers as input (theta_as_trig applies);
# the centreline model turns theta into a direction on the table itself (tests/models/
# test_centreline.py checks its continuity across theta = 0)
ACTION_INPUT_MODELS = [name for name in MODEL_NAMES if name != "centreline"]

TWO_PI = 2 * math.pi
TRIG = replace(TINY, theta_as_trig=True)


# -- 6. lld-skip ------------------------------------------------------------------------


def skip_model() -> LocallyLinearSkipModel:
    model = perturbed("lld-skip", TINY)
    assert isinstance(model, LocallyLinearSkipModel) and model.decoder_sees_previous_mask
    return model.eval()


def test_skip_step_equals_one_step_rollout_and_uses_the_refiner() -> None:
    model = skip_model()
    x, u = random_masks(3, seed=15), random_actions(3, seed=16)
    with torch.no_grad():
        step = model.step(x, u)
        assert step.shape == (3, 1, 50, 50)
        torch.testing.assert_close(step, model.rollout(x, u[:, None], "image")[:, 0])
        torch.testing.assert_close(step, model.rollout(x, u[:, None], "latent")[:, 0])
        g = model.transition(model.encode(x), u)
        torch.testing.assert_close(step, torch.sigmoid(model.refiner(model.decode(g), x, u)))
        assert (step - model.decode(g)).abs().max() > 1e-2  # not the plain decoder's drawing


def test_skip_latent_rollout_equals_a_hand_loop() -> None:
    model = skip_model()
    x0, u = random_masks(2, seed=17), random_actions(2, 4, seed=18)
    with torch.no_grad():
        got = model.rollout(x0, u, "latent")
        g, x, want = model.encode(x0), x0, []
        for t in range(4):
            g = model.transition(g, u[:, t])
            x = torch.sigmoid(model._predict_logits(g, x, u[:, t]))
            want.append(x)
        torch.testing.assert_close(got, torch.stack(want, dim=1))
        # the refiner needs every step's mask: decoding the final latent state alone differs
        plain = model.decode(model.latent_rollout(model.encode(x0), u)[:, -1])
        assert (got[:, -1] - plain).abs().max() > 1e-2


def test_skip_parameters_per_stage() -> None:
    model = skip_model()
    ids = {
        stage: {id(p) for p in model.trainable_parameters(stage)}
        for stage in ("autoencoder", "dynamics", "joint")
    }
    refiner = {id(p) for p in model.refiner.parameters()}
    encoder = {id(p) for p in model.state_encoder.parameters()}
    dynamics = {id(p) for p in model.dynamics.parameters()}
    assert refiner and refiner <= ids["dynamics"] and dynamics <= ids["dynamics"]
    assert not encoder & ids["dynamics"]
    assert not refiner & ids["autoencoder"] and encoder <= ids["autoencoder"]
    assert refiner <= ids["joint"]


@pytest.mark.parametrize("pred_rollout", ["one-step", "latent"])
def test_skip_dynamics_loss_terms(pred_rollout: str) -> None:
    model = perturbed("lld-skip", replace(TINY, pred_rollout=pred_rollout))
    masks, u = random_masks(2, 3, seed=19), random_actions(2, 2, seed=20)
    with torch.no_grad():
        terms = model.loss(masks, u, "dynamics")
        assert set(terms) == {"dyn", "pred", "pred_decoder", "total"}
        assert set(model.loss(masks, u, "autoencoder")) == {"state", "action", "total"}
        assert "pred_decoder" in model.loss(masks, u, "joint")
        g_true = [model.encode(masks[:, t]) for t in range(3)]
        g, x, pred, plain = g_true[0], masks[:, 0], 0.0, 0.0
        for t in range(2):
            if pred_rollout == "one-step":
                g, x = g_true[t], masks[:, t]
            g = model.transition(g, u[:, t])
            logits = model._predict_logits(g, x, u[:, t])
            pred = pred + bce(logits, masks[:, t + 1])
            plain = plain + bce(model.decode_logits(g), masks[:, t + 1])
            x = torch.sigmoid(logits)
        torch.testing.assert_close(terms["pred"], pred, rtol=1e-5, atol=1e-3)
        torch.testing.assert_close(terms["pred_decoder"], plain, rtol=1e-5, atol=1e-3)
        cfg = model.config
        want = cfg.w_dyn * terms["dyn"] + cfg.w_pred * (terms["pred"] + terms["pred_decoder"])
        torch.testing.assert_close(terms["total"], want)


def test_planner_latent_mode_matches_skip_rollout() -> None:
    model = skip_model()
    x0 = random_masks(1, seed=21)
    u = random_actions(5, 3, seed=22)
    planner = RopePlanner(model, horizon=3, mode="latent", generator=torch.Generator())
    got = planner.predict_final(x0, u)
    with torch.no_grad():
        want = model.rollout(x0.expand(5, 1, 50, 50), u, "latent")[:, -1]
        plain = model.decode(model.latent_rollout(model.encode(x0).expand(5, -1), u)[:, -1])
    assert got.shape == (5, 1, 50, 50)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    assert (got - plain).abs().max() > 1e-2  # the plain models' shortcut would be wrong here


@pytest.mark.slow
def test_refiner_alone_learns_to_shift_the_previous_mask() -> None:
    """Lines moved down one pixel: copying x(t) overlaps x(t+1) nowhere, yet the refiner
    alone (everything else frozen at its initialisation) learns the edit."""
    model = seeded("lld-skip", TINY, seed=0)
    gen = torch.Generator().manual_seed(0)
    masks = torch.zeros(4, 2, 1, 50, 50)
    for i in range(4):
        r = int(torch.randint(10, 40, (1,), generator=gen))
        c = int(torch.randint(5, 15, (1,), generator=gen))
        n = int(torch.randint(15, 30, (1,), generator=gen))
        masks[i, 0, 0, r, c : c + n] = 1
        masks[i, 1, 0, r + 1, c : c + n] = 1
    u = torch.tensor([25.0, 25.0, 0.05, 1.0]).expand(4, 1, 4).clone()
    for p in model.parameters():
        p.requires_grad_(False)
    for p in model.refiner.parameters():
        p.requires_grad_(True)
    frozen = {k: v.clone() for k, v in model.state_dict().items() if not k.startswith("refiner")}
    opt = torch.optim.Adam(model.refiner.parameters(), lr=3e-3)
    with torch.no_grad():
        first = float(model.loss(masks, u, "dynamics")["pred"])
    for _ in range(200):
        loss = model.loss(masks, u, "dynamics")["pred"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        last = float(model.loss(masks, u, "dynamics")["pred"])
        pred = model.step(masks[:, 0], u[:, 0]) > 0.5
    assert last < 0.05 * first
    target = masks[:, 1] > 0.5
    iou = (pred & target).sum((1, 2, 3)) / (pred | target).sum((1, 2, 3)).clamp(min=1)
    assert (iou > 0.8).all()
    for k, v in model.state_dict().items():
        if k in frozen:
            assert torch.equal(v, frozen[k])


# -- 7. MaskRefiner ---------------------------------------------------------------------


def test_refiner_output_shape_and_inputs() -> None:
    torch.manual_seed(0)
    refiner = MaskRefiner(8)
    seen = []
    refiner.net.register_forward_pre_hook(lambda mod, args: seen.append(args[0]))
    decoded, x_prev = torch.rand(2, 1, 50, 50), random_masks(2, seed=23)
    u = torch.tensor([[12.3, 37.8, 0.08, 1.0], [40.6, 5.2, 0.01, 4.0]])
    out = refiner(decoded, x_prev, u)
    assert out.shape == (2, 1, 50, 50)
    (h,) = seen
    assert h.shape == (2, MaskRefiner.IN_CHANNELS, 50, 50)
    torch.testing.assert_close(h[:, 0:1], decoded)
    torch.testing.assert_close(h[:, 1:2], x_prev)
    blob = h[:, 2]
    for i, (row, col) in enumerate([(37, 12), (5, 40)]):  # pixel (row floor y, col floor x)
        peak = int(blob[i].argmax())
        assert divmod(peak, 50) == (row, col)
        dist2 = (row + 0.5 - u[i, 1]) ** 2 + (col + 0.5 - u[i, 0]) ** 2
        assert float(blob[i].max()) == pytest.approx(math.exp(-dist2 / (2 * 1.5**2)), rel=1e-5)
        assert float(blob[i, 0 if row > 25 else 49, 49 if col < 25 else 0]) < 1e-6
        planes = [(u[i, 2] - 0.01) / 0.14, torch.cos(u[i, 3]), torch.sin(u[i, 3])]
        for c, value in enumerate(planes, start=3):
            torch.testing.assert_close(h[i, c], torch.full((50, 50), float(value)))


def test_refiner_grasp_point_acts_locally() -> None:
    """Moving the grasp point changes the output near the old and new points only: the
    action's position reaches the mask through the blob and a 17 px receptive field."""
    torch.manual_seed(0)
    refiner = MaskRefiner(8)
    with torch.no_grad():  # its last conv starts at zero (an exact copy of x(t)): wake it
        refiner.net[-1].weight.normal_(0, 0.1)
    decoded, x_prev = torch.rand(1, 1, 50, 50), random_masks(1, seed=24)
    a = torch.tensor([[10.5, 10.5, 0.08, 1.0]])
    b = torch.tensor([[40.5, 40.5, 0.08, 1.0]])
    with torch.no_grad():
        diff = (refiner(decoded, x_prev, a) - refiner(decoded, x_prev, b)).abs()[0, 0]
    centres = torch.arange(50, dtype=torch.float32) + 0.5
    rows, cols = torch.meshgrid(centres, centres, indexing="ij")
    near_a = (rows - 10.5) ** 2 + (cols - 10.5) ** 2
    near_b = (rows - 40.5) ** 2 + (cols - 40.5) ** 2
    far = torch.minimum(near_a, near_b) > 20**2
    assert far.sum() > 500
    assert float(diff[far].max()) < 1e-5
    assert float(diff[near_a < 2**2].max()) > 1e-3 and float(diff[near_b < 2**2].max()) > 1e-3


# -- 8. checkpoint format version 2 -----------------------------------------------------


def test_format_version_1_checkpoints_are_refused(tmp_path) -> None:
    assert FORMAT_VERSION == 2
    old = tmp_path / "v1.pt"
    torch.save({"kind": "ropedyn-checkpoint", "format_version": 1, "config": {}, "model": {}}, old)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(old)
    assert "format_version 1" in str(err.value) and "format_version 2" in str(err.value)


def test_skip_model_with_new_options_round_trips_through_a_checkpoint(tmp_path) -> None:
    config = get_preset("tiny").with_overrides(
        {
            "model": "lld-skip",
            "model_config.theta_as_trig": True,
            "model_config.latent_activation": "none",
            "model_config.refiner_channels": 4,
            "train.device": "cpu",
        }
    )
    model = seeded("lld-skip", config.model_config).eval()
    path = save_checkpoint(
        tmp_path / "m.pt", {"config": config.to_dict(), "model": model.state_dict()}
    )
    assert load_checkpoint(path)["format_version"] == 2
    loaded, got_config = model_from_checkpoint(path)
    assert got_config == config and isinstance(loaded, LocallyLinearSkipModel)
    assert loaded.refiner.net[0].out_channels == 4
    x, u = random_masks(2, seed=25), random_actions(2, 3, seed=26)
    with torch.no_grad():
        torch.testing.assert_close(
            loaded.eval().rollout(x, u, "latent"), model.rollout(x, u, "latent")
        )


# -- summary ----------------------------------------------------------------------------


def test_summary_says_lld_skip_draws_every_step() -> None:
    out = summary_table("lld-skip", "tiny")
    assert "latent rollout: stays in latent space" not in out
    assert "latent rollout: decodes every step" in out


def test_untrained_refiner_copies_the_previous_mask() -> None:
    """lld-skip starts as the copy baseline: thresholded at 0.5, its first prediction is x(t)."""
    model = seeded("lld-skip", TINY).eval()
    x, u = random_masks(3, seed=8), random_actions(3, 2, seed=9)
    with torch.no_grad():
        pred = model.rollout(x, u, "image")
    assert torch.equal(pred[:, 0] > 0.5, x > 0.5)
    assert torch.equal(pred[:, 1] > 0.5, x > 0.5)
