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
from ropedyn.sim.geometry import paired_segment_distance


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
        # Sub-pixels a segment's bounding box is widened by: the drawn half width in sub-pixels
        # where the view is finest (the smallest table step between neighbours), plus one.
        step = min(
            np.linalg.norm(np.diff(self._plane, axis=0), axis=-1).min(),
            np.linalg.norm(np.diff(self._plane, axis=1), axis=-1).min(),
        )
        self._pad = int(np.ceil(halfwidth / step)) + 1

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
        px = self.camera.project(centreline) * s  # sub-pixel coordinates
        xy = centreline[:, :2]
        # Test each segment only against the sub-pixels of its own projected bounding box
        # (widened by the drawn half width): a few hundred points each, all in one pass.
        pad = self._pad
        lo = np.floor(np.minimum(px[:-1], px[1:])).astype(int) - pad
        hi = np.ceil(np.maximum(px[:-1], px[1:])).astype(int) + pad
        c0, r0 = np.maximum(lo[:, 0], 0), np.maximum(lo[:, 1], 0)
        c1, r1 = np.minimum(hi[:, 0], w * s), np.minimum(hi[:, 1], h * s)
        segments = np.flatnonzero((c0 < c1) & (r0 < r1))
        if len(segments) == 0:
            return np.zeros((h, w), dtype=np.uint8)
        cells = [
            (np.arange(r0[i], r1[i])[:, None] * (w * s) + np.arange(c0[i], c1[i])).ravel()
            for i in segments
        ]
        index = np.concatenate(cells)
        seg = np.repeat(segments, [len(c) for c in cells])
        dist, _ = paired_segment_distance(self._plane.reshape(-1, 2)[index], xy[seg], xy[seg + 1])
        covered = np.zeros((h * s, w * s), dtype=bool)
        covered.reshape(-1)[index[dist <= self.halfwidth]] = True
        coverage = covered.reshape(h, s, w, s).mean(axis=(1, 3))
        return (coverage > self.threshold).astype(np.uint8)
