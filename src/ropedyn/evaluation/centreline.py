"""Rope shape error in metres: a predicted mask against the true simulated centreline.

A prediction is a mask, not a rope, so its shape is read off the image: the centres of the
predicted rope pixels (p > threshold) are back-projected through the dataset's camera onto the
plane z = height (the rope's axis height when it lies on the table, i.e. its radius). The error
is the symmetric mean distance between those table points P and the true centreline C, a
polyline of V vertices:

    d(P -> C) = mean over points p in P of the distance from p to the nearest segment of C
    d(C -> P) = mean over points c, C resampled evenly along its arc length at most `spacing`
                apart (5 mm by default, both ends included), of the distance to the nearest p
    error     = (d(P -> C) + d(C -> P)) / 2

Distances are 3-D (the centreline's own heights are kept). Even a perfect mask scores a little
above 0: pixel centres lie up to half a pixel (about 1 cm at the image centre) off the
centreline. An empty prediction has no points and scores NaN; callers exclude it from means and
count it (`ropedyn evaluate` reports "empty_predictions"), and `ropedyn evaluate` also reports
`centreline_m_all`, where an empty prediction scores `empty_centreline_penalty_m` instead: the
longest distance on the table plane inside the camera's view (the analogue of the image
diagonal that an empty Chamfer distance scores). See docs/evaluation.md.
"""

from __future__ import annotations

import numpy as np
import torch

from ropedyn.camera import Camera

DEFAULT_SPACING = 0.005
"""Resampling step along the true centreline, metres."""
DEFAULT_HEIGHT = 0.006
"""Plane height for back-projection when the data gives no rope radius (the simulator's)."""
_CHUNK = 16  # samples per block; the largest is C x M x n doubles, 16 x 121 x 2500 (39 MB)
_BAND = 0.03
"""d(C -> P) first looks only at the rope pixels this close to C (metres, about two pixels):
exact wherever every point of C finds one within the band (see `_line_to_points`)."""


def rope_height(settings: dict) -> float:
    """The back-projection height of a dataset: settings["sim"]["rope_radius"], else 6 mm."""
    sim = settings.get("sim") if isinstance(settings, dict) else None
    radius = sim.get("rope_radius") if isinstance(sim, dict) else None
    return float(radius) if isinstance(radius, int | float) and radius > 0 else DEFAULT_HEIGHT


def empty_centreline_penalty_m(camera: Camera, height: float = DEFAULT_HEIGHT) -> float:
    """Centreline error (metres) charged to an empty prediction in `centreline_m_all`.

    The largest distance between the four image corners (0, 0), (W, 0), (0, H), (W, H)
    back-projected onto the plane z = height: the diagonal of the camera's footprint on the
    table, no closer than any two points of the view, as EMPTY_CHAMFER_PENALTY (50 sqrt(2) px)
    is the image diagonal. About 1.43 m for the default camera and 6 mm height."""
    w, h = float(camera.width), float(camera.height)
    corners = camera.backproject(np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]]), height)
    if not np.all(np.isfinite(corners)):
        raise ValueError(
            f"the camera's view does not meet the plane z = {height} at every image corner, "
            "so there is no footprint diagonal to charge empty predictions"
        )
    return float(np.linalg.norm(corners[:, None] - corners[None], axis=-1).max())


def pixel_table_points(camera: Camera, height: float) -> np.ndarray:
    """World points (H*W, 3) where each pixel centre's ray meets the plane z = height.

    Row-major pixel order, so index r * W + c is pixel (row r, column c)."""
    rows, cols = np.mgrid[0 : camera.height, 0 : camera.width]
    centres = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], axis=-1)  # (x, y) = (col, row)
    return camera.backproject(centres, height)


