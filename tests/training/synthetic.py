"""A small synthetic rope world for training tests: a chain dragged at a grasped node.

Not a physics simulator: the grasped node moves by the drag vector and the rest of the chain
follows it (follow-the-leader, fixed segment length), which is enough for masks whose change
depends on the action's grasp point, length and direction.
"""

from __future__ import annotations

import numpy as np

from ropedyn.data.format import RopeData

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
        settings={"generator": "tests.training.synthetic", "seed": seed},
    )
