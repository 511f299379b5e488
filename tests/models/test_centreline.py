"""The `centreline` model: drawing, perception, dynamics symmetries, its loss and its targets."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ropedyn.config import CentrelineConfig, get_preset, preset_for
from ropedyn.data.format import RopeData
from ropedyn.data.windows import RopeWindows
from ropedyn.models import build_model
from ropedyn.models.centreline.drawing import Drawer
from ropedyn.models.centreline.dynamics import RopeDynamics
from ropedyn.models.centreline.geometry import (
    TablePlane,
    align_to,
    camera_mismatch,
    camera_of,
    resample,
    vertex_distances,
)
from ropedyn.models.centreline.perception import ClassicalPerception
from ropedyn.sim.config import SimConfig
from ropedyn.sim.raster import MaskRasteriser


def hand_made_ropes(n: int = 6, seed: int = 0, v: int = 21) -> np.ndarray:
    """Smooth ropes of 0.6 m on the table (n, v, 3), metres, well inside the view: arcs of
    random curvature and heading, at the rope's axis height."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        heading = rng.uniform(0, 2 * math.pi)
        bend = rng.uniform(-4.0, 4.0)  # radians per metre
        s = np.linspace(-0.3, 0.3, v)
        angle = heading + bend * s
        step = np.diff(s, prepend=s[0])
        xy = np.cumsum(np.stack([np.cos(angle) * step, np.sin(angle) * step], -1), axis=0)
        xy = xy - xy.mean(axis=0) + rng.uniform(-0.1, 0.1, size=2)
        out.append(np.concatenate([xy, np.full((v, 1), 0.006)], axis=1))
    return np.stack(out)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    config = preset_for("tiny", "centreline").with_overrides(
        {"model_config.centreline.perception": "learned"}
    )
    return build_model("centreline", config.model_config).eval()


def test_drawing_is_the_simulators_rasterisation() -> None:
    config = CentrelineConfig()
    camera = camera_of(config)
    sim = SimConfig()
    raster = MaskRasteriser.from_config(camera, sim)
    ropes = hand_made_ropes(8)
    drawer = Drawer(camera, config)
    drawn = drawer.masks(torch.from_numpy(ropes[..., :2]).float())[:, 0].numpy()
    for rope, mask in zip(ropes, drawn, strict=True):
        assert mask.sum() > 20
        np.testing.assert_array_equal(mask, raster.rasterise(rope))
    soft = torch.sigmoid(drawer.logits(torch.from_numpy(ropes[..., :2]).float()))[:, 0].numpy()
    truth = drawn > 0.5
    iou = ((soft > 0.5) & truth).sum() / ((soft > 0.5) | truth).sum()
    assert iou > 0.9  # the soft map's cut is nearly the exact drawing
    assert soft[~truth].max() < 0.99 and soft[truth].min() > 0.01


def test_the_bounding_box_leaves_out_only_pixels_that_cannot_be_near(monkeypatch) -> None:
    """The drawing looks at segments only for pixels near the rope's bounding box; looking at
    every pixel gives the same coverage, soft and hard, bit for bit (ropes of every shape,
    and one moved a quarter of a metre aside)."""
    from ropedyn.models.centreline.geometry import point_segment_distance

    config = CentrelineConfig()
    drawer = Drawer(camera_of(config), config)
    ropes = torch.from_numpy(hand_made_ropes(8)[..., :2]).float()
    ropes = torch.cat([ropes, ropes[:1] + torch.tensor([0.25, 0.0])])  # shifted off the view
    fast = {soft: drawer.coverage(ropes, soft) for soft in (True, False)}
    assert fast[False].sum() > 0

    def every_pixel(self, lines, a, c, limit):
        return point_segment_distance(self.centres, a, c).amin(dim=-1)

    monkeypatch.setattr(Drawer, "_centre_distances", every_pixel)
    for soft in (True, False):
        assert torch.equal(drawer.coverage(ropes, soft), fast[soft]), soft


def test_camera_matches_the_simulators_and_mismatch_is_named() -> None:
    camera = camera_of(CentrelineConfig())
    from ropedyn.camera import Camera

    assert camera_mismatch(camera, Camera.from_config(SimConfig()).to_dict()) is None
    other = Camera.from_config(SimConfig(camera_tilt_deg=40.0)).to_dict()
    assert "position" in camera_mismatch(camera, other)


def test_table_plane_round_trip() -> None:
    plane = TablePlane(camera_of(CentrelineConfig()), 0.006)
    px = torch.tensor([[0.5, 0.5], [25.0, 25.0], [49.5, 10.0]])
    back = plane.to_image(plane.to_table(px))
    torch.testing.assert_close(back, px, atol=1e-4, rtol=0)


