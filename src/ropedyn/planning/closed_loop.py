"""Executing actions in the simulator from the exact state a goal came from.

Why: docs/design.md, Planner.

The honest test of a planner: restore x(t)'s simulator state, execute the planned action,
observe, and compare the resulting rope with the goal, beside the ground-truth action (replayed
from the same state, which reproduces the goal) and a random on-rope action. The rope shape
error compares simulated centrelines directly (`centreline_distance_m`); the evaluation
package's `centreline_error_m` instead recovers a centreline from predicted masks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from ropedyn.evaluation.metrics import chamfer_px, iou
from ropedyn.sim.episodes import sample_action
from ropedyn.sim.rope import RopeSim


def centreline_distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance (m) between corresponding vertices of two centrelines, each V x 3.

    A rope has no preferred end, so the vertex order of `b` is tried both ways and the smaller
    mean is returned (as the Contrastive Forward Model's bead position error does).
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"centrelines must both have shape V x 3, got {a.shape} and {b.shape}")
    forward = np.linalg.norm(a - b, axis=1).mean()
    backward = np.linalg.norm(a - b[::-1], axis=1).mean()
    return float(min(forward, backward))


@dataclass
class Outcome:
    """The rope after executing one or more actions, compared with a goal."""

    mask: np.ndarray  # 50 x 50 uint8, the observed mask
    iou: float
    chamfer_px: float
    centreline_m: float
    valid: bool  # every executed action grasped the rope and was followed
    actions: np.ndarray  # k x 4, the actions executed

    def metrics(self) -> dict[str, float]:
        return {"iou": self.iou, "chamfer_px": self.chamfer_px, "centreline_m": self.centreline_m}


def compare(
    mask: np.ndarray, centreline: np.ndarray, goal_mask: np.ndarray, goal_centreline: np.ndarray
) -> dict[str, float]:
    """IoU, Chamfer (px) and centreline error (m) of an observed rope against the goal."""
    m = torch.as_tensor(np.asarray(mask), dtype=torch.float32)
    g = torch.as_tensor(np.asarray(goal_mask), dtype=torch.float32)
    return {
        "iou": float(iou(m, g)[0]),
        "chamfer_px": float(chamfer_px(m, g)[0]),
        "centreline_m": centreline_distance_m(centreline, goal_centreline),
    }


class ClosedLoop:
    """Runs action policies in a `RopeSim` from stored simulator states.

    A policy maps the observed mask (50 x 50 uint8) and the step index to one action (4,).
    Every run starts with `set_state`, so runs are independent of each other and of order.
    """

    def __init__(self, sim: RopeSim) -> None:
        self.sim = sim

    def run(
        self,
        state: np.ndarray,
        policy: Callable[[np.ndarray, int], np.ndarray],
        steps: int,
        goal_mask: np.ndarray,
        goal_centreline: np.ndarray,
    ) -> Outcome:
        """Restore `state`, then `steps` times: observe, act, execute; compare with the goal."""
        self.sim.set_state(state)
        mask, valid, executed = self.sim.observe(), True, []
        for k in range(steps):
            u = np.asarray(policy(mask, k), dtype=np.float64).reshape(4)
            result = self.sim.execute(u)
            valid = valid and result.valid
            executed.append(u)
            mask = self.sim.observe()
        scores = compare(mask, self.sim.centreline(), goal_mask, goal_centreline)
        return Outcome(mask.astype(np.uint8), valid=valid, actions=np.stack(executed), **scores)

    def replay(self, state, actions, goal_mask, goal_centreline) -> Outcome:
        """Execute fixed actions (k x 4), e.g. the ground truth, from `state`."""
        actions = np.asarray(actions, dtype=np.float64).reshape(-1, 4)
        return self.run(state, lambda _m, k: actions[k], len(actions), goal_mask, goal_centreline)

    def random(self, state, steps, rng: np.random.Generator, goal_mask, goal_centreline) -> Outcome:
        """`steps` random actions, each grasping a random rope pixel of the observed mask."""
        return self.run(
            state,
            lambda mask, _k: sample_action(rng, mask, p_off_rope=0.0),
            steps,
            goal_mask,
            goal_centreline,
        )


def normalised_scores(planned, zero, truth, eps: float = 1e-9) -> dict[str, float]:
    """Per-trial (planned - zero) / (truth - zero) on IoU, averaged.

    zero: the reference that scores 0, e.g. the mean of random actions or doing nothing; 1
    means as good as the ground-truth action. Trials whose denominator is below eps in
    magnitude (the reference did as well as the truth) are left out of the average and counted
    in `skipped` (mean and std are None when all are). `of_means` is the same ratio of the
    three means, which no single trial can dominate.
    """
    p, r, t = (np.asarray(v, dtype=np.float64) for v in (planned, zero, truth))
    den = t - r
    ok = np.abs(den) >= eps
    per_trial = (p[ok] - r[ok]) / den[ok]
    den_mean = t.mean() - r.mean()
    return {
        "mean": float(per_trial.mean()) if ok.any() else None,
        "std": float(per_trial.std()) if ok.any() else None,
        "n": int(ok.sum()),
        "skipped": int((~ok).sum()),
        "of_means": float((p.mean() - r.mean()) / den_mean) if abs(den_mean) >= eps else None,
    }
