"""Goal settings that could not give what they ask for are errors or stated notes, never
dropped silently: goals farther than any run of the split, and action caps below k."""

from __future__ import annotations

import pytest

from ropedyn.cli import main
from ropedyn.errors import SettingError
from ropedyn.planning.protocol import PlanStudy
from ropedyn.sim.collect import collect
from ropedyn.sim.config import SimConfig


def test_a_cap_below_the_goal_distance_is_refused() -> None:
    with pytest.raises(
        SettingError, match=r"max_actions.* 2 is less than the goal distance k = 27"
    ):
        PlanStudy(goal_steps=(3, 27), max_actions=2)
    PlanStudy(goal_steps=(3, 27), max_actions=2, goal_trials=0)  # no goals: nothing to cap
    PlanStudy(goal_steps=(3, 27), max_actions=2, closed_loop=False)
    PlanStudy(goal_steps=(3, 5), max_actions=5)


@pytest.fixture(scope="module")
def short_file(tmp_path_factory):
    """6 transitions in two episodes of 3: no goal is more than 3 actions away."""
    path = tmp_path_factory.mktemp("goals") / "rope.h5"
    config = SimConfig(max_episode_actions=3, p_off_rope=0.0, settle_max_time=0.15)
    return collect(path, transitions=6, seed=0, workers=1, config=config, progress=False)


@pytest.mark.slow
def test_goals_farther_than_any_run_are_an_error_and_fewer_trials_a_note(
    short_file, tmp_path, capsys
) -> None:
    argv = ["plan", "--runs", "pretrained:default", "--data", str(short_file), "--split", "all"]
    argv += ["--trials", "1", "--random-draws", "1", "--threads", "1"]
    assert main([*argv, "--goal-steps", "100", "--out", str(tmp_path / "far")]) == 2
    err = capsys.readouterr().err
    assert "--goal-steps 100: split 'all' has no run of 100 consecutive valid transitions" in err
    assert not (tmp_path / "far").exists()
    capped = ["--goal-steps", "3", "--max-actions", "2", "--out", str(tmp_path / "capped")]
    assert main([*argv, *capped]) == 2
    assert "is less than the goal distance k = 3" in capsys.readouterr().err
    few = ["--goal-steps", "1", "--max-actions", "1", "--out", str(tmp_path / "few")]
    assert main([*argv, *few]) == 0
    out = capsys.readouterr().out
    assert "note: 6 goal trials per k, not 20: split 'all' holds only 6 runs of 1 valid" in out
