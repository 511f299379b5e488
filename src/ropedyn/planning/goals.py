"""Multi-step goals in closed loop: model-predictive control towards x(s + k) in the simulator.

A goal trial starts at frame s of a simulated file and aims at the rope of frame s + k, which
the k true actions u(s..s+k-1) produced. A policy observes the mask, acts, the simulator
executes, and so on, up to `max_actions` actions; the episode stops as soon as the rope is
within `success_m` of the goal: the mean distance between corresponding centreline vertices,
taking the better of the two rope directions (`closed_loop.centreline_distance_m`), 2 cm by
default. The stop uses the simulator's centreline, which a real robot would not see; it is
how the success-rate curves of the peers are measured (success within n actions), and it
does not change whether or when an episode first succeeds.

The same protocol runs the model-free references: `truth` replays the k true actions (it
reaches the goal after k actions up to the simulator's reproducibility), `random` draws on-rope
actions, and `no_op` executes nothing (its success is the start's own distance to the goal).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from ropedyn.data.format import RopeData
from ropedyn.evaluation.metrics import summarise
from ropedyn.planning.closed_loop import ClosedLoop, compare
from ropedyn.sim.episodes import sample_action

SUCCESS_M = 0.02
GOAL_STEPS = (3, 5)
MAX_ACTIONS = 10
DEFAULT_GOAL_TRIALS = 20
Policy = Callable[[np.ndarray, int], np.ndarray]


@dataclass
class Episode:
    """One goal trial of one policy: what was done and how close the rope came, per action."""

    frame: int
    k: int
    start: dict[str, float]  # iou, chamfer_px, centreline_m of x(s) against the goal
    actions: list[np.ndarray] = field(default_factory=list)  # each (4,), as executed
    masks: list[np.ndarray] = field(default_factory=list)  # observed after each action
    scores: list[dict[str, float]] = field(default_factory=list)  # after each action
    valid: list[bool] = field(default_factory=list)  # the simulator followed the action
    success_at: int | None = None  # actions taken when the goal was first reached (0: at start)

    @property
    def actions_taken(self) -> int:
        return len(self.actions)

    @property
    def final(self) -> dict[str, float]:
        """The scores when the episode ended (the start's when no action was taken)."""
        return self.scores[-1] if self.scores else self.start


def run_episode(
    loop: ClosedLoop,
    data: RopeData,
    frame: int,
    k: int,
    policy: Policy | None,
    max_actions: int,
    success_m: float = SUCCESS_M,
) -> Episode:
    """Restore frame's simulator state and let `policy` act towards frame + k's rope.

    policy(observed mask 50 x 50 uint8, action index) -> action (4,); None is the no-op (no
    action at all). Stops at the first action after which the centreline error is at most
    success_m, or after max_actions.
    """
    goal_mask, goal_line = data.masks[frame + k], data.centrelines[frame + k]
    start = compare(data.masks[frame], data.centrelines[frame], goal_mask, goal_line)
    episode = Episode(int(frame), int(k), start)
    if start["centreline_m"] <= success_m:
        episode.success_at = 0
        return episode
    if policy is None:
        return episode
    sim = loop.sim
    sim.set_state(data.sim_states[frame])
    mask = sim.observe()
    for j in range(max_actions):
        u = np.asarray(policy(mask, j), dtype=np.float64).reshape(4)
        result = sim.execute(u)
        mask = sim.observe()
        scores = compare(mask, sim.centreline(), goal_mask, goal_line)
        episode.actions.append(u)
        episode.masks.append(mask.astype(np.uint8))
        episode.scores.append(scores)
        episode.valid.append(bool(result.valid))
        if scores["centreline_m"] <= success_m:
            episode.success_at = j + 1
            break
    return episode


def replay_policy(actions: np.ndarray) -> Policy:
    """The true actions, one per step (the episode's max_actions must not exceed their count)."""
    actions = np.asarray(actions, dtype=np.float64).reshape(-1, 4)
    return lambda _mask, j: actions[j]


def random_policy(rng: np.random.Generator) -> Policy:
    """A uniform action grasping a uniformly drawn rope pixel of the observed mask."""

    def policy(mask: np.ndarray, _j: int) -> np.ndarray:
        if not mask.any():
            return IDLE.copy()
        return sample_action(rng, mask, p_off_rope=0.0)

    return policy


# Executed when the rope has left the view: nothing can be grasped, and a miss moves nothing.
IDLE = np.array([0.5, 0.5, 0.01, 0.0])


def mpc_policy(planner, goal_mask: np.ndarray) -> Policy:
    """Model-predictive control: plan afresh from every observed mask, execute the first action.

    planner: a `RopePlanner`; its horizon H is the length of every planned sequence.
    """
    goal = torch.as_tensor(np.asarray(goal_mask), device=planner.device).float()

    def policy(mask: np.ndarray, _j: int) -> np.ndarray:
        if not mask.any():
            return IDLE.copy()
        current = torch.as_tensor(mask, device=planner.device).float()
        return planner.plan(current, goal).action.double().cpu().numpy()

    return policy


def summarise_episodes(episodes: list[Episode], max_actions: int) -> dict:
    """plan.json's entry for one goal distance k (docs/planning.md).

    success_curve[j]: the fraction of trials that reached the goal within j + 1 actions. iou,
    chamfer_px and centreline_m are those when each episode ended (at success, or after its
    last action); actions_taken counts the actions executed.
    """
    if not episodes:
        raise ValueError("summarise_episodes needs at least one episode")
    reached = np.array(
        [np.inf if e.success_at is None else e.success_at for e in episodes], dtype=np.float64
    )
    curve = [float(np.mean(reached <= j)) for j in range(1, max_actions + 1)]
    final = {m: [e.final[m] for e in episodes] for m in ("iou", "chamfer_px", "centreline_m")}
    valid = [v for e in episodes for v in e.valid]
    return {
        "trials": len(episodes),
        "max_actions": int(max_actions),
        "success_rate": float(np.mean(np.isfinite(reached))),
        "success_curve": curve,
        **{m: summarise(torch.tensor(v)) for m, v in final.items()},
        "actions_taken": summarise(torch.tensor([float(e.actions_taken) for e in episodes])),
        "valid_fraction": float(np.mean(valid)) if valid else None,
    }
