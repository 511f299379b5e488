"""Centreline -> mask, as the simulator draws it, batched in torch.

Each pixel is supersample x supersample sub-pixels whose rays meet the rope's axis plane; a
sub-pixel is covered within `mask_halfwidth` of the centreline (distances in the table plane)
and a pixel is rope when more than `coverage_threshold` of it is covered: the simulator's own
rasterisation (`ropedyn.sim.raster.MaskRasteriser`), which the tests compare against. The soft
map replaces "covered" by a sigmoid of the distance, so a metric or a cost that needs
probabilities gets them, and p > 0.5 where the soft coverage passes the threshold.

Only pixels whose centre lies near the rope are supersampled: a pixel's sub-pixels are at most
its footprint's half diagonal from its centre, so farther pixels are empty.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ropedyn.actions import IMAGE_SIZE
from ropedyn.camera import Camera
from ropedyn.config import CentrelineConfig
from ropedyn.models.centreline.geometry import TablePlane, point_segment_distance

SOFT_WIDTH = 0.0015
"""Metres over which the soft map's sub-pixel coverage goes from about 0.27 to 0.73."""
LOGIT_SCALE = 0.05
"""Coverage fraction per unit logit of the drawn probability map."""
_PAIRS_PER_CHUNK = 4_000_000  # point-segment pairs per block (about 100 MB of temporaries)


