"""A gymnasium environment around `RopeSim`: observe a 50x50 mask, act with u = (x, y, l, theta).

Episode logic follows the data collection (docs/design.md, Simulator): an episode starts from a
random smooth rope without loops and ends (`terminated`) when the rope leaves the view, crosses
itself or the simulation goes unstable; it is cut (`truncated`) after `max_episode_actions` actions
(only when it did not also terminate on that step).

Reward: the IoU of the new mask with the goal mask passed as `options["goal_mask"]` to `reset`
(1.0 when both are empty), or 0.0 when no goal was given. The goal lasts until the next reset.

Actions are not clipped: an out-of-range, non-finite or wrongly shaped action raises
`ropedyn.actions.ActionError` (a ValueError) naming the field, as `RopeSim.execute` does.
An action whose grasp point misses the rope is an accepted step that changes nothing
(`info["valid"]` is False, `info["reason"]` is "missed").
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ropedyn.actions import ACTION_HIGH, ACTION_LOW, IMAGE_SIZE
from ropedyn.sim.config import SimConfig
from ropedyn.sim.rope import RopeSim


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two binary masks (50, 50); 1.0 when both are empty."""
    a, b = np.asarray(a) > 0, np.asarray(b) > 0
    union = int((a | b).sum())
    return 1.0 if union == 0 else float((a & b).sum()) / union


class RopeEnv(gym.Env):
    """Pick-and-drag on a simulated rope. Observation: mask (50, 50) uint8 in {0, 1}."""

    metadata = {"render_modes": []}

    def __init__(
        self, config: SimConfig | None = None, max_episode_actions: int | None = None
    ) -> None:
        self.sim = RopeSim(config)
        self.config = self.sim.config
        limit = (
            self.config.max_episode_actions if max_episode_actions is None else max_episode_actions
        )
        if int(limit) < 1:
            raise ValueError(f"max_episode_actions must be >= 1, got {max_episode_actions}")
        self.max_episode_actions = int(limit)
        self.observation_space = gym.spaces.Box(0, 1, (IMAGE_SIZE, IMAGE_SIZE), np.uint8)
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float64)
        self.goal_mask: np.ndarray | None = None
        self._actions_taken = 0

    # ----- gymnasium API -----
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: a random rope from `self.np_random`, or `options["state"]` exactly.

        options: "state" (a simulator state vector from `get_state` or a dataset's sim_states)
        and "goal_mask" (50, 50) for the reward. Unknown keys raise ValueError.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"state", "goal_mask"})
        if unknown:
            raise ValueError(f"unknown reset options: {', '.join(unknown)}")
        goal = options.get("goal_mask")
        if goal is not None:
            goal = np.asarray(goal)
            if goal.shape != (IMAGE_SIZE, IMAGE_SIZE):
                raise ValueError(f"goal_mask must have shape (50, 50), got {goal.shape}")
            goal = (goal > 0).astype(np.uint8)
        self.goal_mask = goal
        if options.get("state") is not None:
            self.sim.set_state(options["state"])
            mask = self.sim.observe()
        else:
            mask = self.sim.reset(self.np_random)
        self._actions_taken = 0
        return mask, {"centreline": self.sim.centreline(), "state": self.sim.get_state()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        result = self.sim.execute(action)  # validates the action, raises ActionError
        self._actions_taken += 1
        mask = self.sim.observe()
        left_view = not self.sim.in_view()
        crossed = self.sim.crossed()
        unstable = result.reason == "unstable"
        terminated = left_view or crossed or unstable
        truncated = not terminated and self._actions_taken >= self.max_episode_actions
        reward = 0.0 if self.goal_mask is None else mask_iou(mask, self.goal_mask)
        info = {
            "valid": result.valid,
            "reason": result.reason,
            "left_view": left_view,
            "crossed": crossed,
            "grasped_body": result.grasped_body,
            "displacement": result.displacement,
            "centreline": self.sim.centreline(),
            "state": self.sim.get_state(),
        }
        return mask, reward, terminated, truncated, info

    # ----- exact state -----
    def get_state(self) -> np.ndarray:
        """The simulator's full integration state, float64 (`RopeSim.get_state`)."""
        return self.sim.get_state()

    def set_state(self, state: np.ndarray) -> np.ndarray:
        """Restore a state exactly (`RopeSim.set_state`) and return its mask."""
        self.sim.set_state(state)
        return self.sim.observe()
