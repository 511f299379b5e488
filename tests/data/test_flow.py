"""The rope's true motion from the centrelines, and the windows that serve it to training."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ropedyn.data import DatasetError, RopeData, RopeWindows, flip_masks_horizontal, load_dataset
from ropedyn.data.flow import dense_points, mirror_motion, rope_motion, rope_motion_on_rope
from ropedyn.models.lld_warp import DragWarp
from ropedyn.models.lld_warp.losses import motion_error


@pytest.fixture(scope="module")
def ropes(small_rope_file):
    return load_dataset(small_rope_file)


def _moved(masks: np.ndarray, motion: np.ndarray) -> np.ndarray:
    x = torch.from_numpy(masks.astype(np.float32))[:, None]
    at = DragWarp.pixel_grid(masks.shape[-1]) - torch.from_numpy(motion)
    return (DragWarp.sample(x, at)[:, 0] > 0.5).numpy()


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    inter, union = (a & b).sum((1, 2)), (a | b).sum((1, 2))
    return inter / np.maximum(union, 1)


def test_moving_a_mask_by_its_motion_lands_near_the_next_mask(ropes) -> None:
    frames = RopeWindows(ropes, k=1, split="all").starts
    motion = rope_motion(ropes, frames)
    assert motion.shape == (len(frames), 2, 50, 50) and motion.dtype == np.float32
    now, after = ropes.masks[frames].astype(bool), ropes.masks[frames + 1].astype(bool)
    moved = _moved(ropes.masks[frames], motion)
    assert _iou(moved, after).mean() > _iou(now, after).mean() + 0.15
    # the rope's pixels at t+1 carry the motion of the rope there: a drag moves some of them
    on_rope = np.linalg.norm(motion, axis=1)[after]
    assert on_rope.max() > 1.0


def test_dense_points_keep_the_vertices_and_split_each_segment(ropes) -> None:
    from ropedyn.camera import Camera

    camera = Camera.from_dict(ropes.camera)
    lines = ropes.centrelines[:2]
    points = dense_points(camera, lines)
    v = lines.shape[1]
    assert points.shape == (2, 4 * (v - 1) + 1, 2)
    np.testing.assert_allclose(points[:, ::4], camera.project(lines.astype(np.float64)))


def test_mirrored_motion_moves_the_mirrored_masks(ropes) -> None:
    frames = RopeWindows(ropes, k=1, split="all").starts[:12]
    motion = rope_motion(ropes, frames)
    plain = _moved(ropes.masks[frames], motion)
    mirrored = _moved(flip_masks_horizontal(ropes.masks[frames]), mirror_motion(motion))
    assert np.array_equal(mirrored, flip_masks_horizontal(plain))
    np.testing.assert_array_equal(mirror_motion(mirror_motion(motion)), motion)


def test_motion_needs_centrelines_and_a_next_frame(ropes) -> None:
    with pytest.raises(DatasetError, match="no centrelines"):
        rope_motion(dataclasses.replace(ropes, centrelines=None), np.array([0]))
    with pytest.raises(DatasetError, match="no camera"):
        rope_motion(dataclasses.replace(ropes, camera=None), np.array([0]))
    two = RopeData.concat([ropes, ropes])  # two episodes: the first one's last frame is inside
    with pytest.raises(ValueError, match="last"):
        rope_motion(two, np.array([ropes.n_frames - 1]))
    assert rope_motion(two, np.array([ropes.n_frames])).shape == (1, 2, 50, 50)
    with pytest.raises(ValueError, match="next frame"):
        rope_motion(ropes, np.array([ropes.n_frames - 1]))


def test_motion_on_the_rope_is_the_dense_motion_at_the_next_masks_pixels(ropes) -> None:
    frames = RopeWindows(ropes, k=1, split="all").starts
    starts, pixels, motion = rope_motion_on_rope(ropes, frames, chunk=7)  # chunks of any size
    dense = rope_motion(ropes, frames).reshape(len(frames), 2, -1)
    assert starts.shape == (len(frames) + 1,) and starts[0] == 0 and motion.shape == (starts[-1], 2)
    for i, f in enumerate(frames):
        rope = np.flatnonzero(ropes.masks[f + 1].ravel())
        np.testing.assert_array_equal(pixels[starts[i] : starts[i + 1]], rope)
        here = motion[starts[i] : starts[i + 1]]
        np.testing.assert_allclose(here, dense[i][:, rope].T, atol=1e-4)
    with pytest.raises(DatasetError, match="no centrelines"):
        rope_motion_on_rope(dataclasses.replace(ropes, centrelines=None), frames)


def test_windows_serve_the_motion_by_key_mirrored_with_the_masks(ropes) -> None:
    windows = RopeWindows(ropes, k=2, split="all", augment=True, max_shift=0, vflip=False)
    rng = np.random.default_rng(0)
    masks, _, keys = windows.keyed_batch(np.arange(len(windows)), rng)
    assert (keys % 2 == 1).any() and (keys % 2 == 0).any()  # some windows mirrored
    motion = windows.keyed_motion(keys)
    assert motion.shape == (len(windows), 2, 2, 50, 50)
    # known exactly on the rope's pixels at t+1, the only ones the loss weighs
    after = masks[:, 1:, 0] > 0
    assert torch.equal(torch.isfinite(motion).all(dim=2), after)
    frames = keys[:, :-1] // 2
    plain = rope_motion(ropes, frames.ravel()).reshape(*frames.shape, 2, 50, 50)
    expected = np.where((keys[:, :-1] % 2 == 1)[..., None, None, None], mirror_motion(plain), plain)
    on_rope = after[:, :, None].expand_as(motion).numpy()
    np.testing.assert_allclose(motion.numpy()[on_rope], expected[on_rope], atol=0.02)  # float16
    # so the motion term is the one the dense motion gives
    field = torch.randn(motion.shape)
    served = motion_error(field, motion, masks[:, 1:])
    dense = motion_error(field, torch.from_numpy(expected), masks[:, 1:])
    assert served.item() == pytest.approx(dense.item(), rel=1e-3) and served.item() > 0


def test_unknown_keys_give_nan_and_bad_keys_are_refused(ropes) -> None:
    windows = RopeWindows(ropes, k=1, split="train")
    keys = 2 * (windows.starts[:3, None] + np.arange(2))
    keys[1] = -1  # a shifted window: its masks are no stored frames
    motion = windows.keyed_motion(keys)
    assert torch.isnan(motion[1]).all() and torch.isfinite(motion[[0, 2]]).flatten(1).any(1).all()
    with pytest.raises(ValueError, match="shape"):
        windows.keyed_motion(keys[:, :1])
    val = RopeWindows(ropes, k=1, split="val")
    outside = 2 * (val.starts[:1, None] + np.arange(2))
    with pytest.raises(ValueError, match="outside"):
        windows.keyed_motion(outside)
