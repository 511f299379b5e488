"""The planning trials of paper Table I, and their closed-loop and multi-step extensions.

One-step trial at frame t: plan from x(t) to the goal x(t+1), then score
- the action score: mean over the four elements of (planned - true)^2 in canonical units
  (x, y px; l m; theta rad). theta enters raw, as the paper's MSE does, so 0.1 rad and
  2 pi - 0.1 rad count as far apart; `action_score_wrapped` uses the wrapped difference
  in [-pi, pi] instead. x and y dominate either way (pixels against metres);
- the state score: pixel MSE (mean over the 2500 pixels) between the model's one-step
  prediction under the planned action and x(t+1); `state_score_sum` is the sum over pixels;
- in closed loop: IoU, Chamfer and centreline error of the simulated result against the goal,
  beside three model-free references from the same state: the true action replayed, the mean
  of `random_draws` random on-rope actions, and doing nothing (x(t) itself against the goal).

Goals k > 1 actions away, in closed loop with replanning, are `goals`.
Trials are chosen and seeded from (seed, trial index) alone, so any run can be repeated.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ropedyn.data.format import RopeData
from ropedyn.data.windows import split_frames
from ropedyn.evaluation.metrics import pixel_mse, pixel_sse
from ropedyn.planning.closed_loop import ClosedLoop, Outcome, compare
from ropedyn.planning.planner import RopePlanner

RANDOM_DRAWS = 10
# Stream tags, so that the seeds of one-step trials, goal trials and random draws never collide.
ONE_STEP, RANDOM, GOAL, GOAL_RANDOM = 1, 2, 3, 4


def trial_seed(seed: int, kind: int, index: int, *more: int) -> int:
    """A 63-bit seed for trial `index` of one kind (and any further keys), from the run's seed."""
    entropy = [seed, kind, index, *more]
    return int(np.random.SeedSequence(entropy).generate_state(2, np.uint64)[0] >> 1)


def candidate_frames(data: RopeData, split: str, k: int = 1) -> np.ndarray:
    """Frames t of `split` whose k transitions t..t+k-1 are valid and in one episode: the
    starts of the split's k-step windows (`ropedyn.data.windows.split_frames`)."""
    return split_frames(data).starts(data, k, split)


def select_transitions(data: RopeData, split: str, n: int, seed: int, k: int = 1) -> np.ndarray:
    """n frames t (sorted) whose k transitions t..t+k-1 are valid, in one episode of `split`.

    Chosen without replacement by a generator seeded with (seed, k). Raises ValueError when
    fewer than n exist.
    """
    candidates = candidate_frames(data, split, k)
    if n > len(candidates):
        what = "valid transitions" if k == 1 else f"runs of {k} consecutive valid transitions"
        raise ValueError(
            f"asked for {n} trials but split {split!r} has only {len(candidates)} {what} "
            f"({split_frames(data).describe(split)}); ask for fewer or use the split 'all'"
        )
    rng = np.random.default_rng([seed, k])
    return np.sort(candidates[rng.choice(len(candidates), size=n, replace=False)])