class Drawer(torch.nn.Module):
    """Draws centrelines (B, V, 2), table metres, as 50 x 50 masks of a camera."""

    def __init__(self, camera: Camera, config: CentrelineConfig) -> None:
        super().__init__()
        self.halfwidth = config.mask_halfwidth
        self.threshold = config.coverage_threshold
        s = self.supersample = config.supersample
        n = IMAGE_SIZE
        # the fixed grid in float64 numpy, as the simulator computes it (and no tensor is
        # made before the buffers: models are also built on the meta device to count them)
        offsets = (np.arange(s) + 0.5) / s
        rows, cols = np.mgrid[0:n, 0:n]
        corner = np.stack([cols, rows], -1).reshape(n * n, 1, 2).astype(np.float64)
        oy, ox = np.meshgrid(offsets, offsets, indexing="ij")
        sub = corner + np.stack([ox, oy], -1).reshape(1, s * s, 2)  # P x s^2 x 2, (x, y)
        sub_table = camera.backproject(sub, config.rope_radius)[..., :2]
        centre = sub_table.mean(axis=1)
        self.reach = float(np.linalg.norm(sub_table - centre[:, None], axis=-1).max())
        sub_table = torch.tensor(sub_table, dtype=torch.float32)
        centre = torch.tensor(centre, dtype=torch.float32)
        self.register_buffer("sub_points", sub_table, False)  # P x s^2 x 2
        self.register_buffer("centres", centre, False)  # P x 2

    def coverage(self, lines: Tensor, soft: bool = True) -> Tensor:
        """Covered fraction (B, 50, 50) of each pixel; soft: a smooth function of distance."""
        b = lines.shape[0]
        out = torch.zeros(b, self.centres.shape[0], dtype=lines.dtype, device=lines.device)
        segments = lines.shape[1] - 1
        chunk = max(1, _PAIRS_PER_CHUNK // max(1, self.centres.shape[0] * segments))
        for start in range(0, b, chunk):
            part = lines[start : start + chunk]
            out[start : start + chunk] = self._coverage(part, soft)
        return out.view(b, IMAGE_SIZE, IMAGE_SIZE)

    def _coverage(self, lines: Tensor, soft: bool) -> Tensor:
        a, c = lines[:, :-1], lines[:, 1:]
        near_limit = self.halfwidth + self.reach + (4 * SOFT_WIDTH if soft else 0.0)
        d_centre = self._centre_distances(lines, a, c, near_limit)  # B x P
        near = d_centre <= near_limit
        k = int(near.sum(dim=1).max().item()) if near.numel() else 0
        b, p = d_centre.shape
        out = torch.zeros(b, p, dtype=lines.dtype, device=lines.device)
        if k == 0:
            return out
        order = torch.topk(-d_centre, k, dim=1).indices  # B x k, nearest first
        pts = self.sub_points[order].reshape(b, -1, 2)  # B x (k s^2) x 2
        d = point_segment_distance(pts, a, c).amin(dim=-1).view(b, k, -1)
        if soft:
            covered = torch.sigmoid((self.halfwidth - d) / (SOFT_WIDTH / 2.0))
        else:
            covered = (d <= self.halfwidth).to(lines.dtype)
        frac = covered.mean(dim=-1) * near.gather(1, order).to(lines.dtype)
        return out.scatter(1, order, frac)

    def _centre_distances(self, lines: Tensor, a: Tensor, c: Tensor, limit: float) -> Tensor:
        """Each pixel centre's distance (B, P) to the centreline, exactly where it can be
        within `limit`; inf where it cannot: farther than `limit` from the bounding box of
        the rope's vertices, which holds the whole polyline (a rope covers a small part of
        the image, so most pixels are left out before any segment is looked at)."""
        low, high = lines.amin(dim=1), lines.amax(dim=1)  # B x 2
        gap = (low[:, None] - self.centres[None]).clamp_min(0) + (
            self.centres[None] - high[:, None]
        ).clamp_min(0)  # B x P x 2: outside the box along x and y (one of the two is 0)
        inside = gap.norm(dim=-1) <= limit
        k = int(inside.sum(dim=1).max().item())
        out = torch.full(inside.shape, float("inf"), dtype=lines.dtype, device=lines.device)
        if k == 0:
            return out
        chosen = torch.topk(inside.to(torch.int8), k, dim=1).indices  # every candidate
        d = point_segment_distance(self.centres[chosen], a, c).amin(dim=-1)  # B x k
        d = torch.where(inside.gather(1, chosen), d, torch.full_like(d, float("inf")))
        return out.scatter(1, chosen, d)

    def logits(self, lines: Tensor) -> Tensor:
        """Logits (B, 1, 50, 50) of the soft map: 0 where the coverage is the threshold."""
        return ((self.coverage(lines, soft=True) - self.threshold) / LOGIT_SCALE)[:, None]

    def masks(self, lines: Tensor) -> Tensor:
        """Binary masks (B, 1, 50, 50) float, the simulator's drawing of the centrelines."""
        return (self.coverage(lines, soft=False) > self.threshold).to(lines.dtype)[:, None]


class Mover(torch.nn.Module):
    """x(t)'s own pixels moved along the motion of its centreline (the other way to draw).

    Each output pixel takes x(t), sampled bilinearly, at itself minus the displacement of the
    centreline point nearest to it after the move, the centrelines as the camera sees them
    with each segment split in `split`. Where the rope lay and was not moved, x(t) comes back
    unchanged: the perception's error then moves no pixel, which redrawing adds everywhere."""

    def __init__(self, plane: TablePlane, split: int = 4) -> None:
        super().__init__()
        self.plane, self.split = plane, split
        pixel = torch.arange(IMAGE_SIZE, dtype=torch.float32, device="cpu") + 0.5
        rows, cols = torch.meshgrid(pixel, pixel, indexing="ij")
        self.register_buffer("pixels", torch.stack([cols, rows], -1).reshape(-1, 2), False)

    def dense(self, lines: Tensor) -> Tensor:
        """Image points (B, split (V - 1) + 1, 2) along centrelines (B, V, 2)."""
        px = self.plane.to_image(lines)
        a, b = px[:, :-1], px[:, 1:]
        steps = torch.arange(self.split, device=px.device, dtype=px.dtype) / self.split
        inner = a[:, :, None] + (b - a)[:, :, None] * steps[None, None, :, None]
        return torch.cat([inner.flatten(1, 2), px[:, -1:]], dim=1)

    def forward(self, x: Tensor, lines: Tensor, moved: Tensor) -> Tensor:
        """x (B, 1, 50, 50) probabilities whose rope is `lines` (B, V, 2), moved to `moved`."""
        before, after = self.dense(lines), self.dense(moved)
        nearest = torch.cdist(self.pixels[None].expand(len(x), -1, -1), after).argmin(-1)
        motion = torch.gather(after - before, 1, nearest[..., None].expand(-1, -1, 2))
        at = self.pixels[None] - motion  # B x P x 2, where each pixel takes x from
        grid = (at / IMAGE_SIZE * 2 - 1).view(len(x), IMAGE_SIZE, IMAGE_SIZE, 2)
        return torch.nn.functional.grid_sample(
            x, grid, mode="bilinear", padding_mode="zeros", align_corners=False
        )
