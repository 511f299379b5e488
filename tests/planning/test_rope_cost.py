"""Rope-specific planning pieces: rope pixels, snapping grasp points, BCE to the goal."""

import pytest
import torch

from ropedyn.actions import ACTION_HIGH, ACTION_LOW
from ropedyn.planning import (
    CEMConfig,
    CEMOptimizer,
    GraspOnRope,
    bce_to_goal,
    make_rope_cost,
    rope_pixels,
    snap_to_rope,
)


def rope_mask() -> torch.Tensor:
    """An L-shaped rope: row 10, columns 5..29, then column 29, rows 10..39."""
    m = torch.zeros(50, 50)
    m[10, 5:30] = 1.0
    m[10:40, 29] = 1.0
    return m


def random_actions(n: int, h: int, seed: int) -> torch.Tensor:
    low = torch.tensor(ACTION_LOW, dtype=torch.float32)
    high = torch.tensor(ACTION_HIGH, dtype=torch.float32)
    u = torch.rand(n, h, 4, generator=torch.Generator().manual_seed(seed))
    return low + (high - low) * u


def on_mask(points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    idx = points.floor().long().clamp(0, 49)
    return mask[idx[:, 1], idx[:, 0]]


def test_rope_pixels_are_centres_in_xy_order():
    m = torch.zeros(50, 50)
    m[3, 7] = 1.0  # row 3, column 7
    torch.testing.assert_close(rope_pixels(m), torch.tensor([[7.5, 3.5]]))
    assert rope_pixels(rope_mask()).shape == (25 + 29, 2)


@pytest.mark.parametrize("jitter", [False, True])
def test_snapped_grasp_points_land_on_rope(jitter):
    mask = rope_mask()
    actions = random_actions(500, 2, seed=0)
    actions[:3, 0, :2] = torch.tensor([[50.0, 50.0], [0.0, 0.0], [50.0, 0.0]])  # corners
    gen = torch.Generator().manual_seed(1) if jitter else None
    snapped = snap_to_rope(actions, mask, gen)
    assert (on_mask(snapped[:, 0, :2], mask) == 1).all()
    # Only the grasp point of the first step changes.
    torch.testing.assert_close(snapped[:, 0, 2:], actions[:, 0, 2:])
    torch.testing.assert_close(snapped[:, 1], actions[:, 1])
    assert not torch.equal(actions, snapped)


def test_snap_goes_to_nearest_pixel_and_keeps_points_on_rope():
    mask = rope_mask()
    actions = random_actions(4, 1, seed=2)
    on_rope = torch.tensor([[12.3, 10.9], [29.01, 33.7]])
    actions[:2, 0, :2] = on_rope
    actions[2, 0, :2] = torch.tensor([12.5, 2.0])  # straight above row 10 at column 12
    actions[3, 0, :2] = torch.tensor([45.0, 20.2])  # right of column 29 at row 20
    snapped = snap_to_rope(actions, mask)
    assert torch.equal(snapped[:2], actions[:2])
    torch.testing.assert_close(snapped[2, 0, :2], torch.tensor([12.5, 10.5]))
    torch.testing.assert_close(snapped[3, 0, :2], torch.tensor([29.5, 20.5]))


def test_jitter_stays_inside_pixel_and_is_reproducible():
    mask = torch.zeros(50, 50)
    mask[49, 49] = 1.0  # the last pixel: float32 rounding at its far edge would leave the image
    actions = random_actions(2000, 1, seed=3)
    a = snap_to_rope(actions, mask, torch.Generator().manual_seed(5))
    b = snap_to_rope(actions, mask, torch.Generator().manual_seed(5))
    assert torch.equal(a, b)
    xy = a[:, 0, :2]
    assert (xy.floor() == 49).all() and (xy < 50).all()


def test_empty_mask_raises():
    with pytest.raises(ValueError, match="empty"):
        snap_to_rope(random_actions(3, 1, 0), torch.zeros(50, 50))
    with pytest.raises(ValueError, match="empty"):
        GraspOnRope(torch.zeros(50, 50))


def test_bce_lowest_for_goal_itself():
    goal = rope_mask()
    other = torch.zeros(50, 50)
    other[20, 5:30] = 1.0
    preds = torch.stack([other, goal * 0.9 + 0.05, goal, torch.full((50, 50), 0.5)])
    costs = bce_to_goal(preds[:, None], goal)
    assert costs.shape == (4,)
    assert int(costs.argmin()) == 2 and torch.isfinite(costs).all()
    torch.testing.assert_close(bce_to_goal(preds, goal), costs)


def test_rope_cost_plans_with_cem():
    """A fake predictor that moves the rope down by the grasp point's x; CEM recovers it."""
    start = rope_mask()
    goal = torch.roll(start, shifts=6, dims=0)  # shift 6 rows down

    def predict_final(actions: torch.Tensor) -> torch.Tensor:
        # Smooth in x so the cost has a basin: blend of the two nearest integer shifts.
        shift = actions[:, 0, 0] / 5.0  # x = 30 -> shift 6
        lo = shift.floor().long().clamp(0, 9)
        w = (shift - lo).clamp(0, 1)[:, None, None]
        rolled = torch.stack([torch.roll(start, int(s), dims=0) for s in range(11)])
        return (1 - w) * rolled[lo] + w * rolled[lo + 1]

    cost = make_rope_cost(predict_final, goal)
    low = torch.tensor(ACTION_LOW, dtype=torch.float32)[None]
    high = torch.tensor(ACTION_HIGH, dtype=torch.float32)[None]
    opt = CEMOptimizer(CEMConfig(), low, high, torch.Generator().manual_seed(0))
    result = opt.optimize(cost, constraint=GraspOnRope(start))
    assert float(result.best[0, 0]) == pytest.approx(30.0, abs=1.0)
    assert on_mask(result.best[:, :2], start).item() == 1
