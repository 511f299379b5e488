"""The analytic rasteriser: a thin, connected rope mask inside the view."""

from __future__ import annotations

import numpy as np
import pytest

from ropedyn.sim.rope import RopeSim

from .helpers import is_connected8, touches_border, wavy_shape


def straight(sim: RopeSim, angle: float, centre=(0.0, 0.0)) -> np.ndarray:
    """Centreline (n + 1, 3) of a straight rope through `centre` at `angle`, at axis height."""
    c = sim.config
    s = np.linspace(-c.rope_length / 2, c.rope_length / 2, c.n_segments + 1)
    xy = np.asarray(centre) + s[:, None] * [np.cos(angle), np.sin(angle)]
    return np.column_stack([xy, np.full(len(s), c.rope_radius)])


@pytest.mark.parametrize("y", [-0.15, 0.0, 0.013, 0.2])
def test_horizontal_rope_is_one_to_two_pixels_wide(sim: RopeSim, y: float) -> None:
    mask = sim.rasteriser.rasterise(straight(sim, 0.0, (0.0, y)))
    assert mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 1}
    assert is_connected8(mask)
    assert not touches_border(mask)
    cols = np.flatnonzero(mask.any(axis=0))
    per_column = mask[:, cols[0] : cols[-1] + 1].sum(axis=0)
    assert per_column.min() >= 1 and per_column.max() <= 2, per_column
    # The span matches the projected rope ends within a pixel.
    ends = sim.camera.project(straight(sim, 0.0, (0.0, y))[[0, -1]])[:, 0]
    assert abs(cols[0] - ends[0]) <= 1.5 and abs(cols[-1] + 1 - ends[1]) <= 1.5


def test_vertical_rope_is_one_to_two_pixels_wide(sim: RopeSim) -> None:
    # World x = 0 lands exactly on a column boundary: the worst case, two half-covered columns.
    mask = sim.rasteriser.rasterise(straight(sim, np.pi / 2))
    assert is_connected8(mask) and not touches_border(mask)
    rows = np.flatnonzero(mask.any(axis=1))
    per_row = mask[rows[0] : rows[-1] + 1].sum(axis=1)
    assert per_row.min() >= 1 and per_row.max() <= 2, per_row


@pytest.mark.parametrize("angle", [0.3, np.pi / 4, 2.0])
def test_oblique_rope_is_thin_and_connected(sim: RopeSim, angle: float) -> None:
    mask = sim.rasteriser.rasterise(straight(sim, angle))
    assert is_connected8(mask) and not touches_border(mask)
    # Thin: about (length in px) x (1 to 2) pixels, never a thick band.
    cols = np.flatnonzero(mask.any(axis=0))
    rows = np.flatnonzero(mask.any(axis=1))
    extent = max(cols[-1] - cols[0], rows[-1] - rows[0]) + 1
    assert extent <= mask.sum() <= 2.5 * extent


def test_physical_rope_mask(sim: RopeSim) -> None:
    """The rope laid by the physics gives the same kind of mask as its ideal centreline."""
    sim.set_shape(wavy_shape(sim, amplitude=0.8, phase=0.5, tilt=0.2))
    mask = sim.observe()
    assert is_connected8(mask) and not touches_border(mask)
    assert np.array_equal(mask, sim.rasteriser.rasterise(sim.centreline()))


def test_rope_outside_the_view_gives_an_empty_mask(sim: RopeSim) -> None:
    assert sim.rasteriser.rasterise(straight(sim, 0.0, (3.0, 0.0))).sum() == 0
