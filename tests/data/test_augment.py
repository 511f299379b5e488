"""Translation and flips of masks and actions, and one transform per window."""

from __future__ import annotations

import numpy as np
import pytest

from ropedyn.data import (
    allowed_shifts,
    augment_batch,
    augment_window,
    flip_masks_horizontal,
    flip_masks_vertical,
    translate_masks,
)


def on_rope(mask: np.ndarray, u: np.ndarray) -> bool:
    """Whether the grasp point (x, y) lies on a rope pixel: column floor(x), row floor(y)."""
    return bool(mask[int(np.floor(u[1])), int(np.floor(u[0]))])


def test_flips_twice_are_identity(data):
    m = data.masks
    np.testing.assert_array_equal(flip_masks_horizontal(flip_masks_horizontal(m)), m)
    np.testing.assert_array_equal(flip_masks_vertical(flip_masks_vertical(m)), m)
    assert flip_masks_horizontal(m)[0, 3, 49 - 7] == m[0, 3, 7]
    assert flip_masks_vertical(m)[0, 49 - 3, 7] == m[0, 3, 7]


def test_translate_and_back(data):
    m = data.masks  # ropes lie in columns 10..40 and rows 12..38 (conftest)
    dx = np.array([3, -5, 0, 7, -8, 1, 2, -2, 4])
    dy = np.array([-4, 6, 2, 0, -7, 1, -1, 3, 5])
    moved = translate_masks(m, dx, dy)
    assert (moved.sum(axis=(1, 2)) == m.sum(axis=(1, 2))).all()  # nothing fell off
    np.testing.assert_array_equal(moved[0, 20 - 4, 20 + 3], m[0, 20, 20])
    np.testing.assert_array_equal(translate_masks(moved, -dx, -dy), m)


def test_translate_zero_fills(data):
    moved = translate_masks(data.masks, 60, 0)
    assert moved.dtype == np.uint8 and not moved.any()


def test_theta_follows_spec():
    masks = np.zeros((1, 2, 50, 50), np.uint8)
    masks[0, :, 20:30, 20:30] = 1
    u = np.array([[[22.0, 21.0, 0.05, 0.5]]])
    expected = {
        (22.0, 21.0): 0.5,  # unchanged
        (28.0, 21.0): np.pi - 0.5,  # horizontal flip: x -> 50 - x, theta -> pi - theta
        (22.0, 29.0): 2 * np.pi - 0.5,  # vertical flip: y -> 50 - y, theta -> 2 pi - theta
        (28.0, 29.0): np.pi + 0.5,  # both: a half turn
    }
    seen = set()
    for seed in range(40):
        m2, v = augment_batch(masks, u, np.random.default_rng(seed), max_shift=0)
        x, y, l, theta = v[0, 0]
        assert l == pytest.approx(0.05) and theta == pytest.approx(expected[(x, y)])
        assert on_rope(m2[0, 0], v[0, 0])
        seen.add((x, y))
    assert len(seen) == 4


def test_grasp_stays_on_rope_pixel(data):
    rng = np.random.default_rng(3)
    windows = [(0, 2), (5, 8)]  # frames t..t+k with all transitions valid
    for _ in range(25):
        for t0, t1 in windows:
            masks, u = data.masks[t0 : t1 + 1], data.actions[t0:t1]
            assert all(on_rope(masks[j], u[j]) for j in range(len(u)))
            m2, u2 = augment_window(masks, u, rng)
            assert m2.shape == masks.shape and u2.dtype == np.float32
            assert (m2.sum(axis=(1, 2)) == masks.sum(axis=(1, 2))).all()
            assert all(on_rope(m2[j], u2[j]) for j in range(len(u)))


def test_shift_keeps_rope_and_grasp_inside():
    masks = np.zeros((2, 2, 50, 50), np.uint8)
    masks[0, 0, 10:12, 2:30] = 1  # left edge at column 2: dx >= -2
    masks[0, 1, 40:47, 20:22] = 1  # bottom edge at row 46: dy <= 3
    masks[1, :, 20:25, 20:25] = 1
    u = np.array([[[29.5, 11.5, 0.05, 1.0]], [[24.9, 20.5, 0.05, 1.0]]])
    dx_lo, dx_hi, dy_lo, dy_hi = allowed_shifts(masks, u, max_shift=10)
    np.testing.assert_array_equal(dx_lo, [-2, -10])
    np.testing.assert_array_equal(dx_hi, [10, 10])  # 20 columns to spare, capped at 10
    np.testing.assert_array_equal(dy_lo, [-10, -10])
    np.testing.assert_array_equal(dy_hi, [3, 10])
    for seed in range(20):
        m2, u2 = augment_batch(masks, u, np.random.default_rng(seed), hflip=False, vflip=False)
        assert (m2.sum(axis=(2, 3)) == masks.sum(axis=(2, 3))).all()
        assert ((u2[..., :2] >= 0) & (u2[..., :2] <= 50)).all()


def test_grasp_near_border_limits_shift():
    masks = np.zeros((1, 2, 50, 50), np.uint8)
    masks[0, :, 20:25, 20:25] = 1
    u = np.array([[[49.2, 2.0, 0.05, 1.0]]])  # grasp points off the rope are allowed too
    dx_lo, dx_hi, dy_lo, dy_hi = allowed_shifts(masks, u, max_shift=10)
    assert (dx_hi[0], dy_lo[0]) == (0, -2)


def test_same_rng_same_transform(data):
    masks, u = data.masks[None, 0:3], data.actions[None, 0:2]
    a = augment_batch(masks, u, np.random.default_rng(9))
    b = augment_batch(masks, u, np.random.default_rng(9))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