def action_scores(planned: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw and wrapped-theta action scores of actions N x 4 against the truth N x 4, shape N."""
    d = np.asarray(planned, dtype=np.float64) - np.asarray(truth, dtype=np.float64)
    raw = (d**2).mean(axis=-1)
    d[..., 3] = (d[..., 3] + np.pi) % (2 * np.pi) - np.pi
    return raw, (d**2).mean(axis=-1)


@dataclass
class Baselines:
    """Model-free references for each one-step trial, executed from the trial's state."""

    truth: list[Outcome] = field(default_factory=list)
    random: list[list[Outcome]] = field(default_factory=list)  # `draws` per trial
    no_op: list[dict[str, float]] = field(default_factory=list)  # x(t) against the goal

    def per_trial(self, which: str, metric: str) -> np.ndarray:
        """One value per trial: random is the mean over its draws."""
        if which == "truth":
            return np.array([getattr(o, metric) for o in self.truth])
        if which == "random":
            return np.array([np.mean([getattr(o, metric) for o in d]) for d in self.random])
        if which == "no_op":
            return np.array([s[metric] for s in self.no_op])
        raise ValueError(f"unknown baseline {which!r}")


def run_baselines(
    loop: ClosedLoop,
    data: RopeData,
    frames: np.ndarray,
    seed: int,
    draws: int = RANDOM_DRAWS,
    journal: Any = None,
) -> Baselines:
    """Replay the true action, `draws` random on-rope actions and no action from each frame.
    journal: a `journal.Scope` that keeps each trial's references, and gives back those kept."""
    if draws < 1:
        raise ValueError(f"random draws must be >= 1, got {draws}")
    out = Baselines()
    for i, t in enumerate(frames):
        compute = functools.partial(_references, loop, data, i, t, seed, draws)
        truth, random, no_op = compute() if journal is None else journal.references(i, compute)
        out.truth.append(truth)
        out.random.append(random)
        out.no_op.append(no_op)
    return out


def _references(
    loop: ClosedLoop, data: RopeData, i: int, t: int, seed: int, draws: int
) -> tuple[Outcome, list[Outcome], dict[str, float]]:
    goal_mask, goal_line = data.masks[t + 1], data.centrelines[t + 1]
    state = data.sim_states[t]
    truth = loop.replay(state, data.actions[t : t + 1], goal_mask, goal_line)
    rngs = [np.random.default_rng(trial_seed(seed, RANDOM, i, j)) for j in range(draws)]
    random = [loop.random(state, 1, r, goal_mask, goal_line) for r in rngs]
    return truth, random, compare(data.masks[t], data.centrelines[t], goal_mask, goal_line)


@dataclass
class OneStep:
    """A run's one-step trials: one row per trial, and what the overlay figure draws."""

    rows: list[dict] = field(default_factory=list)
    predictions: list[np.ndarray] = field(default_factory=list)  # 50 x 50 probabilities
    simulated: list[np.ndarray | None] = field(default_factory=list)  # 50 x 50 uint8


def one_step_row(
    i: int,
    t: int,
    action: np.ndarray,
    truth: np.ndarray,
    predicted: Tensor,
    predicted_true: Tensor,
    goal: Tensor,
    plan: Any,
    seconds: float,
) -> dict[str, Any]:
    """trials.csv's row of one-step trial i at frame t: the planned and true actions, Table
    I's action and state scores (the prediction under the planned action and under the true
    one, each 1 x 50 x 50, against the goal) and the plan's cost and search; the simulated
    outcome is added by `add_replay`. Every planner's rows (models and the oracle) are these."""
    raw, wrapped = action_scores(action[None], truth[None])
    return {
        "trial": i,
        "frame": int(t),
        **{f"planned_{n}": float(v) for n, v in zip("xylt", action, strict=True)},
        **{f"true_{n}": float(v) for n, v in zip("xylt", truth, strict=True)},
        "action_score": float(raw[0]),
        "action_score_wrapped": float(wrapped[0]),
        "state_score": float(pixel_mse(predicted, goal)[0]),
        "state_score_sum": float(pixel_sse(predicted, goal)[0]),
        "state_score_true_action": float(pixel_mse(predicted_true, goal)[0]),
        "cost": plan.cost,
        "iterations": plan.iterations,
        "plan_seconds": seconds,
    }


def add_replay(row: dict[str, Any], loop: ClosedLoop, data: RopeData, t: int, action) -> Any:
    """Execute `action` from frame t's simulator state; add its scores to `row` (sim_*) and
    return the simulated mask."""
    result = loop.replay(data.sim_states[t], action, data.masks[t + 1], data.centrelines[t + 1])
    row.update({f"sim_{k}": v for k, v in result.metrics().items()})
    row["sim_valid"] = result.valid
    return result.mask


def run_one_step(
    planner: RopePlanner,
    data: RopeData,
    frames: np.ndarray,
    seed: int,
    loop: ClosedLoop | None = None,
    journal: Any = None,
) -> OneStep:
    """Plan x(t) -> x(t+1) for each frame t; score it, and execute it when `loop` is given.
    journal: a `journal.Scope` that keeps each finished trial, and gives back those it kept."""
    return kept_one_step(
        frames, lambda i, t: _one_step_trial(planner, data, i, t, seed, loop), journal
    )


def kept_one_step(frames: np.ndarray, trial, journal: Any = None) -> OneStep:
    """Every one-step trial of a planner: trial(i, t) -> (row, predicted mask, simulated
    mask or None) for each frame t, or what `journal` kept of trial i."""
    out = OneStep()
    for i, t in enumerate(frames):
        compute = functools.partial(trial, i, t)
        row, prediction, simulated = compute() if journal is None else journal.one_step(i, compute)
        out.rows.append(row)
        out.predictions.append(prediction)
        out.simulated.append(simulated)
    return out


def _one_step_trial(
    planner: RopePlanner, data: RopeData, i: int, t: int, seed: int, loop: ClosedLoop | None
) -> tuple[dict[str, Any], np.ndarray, np.ndarray | None]:
    """One-step trial i at frame t: its row, predicted mask and simulated mask (or None)."""
    dev = planner.device
    current = torch.as_tensor(data.masks[t], device=dev).float()
    goal = torch.as_tensor(data.masks[t + 1], device=dev).float()
    planner.reset(trial_seed(seed, ONE_STEP, i))
    start = time.perf_counter()
    plan = planner.plan(current, goal)
    seconds = time.perf_counter() - start
    action = plan.action.double().cpu().numpy()
    truth = data.actions[t].astype(np.float64)
    x0 = current.reshape(1, 1, 50, 50)
    # One step under the planned and under the true action (for H = 1 the first is
    # plan.predicted_final; for longer horizons that is the prediction after H steps).
    both = torch.stack([plan.action, torch.as_tensor(truth, device=dev).to(plan.action)])
    pred = planner.predict_final(x0, both[:, None])[:, 0]  # shape 2 x 50 x 50
    row = one_step_row(i, t, action, truth, pred[:1], pred[1:], goal, plan, seconds)
    simulated = None if loop is None else add_replay(row, loop, data, t, action)
    return row, pred[0].float().cpu().numpy(), simulated
