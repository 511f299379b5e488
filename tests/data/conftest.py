"""Small synthetic rope datasets built in code, shared by the data tests."""

from __future__ import annotations

import numpy as np
import pytest

from ropedyn.data import RopeData

SIZE = 50


def draw_rope(rng: np.random.Generator, thickness: float = 1.6) -> np.ndarray:
    """A smooth thick curve (50, 50) uint8 kept away from the border, like a rope mask."""
    t = np.linspace(0.0, 1.0, 200)
    c0, c1 = rng.uniform(12, 18), rng.uniform(32, 38)
    r_mid, amp, phase = rng.uniform(20, 30), rng.uniform(2, 6), rng.uniform(0, np.pi)
    cols = c0 + (c1 - c0) * t
    rows = r_mid + amp * np.sin(2 * np.pi * t + phase)
    rr, cc = np.mgrid[0:SIZE, 0:SIZE] + 0.5  # pixel centres
    d2 = (rr[..., None] - rows) ** 2 + (cc[..., None] - cols) ** 2
    return (d2.min(axis=-1) <= thickness**2).astype(np.uint8)


def grasp_on_rope(mask: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """(x, y) of a random rope pixel's centre: x is the column, y the row."""
    r, c = np.argwhere(mask)[rng.integers(int(mask.sum()))]
    return float(c) + 0.5, float(r) + 0.5


def make_data(
    lengths: tuple[int, ...] = (5, 4),
    invalid: tuple[int, ...] = (2,),
    seed: int = 0,
    extras: bool = True,
) -> RopeData:
    """Episodes of the given lengths; transitions at frames `invalid` marked invalid.

    Valid rows have grasp points on rope pixels; an episode's last frame has a zero action.
    extras: include centrelines (F, 7, 3) and sim states (F, 11).
    """
    rng = np.random.default_rng(seed)
    n = sum(lengths)
    masks = np.stack([draw_rope(rng) for _ in range(n)])
    actions = np.zeros((n, 4), dtype=np.float32)
    valid = np.ones(n, dtype=bool)
    starts = np.cumsum([0, *lengths[:-1]])
    last = np.cumsum(lengths) - 1
    for i in range(n):
        x, y = grasp_on_rope(masks[i], rng)
        actions[i] = (x, y, rng.uniform(0.01, 0.15), rng.uniform(0, 2 * np.pi))
    valid[list(invalid)] = False
    valid[last] = False
    actions[last] = 0.0
    return RopeData(
        masks=masks,
        actions=actions,
        valid=valid,
        episode_starts=starts,
        centrelines=rng.normal(size=(n, 7, 3)).astype(np.float32) if extras else None,
        sim_states=rng.normal(size=(n, 11)) if extras else None,
        source="simulation",
        seed=seed,
        settings={"episodes": len(lengths), "dt": 0.004, "names": ["a", "b"]},
        camera={"fovy": 45.0, "pos": [0.0, -0.5, 0.8], "width": 50} if extras else None,
    )


@pytest.fixture
def data() -> RopeData:
    return make_data()


@pytest.fixture
def make_rope():
    """The `make_data` factory, for tests that need other episode layouts."""
    return make_data
