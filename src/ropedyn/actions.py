"""Pick-and-drag actions and their bounds (docs/design.md, Actions).

An action is u = (x, y, l, theta), the canonical order of this project:

- x, y: the grasp point in pixel coordinates of the 50x50 mask, in [0, 50]. x runs along the
  columns (left to right), y along the rows (top to bottom); pixel (row r, column c) covers
  [c, c + 1) x [r, r + 1), so its centre is (c + 0.5, r + 0.5).
- l: drag length in metres, in [0.01, 0.15].
- theta: drag direction in the table (world) plane, in [0, 2 pi), measured from the world +x
  axis towards +y. The camera is set up so that image x grows with world x and image y grows
  towards world -y (the far side of the table is the top of the image).

The reference code stores actions as (x, y, theta, l, valid); `from_reference` converts.

The bounds are checked here only: `validate_actions` (numpy, raises naming the bad field),
`actions_in_bounds` (numpy, per row), `check_action_tensor` (torch, shape and finiteness; the
models' input check).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch is imported when a tensor is checked, so numpy users never load it
    import torch

IMAGE_SIZE = 50
"""Side of the square rope masks, pixels (docs/design.md, Masks): the project's one image size."""
ACTION_DIM = 4
ACTION_NAMES = ("x", "y", "l", "theta")
ACTION_LOW = np.array([0.0, 0.0, 0.01, 0.0], dtype=np.float64)
ACTION_HIGH = np.array([50.0, 50.0, 0.15, 2 * np.pi], dtype=np.float64)
MODEL_LOW = np.array([0.0, 0.0, 0.0, 0.0]) - 1e-4
"""The lowest action a model takes: the box's, but with l from 0 (an episode's padded last row)."""
ACTION_SCALE = (
    ACTION_HIGH - ACTION_LOW
)  # [50, 50, 0.14, 2 pi]; the decoder's Sigmoid is scaled by it

TWO_PI = 2 * np.pi


class ActionError(ValueError):
    """An action array of the wrong shape, with NaN, or outside the bounds."""


def validate_actions(u: np.ndarray, name: str = "action", atol: float = 1e-6) -> np.ndarray:
    """Check an action array of shape (..., 4) and return it as float64.

    Raises ActionError naming the bad element and value for wrong shapes, non-finite values
    and values outside [ACTION_LOW, ACTION_HIGH] (theta may equal 2 pi within atol).
    """
    raw = np.asarray(u)
    if not (np.issubdtype(raw.dtype, np.number) or raw.dtype == bool) or np.iscomplexobj(raw):
        raise ActionError(f"{name} must hold real numbers, got dtype {raw.dtype}")
    u = raw.astype(np.float64)
    if u.ndim == 0 or u.shape[-1] != ACTION_DIM:
        raise ActionError(f"{name} must have shape (..., 4) as (x, y, l, theta), got {u.shape}")
    bad = ~np.isfinite(u)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ActionError(
            f"{name} has a non-finite {ACTION_NAMES[idx[-1]]} at index {idx}: {u[idx]}"
        )
    outside = ~_within_bounds(u, atol)
    for j, field in enumerate(ACTION_NAMES):
        if outside[..., j].any():
            idx = tuple(int(i) for i in np.argwhere(outside[..., j])[0])
            raise ActionError(
                f"{name} {field}={u[..., j][idx]:.6g} at index {idx} is outside "
                f"[{ACTION_LOW[j]:.6g}, {ACTION_HIGH[j]:.6g}]"
            )
    return u


def _within_bounds(u: np.ndarray, atol: float) -> np.ndarray:
    """Element-wise: within [ACTION_LOW - atol, ACTION_HIGH + atol]; NaN is not. Shape (..., 4)."""
    with np.errstate(invalid="ignore"):
        return (u >= ACTION_LOW - atol) & (u <= ACTION_HIGH + atol)


