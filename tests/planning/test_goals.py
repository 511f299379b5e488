"""The multi-step goal summary: success curves, final scores, actions taken."""

import numpy as np
import pytest

from ropedyn.planning.goals import Episode, summarise_episodes


def episode(success_at, errors_cm, frame=0) -> Episode:
    start = {"iou": 0.1, "chamfer_px": 3.0, "centreline_m": 0.10}
    e = Episode(frame, 5, start, success_at=success_at)
    for cm in errors_cm:
        e.actions.append(np.zeros(4))
        e.masks.append(np.zeros((50, 50), np.uint8))
        e.scores.append({"iou": 1 - cm / 10, "chamfer_px": cm, "centreline_m": cm / 100})
        e.valid.append(True)
    return e


def test_success_curve_counts_first_success_within_each_budget() -> None:
    episodes = [
        episode(2, [5.0, 1.5]),  # reached after 2 actions
        episode(None, [6.0, 5.0, 4.0, 3.0]),  # never, 4 actions (max)
        episode(0, []),  # already at the goal: no action taken
        episode(4, [9.0, 8.0, 3.0, 1.0]),
    ]
    s = summarise_episodes(episodes, max_actions=4)
    assert s["trials"] == 4 and s["max_actions"] == 4
    assert s["success_curve"] == [0.25, 0.5, 0.5, 0.75]
    assert s["success_rate"] == 0.75
    assert s["actions_taken"]["mean"] == pytest.approx((2 + 4 + 0 + 4) / 4)
    # final scores: the last action's, or the start's when none was taken
    assert s["centreline_m"]["mean"] == pytest.approx((0.015 + 0.03 + 0.10 + 0.01) / 4)
    assert s["valid_fraction"] == 1.0


def test_summary_needs_episodes() -> None:
    with pytest.raises(ValueError, match="at least one episode"):
        summarise_episodes([], 10)
