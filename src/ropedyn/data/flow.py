"""The rope's true motion in the image, from a simulated file's centrelines.

For the transition from frame f to f + 1, pixel p's motion is the displacement, in pixels, of
the centreline point nearest to p at f + 1 (the centrelines as the camera sees them, each
segment split in four so that a point lies within a fraction of a pixel of every rope pixel).
Moving x(f) by it (pixel p takes x(f) at p minus its motion) gives x(f + 1) up to the
rasteriser's rounding, far closer than copying x(f) does (docs/studies/lld-warp.md).
`lld-warp` can learn its field from it (`lld_warp.flow_weight`); away from the rope at f + 1
the value is defined but carries no meaning, so losses weight it by the mask at f + 1, and
training computes it only there (`rope_motion_on_rope`).
"""

from __future__ import annotations

import numpy as np
import torch

from ropedyn.camera import Camera
from ropedyn.data.format import DatasetError, RopeData

SPLIT = 4
"""Points per centreline segment (the segments' own ends included once)."""


def has_centrelines(data: RopeData) -> bool:
    """Whether `data` can give the rope's motion: centrelines and the camera that drew it."""
    return data.centrelines is not None and data.camera is not None


def dense_points(camera: Camera, lines: np.ndarray) -> np.ndarray:
    """Centrelines (..., V, 3) metres -> image points (..., SPLIT (V - 1) + 1, 2), each segment
    split in SPLIT, in the same order for every frame (so point j is the same piece of rope)."""
    a = camera.project(np.asarray(lines, dtype=np.float64))
    steps = [a[..., :-1, :] + (a[..., 1:, :] - a[..., :-1, :]) * (s / SPLIT) for s in range(SPLIT)]
    inner = np.stack(steps, axis=-2).reshape(*a.shape[:-2], -1, 2)  # segment-major order
    return np.concatenate([inner, a[..., -1:, :]], axis=-2)


def pixel_centres(size: int) -> np.ndarray:
    """(size * size, 2) pixel centres (column, row), row-major, at .5."""
    centres = np.arange(size) + 0.5
    return np.stack(np.meshgrid(centres, centres, indexing="xy"), -1).reshape(-1, 2)


def _checked_frames(data: RopeData, frames: np.ndarray) -> np.ndarray:
    """`frames` as int64, refused unless `data` has centrelines and a camera and each frame
    has a next frame in its own episode."""
    if not has_centrelines(data):
        raise DatasetError(
            "the rope's motion needs centrelines and a camera (a simulated file); this data "
            f"has {'no centrelines' if data.centrelines is None else 'no camera'}"
        )
    frames = np.asarray(frames, dtype=np.int64)
    if frames.size and (frames.min() < 0 or frames.max() >= data.n_frames - 1):
        raise ValueError(f"frames must lie in [0, {data.n_frames - 1}), each with a next frame")
    last = np.append(data.episode_starts[1:], data.n_frames) - 1  # each episode's last frame
    if np.isin(frames, last).any():
        raise ValueError("a frame is its episode's last: it has no next frame to move to")
    return frames


def _motion_at(camera: Camera, data: RopeData, part: np.ndarray, at: torch.Tensor) -> torch.Tensor:
    """The motion from each frame of `part` (n,) to its next at image points `at` (n, P, 2):
    (n, P, 2), the displacement of the centreline point nearest to each point at f + 1."""
    now = torch.from_numpy(dense_points(camera, data.centrelines[part])).float()
    after = torch.from_numpy(dense_points(camera, data.centrelines[part + 1])).float()
    nearest = torch.cdist(at, after).argmin(-1)  # (n, P)
    return torch.gather(after - now, 1, nearest[..., None].expand(-1, -1, 2))


def rope_motion(data: RopeData, frames: np.ndarray, chunk: int = 256) -> np.ndarray:
    """The rope's motion from each of `frames` (F,) to the next frame: (F, 2, H, W) float32 in
    pixels (column, row) at every pixel (see the module docstring). Frames whose next frame
    belongs to another episode are refused; whether the transition is valid is the caller's
    concern (windows hold valid ones only)."""
    frames = _checked_frames(data, frames)
    camera = Camera.from_dict(data.camera)
    h, w = data.masks.shape[-2:]
    pixels = torch.from_numpy(pixel_centres(w)).float()
    out = np.empty((len(frames), 2, h, w), dtype=np.float32)
    for i in range(0, len(frames), chunk):
        part = frames[i : i + chunk]
        moved = _motion_at(camera, data, part, pixels.expand(len(part), -1, -1))  # (n, HW, 2)
        out[i : i + len(part)] = moved.transpose(1, 2).reshape(len(part), 2, h, w).numpy()
    return out


def rope_motion_on_rope(
    data: RopeData, frames: np.ndarray, chunk: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`rope_motion` at the rope's pixels of each next frame only (where losses read it), as a
    ragged table: `starts` (F + 1,) int64, frame i's entries being `starts[i]:starts[i + 1]`;
    `pixels` (N,) int32, each entry's pixel as row * W + column; `motion` (N, 2) float32
    (column, row). The same values as `rope_motion` there, for a small fraction of its time:
    a rope covers only a few dozen of a mask's 2,500 pixels."""
    frames = _checked_frames(data, frames)
    camera = Camera.from_dict(data.camera)
    w = data.masks.shape[-1]
    centres = torch.from_numpy(pixel_centres(w)).float()
    # per chunk; each list starts with an empty part, so that no frames give empty tables
    counts: list[np.ndarray] = [np.zeros(0, np.int64)]
    pixels: list[np.ndarray] = [np.zeros(0, np.int32)]
    motion: list[np.ndarray] = [np.zeros((0, 2), np.float32)]
    for i in range(0, len(frames), chunk):  # a chunk of masks at a time, not all of them
        part = frames[i : i + chunk]
        on_rope = data.masks[part + 1].reshape(len(part), -1) > 0
        n_on = on_rope.sum(1)
        index = np.zeros((len(part), max(int(n_on.max(initial=0)), 1)), dtype=np.int64)
        filled = np.arange(index.shape[1])[None, :] < n_on[:, None]  # padded with pixel 0
        index[filled] = np.nonzero(on_rope)[1]  # row-major: grouped by frame, in order
        moved = _motion_at(camera, data, part, centres[torch.from_numpy(index)]).numpy()
        counts.append(n_on)
        pixels.append(index[filled].astype(np.int32))
        motion.append(moved[filled])
    starts = np.concatenate([[0], np.cumsum(np.concatenate(counts))]).astype(np.int64)
    return starts, np.concatenate(pixels), np.concatenate(motion).astype(np.float32, copy=False)


def mirror_motion(motion: np.ndarray) -> np.ndarray:
    """The motion (..., 2, H, W) of the masks mirrored left-right (`flip_masks_horizontal`):
    the field flips with the image and its column component changes sign."""
    out = np.ascontiguousarray(np.asarray(motion)[..., ::-1])
    out[..., 0, :, :] *= -1
    return out
