"""Mask -> an ordered centreline of V table points (metres).

Two ways, behind one call (`Perception.forward`, masks B x 1 x 50 x 50 -> B x V x 2):

- `learned`: a small conv net sees the mask and each pixel's column and row, and regresses the
  V points; it is trained on simulated files' centrelines, its loss the mean vertex distance in
  the better of the two orderings (the ends look alike).
- `classical`: the mask's pixels (p > 0.5) back-projected onto the table, ordered along the rope
  by their geodesic distance from one end (a path through 8-connected pixels; gaps cost more),
  averaged in short runs and resampled evenly along the arc. It needs no training, so it is
  what a file of masks only (an imported reference folder) can use.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from ropedyn.actions import IMAGE_SIZE
from ropedyn.config import CentrelineConfig
from ropedyn.models.centreline.geometry import TablePlane, resample

OUTPUT_SCALE = 0.25
"""Metres per unit of the learned net's output (the view spans about 1.1 m of table)."""
GAP_COST = 4.0
"""The classical ordering's cost per metre of a jump between pixels that do not touch."""


class LearnedPerception(nn.Module):
    """Three stages of two 3x3 convs (the second strided) and two FC layers."""

    def __init__(self, config: CentrelineConfig) -> None:
        super().__init__()
        c1, c2, c3 = config.perception_channels
        layers: list[nn.Module] = []
        width = 3
        for c in (c1, c2, c3):
            layers += [
                nn.Conv2d(width, c, 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(c, c, 3, stride=2, padding=1),
                nn.ReLU(),
            ]
            width = c
        self.convs = nn.Sequential(*layers)
        side = IMAGE_SIZE
        for _ in range(3):
            side = (side + 1) // 2  # 25, 13, 7
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(c3 * side * side, config.perception_hidden),
            nn.ReLU(),
            nn.Linear(config.perception_hidden, 2 * config.n_vertices),
        )
        self.n_vertices = config.n_vertices
        lin = torch.linspace(-1, 1, IMAGE_SIZE, device="cpu")
        rows, cols = torch.meshgrid(lin, lin, indexing="ij")
        self.register_buffer("coords", torch.stack([cols, rows])[None], persistent=False)

    def forward(self, masks: Tensor) -> Tensor:
        x = torch.cat([masks, self.coords.expand(masks.shape[0], -1, -1, -1)], dim=1)
        out = self.head(self.convs(x))
        return out.view(-1, self.n_vertices, 2) * OUTPUT_SCALE


class ClassicalPerception(nn.Module):
    """The mask's own pixels, ordered along the rope (module docstring). No parameters."""

    def __init__(self, config: CentrelineConfig, plane: TablePlane) -> None:
        super().__init__()
        self.n_vertices = config.n_vertices
        self.rope_length = config.rope_length
        self.plane = plane
        rows, cols = np.mgrid[0:IMAGE_SIZE, 0:IMAGE_SIZE]
        centres = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], -1).astype(np.float32)
        self.register_buffer("centre_px", torch.from_numpy(centres), persistent=False)

    def forward(self, masks: Tensor) -> Tensor:
        on = (masks[:, 0] > 0.5).reshape(masks.shape[0], -1).cpu().numpy()
        table = self.plane.to_table(self.centre_px).detach().cpu().numpy().astype(np.float64)
        px = self.centre_px.cpu().numpy()
        lines = [order_pixels(px[row], table[row], self.n_vertices, self.rope_length) for row in on]
        return torch.from_numpy(np.stack(lines)).to(masks.device, masks.dtype)


def order_pixels(
    pixels: np.ndarray,
    points: np.ndarray,
    n: int,
    length: float | None = None,
    per_group: float = 2.0,
) -> np.ndarray:
    """Pixel centres (P, 2) and their table points (P, 2) of one rope -> n ordered points (n, 2).

    The far end is found by two sweeps of shortest paths (from any pixel to the farthest, then
    from there); the pixels are sorted by their path length from that end, averaged in runs of
    `per_group` pixels, each end extended along its direction to the rope's `length` (pixel
    centres stop short of the ends, and the vertices are matched by arc length), and the
    polyline resampled to n points. No pixel: n zeros."""
    count = len(points)
    if count == 0:
        return np.zeros((n, 2), dtype=np.float32)
    if count == 1:
        return np.repeat(points.astype(np.float32), n, axis=0)
    metric = np.linalg.norm(points[:, None] - points[None], axis=-1)
    touching = np.abs(pixels[:, None] - pixels[None]).max(axis=-1) <= 1.0 + 1e-6
    weights = np.where(touching, metric, GAP_COST * metric + 0.05)
    far = _geodesic(weights, 0)
    end = int(np.argmax(far))
    along = _geodesic(weights, end)
    order = np.argsort(along, kind="stable")
    runs = max(2, min(count, int(round(count / per_group))))
    groups = np.array_split(order, runs)
    line = np.stack([points[g].mean(axis=0) for g in groups])
    if length is not None and len(line) >= 2:
        line = _extended(line, length)
    out = resample(torch.from_numpy(line[None]), n)[0].numpy()
    return out.astype(np.float32)


def _extended(line: np.ndarray, length: float) -> np.ndarray:
    """The polyline (M, 2) with each end moved outward along its last few points' direction
    by half of what it lacks of `length` (unchanged when it is long enough)."""
    missing = length - np.linalg.norm(np.diff(line, axis=0), axis=1).sum()
    if missing <= 0:
        return line
    reach = min(3, len(line) - 1)
    out = line.copy()
    for end, inner in ((0, reach), (-1, -1 - reach)):
        direction = line[end] - line[inner]
        norm = np.linalg.norm(direction)
        if norm > 0:
            out[end] = line[end] + direction / norm * missing / 2
    return out


def _geodesic(weights: np.ndarray, source: int) -> np.ndarray:
    """Shortest path lengths (P,) from `source` over a dense weight matrix (P, P)."""
    count = len(weights)
    dist = np.full(count, np.inf)
    dist[source] = 0.0
    done = np.zeros(count, dtype=bool)
    for _ in range(count):
        u = int(np.argmin(np.where(done, np.inf, dist)))
        done[u] = True
        dist = np.minimum(dist, dist[u] + weights[u])
    return dist


class Perception(nn.Module):
    """The configured perception (`CentrelineConfig.perception`)."""

    def __init__(self, config: CentrelineConfig, plane: TablePlane) -> None:
        super().__init__()
        self.kind = config.perception
        self.learned = LearnedPerception(config) if self.kind == "learned" else None
        self.classical = ClassicalPerception(config, plane)

    def forward(self, masks: Tensor) -> Tensor:
        if self.learned is not None:
            return self.learned(masks)
        return self.classical(masks)
