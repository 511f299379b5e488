"""Centreline error in metres, on masks rasterised from known centrelines (no MuJoCo run)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedyn.evaluation import centreline_error_m, rope_height, step_metrics
from ropedyn.evaluation.centreline import (
    empty_centreline_penalty_m,
    pixel_table_points,
    resample_polylines,
)
from ropedyn.sim.camera import Camera
from ropedyn.sim.config import SimConfig
from ropedyn.sim.geometry import point_segment_distance
from ropedyn.sim.raster import MaskRasteriser

CONFIG = SimConfig()
CAMERA = Camera.from_config(CONFIG)
HEIGHT = CONFIG.rope_radius
RASTER = MaskRasteriser.from_config(CAMERA, CONFIG)


def rope(wave: float = 0.04, phase: float = 0.0, shift: tuple[float, float] = (0, 0)):
    """A gently curved rope along world x on the table: (31, 3) metres."""
    x = np.linspace(-0.25, 0.25, 31)
    y = wave * np.sin(2 * np.pi * x / 0.5 + phase)
    line = np.column_stack([x + shift[0], y + shift[1], np.full_like(x, HEIGHT)])
    px = CAMERA.project(line)
    assert (px > 2).all() and (px < 48).all()  # in view
    return line


def footprint() -> float:
    """Table distance between two neighbouring pixel centres at the image centre (metres)."""
    a, b = CAMERA.backproject(np.array([[25.5, 25.5], [26.5, 25.5]]), HEIGHT)
    return float(np.linalg.norm(a - b))


def test_rasterised_centreline_scores_near_zero() -> None:
    lines = np.stack([rope(0.04, p) for p in (0.0, 1.0, 2.5)])
    masks = torch.from_numpy(np.stack([RASTER.rasterise(c) for c in lines])).float()
    err = centreline_error_m(masks, lines, CAMERA, HEIGHT)
    assert err.shape == (3,) and err.dtype == torch.float64
    assert 0.012 < footprint() < 0.03
    assert torch.all(err < 0.5 * footprint()) and torch.all(err < 0.01), err


@pytest.mark.parametrize("d", [0.03, 0.06, 0.1])
def test_error_grows_by_the_shift(d: float) -> None:
    line = rope(wave=0.0)  # straight along x, shifted across it: every distance changes by ~d
    mask = torch.from_numpy(RASTER.rasterise(line)).float()[None]
    base = float(centreline_error_m(mask, line[None], CAMERA, HEIGHT)[0])
    up, down = (
        float(centreline_error_m(mask, rope(0.0, shift=(0, s))[None], CAMERA, HEIGHT)[0])
        for s in (d, -d)
    )
    # The rope's pixel centres lie a few mm to one side of the line, so one direction of shift
    # adds that offset and the other removes it; each stays within the offset of d ...
    assert up == pytest.approx(d, abs=base) and down == pytest.approx(d, abs=base)
    # ... and their mean cancels it.
    assert 0.5 * (up + down) == pytest.approx(d, abs=0.002)


def test_empty_prediction_is_nan_and_batches_match() -> None:
    lines = np.stack([rope(0.04, 0.3), rope(0.02, 2.0), rope(0.03, 1.1)])
    masks = np.stack([RASTER.rasterise(c) for c in lines]).astype(np.float32)
    masks[1] = 0.0
    err = centreline_error_m(masks[:, None], lines, CAMERA, HEIGHT)  # numpy B x 1 x 50 x 50
    assert torch.isnan(err[1]) and torch.isfinite(err[[0, 2]]).all()
    for i in (0, 2):
        one = centreline_error_m(masks[i : i + 1], lines[i : i + 1], CAMERA, HEIGHT)
        assert float(err[i]) == float(one[0])


def reference_error(mask: np.ndarray, line: np.ndarray, spacing: float = 0.005) -> float:
    """Straightforward per-sample version (a flat centreline, so 2-D distances suffice)."""
    rows, cols = np.nonzero(mask > 0.5)
    pts = CAMERA.backproject(np.column_stack([cols + 0.5, rows + 0.5]), HEIGHT)[:, :2]
    p_to_c = point_segment_distance(pts, line[:-1, :2], line[1:, :2])[0].min(axis=1).mean()
    arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    s = np.linspace(0, arc[-1], int(np.ceil(arc[-1] / spacing)) + 1)
    dense = np.column_stack([np.interp(s, arc, line[:, i]) for i in range(2)])
    c_to_p = np.linalg.norm(dense[:, None] - pts[None], axis=-1).min(axis=1).mean()
    return 0.5 * (p_to_c + c_to_p)


def test_matches_a_per_sample_reference() -> None:
    rng = np.random.default_rng(0)
    masks = (rng.random((4, 50, 50)) > 0.97).astype(np.float32)
    lines = np.stack([rope(0.03, p, shift=(0.02 * p, 0)) for p in range(4)])
    err = centreline_error_m(torch.from_numpy(masks), lines, CAMERA, HEIGHT)
    for i in range(4):
        assert float(err[i]) == pytest.approx(reference_error(masks[i], lines[i]), rel=1e-9)


def test_the_band_along_the_rope_gives_the_exact_error() -> None:
    """d(C -> P) looks first at the pixels near the centreline; each kind of mask that takes a
    different path through it scores what the per-sample reference does: mostly on (as a
    blurry prediction), a rope far from its line (no pixel in the band), a rope beside a
    distant blob, and half a rope whose other half lies beside the line (the second pass)."""
    rng = np.random.default_rng(1)
    lines = np.stack([rope(0.03, p) for p in range(5)])
    masks = np.stack(
        [
            (rng.random((50, 50)) > 0.2),
            RASTER.rasterise(rope(0.03, 1.0, shift=(0, 0.12))) > 0.5,
            (RASTER.rasterise(lines[2]) > 0.5) | (np.arange(50)[:, None] < 4),
            np.where(  # half of the rope on its line, the other half 6 cm beside it
                np.arange(50)[None] < 25,
                RASTER.rasterise(lines[3]) > 0.5,
                RASTER.rasterise(rope(0.03, 3, shift=(0, 0.06))) > 0.5,
            ),
            RASTER.rasterise(lines[4]) > 0.5,
        ]
    ).astype(np.float32)
    err = centreline_error_m(torch.from_numpy(masks), lines, CAMERA, HEIGHT)
    for i in range(len(masks)):
        assert float(err[i]) == pytest.approx(reference_error(masks[i], lines[i]), rel=1e-9), i


def test_resampling_and_helpers() -> None:
    lines = np.stack([rope(0.04), rope(0.0)])
    dense, member = resample_polylines(lines, 0.005)
    n = member.sum(axis=1)
    assert n[0] > n[1] and member[:, 0].all()  # the wavy rope is longer
    steps = np.linalg.norm(np.diff(dense, axis=1), axis=-1)
    assert steps.max() <= 0.005 + 1e-12 and (steps[1, n[1] - 1 :] == 0).all()  # padding repeats
    np.testing.assert_allclose(dense[:, 0], lines[:, 0], atol=1e-12)
    np.testing.assert_allclose(dense[np.arange(2), n - 1], lines[:, -1], atol=1e-12)
    np.testing.assert_allclose(CAMERA.project(pixel_table_points(CAMERA, HEIGHT))[51], [1.5, 1.5])
    assert rope_height({"sim": {"rope_radius": 0.01}}) == 0.01 and rope_height({}) == 0.006
    with pytest.raises(ValueError, match="centrelines"):
        centreline_error_m(torch.zeros(2, 50, 50), lines[:1], CAMERA, HEIGHT)
    with pytest.raises(ValueError, match="pred_masks"):
        centreline_error_m(torch.zeros(2, 40, 40), lines, CAMERA, HEIGHT)


def test_empty_penalty_is_the_footprint_diagonal() -> None:
    penalty = empty_centreline_penalty_m(CAMERA, HEIGHT)
    grid = pixel_table_points(CAMERA, HEIGHT).reshape(50, 50, 3)  # pixel centres on the table
    points = np.concatenate([grid[0], grid[-1], grid[:, 0], grid[:, -1]])  # the border ones
    farthest = np.linalg.norm(points[:, None] - points[None], axis=-1).max()
    # beyond any two pixel centres, by at most the corner half pixels
    assert farthest < penalty < farthest + 4 * footprint()
    assert penalty == pytest.approx(1.4268, abs=1e-3)  # the default camera, documented
    # step_metrics charges it to empty predictions in centreline_m_all only
    lines = np.stack([rope(0.04, 0.3), rope(0.02, 2.0)])
    masks = torch.from_numpy(np.stack([RASTER.rasterise(c) for c in lines])).float()
    pred = masks.clone()
    pred[1] = 0.0
    scores = step_metrics(pred[:, None, None], masks[:, None, None], lines[:, None], CAMERA, HEIGHT)
    assert torch.isnan(scores["centreline_m"][1, 0])
    assert float(scores["centreline_m_all"][1, 0]) == penalty
    assert float(scores["centreline_m_all"][0, 0]) == float(scores["centreline_m"][0, 0])
