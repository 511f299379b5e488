"""Plane geometry of a rope centreline: distances, self-crossing, random smooth shapes."""

from __future__ import annotations

import numpy as np


def point_segment_distance(
    points: np.ndarray, a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distances from points (P, 2) to segments a -> b (S, 2) each.

    Returns (distances P x S, parameters t P x S in [0, 1] of the nearest point a + t (b - a)).
    """
    return paired_segment_distance(points[:, None, :], a[None], b[None])


def paired_segment_distance(
    points: np.ndarray, a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distances from points (..., 2) to the segments a -> b (..., 2) of the same index (the
    shapes broadcast), and the parameters t in [0, 1] of the nearest points a + t (b - a)."""
    ab = b - a
    ap = points - a
    denom = np.maximum((ab * ab).sum(-1), 1e-18)
    t = np.clip((ap * ab).sum(-1) / denom, 0.0, 1.0)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points - nearest, axis=-1), t


def polyline_self_intersects(vertices: np.ndarray) -> bool:
    """Whether a planar polyline (V, 2) crosses itself (adjacent segments excluded)."""
    p, q = vertices[:-1], vertices[1:]
    n = len(p)
    if n < 3:
        return False
    i, j = np.triu_indices(n, k=2)
    a, b, c, d = p[i], q[i], p[j], q[j]

    def orient(u, v, w):
        return (v[:, 0] - u[:, 0]) * (w[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (w[:, 0] - u[:, 0])

    d1, d2 = orient(c, d, a), orient(c, d, b)
    d3, d4 = orient(a, b, c), orient(a, b, d)
    return bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def random_smooth_shape(
    rng: np.random.Generator, n_segments: int, length: float, max_total_turn: float
) -> np.ndarray:
    """A random smooth planar curve (n_segments + 1, 2) of the given length, centred at 0.

    Curvature is a sum of three random sinusoids along the arc length; its total absolute
    turning is scaled to at most max_total_turn so that loops are rare (and rejected by callers).
    """
    s = (np.arange(n_segments) + 0.5) / n_segments
    kappa = np.zeros(n_segments)
    for m in range(1, 4):
        kappa += rng.normal() / m * np.sin(2 * np.pi * m * s / 2 + rng.uniform(0, 2 * np.pi))
    turns = kappa / n_segments
    total = np.abs(turns).sum()
    target = rng.uniform(0.0, max_total_turn)
    if total > 1e-9:
        turns *= target / total
    heading = rng.uniform(0, 2 * np.pi) + np.concatenate([[0.0], np.cumsum(turns[1:])])
    seg = length / n_segments
    steps = seg * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    vertices = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return vertices - vertices.mean(axis=0)
