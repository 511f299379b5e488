"""An oblique pinhole camera over the table, and the table-plane back-projection.

The camera sits in the world y-z plane, behind the table's near edge, and looks at the world
origin. Its image x axis is world +x, so a left-right mirror of the world (x -> -x) is exactly a
left-right mirror of the image; the top of the image is the far side of the table (+y).

Pure numpy, outside `ropedyn.sim` (whose package loads MuJoCo), so evaluation can use it on
data without a simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ropedyn.actions import IMAGE_SIZE

if TYPE_CHECKING:  # importing ropedyn.sim.config would load the sim package, and MuJoCo
    from ropedyn.sim.config import SimConfig


@dataclass(frozen=True)
class Camera:
    position: np.ndarray  # (3,) world, metres
    rotation: np.ndarray  # (3, 3) world -> camera; rows are the camera's right, down, forward axes
    focal: float  # pixels, the same for both axes
    width: int = IMAGE_SIZE
    height: int = IMAGE_SIZE

    @classmethod
    def from_config(cls, config: SimConfig) -> Camera:
        tilt = math.radians(config.camera_tilt_deg)
        position = config.camera_distance * np.array([0.0, -math.sin(tilt), math.cos(tilt)])
        forward = -position / np.linalg.norm(position)
        right = np.array([1.0, 0.0, 0.0])
        down = np.cross(forward, right)  # points towards the camera on the table: world -y
        rotation = np.stack([right, down, forward])
        focal = (config.image_size / 2) / math.tan(math.radians(config.camera_fovy_deg) / 2)
        return cls(position, rotation, float(focal), config.image_size, config.image_size)

    @property
    def centre(self) -> tuple[float, float]:
        return self.width / 2, self.height / 2

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> image coordinates (..., 2) as (x = column, y = row)."""
        cam = (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation.T
        cx, cy = self.centre
        return np.stack(
            [
                self.focal * cam[..., 0] / cam[..., 2] + cx,
                self.focal * cam[..., 1] / cam[..., 2] + cy,
            ],
            axis=-1,
        )

    def backproject(self, pixels: np.ndarray, height: float = 0.0) -> np.ndarray:
        """Image coordinates (..., 2) -> the world points (..., 3) on the plane z = height."""
        pixels = np.asarray(pixels, dtype=np.float64)
        cx, cy = self.centre
        rays_cam = np.stack(
            [
                (pixels[..., 0] - cx) / self.focal,
                (pixels[..., 1] - cy) / self.focal,
                np.ones(pixels.shape[:-1]),
            ],
            axis=-1,
        )
        rays = rays_cam @ self.rotation  # camera -> world directions
        s = (height - self.position[2]) / rays[..., 2]
        return self.position + s[..., None] * rays

    def to_dict(self) -> dict:
        return {
            "model": "pinhole",
            "position": self.position.tolist(),
            "rotation_world_to_camera": self.rotation.tolist(),
            "focal_px": self.focal,
            "principal_point_px": list(self.centre),
            "width": self.width,
            "height": self.height,
            "pixel_convention": "x = column, y = row; pixel (r, c) covers [c, c+1) x [r, r+1)",
        }

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        return cls(
            np.asarray(d["position"], dtype=np.float64),
            np.asarray(d["rotation_world_to_camera"], dtype=np.float64),
            float(d["focal_px"]),
            int(d["width"]),
            int(d["height"]),
        )
