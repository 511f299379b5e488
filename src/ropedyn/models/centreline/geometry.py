"""Centrelines on the table in torch: the camera's table plane, orderings, resampling.

A centreline is V ordered points (x, y) on the table, metres, in the world frame of
`ropedyn.camera`. Its two ends look alike in a mask, so distances between centrelines take the
better of the two orderings (`vertex_distances`).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch
from torch import Tensor

from ropedyn.actions import IMAGE_SIZE
from ropedyn.camera import Camera
from ropedyn.config import CentrelineConfig


def camera_of(config: CentrelineConfig) -> Camera:
    """The pinhole camera that `config` names (the simulator's construction)."""
    settings = SimpleNamespace(
        camera_tilt_deg=config.camera_tilt_deg,
        camera_distance=config.camera_distance,
        camera_fovy_deg=config.camera_fovy_deg,
        image_size=IMAGE_SIZE,
    )
    return Camera.from_config(settings)


def camera_mismatch(camera: Camera, recorded: dict, atol: float = 1e-6) -> str | None:
    """What differs between `camera` and a data file's recorded camera dict, or None."""
    other = Camera.from_dict(recorded)
    for name in ("position", "rotation", "focal"):
        a, b = np.asarray(getattr(camera, name)), np.asarray(getattr(other, name))
        if a.shape != b.shape or not np.allclose(a, b, atol=atol):
            return f"{name}: the model's {a.tolist()} against the file's {b.tolist()}"
    if (camera.width, camera.height) != (other.width, other.height):
        return f"image size {camera.width} x {camera.height} against {other.width} x {other.height}"
    return None


class TablePlane(torch.nn.Module):
    """Projection between image coordinates (x = column, y = row) and the plane z = height."""

    def __init__(self, camera: Camera, height: float) -> None:
        super().__init__()
        self.height = float(height)
        self.focal = float(camera.focal)
        self.cx, self.cy = (float(c) for c in camera.centre)
        self.register_buffer("position", torch.tensor(camera.position, dtype=torch.float32), False)
        self.register_buffer("rotation", torch.tensor(camera.rotation, dtype=torch.float32), False)

    def to_table(self, pixels: Tensor) -> Tensor:
        """Image points (..., 2) -> table points (..., 2) on z = height."""
        ones = torch.ones_like(pixels[..., :1])
        rays_cam = torch.cat(
            [
                (pixels[..., :1] - self.cx) / self.focal,
                (pixels[..., 1:] - self.cy) / self.focal,
                ones,
            ],
            dim=-1,
        )
        rays = rays_cam @ self.rotation
        s = (self.height - self.position[2]) / rays[..., 2:]
        return (self.position + s * rays)[..., :2]

    def to_image(self, points: Tensor) -> Tensor:
        """Table points (..., 2) on z = height -> image points (..., 2)."""
        z = torch.full_like(points[..., :1], self.height)
        cam = (torch.cat([points, z], dim=-1) - self.position) @ self.rotation.T
        return torch.stack(
            [
                self.focal * cam[..., 0] / cam[..., 2] + self.cx,
                self.focal * cam[..., 1] / cam[..., 2] + self.cy,
            ],
            dim=-1,
        )


def _both_orderings(a: Tensor, b: Tensor) -> tuple[Tensor, Tensor]:
    """Mean vertex distances (...,) of centrelines a to b (..., V, 2), and to b reversed."""
    same = (a - b).norm(dim=-1).mean(dim=-1)
    flipped = (a - b.flip(-2)).norm(dim=-1).mean(dim=-1)
    return same, flipped


def vertex_distances(a: Tensor, b: Tensor) -> Tensor:
    """Mean distance (..., ) between corresponding vertices of centrelines (..., V, 2), in the
    better of b's two orderings."""
    return torch.minimum(*_both_orderings(a, b))


def align_to(reference: Tensor, lines: Tensor) -> Tensor:
    """`lines` (..., V, 2), each reversed where the reversed order is closer to `reference`."""
    same, flipped = _both_orderings(reference, lines)
    return torch.where((flipped < same)[..., None, None], lines.flip(-2), lines)


def resample(lines: Tensor, n: int) -> Tensor:
    """Polylines (B, M, 2) -> (B, n, 2) points evenly spaced along each one's arc length,
    both ends kept."""
    seg = (lines[:, 1:] - lines[:, :-1]).norm(dim=-1)  # B x (M-1)
    arc = torch.cat([torch.zeros_like(seg[:, :1]), seg.cumsum(dim=1)], dim=1)  # B x M
    total = arc[:, -1:].clamp_min(1e-9)
    targets = torch.linspace(0, 1, n, device=lines.device, dtype=lines.dtype)[None] * total
    idx = torch.searchsorted(arc.contiguous(), targets.contiguous()).clamp(1, lines.shape[1] - 1)
    lo, hi = arc.gather(1, idx - 1), arc.gather(1, idx)
    w = ((targets - lo) / (hi - lo).clamp_min(1e-12)).clamp(0, 1)[..., None]
    p_lo = lines.gather(1, (idx - 1)[..., None].expand(-1, -1, 2))
    p_hi = lines.gather(1, idx[..., None].expand(-1, -1, 2))
    return p_lo + w * (p_hi - p_lo)


def point_segment_distance(points: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """Distances (B, P, S) from points (P, 2) or (B, P, 2) to segments a -> b (B, S, 2)."""
    if points.ndim == 2:
        points = points[None]
    ab = b - a  # B x S x 2
    ap = points[:, :, None, :] - a[:, None, :, :]  # B x P x S x 2
    denom = (ab * ab).sum(-1).clamp_min(1e-12)[:, None, :]
    t = ((ap * ab[:, None]).sum(-1) / denom).clamp(0, 1)
    closest = ap - t[..., None] * ab[:, None]
    return closest.norm(dim=-1)


__all__ = [
    "TablePlane",
    "align_to",
    "camera_mismatch",
    "camera_of",
    "point_segment_distance",
    "resample",
    "vertex_distances",
]