def test_vertex_distance_takes_the_better_ordering() -> None:
    ropes = torch.from_numpy(hand_made_ropes(3)[..., :2]).float()
    assert torch.allclose(vertex_distances(ropes, ropes.flip(1)), torch.zeros(3), atol=1e-7)
    shifted = ropes + torch.tensor([0.01, 0.0])
    torch.testing.assert_close(vertex_distances(shifted.flip(1), ropes), torch.full((3,), 0.01))
    torch.testing.assert_close(align_to(ropes, shifted.flip(1)), shifted)


def test_resample_keeps_ends_and_spaces_evenly() -> None:
    line = torch.tensor([[[0.0, 0.0], [0.1, 0.0], [0.3, 0.0]]])
    out = resample(line, 7)
    torch.testing.assert_close(out[0, :, 0], torch.linspace(0, 0.3, 7))
    assert torch.all(out[0, :, 1] == 0)


def test_classical_perception_round_trip_on_hand_made_ropes() -> None:
    config = CentrelineConfig(perception="classical")
    camera = camera_of(config)
    ropes = torch.from_numpy(hand_made_ropes(8, seed=1)[..., :2]).float()
    masks = Drawer(camera, config).masks(ropes)
    seen = ClassicalPerception(config, TablePlane(camera, config.rope_radius))(masks)
    error_mm = 1000 * vertex_distances(seen, ropes)
    # about half a pixel (14-32 mm of table) on average; a reversed rope is the same rope
    assert error_mm.mean() < 15, error_mm
    again = ClassicalPerception(config, TablePlane(camera, config.rope_radius))(masks.flip(0))
    torch.testing.assert_close(again.flip(0), seen)


def test_classical_perception_of_an_empty_mask_is_defined() -> None:
    config = CentrelineConfig(perception="classical")
    camera = camera_of(config)
    seen = ClassicalPerception(config, TablePlane(camera, 0.006))(torch.zeros(1, 1, 50, 50))
    assert seen.shape == (1, 21, 2) and torch.isfinite(seen).all()