def actions_in_bounds(u: np.ndarray, atol: float = 1e-6) -> np.ndarray:
    """Per-row check of actions (..., 4): finite and within the action bounds -> (...,) bool.

    The same test as `validate_actions`, which gives the message for a bad row."""
    return _within_bounds(np.asarray(u, dtype=np.float64), atol).all(axis=-1)


def check_action_tensor(u: torch.Tensor, name: str, lead: int) -> torch.Tensor:
    """u must be a finite tensor of shape (lead dims..., 4) in canonical units, within the
    action box (l from 0: a padded "no drag" row is allowed); returns it as a float tensor. The
    models' input check; data and simulator inputs get `validate_actions`' strict bounds."""
    import torch

    if not isinstance(u, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(u).__name__}")
    if u.ndim != lead + 1 or u.shape[-1] != ACTION_DIM:
        want = " x ".join(["B", "H"][:lead] + ["4"])
        raise ValueError(f"{name} must have shape {want} as (x, y, l, theta), got {tuple(u.shape)}")
    bad = ~torch.isfinite(u)
    if bad.any():
        idx = tuple(int(i) for i in bad.nonzero()[0])
        raise ValueError(f"{name} has a non-finite value {u[idx].item()} at index {idx}")
    if u.is_complex():
        raise TypeError(f"{name} must be real, got {u.dtype}")
    low = torch.tensor(MODEL_LOW, dtype=torch.float64, device=u.device)
    high = torch.tensor(ACTION_HIGH + 1e-4, dtype=torch.float64, device=u.device)
    outside = (u.double() < low) | (u.double() > high)
    if outside.any():
        idx = tuple(int(i) for i in outside.nonzero()[0])
        j = idx[-1]
        raise ValueError(
            f"{name} {ACTION_NAMES[j]}={u[idx].item():.6g} at index {idx[:-1]} is outside "
            f"[{max(MODEL_LOW[j], 0.0):.6g}, {ACTION_HIGH[j]:.6g}]"
        )
    return u if u.is_floating_point() else u.float()


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Map angles into [0, 2 pi)."""
    return np.mod(theta, TWO_PI)


def from_reference(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference rows (x, y, theta, l, valid) -> canonical actions (N, 4) and valid flags (N,)."""
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != 5:
        raise ActionError(
            f"reference actions must have shape (N, 5) as (x, y, theta, l, valid), got {rows.shape}"
        )
    u = rows[:, [0, 1, 3, 2]].copy()
    u[:, 3] = wrap_angle(u[:, 3])
    return u, rows[:, 4] > 0.5


def to_reference(u: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Canonical actions (N, 4) and valid flags (N,) -> reference rows (x, y, theta, l, valid)."""
    u = np.asarray(u, dtype=np.float64)
    return np.column_stack(
        [u[:, 0], u[:, 1], u[:, 3], u[:, 2], np.asarray(valid, dtype=np.float64)]
    )


def flip_horizontal(u: np.ndarray) -> np.ndarray:
    """Action of a mask mirrored left-right: x -> 50 - x, theta -> pi - theta (mod 2 pi)."""
    u = np.array(u, dtype=np.float64, copy=True)
    u[..., 0] = IMAGE_SIZE - u[..., 0]
    u[..., 3] = wrap_angle(np.pi - u[..., 3])
    return u


def flip_vertical(u: np.ndarray) -> np.ndarray:
    """Action of a mask mirrored top-bottom: y -> 50 - y, theta -> 2 pi - theta (mod 2 pi)."""
    u = np.array(u, dtype=np.float64, copy=True)
    u[..., 1] = IMAGE_SIZE - u[..., 1]
    u[..., 3] = wrap_angle(-u[..., 3])
    return u


def translate(u: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Action of a mask shifted by dx columns and dy rows: the grasp point moves along."""
    u = np.array(u, dtype=np.float64, copy=True)
    u[..., 0] += dx
    u[..., 1] += dy
    return u
