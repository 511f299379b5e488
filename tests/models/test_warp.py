"""`lld-warp` and its DragWarp: the next mask is x(t) moved along a field linear in the drag."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from ropedyn.config import RunConfig, WarpConfig, get_preset
from ropedyn.models import build_model
from ropedyn.models.lld_warp import DragWarp, LocallyLinearWarpModel
from ropedyn.training.checkpoint import model_from_checkpoint, save_checkpoint

from .conftest import TINY, random_actions, random_masks

WARP = replace(TINY, lld_warp=WarpConfig(hidden=8, grid=5))
UNET = replace(TINY, lld_warp=WarpConfig(hidden=8, unet_channels=4))
CROP = replace(TINY, lld_warp=WarpConfig(hidden=8, grid=5, crop=16, crop_channels=4))


def warp_model(seed: int = 0, config=WARP) -> LocallyLinearWarpModel:
    torch.manual_seed(seed)
    model = build_model("lld-warp", config)
    assert isinstance(model, LocallyLinearWarpModel) and model.decoder_sees_previous_mask
    return model


def constant_field(warp: DragWarp, m: tuple[float, float, float, float]) -> None:
    """Make M the same 2 x 2 matrix (pixels per metre, rows [xx, xy, yx, yy]) everywhere."""
    with torch.no_grad():
        warp.field[-1].weight.zero_()
        warp.field[-1].bias.copy_(torch.tensor(m) / DragWarp.SCALE)


def one_pixel(row: int, col: int) -> torch.Tensor:
    x = torch.zeros(1, 1, 50, 50)
    x[0, 0, row, col] = 1.0
    return x


def moved(warp: DragWarp, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    g = torch.zeros(x.shape[0], WARP.latent_state)
    u_in = torch.zeros(x.shape[0], warp.context[0].in_features - WARP.latent_state)
    with torch.no_grad():
        return warp(g, u_in, u, x)


def test_untrained_warp_copies_the_mask_in_every_mode() -> None:
    model = warp_model().eval()
    x, u = random_masks(3, seed=1), random_actions(3, 4, seed=2)
    with torch.no_grad():
        for mode in ("image", "latent"):
            pred = model.rollout(x, u, mode)
            for t in range(4):
                assert torch.equal(pred[:, t] > 0.5, x > 0.5), (mode, t)
        step = model.step(x, u[:, 0])
    assert float(step.min()) >= model.EPS * 0.999 and float(step.max()) <= 1 - model.EPS * 0.999


@pytest.mark.parametrize(
    ("theta", "length", "want"),
    [
        (0.0, 0.06, (20, 13)),  # +x of the table: 3 px along the columns with M = 50 I
        (math.pi / 2, 0.06, (23, 10)),  # +y: 3 px down the rows
        (math.pi, 0.04, (20, 8)),
        (0.0, 0.12, (20, 16)),  # twice the drag, twice the move
    ],
)
def test_a_pixel_moves_by_the_field_times_the_drag(theta, length, want) -> None:
    warp = warp_model().warp
    constant_field(warp, (50.0, 0.0, 0.0, 50.0))
    u = torch.tensor([[25.0, 25.0, length, theta]])
    out = moved(warp, one_pixel(20, 10), u)[0, 0]
    assert out.shape == (50, 50)
    assert float(out[want]) == pytest.approx(1.0, abs=1e-4)
    assert float(out.sum()) == pytest.approx(1.0, abs=1e-4)  # moved whole, not smeared


def test_the_field_mixes_directions_and_moves_by_fractions_of_a_pixel() -> None:
    warp = warp_model().warp
    # a rotation by 90 degrees: a drag along +x moves the mask down the rows
    constant_field(warp, (0.0, 0.0, 50.0, 0.0))
    out = moved(warp, one_pixel(20, 10), torch.tensor([[25.0, 25.0, 0.04, 0.0]]))[0, 0]
    assert float(out[22, 10]) == pytest.approx(1.0, abs=1e-4)
    # half a pixel: the pixel's value is shared between its old and new place (bilinear)
    constant_field(warp, (25.0, 0.0, 0.0, 25.0))
    out = moved(warp, one_pixel(20, 10), torch.tensor([[25.0, 25.0, 0.02, 0.0]]))[0, 0]
    assert float(out[20, 10]) == pytest.approx(0.5, abs=1e-4)
    assert float(out[20, 11]) == pytest.approx(0.5, abs=1e-4)
    # moved out of the image: nothing comes back in
    constant_field(warp, (50.0, 0.0, 0.0, 50.0))
    out = moved(warp, one_pixel(20, 48), torch.tensor([[25.0, 25.0, 0.15, 0.0]]))[0, 0]
    assert float(out.abs().max()) < 1e-6


def test_the_field_depends_on_where_the_grasp_is() -> None:
    """M is a function of each place's offset from the grasp point: the same mask and drag
    from another grasp point move it differently once the field is trained off zero."""
    warp = warp_model(seed=3).warp
    with torch.no_grad():
        warp.field[-1].weight.normal_(0, 0.5)
    g = torch.zeros(1, WARP.latent_state)
    u_in = torch.zeros(1, warp.context[0].in_features - WARP.latent_state)
    near = torch.tensor([[10.0, 10.0, 0.1, 1.0]])
    far = torch.tensor([[40.0, 40.0, 0.1, 1.0]])
    with torch.no_grad():
        a, b = warp.matrices(g, u_in, near), warp.matrices(g, u_in, far)
    assert a.shape == (1, 4, 50, 50)
    assert float((a - b).abs().max()) > 1e-2


def test_grid_upsampling_and_config_checks() -> None:
    warp = DragWarp(latent=6, action_in=5, hidden=4, grid=50)
    with torch.no_grad():
        m = warp.matrices(torch.zeros(2, 6), torch.zeros(2, 5), random_actions(2, seed=4))
    assert m.shape == (2, 4, 50, 50)
    assert WarpConfig().grid == 13 and WarpConfig().hidden == 64
    bads = (
        {"grid": 0},
        {"grid": 51},
        {"hidden": 0},
        {"hidden": True},
        {"grid": 12.0},
        {"smooth_sigma": 0.0},
        {"smooth_weight": -1.0},
        {"smooth_weight": float("nan")},
        {"flow_weight": -1.0},
        {"flow_weight": float("inf")},
        {"detach_context": 1},
    )
    for bad in bads:
        with pytest.raises(ValueError, match="model_config.lld_warp"):
            WarpConfig(**bad)


def test_warp_parameters_per_stage_and_gradients() -> None:
    model = warp_model()
    ids = {s: {id(p) for p in model.trainable_parameters(s)} for s in ("autoencoder", "dynamics")}
    warp = {id(p) for p in model.warp.parameters()}
    assert warp <= ids["dynamics"] and not warp & ids["autoencoder"]
    constant_field(model.warp, (40.0, 5.0, -5.0, 40.0))
    with torch.no_grad():
        model.warp.field[-1].weight.normal_(0, 0.1)  # let the context reach the field
    masks, u = random_masks(2, 3, seed=5), random_actions(2, 2, seed=6)
    terms = model.loss(masks, u, "dynamics")
    assert set(terms) == {"dyn", "pred", "pred_decoder", "pred_smooth", "total"}
    terms["total"].backward()
    assert all(p.grad is not None for p in model.warp.parameters())
    assert all(p.grad is not None for p in model.dynamics.parameters())
    assert all(p.grad is None for p in model.state_encoder.parameters())  # frozen stage


@pytest.mark.slow
@pytest.mark.parametrize("config", [WARP, UNET], ids=["grid", "unet"])
def test_warp_alone_learns_a_drag(config) -> None:
    """Lines dragged down by 1 or 2 px (theta = pi / 2, l 0.02 or 0.04 m, a camera of 50 px
    per metre): copying x(t) overlaps x(t+1) nowhere, yet the field alone learns the move, and
    the same field moves a line 3 px for a drag it never saw (l 0.06 m)."""
    model = warp_model(seed=0, config=config)
    gen = torch.Generator().manual_seed(0)

    def lines(n: int, shifts: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        masks, u = torch.zeros(n, 2, 1, 50, 50), torch.zeros(n, 1, 4)
        for i in range(n):
            r = int(torch.randint(10, 35, (1,), generator=gen))
            c = int(torch.randint(5, 15, (1,), generator=gen))
            s = shifts[i % len(shifts)]
            masks[i, 0, 0, r, c : c + 25] = 1
            masks[i, 1, 0, r + s, c : c + 25] = 1
            u[i, 0] = torch.tensor([c + 12.5, r + 0.5, 0.02 * s, math.pi / 2])
        return masks, u

    masks, u = lines(8, [1, 2])
    for p in model.parameters():
        p.requires_grad_(False)
    for p in model.warp.parameters():
        p.requires_grad_(True)
    opt = torch.optim.Adam(model.warp.parameters(), lr=1e-2)

    def loss() -> torch.Tensor:
        terms = model.loss(masks, u, "dynamics")
        return terms["pred"] + terms["pred_smooth"]

    with torch.no_grad():
        first = float(model.loss(masks, u, "dynamics")["pred"])
    for _ in range(150):
        value = loss()
        opt.zero_grad()
        value.backward()
        opt.step()
    with torch.no_grad():
        last = float(model.loss(masks, u, "dynamics")["pred"])
        unseen, u3 = lines(4, [3])
        for m, a in ((masks, u), (unseen, u3)):
            pred = model.step(m[:, 0], a[:, 0]) > 0.5
            target = m[:, 1] > 0.5
            inter = (pred & target).sum((1, 2, 3)).float()
            iou = inter / (pred | target).sum((1, 2, 3)).clamp(min=1)
            # the U-Net sees the line at 2 px cells: it carries the drag to a 3 px one less
            # exactly (IoU 0.80-0.84 here; copying scores 0)
            floor = 0.75 if m is unseen and config is UNET else 0.8
            assert (iou > floor).all(), iou
    assert last < 0.25 * first  # the squeezed background (EPS) keeps a floor


@pytest.mark.parametrize("field", ["grid", "unet", "crop"])
def test_warp_model_round_trips_through_a_checkpoint(tmp_path, field) -> None:
    extra = {
        "grid": {},
        "unet": {"model_config.lld_warp.unet_channels": 4},
        "crop": {"model_config.lld_warp.crop": 12, "model_config.lld_warp.crop_channels": 4},
    }[field]
    config = get_preset("tiny").with_overrides(
        {"model": "lld-warp", "model_config.lld_warp.grid": 7, "train.device": "cpu", **extra}
    )
    assert isinstance(config, RunConfig) and config.model_config.lld_warp.grid == 7
    torch.manual_seed(0)
    model = build_model("lld-warp", config.model_config)
    with torch.no_grad():
        if field == "unet":
            model.warp.unet.out.weight.normal_(0, 0.2)
        else:
            constant_field(model.warp, (30.0, 1.0, 2.0, 30.0))
        if field == "crop":
            model.warp.crop.out[-1].weight.normal_(0, 0.2)
    path = save_checkpoint(
        tmp_path / "m.pt", {"config": config.to_dict(), "model": model.state_dict()}
    )
    loaded, got = model_from_checkpoint(path)
    assert got == config and isinstance(loaded, LocallyLinearWarpModel)
    assert loaded.warp.grid == 7
    x, u = random_masks(2, seed=7), random_actions(2, 3, seed=8)
    with torch.no_grad():
        torch.testing.assert_close(
            loaded.eval().rollout(x, u, "latent"), model.eval().rollout(x, u, "latent")
        )


def test_blurred_error_falls_as_a_line_approaches_its_target() -> None:
    """The sharp masks of a line k >= 1 px off overlap nowhere, whatever k is; blurred, the
    error falls with every pixel closer, which is what tells the field which way to move."""
    from ropedyn.masks import gaussian_blur
    from ropedyn.models.lld_warp.losses import blurred_error

    target = one_pixel(25, 10).repeat(1, 1, 1, 1)
    target[0, 0, 25, 10:35] = 1
    errors = []
    for k in (8, 5, 3, 2, 1, 0):
        line = torch.zeros_like(target)
        line[0, 0, 25 - k, 10:35] = 1
        errors.append(float(blurred_error(line, target, 3.0)))
    assert errors == sorted(errors, reverse=True) and errors[-1] == 0.0
    assert len(set(errors)) == len(errors)
    blurred = gaussian_blur(target, 3.0)
    assert blurred.shape == target.shape
    assert float(blurred.sum()) == pytest.approx(25.0, rel=1e-3)  # mass kept away from edges


def test_smooth_term_is_weighted_and_can_be_dropped() -> None:
    from ropedyn.models.lld_warp.losses import blurred_error

    masks, u = random_masks(2, 2, seed=9), random_actions(2, 1, seed=10)
    model = warp_model()
    off = build_model(
        "lld-warp", replace(WARP, lld_warp=WarpConfig(hidden=8, grid=5, smooth_weight=0.0))
    )
    off.load_state_dict(model.state_dict())
    with torch.no_grad():
        terms, plain = model.loss(masks, u, "dynamics"), off.loss(masks, u, "dynamics")
        pred = model.step(masks[:, 0], u[:, 0])
        want = WARP.lld_warp.smooth_weight * blurred_error(pred[:, None], masks[:, 1:], 3.0)
    assert "pred_smooth" not in plain
    torch.testing.assert_close(terms["pred_smooth"], want)
    torch.testing.assert_close(terms["total"], plain["total"] + WARP.w_pred * want)


def test_a_field_that_sees_the_mask_depends_on_it() -> None:
    torch.manual_seed(0)
    blind = DragWarp(latent=6, action_in=5, hidden=8, grid=13)
    seeing = DragWarp(latent=6, action_in=5, hidden=8, grid=13, mask_channels=4)
    for warp in (blind, seeing):
        with torch.no_grad():
            warp.field[-1].weight.normal_(0, 0.5)
    g, u_in, u = torch.zeros(1, 6), torch.zeros(1, 5), torch.tensor([[25.0, 25.0, 0.1, 1.0]])
    a, b = random_masks(1, seed=11), random_masks(1, seed=12)
    with torch.no_grad():
        assert torch.equal(blind.matrices(g, u_in, u, a), blind.matrices(g, u_in, u, b))
        assert (
            float((seeing.matrices(g, u_in, u, a) - seeing.matrices(g, u_in, u, b)).abs().max())
            > 1e-3
        )
    with pytest.raises(ValueError, match="x_prev"):
        seeing.matrices(g, u_in, u)
    for bad in (-1, True, 2.0):
        with pytest.raises(ValueError, match="mask_channels"):
            WarpConfig(mask_channels=bad)


def test_a_unet_field_starts_as_a_copy_and_sees_the_mask() -> None:
    model = warp_model(config=UNET).eval()
    assert model.warp.unet is not None and not hasattr(model.warp, "field")
    x, u = random_masks(3, seed=1), random_actions(3, 2, seed=2)
    with torch.no_grad():
        for mode in ("image", "latent"):
            assert torch.equal(model.rollout(x, u, mode)[:, -1] > 0.5, x > 0.5)
        model.warp.unet.out.weight.normal_(0, 0.5)
        g, a = torch.zeros(1, UNET.latent_state), torch.tensor([[25.0, 25.0, 0.1, 1.0]])
        u_in = torch.zeros(1, model.warp.context[0].in_features - UNET.latent_state)
        one, other = random_masks(1, seed=11), random_masks(1, seed=12)
        m1, m2 = model.warp.matrices(g, u_in, a, one), model.warp.matrices(g, u_in, a, other)
        assert m1.shape == (1, 4, 50, 50) and float((m1 - m2).abs().max()) > 1e-3
        # and where the grasp is: the same mask, the grasp moved
        moved_grasp = a + torch.tensor([[10.0, 0.0, 0.0, 0.0]])
        assert float((model.warp.matrices(g, u_in, moved_grasp, one) - m1).abs().max()) > 1e-3
    with pytest.raises(ValueError, match="x_prev"):
        model.warp.matrices(g, u_in, a)
    masks, acts = random_masks(2, 3, seed=5), random_actions(2, 2, seed=6)
    model.train().loss(masks, acts, "dynamics")["total"].backward()
    assert all(p.grad is not None for p in model.warp.unet.parameters())
    for bad in (-1, True, 2.0):
        with pytest.raises(ValueError, match="unet_channels"):
            WarpConfig(unet_channels=bad)
    with pytest.raises(ValueError, match="mask_channels to 0"):
        WarpConfig(unet_channels=8, mask_channels=4)


def test_a_grasp_crop_starts_as_nothing_and_corrects_only_around_the_grasp() -> None:
    model = warp_model(config=CROP).eval()
    crop = model.warp.crop
    assert crop is not None and crop.side == 16 and warp_model().warp.crop is None
    x, u = random_masks(3, seed=1), random_actions(3, 2, seed=2)
    with torch.no_grad():
        for mode in ("image", "latent"):
            assert torch.equal(model.rollout(x, u, mode)[:, -1] > 0.5, x > 0.5)
    g = torch.zeros(1, CROP.latent_state)
    u_in = torch.zeros(1, model.warp.context[0].in_features - CROP.latent_state)
    a = torch.tensor([[25.0, 20.0, 0.1, 1.0]])  # the patch's pixels are the image's
    seen = []
    crop.first.register_forward_pre_hook(lambda _m, args: seen.append(args[0][:, 0].clone()))
    with torch.no_grad():
        constant_field(model.warp, (0.0, 0.0, 0.0, 0.0))
        crop.out[-1].bias.copy_(torch.tensor([1.0, 2.0, 3.0, 4.0]))
        one = random_masks(1, seed=11)
        m = model.warp.matrices(g, u_in, a, one)
    # the net saw x(t)'s pixels 8 px either side of the grasp, unresampled
    torch.testing.assert_close(seen[0][0], one[0, 0, 12:28, 17:33])
    # a constant correction, tapered to the patch's edge, lands on those pixels; none beyond
    want = torch.zeros(4, 50, 50)
    want[:, 12:28, 17:33] = torch.tensor([1.0, 2.0, 3.0, 4.0])[:, None, None] * crop.taper[0]
    torch.testing.assert_close(m[0], want * DragWarp.SCALE)
    assert float(crop.taper.max()) == 1.0 and float(crop.taper[0, 0, 0, 0]) < 0.1
    with torch.no_grad():
        crop.out[-1].weight.normal_(0, 0.5)
        m1 = model.warp.matrices(g, u_in, a, one)
        near, far = one.clone(), one.clone()
        near[0, 0, 18:22, 23:27] = 1 - near[0, 0, 18:22, 23:27]
        far[0, 0, 40:44, 2:6] = 1 - far[0, 0, 40:44, 2:6]
        assert float((model.warp.matrices(g, u_in, a, near) - m1).abs().max()) > 1e-3
        torch.testing.assert_close(model.warp.matrices(g, u_in, a, far), m1)
    with pytest.raises(ValueError, match="x_prev"):
        model.warp.matrices(g, u_in, a)
    masks, acts = random_masks(2, 3, seed=5), random_actions(2, 2, seed=6)
    model.train().loss(masks, acts, "dynamics")["total"].backward()
    assert all(p.grad is not None for p in crop.parameters())
    for bad in (-2, 3, 52, True, 2.0):
        with pytest.raises(ValueError, match="crop"):
            WarpConfig(crop=bad)
    with pytest.raises(ValueError, match="crop_channels"):
        WarpConfig(crop=8, crop_channels=0)


def test_rollouts_compose_the_fields_and_sample_the_first_mask_once() -> None:
    """Two drags of half a pixel each: the composed rollout moves the pixel one whole pixel,
    still sharp; moving the soft first prediction again (the base class's rollout) smears it
    over three pixels. The first step is `step` in both modes."""
    from ropedyn.models.base import LatentDynamicsModel

    model = warp_model().eval()
    constant_field(model.warp, (25.0, 0.0, 0.0, 25.0))  # 0.5 px per 0.02 m along +x
    x0 = one_pixel(20, 10)
    u = torch.tensor([[[25.0, 25.0, 0.02, 0.0], [25.0, 25.0, 0.02, 0.0]]])
    eps = model.EPS
    with torch.no_grad():
        for mode in ("image", "latent"):
            pred = model.rollout(x0, u, mode)[0, :, 0]
            torch.testing.assert_close(pred[0], model.step(x0, u[:, 0])[0, 0])
            assert float(pred[0, 20, 10]) == pytest.approx(eps + (1 - 2 * eps) * 0.5, abs=1e-4)
            assert float(pred[1, 20, 11]) == pytest.approx(1 - eps, abs=1e-4)  # moved whole
            assert float(pred[1, 20, 10]) == pytest.approx(eps, abs=1e-4)
        rewarped = LatentDynamicsModel.rollout(model, x0, u, "latent")[0, 1, 0]
    assert float(rewarped[20, 11]) < 0.6 and float(rewarped[20, 10]) > 0.2
    assert float(rewarped[20, 12]) > 0.2


def test_composed_rollout_matches_a_hand_loop() -> None:
    model = warp_model(seed=4).eval()
    with torch.no_grad():
        model.warp.field[-1].weight.normal_(0, 0.3)
        model.warp.field[-1].bias.normal_(0, 0.3)
    x0, u = random_masks(2, seed=13), random_actions(2, 3, seed=14)
    with torch.no_grad():
        got = model.rollout(x0, u, "latent")
        w, g, x = model.warp, model.encode(x0), x0
        source = w.pixels.expand(2, -1, -1, -1)  # where each pixel's rope was in x(0)
        for t in range(3):
            g = model.transition(g, u[:, t])
            f = w.flow(g, model.action_input(u[:, t]), u[:, t], x)
            source = w.sample(source - w.pixels, w.pixels - f) + w.pixels - f
            x = model.EPS + (1 - 2 * model.EPS) * w.sample(x0, source)
            torch.testing.assert_close(got[:, t], x)


def _dynamics_grads(model: LocallyLinearWarpModel, masks, u, terms: tuple[str, ...]) -> float:
    """The summed absolute gradient on the dynamics of the chosen loss terms."""
    model.zero_grad(set_to_none=True)
    loss = model.loss(masks, u, "dynamics")
    sum(loss[t] for t in terms).backward()
    grads = [p.grad.abs().sum() for p in model.dynamics.parameters() if p.grad is not None]
    return float(sum(grads)) if grads else 0.0


def test_a_detached_context_keeps_the_warp_loss_out_of_the_dynamics() -> None:
    masks, u = random_masks(2, 3, seed=5), random_actions(2, 2, seed=6)
    models = {}
    for detach in (False, True):
        config = replace(WARP, lld_warp=WarpConfig(hidden=8, grid=5, detach_context=detach))
        torch.manual_seed(0)
        models[detach] = build_model("lld-warp", config)
        constant_field(models[detach].warp, (40.0, 5.0, -5.0, 40.0))
        with torch.no_grad():
            models[detach].warp.field[-1].weight.normal_(0, 0.1)  # the context reaches M
    models[True].load_state_dict(models[False].state_dict())
    with torch.no_grad():  # the same values either way: only where gradients go differs
        a, b = models[False].loss(masks, u, "dynamics"), models[True].loss(masks, u, "dynamics")
    torch.testing.assert_close(a["total"], b["total"])
    warp_terms = ("pred", "pred_smooth")
    # the warp's own terms reach the dynamics only through the field's context
    assert _dynamics_grads(models[False], masks, u, warp_terms) > 0
    assert _dynamics_grads(models[True], masks, u, warp_terms) == 0
    assert _dynamics_grads(models[True], masks, u, ("dyn", "pred_decoder")) > 0
    models[True].zero_grad(set_to_none=True)
    models[True].loss(masks, u, "dynamics")["total"].backward()
    assert all(p.grad is not None for p in models[True].warp.parameters())


def test_the_motion_term_compares_the_field_with_the_true_motion() -> None:
    from ropedyn.models.lld_warp.losses import motion_error

    config = replace(WARP, lld_warp=WarpConfig(hidden=8, grid=5, flow_weight=2.0))
    torch.manual_seed(0)
    model = build_model("lld-warp", config)
    assert model.extra_targets == ("motion",) and warp_model().extra_targets == ()
    assert model.targets_for("autoencoder") == () and model.targets_for("dynamics") == ("motion",)
    constant_field(model.warp, (40.0, 0.0, 0.0, 40.0))
    masks, u = random_masks(2, 3, seed=7), random_actions(2, 2, seed=8)
    with torch.no_grad():
        flow = model.warp.flow(
            torch.zeros(1, WARP.latent_state), model.action_input(u[:1, 0]), u[:1, 0], masks[:1, 0]
        )
    # the field is constant (no context weights), so the true motion can be made equal to it
    truth = torch.stack(
        [
            torch.stack(
                [
                    model.warp.flow(
                        torch.zeros(1, WARP.latent_state),
                        model.action_input(u[i : i + 1, t]),
                        u[i : i + 1, t],
                        masks[i : i + 1, t],
                    )[0]
                    for t in range(2)
                ]
            )
            for i in range(2)
        ]
    ).detach()
    assert truth.shape == (2, 2, 2, 50, 50) and flow.abs().max() > 0
    with torch.no_grad():
        exact = model.loss(masks, u, "dynamics", targets={"motion": truth})
        off = model.loss(
            masks, u, "dynamics", targets={"motion": truth + 1.0}
        )  # 1 px off in x and y
        unknown = model.loss(
            masks, u, "dynamics", targets={"motion": torch.full_like(truth, float("nan"))}
        )
        without = model.loss(masks, u, "dynamics")
    assert float(exact["pred_motion"]) == pytest.approx(0.0, abs=1e-6)
    want = 2.0 * 2 * float(masks[:, 1:].sum())  # weight x (1 + 1 px^2) x rope pixels at t+1
    assert float(off["pred_motion"]) == pytest.approx(want, rel=1e-4)
    assert float(unknown["pred_motion"]) == 0.0 and "pred_motion" not in without
    torch.testing.assert_close(off["total"], without["total"] + WARP.w_pred * off["pred_motion"])
    # NaN targets pass no gradient (a masked NaN would otherwise poison every weight)
    nan = truth.clone()
    nan[0] = float("nan")
    model.zero_grad(set_to_none=True)
    model.loss(masks, u, "dynamics", targets={"motion": nan})["pred_motion"].backward()
    assert all(torch.isfinite(p.grad).all() for p in model.warp.parameters() if p.grad is not None)
    grads = torch.zeros(2, 2, 2, 50, 50, requires_grad=True)
    motion_error(grads, nan, masks[:, 1:]).backward()
    assert grads.grad[0].abs().sum() == 0 and grads.grad[1].abs().sum() > 0


def test_motion_is_refused_by_models_that_learn_nothing_from_it() -> None:
    masks, u = random_masks(2, 2, seed=1), random_actions(2, 1, seed=2)
    motion = torch.zeros(2, 1, 2, 50, 50)
    for model in (build_model("lld", TINY), warp_model()):
        with pytest.raises(ValueError, match="takes no target 'motion'"):
            model.loss(masks, u, "dynamics", targets={"motion": motion})
    config = replace(WARP, lld_warp=WarpConfig(hidden=8, grid=5, flow_weight=1.0))
    with pytest.raises(ValueError, match="motion must have shape"):
        build_model("lld-warp", config).loss(
            masks, u, "dynamics", targets={"motion": motion[:, :, :1]}
        )
