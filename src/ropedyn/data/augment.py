"""Data augmentation by translation and flips (docs/design.md, Actions), vectorised over a batch.

Masks and actions move together: a mask shifted by (dx, dy) pixels gets its grasp point shifted
by the same amount (`ropedyn.actions.translate`); a mirrored mask gets the mirrored action
(`ropedyn.actions.flip_horizontal` / `flip_vertical`). Pixel (r, c) has centre (c + 0.5, r + 0.5),
so mirroring column c -> W - 1 - c is the same map as x -> 50 - x, and a grasp point on a rope
pixel stays on the mirrored rope pixel.

A window (k + 1 frames, k actions) gets ONE transform for all its frames, so the dynamics it
shows stay consistent.
"""

from __future__ import annotations

import numpy as np

from ropedyn.actions import IMAGE_SIZE, flip_horizontal, flip_vertical, translate


def translate_masks(masks: np.ndarray, dx: np.ndarray | int, dy: np.ndarray | int) -> np.ndarray:
    """Shift each mask by integer (dx columns, dy rows), filling with zeros.

    masks: (B, H, W); dx, dy: (B,) or scalars, positive moves right / down. Returns (B, H, W)
    of the same dtype; pixels shifted past the border are lost.
    """
    masks = np.asarray(masks)
    b, h, w = masks.shape
    dx = np.broadcast_to(np.asarray(dx, dtype=np.int64), (b,))
    dy = np.broadcast_to(np.asarray(dy, dtype=np.int64), (b,))
    # out[b, r, c] = masks[b, r - dy, c - dx] where that source pixel exists
    rows = np.arange(h)[None, :] - dy[:, None]  # (B, H)
    cols = np.arange(w)[None, :] - dx[:, None]  # (B, W)
    inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
    src = masks[
        np.arange(b)[:, None, None],
        np.clip(rows, 0, h - 1)[:, :, None],
        np.clip(cols, 0, w - 1)[:, None, :],
    ]
    return np.where(inside, src, np.zeros((), dtype=masks.dtype))


def flip_masks_horizontal(masks: np.ndarray) -> np.ndarray:
    """Mirror left-right (column c -> W - 1 - c). masks: (..., H, W)."""
    return np.ascontiguousarray(np.asarray(masks)[..., ::-1])


def flip_masks_vertical(masks: np.ndarray) -> np.ndarray:
    """Mirror top-bottom (row r -> H - 1 - r). masks: (..., H, W)."""
    return np.ascontiguousarray(np.asarray(masks)[..., ::-1, :])


def _extent(occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last True index along the last axis of (B, N); (0, N - 1) where none is True."""
    n = occupied.shape[-1]
    any_ = occupied.any(axis=-1)
    first = np.where(any_, occupied.argmax(axis=-1), 0)
    last = np.where(any_, n - 1 - occupied[:, ::-1].argmax(axis=-1), n - 1)
    return first, last


def allowed_shifts(
    masks: np.ndarray, actions: np.ndarray, max_shift: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Integer shift ranges that keep every window's rope pixels and grasp points in the image.

    masks: (B, T, H, W); actions: (B, K, 4). Returns (dx_lo, dx_hi, dy_lo, dy_hi), each (B,)
    int64; where a range is empty it is set to [0, 0].
    """
    b, _, h, w = masks.shape
    occupied = masks.astype(bool, copy=False)
    c0, c1 = _extent(occupied.any(axis=(1, 2)))  # columns used by any frame, (B,)
    r0, r1 = _extent(occupied.any(axis=(1, 3)))  # rows used by any frame, (B,)
    x, y = actions[..., 0], actions[..., 1]  # (B, K)
    if actions.shape[1] == 0:  # no grasp points to keep inside
        x = y = np.full((b, 1), IMAGE_SIZE / 2)
    out = []
    for lo_pix, hi_pix, size, coord in ((c0, c1, w, x), (r0, r1, h, y)):
        lo = np.maximum.reduce(
            [np.full(b, -max_shift), -lo_pix, np.ceil(-coord.min(axis=1)).astype(np.int64)]
        )
        hi = np.minimum.reduce(
            [
                np.full(b, max_shift),
                size - 1 - hi_pix,
                np.floor(IMAGE_SIZE - coord.max(axis=1)).astype(np.int64),
            ]
        )
        empty = lo > hi
        out += [np.where(empty, 0, lo), np.where(empty, 0, hi)]
    return tuple(o.astype(np.int64) for o in out)


def augment_batch(
    masks: np.ndarray,
    actions: np.ndarray,
    rng: np.random.Generator,
    max_shift: int = 10,
    hflip: bool = True,
    vflip: bool = True,
    with_flips: bool = False,
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One random transform per window, applied to all its frames and actions.

    masks: (B, k + 1, H, W) 0/1; actions: (B, k, 4) canonical. The shift is drawn uniformly
    from the allowed range on each axis (`allowed_shifts`; none when max_shift is 0), then a
    horizontal flip (when `hflip`) and a vertical flip (when `vflip`), each with probability
    0.5. Returns new arrays of the input dtypes; with `with_flips`, also (B,) bool arrays of the
    windows mirrored in x, and of the windows whose transform is at most that mirror (no shift,
    no vertical flip): their frames are stored frames, or stored frames mirrored, exactly.

    Under an oblique camera only the horizontal flip is exact (the camera is tilted about the
    image's x axis, so mirroring x is a symmetry of the scene); a vertical flip or a shift in y
    changes how many pixels a drag of l metres covers (docs/studies/copy-baseline.md).
    """
    masks = np.asarray(masks)
    actions = np.asarray(actions)
    b, t, h, w = masks.shape
    dx_lo, dx_hi, dy_lo, dy_hi = allowed_shifts(masks, actions, max_shift)
    dx = rng.integers(dx_lo, dx_hi, endpoint=True)
    dy = rng.integers(dy_lo, dy_hi, endpoint=True)
    hflip = rng.random(b) < 0.5 if hflip else np.zeros(b, dtype=bool)
    vflip = rng.random(b) < 0.5 if vflip else np.zeros(b, dtype=bool)

    out = translate_masks(masks.reshape(b * t, h, w), np.repeat(dx, t), np.repeat(dy, t))
    out = out.reshape(b, t, h, w)
    out = np.where(hflip[:, None, None, None], flip_masks_horizontal(out), out)
    out = np.where(vflip[:, None, None, None], flip_masks_vertical(out), out)

    u = translate(actions, dx[:, None], dy[:, None])
    u = np.where(hflip[:, None, None], flip_horizontal(u), u)
    u = np.where(vflip[:, None, None], flip_vertical(u), u)
    if with_flips:
        plain = (np.asarray(dx) == 0) & (np.asarray(dy) == 0) & ~vflip
        return out, u.astype(actions.dtype), hflip, np.broadcast_to(plain, (b,)).copy()
    return out, u.astype(actions.dtype)


def augment_window(
    masks: np.ndarray,
    actions: np.ndarray,
    rng: np.random.Generator,
    max_shift: int = 10,
    hflip: bool = True,
    vflip: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """`augment_batch` for one window: masks (k + 1, H, W), actions (k, 4)."""
    out, u = augment_batch(
        masks[None], actions[None], rng, max_shift=max_shift, hflip=hflip, vflip=vflip
    )
    return out[0], u[0]
