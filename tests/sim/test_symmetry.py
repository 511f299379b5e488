"""Mirrored and shifted situations give mirrored and shifted outcomes (the augmentations' basis).

The data augmentation (docs/design.md, Actions) assumes that flipping or shifting a mask
together with its action gives another plausible transition. In this simulator:

- a left-right mirror of the world (x -> -x) is exactly a left-right mirror of the image
  (the camera sits in the world y-z plane), and the physics is mirror symmetric, so
  `flip_horizontal(u)` on the mirrored rope gives the mirrored mask: tight tolerances
  (measured: bit-identical masks, centrelines equal to about 1e-9 m).
- a near-far mirror of the world (y -> -y) keeps the physics exactly mirrored, but the oblique
  camera images the near side larger than the far side, so the flipped mask is only close to
  the mask of the mirrored world (measured on these cases and on random shapes: Chamfer 0.15
  to 0.52 px, IoU 0.375 to 0.76, as large before the action as after it: the projection
  alone explains it, and the test checks that too).
- a translation by a few pixels at the image centre is a world shift of the corresponding
  metres; away from the centre the same metres are a slightly different number of pixels
  (measured: Chamfer 0.01 to 0.16 px, IoU 0.72 to 0.97).

- a turn of the whole scene about the table normal plus a move along the table (the rigid copies
  of `train.augment_world`, `ropedyn.data.rigid`) gives the turned and moved outcome: measured
  on these cases, equal to round-off (1e-12 m) at 90 and 180 degrees and at some other angles,
  and elsewhere within 3.2 mm after drags that moved the rope 8 to 15 cm (IoU >= 0.918,
  Chamfer <= 0.041 px). Where it is not exact, the laid rope had already settled up to 0.5 mm
  differently before the drag (round-off in which contacts exist first, as for the shifts), and
  the drag amplified that; MuJoCo's pyramidal friction cone, not exactly isotropic, may add to it.

IoU is a harsh measure on a rope one to two pixels wide (half a pixel of offset halves it);
the Chamfer distance is the meaningful one for the approximate cases.
"""

from __future__ import annotations

import numpy as np
import pytest

from ropedyn.actions import flip_horizontal, flip_vertical, translate
from ropedyn.data.augment import flip_masks_horizontal, flip_masks_vertical, translate_masks
from ropedyn.data.rigid import RigidMotion
from ropedyn.sim import RopeSim

from .helpers import mask_scores, pixel_of, wavy_shape

# (amplitude, phase, tilt), grasped vertex, l, theta
CASES = [
    ((0.8, 0.5, 0.2), 15, 0.08, 2.66),
    ((0.5, 2.0, -0.3), 4, 0.12, 0.84),
    ((0.9, 4.0, 0.1), 9, 0.15, 4.2),
]
MIRROR_X = np.array([-1.0, 1.0, 1.0])
MIRROR_Y = np.array([1.0, -1.0, 1.0])


def outcome(sim: RopeSim, vertices: np.ndarray, u: np.ndarray):
    """Lay the rope, execute u; (mask before, mask after, centreline after, result)."""
    sim.set_shape(vertices)
    before = sim.observe()
    result = sim.execute(u)
    return before, sim.observe(), sim.centreline(), result


def case(sim: RopeSim, params):
    shape, vertex, length, theta = params
    vertices = wavy_shape(sim, *shape)
    x, y = pixel_of(sim, vertices[vertex])  # grasp on a body: the same one in every variant
    return vertices, np.array([x, y, length, theta])


@pytest.mark.parametrize("params", CASES)
def test_horizontal_flip_is_exact(sim: RopeSim, params) -> None:
    vertices, u = case(sim, params)
    before_a, after_a, line_a, result_a = outcome(sim, vertices, u)
    before_b, after_b, line_b, result_b = outcome(sim, vertices * [-1.0, 1.0], flip_horizontal(u))
    assert result_a.valid and result_b.valid
    assert result_b.grasped_body == result_a.grasped_body
    for a, b in ((before_a, before_b), (after_a, after_b)):
        score_iou, score_chamfer = mask_scores(b, flip_masks_horizontal(a))
        assert score_iou >= 0.95 and score_chamfer <= 0.1, (score_iou, score_chamfer)
    assert np.abs(line_b * MIRROR_X - line_a).max() < 2e-3


