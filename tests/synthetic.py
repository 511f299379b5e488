"""The synthetic ropes every test folder shares (one home; `pythonpath = ["tests"]`).

Not a physics simulator, so the tests that use them run in milliseconds:

- `draw_rope`, `make_data`: smooth thick curves with random on-rope actions, for the data
  format and window tests (masks and actions only loosely related).
- `initial_chain`, `drag`, `rasterise`, `make_rope_data`: a chain dragged at a grasped node;
  the grasped node moves by the drag vector and the rest follows it (follow-the-leader, fixed
  segment length), enough for masks whose change depends on the action's grasp point, length
  and direction (training and model tests).
- `make_camera_data`: that chain back-projected onto the table through the simulator's camera
  and rasterised by the simulator's rasteriser, so masks, centrelines and camera agree as in
  simulated data, without a MuJoCo run (evaluation and importer tests).
"""

from __future__ import annotations

import numpy as np

from ropedyn.data.format import RopeData
from ropedyn.sim.camera import Camera
from ropedyn.sim.config import SimConfig
from ropedyn.sim.raster import MaskRasteriser

SIZE, NODES, SEGMENT, RADIUS, PX_PER_M = 50, 20, 1.5, 1.3, 120.0


def rasterise(nodes: np.ndarray) -> np.ndarray:
    """Chain nodes (N, 2) as (x, y) pixels -> mask (50, 50) uint8 of pixels near a segment."""
    rr, cc = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    p = np.stack([cc.ravel(), rr.ravel()], axis=1)[:, None, :]  # (P, 1, 2) as (x, y)
    a, b = nodes[:-1][None], nodes[1:][None]  # (1, S, 2)
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-9), 0.0, 1.0)
    d2 = ((a + t[..., None] * ab - p) ** 2).sum(-1).min(axis=1)
    return (d2 <= RADIUS**2).reshape(SIZE, SIZE).astype(np.uint8)


def initial_chain(rng: np.random.Generator) -> np.ndarray:
    """A smooth random chain (N, 2) near the image centre."""
    heading = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0, 0.15, NODES - 1))
    steps = SEGMENT * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    nodes = np.concatenate([[[0.0, 0.0]], np.cumsum(steps, axis=0)])
    return nodes - nodes.mean(axis=0) + SIZE / 2 + rng.uniform(-5, 5, 2)


def drag(nodes: np.ndarray, j: int, delta: np.ndarray) -> np.ndarray:
    """Move node j by delta (2,); the others follow at fixed segment lengths."""
    out = nodes.copy()
    out[j] += delta
    for order in (range(j + 1, NODES), range(j - 1, -1, -1)):
        prev = j
        for i in order:
            v = out[i] - out[prev]
            out[i] = out[prev] + SEGMENT * v / max(np.linalg.norm(v), 1e-9)
            prev = i
    return out


def make_rope_data(n_episodes: int = 8, steps: int = 6, seed: int = 0) -> RopeData:
    """n_episodes episodes of `steps` actions each; episodes end early if the rope leaves view."""
    rng = np.random.default_rng(seed)
    masks, actions, valid, starts = [], [], [], []
    for _ in range(n_episodes):
        starts.append(len(masks))
        nodes = initial_chain(rng)
        for step in range(steps + 1):
            masks.append(rasterise(nodes))
            j = int(rng.integers(NODES))
            l, theta = rng.uniform(0.01, 0.15), rng.uniform(0, 2 * np.pi)
            # image y grows towards world -y (ropedyn.actions), hence the minus sign
            delta = l * PX_PER_M * np.array([np.cos(theta), -np.sin(theta)])
            moved = drag(nodes, j, delta)
            last = step == steps or not ((moved > 2).all() and (moved < SIZE - 2).all())
            x, y = np.clip(nodes[j], 0, SIZE)
            actions.append([x, y, l, theta] if not last else [0.0, 0.0, 0.0, 0.0])
            valid.append(not last)
            if last:
                break
            nodes = moved
    return RopeData(
        masks=np.stack(masks),
        actions=np.asarray(actions, dtype=np.float32),
        valid=np.asarray(valid),
        episode_starts=np.asarray(starts, dtype=np.int64),
        source="simulation",
        settings={"generator": "tests/synthetic.py make_rope_data", "seed": seed},
    )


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


def make_camera_data(n_episodes: int = 10, steps: int = 12, seed: int = 0) -> RopeData:
    """n_episodes episodes of exactly `steps` valid transitions (drags that would leave the view
    are redrawn), with centrelines (F, 20, 3), the camera and settings["sim"]."""
    config = SimConfig()
    camera = Camera.from_config(config)
    raster = MaskRasteriser.from_config(camera, config)
    rng = np.random.default_rng(seed)
    masks, lines, actions, valid, starts = [], [], [], [], []
    for _ in range(n_episodes):
        starts.append(len(masks))
        nodes = initial_chain(rng)
        for step in range(steps + 1):
            line = camera.backproject(nodes, config.rope_radius)  # (20, 3) metres
            masks.append(raster.rasterise(line))
            lines.append(line)
            if step == steps:
                actions.append([0.0, 0.0, 0.0, 0.0])
                valid.append(False)
                break
            for _ in range(100):  # small drags near the centre: a valid one comes quickly
                j = int(rng.integers(len(nodes)))
                l, theta = rng.uniform(0.01, 0.05), rng.uniform(0, 2 * np.pi)
                moved = drag(nodes, j, l * PX_PER_M * np.array([np.cos(theta), -np.sin(theta)]))
                if (moved > 4).all() and (moved < 46).all():
                    break
            actions.append([*nodes[j], l, theta])
            valid.append(True)
            nodes = moved
    return RopeData(
        masks=np.stack(masks),
        actions=np.asarray(actions, dtype=np.float32),
        valid=np.asarray(valid),
        episode_starts=np.asarray(starts, dtype=np.int64),
        centrelines=np.stack(lines).astype(np.float32),
        source="simulation",
        seed=seed,
        settings={"sim": config.to_dict(), "generator": "tests/synthetic.py make_camera_data"},
        camera=camera.to_dict(),
    )
