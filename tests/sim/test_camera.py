"""The oblique pinhole camera: round trips, the image centre, mirror symmetry, obliqueness."""

from __future__ import annotations

import numpy as np

from ropedyn.actions import IMAGE_SIZE
from ropedyn.sim.camera import Camera
from ropedyn.sim.config import SimConfig


def camera() -> Camera:
    return Camera.from_config(SimConfig())


def test_project_inverts_backproject() -> None:
    cam = camera()
    rng = np.random.default_rng(0)
    pixels = rng.uniform(0, IMAGE_SIZE, size=(200, 2))
    for height in (0.0, SimConfig().rope_radius):
        world = cam.backproject(pixels, height)
        np.testing.assert_allclose(world[:, 2], height, atol=1e-12)
        np.testing.assert_allclose(cam.project(world), pixels, atol=1e-9)


def test_backproject_inverts_project_on_the_table() -> None:
    cam = camera()
    rng = np.random.default_rng(1)
    world = np.column_stack([rng.uniform(-0.4, 0.4, (100, 2)), np.zeros(100)])
    np.testing.assert_allclose(cam.backproject(cam.project(world)), world, atol=1e-12)


def test_image_centre_looks_at_the_world_origin() -> None:
    cam = camera()
    np.testing.assert_allclose(cam.backproject(np.array(cam.centre)), 0.0, atol=1e-9)
    np.testing.assert_allclose(cam.project(np.zeros(3)), [25.0, 25.0], atol=1e-9)


def test_axes_follow_the_action_conventions() -> None:
    """Image x grows with world x; image y grows towards world -y (ropedyn.actions)."""
    cam = camera()
    origin = cam.project(np.zeros(3))
    assert cam.project(np.array([0.1, 0.0, 0.0]))[0] > origin[0]
    assert cam.project(np.array([0.0, -0.1, 0.0]))[1] > origin[1]
    # A line along world x stays on one image row (the camera sits in the world y-z plane).
    row = cam.project(np.array([[-0.3, 0.05, 0.0], [0.3, 0.05, 0.0]]))[:, 1]
    assert abs(row[0] - row[1]) < 1e-9


def test_world_left_right_mirror_is_the_image_mirror() -> None:
    cam = camera()
    rng = np.random.default_rng(2)
    world = np.column_stack([rng.uniform(-0.4, 0.4, (100, 2)), rng.uniform(0, 0.02, 100)])
    px = cam.project(world)
    mirrored = cam.project(world * [-1.0, 1.0, 1.0])
    np.testing.assert_allclose(mirrored[:, 0], IMAGE_SIZE - px[:, 0], atol=1e-9)
    np.testing.assert_allclose(mirrored[:, 1], px[:, 1], atol=1e-9)


def test_camera_is_oblique() -> None:
    """Tilt > 0: the far side (top row) covers more metres per pixel than the near side."""
    config = SimConfig()
    cam = Camera.from_config(config)
    assert config.camera_tilt_deg > 0
    forward = cam.rotation[2]
    assert np.degrees(np.arccos(-forward[2])) > 10  # not looking straight down

    def metres_per_px(row: float) -> float:
        ends = cam.backproject(np.array([[0.0, row], [IMAGE_SIZE, row]]))
        return float(np.linalg.norm(ends[1] - ends[0])) / IMAGE_SIZE

    top, bottom = metres_per_px(0.5), metres_per_px(IMAGE_SIZE - 0.5)
    assert top > 1.2 * bottom, (top, bottom)
    # Rows too: a pixel step covers more table depth at the top than at the bottom.
    depth = np.linalg.norm(np.diff(cam.backproject(np.array([[25, 0.0], [25, 1.0]])), axis=0))
    depth_bottom = np.linalg.norm(
        np.diff(cam.backproject(np.array([[25, 49.0], [25, 50.0]])), axis=0)
    )
    assert depth > depth_bottom


def test_camera_dict_round_trip_is_exact() -> None:
    cam = camera()
    back = Camera.from_dict(cam.to_dict())
    np.testing.assert_array_equal(back.position, cam.position)
    np.testing.assert_array_equal(back.rotation, cam.rotation)
    assert back.focal == cam.focal and (back.width, back.height) == (cam.width, cam.height)
