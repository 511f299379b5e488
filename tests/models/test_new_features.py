"""The features beyond the paper: (cos, sin) theta, the normalised action loss, the linear
latent, latent-rollout training windows, first-frame autoencoder windows, `lld-skip` and its
MaskRefiner, and checkpoint format version 2."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F

from ropedyn.actions import ACTION_LOW, ACTION_SCALE
from ropedyn.config import ModelConfig, SkipConfig, WarpConfig, get_preset
from ropedyn.models import MODEL_NAMES, build_model
from ropedyn.models.lld import LocallyLinearSkipModel
from ropedyn.models.losses import action_loss
from ropedyn.models.networks import MaskRefiner, StateEncoder
from ropedyn.models.summary import summary_table
from ropedyn.planning import RopePlanner
from ropedyn.training.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)

from .conftest import TINY, TINY_IMAGE, random_actions, random_masks

# the models whose action networks take the action's numbers as input (theta_as_trig applies);
# the centreline model turns theta into a direction on the table itself (tests/models/
# test_centreline.py checks its continuity across theta = 0)
ACTION_INPUT_MODELS = [name for name in MODEL_NAMES if name != "centreline"]

TWO_PI = 2 * math.pi
TRIG = replace(TINY, theta_as_trig=True)


def seeded(name: str, cfg: ModelConfig, seed: int = 0):
    torch.manual_seed(seed)
    return build_model(name, cfg)


def twin(name: str, model, cfg: ModelConfig):
    """A `name` model with `model`'s weights, built with another config."""
    other = build_model(name, cfg)
    other.load_state_dict(model.state_dict())
    return other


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


# -- 4. pred_rollout --------------------------------------------------------------------


def bce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return F.binary_cross_entropy_with_logits(logits, target, reduction="sum")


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
    import torch.nn.functional as F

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


def test_untrained_refiner_copies_the_previous_mask() -> None:
    """lld-skip starts as the copy baseline: thresholded at 0.5, its first prediction is x(t)."""
    model = seeded("lld-skip", TINY).eval()
    x, u = random_masks(3, seed=8), random_actions(3, 2, seed=9)
    with torch.no_grad():
        pred = model.rollout(x, u, "image")
    assert torch.equal(pred[:, 0] > 0.5, x > 0.5)
    assert torch.equal(pred[:, 1] > 0.5, x > 0.5)


def test_coordinate_planes_give_each_pixel_its_column_and_row() -> None:
    from ropedyn.models.networks import CoordinatePlanes

    x = random_masks(2)
    out = CoordinatePlanes()(x)
    assert out.shape == (2, 3, 50, 50) and torch.equal(out[:, :1], x)
    ramp = torch.linspace(-1.0, 1.0, 50)
    assert torch.equal(out[1, 1, 7], ramp) and torch.equal(out[1, 2, :, 7], ramp)  # x; y


def test_encoder_coords_and_decoder_refine_change_only_what_they_name() -> None:
    base = replace(TINY, latent_activation="none")
    plain = seeded("lld", base)
    coords = seeded("lld", replace(base, encoder_coords=True))
    refine = seeded("lld", replace(base, decoder_refine=4))
    # the coordinate planes are no parameters: the same state keys, a wider first conv
    assert plain.state_dict().keys() == coords.state_dict().keys()
    assert coords.state_encoder.convs[0].weight.shape[1] == 3
    assert plain.state_encoder.convs[0].weight.shape[1] == 1
    # refine: the last transposed conv draws 4 channels, one 3x3 conv draws the logits
    last = refine.state_decoder.tconvs[-1]
    assert isinstance(last, torch.nn.Conv2d) and last.in_channels == 4 and last.out_channels == 1
    x = random_masks(3)
    for model in (plain, coords, refine):
        assert model.decode_logits(model.encode(x)).shape == (3, 1, 50, 50)
    # with the coordinates, a feature's value can carry the rope's column: the same lone pixel
    # one column over then encodes differently
    a, b = torch.zeros(1, 1, 50, 50), torch.zeros(1, 1, 50, 50)
    a[..., 20, 20], b[..., 20, 21] = 1.0, 1.0
    with torch.no_grad():
        coords.state_encoder.convs[0].weight.zero_()
        coords.state_encoder.convs[0].weight[:, 1, 1, 1] = 1.0  # each conv reads x's column
        coords.state_encoder.convs[0].bias.fill_(-1.0)  # so off the rope nothing passes
        coords.state_encoder.convs[0].weight[:, 0, 1, 1] = 2.0
        ga, gb = coords.encode(a), coords.encode(b)
    assert not torch.allclose(ga, gb)


