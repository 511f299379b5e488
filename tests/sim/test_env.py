"""The gymnasium environment: spaces, seeded resets, steps, termination, goal reward."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ropedyn.actions import ACTION_HIGH, ACTION_LOW, ActionError
from ropedyn.sim import RopeEnv, SimConfig

from .helpers import is_connected8


@pytest.fixture(scope="module")
def env() -> RopeEnv:
    return RopeEnv(SimConfig(), max_episode_actions=3)


def on_rope(mask: np.ndarray, length: float = 0.06, theta: float = 1.0) -> np.ndarray:
    """An action grasping the middle rope pixel of a mask."""
    rows, cols = np.nonzero(mask)
    k = len(rows) // 2
    return np.array([cols[k] + 0.5, rows[k] + 0.5, length, theta])


def test_spaces(env: RopeEnv) -> None:
    assert env.observation_space == gym.spaces.Box(0, 1, (50, 50), np.uint8)
    np.testing.assert_array_equal(env.action_space.low, ACTION_LOW)
    np.testing.assert_array_equal(env.action_space.high, ACTION_HIGH)


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")
def test_check_env_passes() -> None:
    # The one warning is ignored: gymnasium recommends a [-1, 1] action box, but the bounds
    # here are the paper's units (pixels, metres, radians) on purpose.
    check_env(RopeEnv(SimConfig(), max_episode_actions=5), skip_render_check=True)


def test_seeded_reset_is_deterministic(env: RopeEnv) -> None:
    mask_a, info_a = env.reset(seed=11)
    assert env.observation_space.contains(mask_a) and is_connected8(mask_a)
    mask_b, info_b = env.reset(seed=12)
    mask_c, info_c = env.reset(seed=11)
    assert np.array_equal(mask_a, mask_c) and np.array_equal(info_a["state"], info_c["state"])
    assert not np.array_equal(info_a["state"], info_b["state"])


def test_step_and_truncation(env: RopeEnv) -> None:
    mask, _ = env.reset(seed=3)
    results = []
    for k in range(3):
        u = on_rope(mask, theta=1.0 + k)
        mask, reward, terminated, truncated, info = env.step(u)
        results.append((mask, info))
        assert env.observation_space.contains(mask)
        assert reward == 0.0  # no goal given
        assert set(info) >= {"valid", "reason", "centreline", "state"}
        assert info["centreline"].shape == (env.config.n_segments + 1, 3)
        np.testing.assert_array_equal(info["state"], env.get_state())
        if terminated:
            break
        assert truncated == (k == 2)
    # Seeded determinism of whole steps.
    mask, _ = env.reset(seed=3)
    for k, (want_mask, want_info) in enumerate(results):
        mask, _, _, _, info = env.step(on_rope(mask, theta=1.0 + k))
        assert np.array_equal(mask, want_mask) and np.array_equal(info["state"], want_info["state"])


def test_missed_step_changes_nothing(env: RopeEnv) -> None:
    mask, info = env.reset(seed=4)
    new_mask, reward, terminated, truncated, step_info = env.step(np.array([0.5, 0.5, 0.1, 0.0]))
    assert not step_info["valid"] and step_info["reason"] == "missed"
    assert np.array_equal(new_mask, mask) and np.array_equal(step_info["state"], info["state"])
    assert not terminated


def test_restore_state_and_goal_reward(env: RopeEnv) -> None:
    mask, info = env.reset(seed=5)
    u = on_rope(mask, length=0.1, theta=0.5)
    goal, _, _, _, after = env.step(u)
    assert after["valid"]
    # Start again from the saved state with the result as the goal: replaying u reaches it.
    start, _ = env.reset(options={"state": info["state"], "goal_mask": goal})
    assert np.array_equal(start, mask)
    reached, reward, _, _, _ = env.step(u)
    assert np.array_equal(reached, goal) and reward == 1.0
    # A miss leaves the start mask, whose IoU with the goal is below 1.
    env.reset(options={"state": info["state"], "goal_mask": goal})
    _, reward_miss, _, _, _ = env.step(np.array([0.5, 0.5, 0.1, 0.0]))
    inter = (mask & goal).sum()
    assert reward_miss == pytest.approx(inter / (mask | goal).sum()) and reward_miss < 1.0
    # set_state passthrough gives the state's mask.
    assert np.array_equal(env.set_state(info["state"]), mask)


def test_rope_leaving_the_view_terminates(env: RopeEnv) -> None:
    mask, _ = env.reset(seed=6)
    line = env.sim.centreline()
    end = env.sim.camera.project(line[-1])
    # Drag the rope's last vertex 15 cm straight away from the image centre, towards the border.
    away = np.array([end[0] - 25.0, -(end[1] - 25.0)])  # image y grows towards world -y
    theta = float(np.arctan2(away[1], away[0]) % (2 * np.pi))
    terminated = False
    for _ in range(3):
        end = env.sim.camera.project(env.sim.centreline()[-1])
        _, _, terminated, _, info = env.step(np.array([*np.clip(end, 0, 50), 0.15, theta]))
        if terminated:
            break
    assert terminated and info["left_view"] and info["valid"]


def test_bad_input_raises(env: RopeEnv) -> None:
    env.reset(seed=1)
    with pytest.raises(ActionError, match="theta"):
        env.step(np.array([25.0, 25.0, 0.05, np.nan]))
    with pytest.raises(ActionError, match="l=0.5"):
        env.step(np.array([25.0, 25.0, 0.5, 1.0]))  # never clipped silently
    with pytest.raises(ValueError, match="goal_mask must have shape"):
        env.reset(options={"goal_mask": np.zeros((10, 10))})
    with pytest.raises(ValueError, match="unknown reset options: shape"):
        env.reset(options={"shape": None})
    with pytest.raises(ValueError, match="simulator state must have shape"):
        env.set_state(np.zeros(3))
    with pytest.raises(ValueError, match="max_episode_actions"):
        RopeEnv(max_episode_actions=0)