def resample_polylines(lines: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Polylines (B, V, 3) -> points evenly spaced in arc length, ends included.

    Line b gets n_b = ceil(length_b / spacing) + 1 points (spacing at most `spacing`, the same
    whatever else is in the batch), padded to the longest: returns points (B, M, 3) and a mask
    (B, M), True for line b's first n_b points (padding repeats its last point)."""
    seg = np.linalg.norm(np.diff(lines, axis=1), axis=-1)  # (B, V-1)
    cum = np.concatenate([np.zeros((len(lines), 1)), np.cumsum(seg, axis=1)], axis=1)  # (B, V)
    total = cum[:, -1]
    n = np.maximum(2, np.ceil(total / spacing - 1e-9).astype(np.int64) + 1)  # (B,)
    m = int(n.max(initial=2))
    j = np.minimum(np.arange(m)[None], n[:, None] - 1)  # (B, M)
    s = total[:, None] * j / (n[:, None] - 1)  # target arc lengths
    # Segment of each target: the last vertex at or before it, kept within 0..V-2.
    idx = (cum[:, None, :] <= s[:, :, None]).sum(-1) - 1  # (B, M)
    idx = np.clip(idx, 0, lines.shape[1] - 2)
    start = np.take_along_axis(cum, idx, axis=1)
    length = np.take_along_axis(seg, idx, axis=1)
    frac = np.clip((s - start) / np.maximum(length, 1e-12), 0.0, 1.0)[..., None]
    a = np.take_along_axis(lines, idx[..., None], axis=1)
    b = np.take_along_axis(lines, idx[..., None] + 1, axis=1)
    return a + frac * (b - a), np.arange(m)[None] < n[:, None]


def centreline_error_m(
    pred_masks: torch.Tensor | np.ndarray,
    centrelines: np.ndarray,
    camera: Camera,
    height: float = DEFAULT_HEIGHT,
    threshold: float = 0.5,
    spacing: float = DEFAULT_SPACING,
) -> torch.Tensor:
    """Symmetric mean distance (metres) between predicted rope pixels and true centrelines.

    pred_masks: B x 50 x 50 or B x 1 x 50 x 50 probabilities (torch or numpy); centrelines:
    B x V x 3 metres, world frame (V >= 2); camera: the dataset's (`Camera.from_dict`); height:
    the back-projection plane (`rope_height(data.settings)`). Returns float64, shape B; NaN
    where the prediction has no pixel above threshold. See the module docstring."""
    masks = torch.as_tensor(pred_masks).detach().cpu()
    if masks.ndim == 4 and masks.shape[1] == 1:
        masks = masks[:, 0]
    shape = (camera.height, camera.width)
    if masks.ndim != 3 or tuple(masks.shape[1:]) != shape:
        raise ValueError(
            f"pred_masks must have shape B x {shape[0]} x {shape[1]} (or B x 1 x ...), "
            f"got {tuple(masks.shape)}"
        )
    lines = np.asarray(centrelines, dtype=np.float64)
    if lines.ndim != 3 or lines.shape[-1] != 3 or lines.shape[1] < 2 or len(lines) != len(masks):
        raise ValueError(
            f"centrelines must have shape {len(masks)} x V x 3 with V >= 2, got {lines.shape}"
        )
    on = (masks > threshold).reshape(len(masks), -1).numpy()  # (B, H*W)
    grid = pixel_table_points(camera, height)  # (H*W, 3)
    out = np.full(len(masks), np.nan)
    for lo in range(0, len(masks), _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        out[sl] = _chunk_error(on[sl], lines[sl], grid, spacing)
    return torch.from_numpy(out)


def _dots(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Every dot product of two point sets per sample: (C, A, 3), (C, B, 3) -> (C, A, B).

    einsum with a contraction path, several times faster than `u @ v.transpose(0, 2, 1)`,
    whose transposed operand numpy multiplies without BLAS."""
    return np.einsum("cak,cbk->cab", u, v, optimize=True)


def _chunk_error(on: np.ndarray, lines: np.ndarray, grid: np.ndarray, spacing: float) -> np.ndarray:
    """centreline_error_m for one chunk: on (C, H*W) bool, lines (C, V, 3) -> (C,).

    Squared distances are expanded (|p|^2 - 2 p.a + |a|^2) so that the big C x n x S and
    C x M x n blocks come from matrix products rather than C x n x S x 3 differences;
    coordinates are centred on each line first, which keeps the cancellation error near 1e-9 m.
    """
    counts = on.sum(axis=1)
    n = int(counts.max(initial=0))
    if n == 0:
        return np.full(len(on), np.nan)
    # Each sample's rope pixels first (stable sort keeps row-major order), padded to n.
    order = np.argsort(~on, axis=1, kind="stable")[:, :n]  # (C, n)
    member = np.arange(n)[None] < counts[:, None]  # (C, n)
    centre = lines.mean(axis=1, keepdims=True)  # (C, 1, 3)
    points = grid[order] - centre  # (C, n, 3)
    line = lines - centre
    p2 = (points**2).sum(-1)  # (C, n)

    # points -> polyline: nearest point a + t (b - a) of every segment, t clipped to [0, 1]
    a, ab = line[:, :-1], np.diff(line, axis=1)  # (C, S, 3)
    ap_ab = _dots(points, ab) - (a * ab).sum(-1)[:, None]  # (C, n, S): (p-a).ab
    ap2 = p2[..., None] - 2 * _dots(points, a) + (a**2).sum(-1)[:, None]
    ab2 = (ab**2).sum(-1)[:, None]  # (C, 1, S)
    t = np.clip(ap_ab / np.maximum(ab2, 1e-18), 0.0, 1.0)
    d2 = np.maximum(ap2 - 2 * t * ap_ab + t**2 * ab2, 0.0).min(axis=-1)  # (C, n)
    p_to_c = np.where(member, np.sqrt(d2), 0.0).sum(axis=1) / np.maximum(counts, 1)

    dense, on_line = resample_polylines(line, spacing)  # (C, M, 3), (C, M)
    d2 = _line_to_points(dense, on_line, points, p2, member, np.where(member, d2, np.inf))
    c_to_p = np.where(on_line, np.sqrt(np.maximum(d2, 0.0)), 0.0).sum(axis=1) / on_line.sum(1)
    return np.where(counts > 0, 0.5 * (p_to_c + c_to_p), np.nan)


def _nearest_d2(dense: np.ndarray, points: np.ndarray, p2: np.ndarray, member: np.ndarray):
    """Squared distance from each dense centreline point to its nearest member point:
    |c|^2 + min over p of (|p|^2 - 2 c.p), non-members at +inf so that they are never the
    nearest. dense (C, M, 3), points (C, n, 3), p2 and member (C, n) -> (C, M)."""
    p2_members = np.where(member, p2, np.inf)[:, None]  # (C, 1, n)
    return (dense**2).sum(-1) + (p2_members - 2 * _dots(dense, points)).min(axis=-1)


def _line_to_points(dense, on_line, points, p2, member, to_line2):
    """d(C -> P)'s squared distances (C, M), exactly, looking only at the rope pixels near the
    centreline (to_line2: each pixel's squared distance to it, C x n; on_line: which of the M
    dense points are real, C x M).

    A pixel p lies at least its distance to C from every point c of C. So once each c has a
    pixel within u, no pixel farther than u from C can be nearer to any c. The first pass looks
    at the pixels within `_BAND` of C; a sample where some c found none that close is done
    again over the pixels within the farthest distance found. A blurry prediction lights most
    of the image, but only a strip along the rope matters: a few hundred of its 2,500 pixels."""
    near = _nearest_in(dense, points, p2, member & (to_line2 <= _BAND**2))
    reach = np.where(on_line, near, -np.inf).max(axis=1)  # (C,): the farthest nearest found
    again = reach > _BAND**2
    if again.any():
        near[again] = _nearest_in(
            dense[again],
            points[again],
            p2[again],
            member[again] & (to_line2[again] <= reach[again, None]),
        )
    return near


def _nearest_in(dense, points, p2, subset):
    """`_nearest_d2` over each sample's subset of points, gathered first when it is small."""
    n_sub = int(subset.sum(axis=1).max(initial=0))
    if n_sub == 0 or n_sub >= 0.5 * points.shape[1]:
        return _nearest_d2(dense, points, p2, subset)
    order = np.argsort(~subset, axis=1, kind="stable")[:, :n_sub]  # each sample's subset first
    return _nearest_d2(
        dense,
        np.take_along_axis(points, order[..., None], axis=1),
        np.take_along_axis(p2, order, axis=1),
        np.take_along_axis(subset, order, axis=1),
    )