@pytest.mark.parametrize("params", CASES)
def test_vertical_flip_is_close(sim: RopeSim, params) -> None:
    vertices, u = case(sim, params)
    before_a, after_a, line_a, result_a = outcome(sim, vertices, u)
    before_b, after_b, line_b, result_b = outcome(sim, vertices * [1.0, -1.0], flip_vertical(u))
    assert result_a.valid and result_b.valid
    assert result_b.grasped_body == result_a.grasped_body
    # The physics is mirrored exactly in the world ...
    assert np.abs(line_b * MIRROR_Y - line_a).max() < 2e-3
    # ... so the flipped mask differs from the mirrored world's only by the projection.
    assert np.array_equal(after_b, sim.rasteriser.rasterise(line_a * MIRROR_Y))
    for a, b in ((before_a, before_b), (after_a, after_b)):
        score_iou, score_chamfer = mask_scores(b, flip_masks_vertical(a))
        assert score_iou >= 0.3 and score_chamfer <= 1.0, (score_iou, score_chamfer)


@pytest.mark.parametrize("params, dx, dy", list(zip(CASES, (3, -2, 4), (2, -3, -1), strict=True)))
def test_translation_is_close(sim: RopeSim, params, dx: int, dy: int) -> None:
    vertices, u = case(sim, params)
    # Metres per pixel at the image centre along x (world x) and y (world -y).
    centre = np.array(sim.camera.centre)
    origin = sim.camera.backproject(centre, sim.config.rope_radius)
    per_col = sim.camera.backproject(centre + [1.0, 0.0], sim.config.rope_radius) - origin
    per_row = sim.camera.backproject(centre + [0.0, 1.0], sim.config.rope_radius) - origin
    shift = (dx * per_col + dy * per_row)[:2]
    before_a, after_a, line_a, result_a = outcome(sim, vertices, u)
    before_b, after_b, line_b, result_b = outcome(sim, vertices + shift, translate(u, dx, dy))
    assert result_a.valid and result_b.valid
    assert result_b.grasped_body == result_a.grasped_body
    assert np.abs(line_b[:, :2] - shift - line_a[:, :2]).max() < 2e-3
    for a, b in ((before_a, before_b), (after_a, after_b)):
        score_iou, score_chamfer = mask_scores(b, translate_masks(a[None], dx, dy)[0])
        assert score_iou >= 0.5 and score_chamfer <= 1.0, (score_iou, score_chamfer)


@pytest.mark.slow
@pytest.mark.parametrize("params", CASES)
@pytest.mark.parametrize("degrees", [90, 30])
def test_rigid_motion_is_close(sim: RopeSim, params, degrees: int) -> None:
    vertices, u = case(sim, params)
    motion = RigidMotion(np.radians(degrees), vertices.mean(axis=0), np.array([0.02, -0.03]))
    _, after_a, line_a, result_a = outcome(sim, vertices, u)
    moved_u = motion.actions(u, sim.camera, sim.config.rope_radius)
    _, after_b, line_b, result_b = outcome(sim, motion.points(vertices), moved_u)
    assert result_a.valid and result_b.valid
    assert result_b.grasped_body == result_a.grasped_body
    expected = motion.centrelines(line_a)
    tolerance = 1e-6 if degrees == 90 else 5e-3  # measured: 1e-12 m and up to 3.2 mm
    assert np.abs(line_b[:, :2] - expected[:, :2]).max() < tolerance
    score_iou, score_chamfer = mask_scores(after_b, sim.rasteriser.rasterise(expected))
    assert score_iou >= 0.85 and score_chamfer <= 0.1, (score_iou, score_chamfer)
    # the rope did move, so the check is not of a rope left alone
    assert np.abs(line_a[:, :2] - vertices).max() > 0.05