def _rotate(points: torch.Tensor, angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return points @ torch.tensor([[c, s], [-s, c]])


@pytest.mark.parametrize("network", ["conv", "transformer", "mlp"])
def test_dynamics_are_equivariant_to_the_tables_symmetries(network: str) -> None:
    torch.manual_seed(0)
    dyn = RopeDynamics(CentrelineConfig(network=network, hidden=16, layers=2)).eval()
    lines = torch.from_numpy(hand_made_ropes(4, seed=2)[..., :2]).float()
    grasp = lines[:, 5] + 0.004
    length = torch.tensor([0.05, 0.1, 0.02, 0.15])
    theta = torch.tensor([0.3, 2.0, 4.0, 5.5])
    with torch.no_grad():
        out = dyn(lines, grasp, length, theta)
        # turned and moved on the table: the prediction turns and moves with it
        phi, move = 1.1, torch.tensor([0.05, -0.02])
        turned = dyn(_rotate(lines, phi) + move, _rotate(grasp, phi) + move, length, theta + phi)
        torch.testing.assert_close(turned, _rotate(out, phi) + move, atol=2e-5, rtol=0)
        # the rope's other end first: the same rope, the same prediction reversed
        torch.testing.assert_close(
            dyn(lines.flip(1), grasp, length, theta), out.flip(1), atol=2e-6, rtol=0
        )
        # mirrored in x: theta -> pi - theta
        m = torch.tensor([-1.0, 1.0])
        mirrored = dyn(lines * m, grasp * m, length, math.pi - theta)
        torch.testing.assert_close(mirrored, out * m, atol=2e-5, rtol=0)
    assert not torch.allclose(out, lines)  # an untrained net moves the rope (no trivial pass)


def test_fewer_symmetric_copies_keep_only_their_symmetries() -> None:
    """Two copies (as is and mirrored) keep the mirror symmetry but not the reversal; one
    keeps neither (an untrained net is not symmetric by itself); any other count is refused."""
    torch.manual_seed(0)
    dyn = RopeDynamics(CentrelineConfig(network="transformer", hidden=16, layers=2)).eval()
    lines = torch.from_numpy(hand_made_ropes(4, seed=2)[..., :2]).float()
    grasp, length = lines[:, 5] + 0.004, torch.tensor([0.05, 0.1, 0.02, 0.15])
    theta, m = torch.tensor([0.3, 2.0, 4.0, 5.5]), torch.tensor([-1.0, 1.0])

    def gaps(copies: int) -> tuple[float, float]:
        dyn.copies = copies
        with torch.no_grad():
            out = dyn(lines, grasp, length, theta)
            reverse = (dyn(lines.flip(1), grasp, length, theta) - out.flip(1)).abs().max()
            mirror = (dyn(lines * m, grasp * m, length, math.pi - theta) - out * m).abs().max()
        return float(reverse), float(mirror)

    assert max(gaps(4)) < 2e-5
    reverse, mirror = gaps(2)
    assert mirror < 2e-5 and reverse > 1e-4
    assert min(gaps(1)) > 1e-4
    dyn.copies = 3
    with pytest.raises(ValueError, match="copies must be 1, 2 or 4, got 3"):
        dyn(lines, grasp, length, theta)


def test_model_interface_shapes_and_distance(model) -> None:
    ropes = torch.from_numpy(hand_made_ropes(3)[..., :2]).float()
    masks = model.draw(ropes)
    g = model.encode(masks)
    assert g.shape == (3, 42) and model.latent_state == 42
    assert model.decode(g).shape == (3, 1, 50, 50)
    u = torch.tensor([[25.0, 25.0, 0.05, 1.0]]).repeat(3, 1)
    assert model.transition(g, u).shape == (3, 42)
    for mode in ("image", "latent"):
        assert model.rollout(masks, u[:, None].repeat(1, 4, 1), mode).shape == (3, 4, 1, 50, 50)
    flat = ropes.flatten(1)
    reversed_goal = ropes[0].flip(0).flatten()
    dist = model.latent_distance(flat, reversed_goal)
    assert dist[0].item() == pytest.approx(0.0, abs=1e-7) and (dist[1:] > 0).all()


def _windows(ropes: np.ndarray) -> RopeData:
    n = len(ropes)
    camera = camera_of(CentrelineConfig())
    raster = MaskRasteriser.from_config(camera, SimConfig())
    masks = np.stack([raster.rasterise(r) for r in ropes])
    actions = np.tile(np.array([[25.0, 25.0, 0.05, 1.0]], dtype=np.float32), (n, 1))
    valid = np.ones(n, dtype=bool)
    valid[-1] = False
    return RopeData(
        masks,
        actions,
        valid,
        np.array([0]),
        centrelines=ropes.astype(np.float32),
        camera=camera.to_dict(),
    )


def test_keyed_targets_are_mirrored_with_the_masks() -> None:
    data = _windows(hand_made_ropes(5))
    windows = RopeWindows(data, k=2, split="all")
    assert windows.has_target("centrelines")
    keys = np.array([[0, 2, 4], [1, 3, 5], [-1, 2, 4]])
    lines = windows.keyed_target("centrelines", keys).numpy()
    np.testing.assert_array_equal(lines[0], data.centrelines[:3])
    np.testing.assert_array_equal(lines[1, ..., 0], -data.centrelines[:3, :, 0])
    np.testing.assert_array_equal(lines[1, ..., 1:], data.centrelines[:3, :, 1:])
    assert np.isnan(lines[2, 0]).all() and np.isfinite(lines[2, 1:]).all()
    with pytest.raises(ValueError, match="unknown target"):
        windows.keyed_target("velocity", keys)
    masks_only = RopeWindows(RopeData(data.masks, data.actions, data.valid, [0]), k=2, split="all")
    assert not masks_only.has_target("centrelines") and not masks_only.has_target("motion")
    with pytest.raises(ValueError, match="this file has no motion"):
        masks_only.keyed_target("motion", keys)


def test_loss_trains_perception_and_dynamics_from_centrelines(model) -> None:
    ropes = hand_made_ropes(3)
    data = _windows(ropes)
    windows = RopeWindows(data, k=2, split="all")
    masks, actions, keys = windows.keyed_batch(np.array([0]))
    targets = {"centrelines": windows.keyed_target("centrelines", keys)}
    model.train()
    terms = model.loss(masks, actions, "joint", targets=targets)
    assert set(terms) == {"state", "pred", "total"} and terms["total"].requires_grad
    terms["total"].backward()
    assert model.perception.learned.head[-1].weight.grad.abs().sum() > 0
    assert next(model.dynamics.parameters()).grad.abs().sum() > 0
    model.zero_grad()
    # without centrelines: the dynamics learn from what the perception sees; the perception
    # itself cannot be learned, and says so
    dyn = model.loss(masks, actions, "dynamics")
    assert torch.isfinite(dyn["pred"]) and dyn["pred"].requires_grad
    with pytest.raises(ValueError, match="needs the file's centrelines"):
        model.loss(masks, actions, "autoencoder")
    model.eval()


def test_family_presets_do_not_change_the_shared_ones() -> None:
    cl = preset_for("default", "centreline")
    assert cl.model == "centreline" and cl.train.window == 4 and cl.train.augment_world == 0
    assert preset_for("default", "lld") == get_preset("default").with_overrides({"model": "lld"})
    assert get_preset("default").train.window == 3


def test_centreline_config_is_checked() -> None:
    with pytest.raises(ValueError, match="perception"):
        CentrelineConfig(perception="magic")
    with pytest.raises(ValueError, match="n_vertices"):
        CentrelineConfig(n_vertices=2)
    with pytest.raises(ValueError, match="coverage_threshold"):
        CentrelineConfig(coverage_threshold=1.5)


def test_moving_pixels_along_no_motion_gives_the_mask_back() -> None:
    config = CentrelineConfig()
    camera = camera_of(config)
    from ropedyn.models.centreline.drawing import Mover

    ropes = torch.from_numpy(hand_made_ropes(4, seed=3)[..., :2]).float()
    masks = Drawer(camera, config).masks(ropes)
    mover = Mover(TablePlane(camera, config.rope_radius))
    torch.testing.assert_close(mover(masks, ropes, ropes), masks, atol=1e-5, rtol=0)
    # moved 3 cm on the table: the moved pixels land where the moved rope is drawn
    shifted = ropes + torch.tensor([0.03, -0.02])
    moved = mover(masks, ropes, shifted)[:, 0] > 0.5
    drawn = Drawer(camera, config).masks(shifted)[:, 0] > 0.5
    iou = (moved & drawn).sum() / (moved | drawn).sum()
    assert iou > 0.5, iou
    copy_iou = ((masks[:, 0] > 0.5) & drawn).sum() / ((masks[:, 0] > 0.5) | drawn).sum()
    assert iou > copy_iou + 0.3


def _saved(tmp_path, ropes: np.ndarray, camera: dict | None = None):
    from ropedyn.data.format import save_dataset

    data = _windows(ropes)
    if camera is not None:
        data.camera = camera
    return save_dataset(tmp_path / "ropes.h5", data)


def test_training_skips_the_perception_stage_it_does_not_need(tmp_path) -> None:
    from ropedyn.training.run import load_run, train

    path = _saved(tmp_path, hand_made_ropes(30, seed=5))
    config = preset_for("tiny", "centreline").with_overrides(
        {"train.epochs_autoencoder": 3, "train.epochs_dynamics": 2}
    )
    history = train(config, path, tmp_path / "run")
    assert [row["stage"] for row in history] == ["dynamics", "dynamics"]  # classical: no stage
    model, loaded = load_run(tmp_path / "run")
    assert loaded.model == "centreline" and model.perception.learned is None


def test_training_refuses_a_file_of_another_camera(tmp_path) -> None:
    from ropedyn.camera import Camera
    from ropedyn.training.run import train

    other = Camera.from_config(SimConfig(camera_tilt_deg=40.0)).to_dict()
    path = _saved(tmp_path, hand_made_ropes(30, seed=5), camera=other)
    with pytest.raises(ValueError, match="camera is not the centreline model's"):
        train(preset_for("tiny", "centreline"), path, tmp_path / "run")


def test_a_file_of_masks_only_trains_the_dynamics_on_perceived_centrelines(tmp_path) -> None:
    from ropedyn.data.format import save_dataset
    from ropedyn.training.run import load_run, train

    full = _windows(hand_made_ropes(30, seed=6))
    masks_only = RopeData(full.masks, full.actions, full.valid, full.episode_starts)
    path = save_dataset(tmp_path / "masks.h5", masks_only)
    config = preset_for("tiny", "centreline").with_overrides({"train.epochs_dynamics": 2})
    history = train(config, path, tmp_path / "run")
    assert [row["stage"] for row in history] == ["dynamics", "dynamics"]
    assert all(np.isfinite(row["val_pred"]) and row["val_pred"] > 0 for row in history)
    model, _ = load_run(tmp_path / "run")
    windows = RopeWindows(masks_only, k=2, split="all")
    masks, actions, _ = windows.keyed_batch(np.array([0, 1]))
    seen = model.perceive(masks.flatten(0, 1)).view(2, 3, -1)
    # the kept (cached) perceived centrelines give the loss that perceiving again gives
    with torch.no_grad():
        cached = model.loss(masks, actions, "dynamics", latents=seen)["pred"]
        fresh = model.loss(masks, actions, "dynamics")["pred"]
    torch.testing.assert_close(cached, fresh)


def test_drags_just_either_side_of_theta_zero_are_the_same_drag(model) -> None:
    ropes = torch.from_numpy(hand_made_ropes(4, seed=7)[..., :2]).float()
    grasp = model.plane.to_image(ropes[:, 4])
    lo = torch.cat([grasp, torch.full((4, 1), 0.08), torch.full((4, 1), 1e-4)], dim=1)
    hi = lo.clone()
    hi[:, 3] = 2 * math.pi - 1e-4
    other = lo.clone()
    other[:, 3] = 2.0
    with torch.no_grad():
        g = ropes.flatten(1)
        seam = (model.transition(g, lo) - model.transition(g, hi)).norm(dim=1)
        apart = (model.transition(g, lo) - model.transition(g, other)).norm(dim=1)
    assert (seam < 1e-2 * apart).all()
