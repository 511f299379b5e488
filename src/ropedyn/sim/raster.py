"""Analytic mask rasteriser: the rope's footprint on the table, seen through the camera.

No OpenGL: each mask pixel is split into supersample x supersample sub-pixels whose viewing rays
are intersected with the plane of the rope's axis once, at construction. A sub-pixel is covered
when its table point lies within the drawn half width of the centreline; a pixel is set when its
coverage exceeds the threshold. Only sub-pixels near the rope's projected bounding box are tested.
"""

from __future__ import annotations

import numpy as np

from ropedyn.camera import Camera
from ropedyn.sim.config import SimConfig
from ropedyn.sim.geometry import point_segment_distance


class MaskRasteriser:
    def __init__(
        self,
        camera: Camera,
        plane_height: float,
        halfwidth: float,
        supersample: int = 4,
        threshold: float = 0.3,
    ) -> None:
        self.camera = camera
        self.halfwidth = halfwidth
        self.supersample = supersample
        self.threshold = threshold
        s = supersample
        offsets = (np.arange(s) + 0.5) / s
        cols = (np.arange(camera.width)[:, None] + offsets[None]).reshape(-1)  # W*s
        rows = (np.arange(camera.height)[:, None] + offsets[None]).reshape(-1)  # H*s
        grid = np.stack(np.meshgrid(cols, rows, indexing="xy"), axis=-1)  # (H*s) x (W*s) x 2
        self._plane = camera.backproject(grid, plane_height)[..., :2]  # table points of sub-pixels

    @classmethod
    def from_config(cls, camera: Camera, config: SimConfig) -> MaskRasteriser:
        """The simulator's rasteriser for `config`: the rope's axis plane, drawn half width,
        supersampling and coverage threshold."""
        return cls(
            camera,
            config.rope_radius,
            config.mask_halfwidth,
            config.supersample,
            config.coverage_threshold,
        )

    def rasterise(self, centreline: np.ndarray) -> np.ndarray:
        """Centreline vertices (V, 3) in metres -> mask (50, 50) uint8 in {0, 1}."""
        h, w, s = self.camera.height, self.camera.width, self.supersample
        covered = np.zeros((h * s, w * s), dtype=bool)
        px = self.camera.project(centreline) * s  # sub-pixel coordinates
        xy = centreline[:, :2]
        # Test each segment only against the sub-pixels of its own projected bounding box
        # (widened by a generous bound on the drawn half width): a few hundred points each.
        pad = 2 * s
        for i in range(len(xy) - 1):
            lo = np.floor(np.minimum(px[i], px[i + 1])).astype(int) - pad
            hi = np.ceil(np.maximum(px[i], px[i + 1])).astype(int) + pad
            c0, r0 = max(lo[0], 0), max(lo[1], 0)
            c1, r1 = min(hi[0], w * s), min(hi[1], h * s)
            if c0 >= c1 or r0 >= r1:
                continue
            window = self._plane[r0:r1, c0:c1].reshape(-1, 2)
            dist, _ = point_segment_distance(window, xy[i : i + 1], xy[i + 1 : i + 2])
            covered[r0:r1, c0:c1] |= (dist[:, 0] <= self.halfwidth).reshape(r1 - r0, c1 - c0)
        coverage = covered.reshape(h, s, w, s).mean(axis=(1, 3))
        return (coverage > self.threshold).astype(np.uint8)
