"""Shapes, grasp points and mask checks shared by the simulator tests."""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from ropedyn.evaluation.metrics import chamfer_px, iou
from ropedyn.sim.rope import RopeSim


def shape_from_headings(headings: np.ndarray, segment_length: float) -> np.ndarray:
    """Planar rope vertices (len(headings) + 1, 2) with these segment headings, centred at 0."""
    steps = segment_length * np.column_stack([np.cos(headings), np.sin(headings)])
    vertices = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return vertices - vertices.mean(axis=0)


def wavy_shape(sim: RopeSim, amplitude: float, phase: float, tilt: float) -> np.ndarray:
    """A smooth loop-free rope (n + 1, 2): headings tilt + amplitude sin(2 pi s + phase)."""
    n = sim.config.n_segments
    s = np.arange(n) / (n - 1)
    return shape_from_headings(
        tilt + amplitude * np.sin(2 * np.pi * s + phase), sim.config.segment_length
    )


def pixel_of(sim: RopeSim, xy: np.ndarray) -> np.ndarray:
    """Image point (x, y) of a table point (2,) at the rope's axis height."""
    return sim.camera.project(np.array([xy[0], xy[1], sim.config.rope_radius]))


def is_connected8(mask: np.ndarray) -> bool:
    """Whether the set pixels of a mask form one 8-connected component (BFS)."""
    pixels = {tuple(p) for p in np.argwhere(mask)}
    if not pixels:
        return False
    start = next(iter(pixels))
    seen, queue = {start}, deque([start])
    while queue:
        r, c = queue.popleft()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                q = (r + dr, c + dc)
                if q in pixels and q not in seen:
                    seen.add(q)
                    queue.append(q)
    return len(seen) == len(pixels)


def touches_border(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def mask_scores(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(IoU, symmetric Chamfer in pixels) of two 50x50 masks, via ropedyn.evaluation.metrics."""
    ta, tb = (
        torch.as_tensor(np.asarray(a, dtype=np.float32)),
        torch.as_tensor(np.asarray(b, dtype=np.float32)),
    )
    return float(iou(ta, tb)[0]), float(chamfer_px(ta, tb)[0])


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two plane vectors in degrees."""
    cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