def test_old_model_configs_read_without_the_new_fields() -> None:
    from dataclasses import asdict

    from ropedyn.config import RunConfig

    d = asdict(get_preset("default"))
    for name in ("encoder_coords", "decoder_refine", "decoder_start", "lld_warp", "pos_weight"):
        del d["model_config"][name]
    old = RunConfig.from_dict(d)
    assert old.model_config.pos_weight == 1.0  # the plain sum, as every earlier run trained
    # a section missing from an old config takes the values its runs were trained with: the
    # dataclass defaults, not the preset's later choices (the preset's lld_warp changed since)
    preset = get_preset("default")
    assert old == replace(preset, model_config=replace(preset.model_config, lld_warp=WarpConfig()))
    assert old.model_config.decoder_start == 3
    assert old.model_config.lld_warp.smooth_weight == 3000.0
    warp = asdict(get_preset("default"))
    later = ("detach_context", "flow_weight", "unet_channels", "crop", "crop_channels")
    for name in later:  # added to lld_warp later
        del warp["model_config"]["lld_warp"][name]
    read = RunConfig.from_dict(warp).model_config.lld_warp
    assert not read.detach_context and read.flow_weight == 0.0 and read.unet_channels == 0
    assert read.crop == 0  # no patch: the field those runs were trained with
    assert preset.model_config.lld_warp.detach_context and preset.model_config.lld_warp.flow_weight
    with pytest.raises(ValueError, match="decoder_refine"):
        replace(TINY, decoder_refine=-1)
    with pytest.raises(ValueError, match="encoder_coords"):
        replace(TINY, encoder_coords="yes")
    for bad in (7, True, 3.0):
        with pytest.raises(ValueError, match="decoder_start"):
            replace(TINY, decoder_start=bad)


@pytest.mark.parametrize("start", [3, 5, 9, 15, 27])
def test_decoder_start_writes_its_map_and_runs_the_convs_after_it(start: int) -> None:
    from ropedyn.config import DECODER_STARTS

    cfg = replace(TINY, latent_activation="none", decoder_start=start)
    model = seeded("lld", cfg)
    first = DECODER_STARTS.index(start)
    decoder = model.state_decoder
    assert decoder.fc.out_features == cfg.decoder_channels[first] * start * start
    tconvs = [m for m in decoder.tconvs if isinstance(m, torch.nn.ConvTranspose2d)]
    assert len(tconvs) == 5 - first
    assert tconvs[0].in_channels == cfg.decoder_channels[first] and tconvs[-1].out_channels == 1
    x = random_masks(2)
    logits = model.decode_logits(model.encode(x))
    assert logits.shape == (2, 1, 50, 50)
    logits.sum().backward()  # every decoder weight takes part
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in decoder.parameters())


def test_decoder_start_lays_the_map_out_in_space() -> None:
    """One active cell of the FC's 15 x 15 map changes the mask only near that cell's place."""
    model = seeded("lld", replace(TINY, latent_activation="none", decoder_start=15))
    decoder = model.state_decoder
    c0 = decoder.c0
    with torch.no_grad():
        decoder.fc.weight.zero_()
        decoder.fc.bias.zero_()
        base = decoder(torch.zeros(1, TINY.latent_state))
        cell = torch.zeros(c0, 15, 15)
        cell[:, 2, 12] = 1.0  # row 2, column 12 of 15: the upper right
        decoder.fc.bias.copy_(cell.flatten())
        changed = (decoder(torch.zeros(1, TINY.latent_state)) - base).abs()[0, 0] > 1e-6
    rows, cols = torch.nonzero(changed, as_tuple=True)
    assert len(rows) > 0
    assert rows.max() < 20 and cols.min() > 30  # 2/15 and 12/15 of 50 px, plus the convs' reach
