"""The planning upper bound: the same CEM, with the simulator itself as its model.

`OraclePlanner` searches the same action box with the same `CEMOptimizer` and the same grasp
constraint as `RopePlanner`, but scores each candidate by executing it in a private copy of
the simulator, restored to the exact current state, and measuring the mean centreline distance
to the goal's rope (`closed_loop.centreline_distance_m`, metres). Its predictions are therefore
exact; what it still misses is what the search misses. The gap between a model and the oracle
is model error, the gap between the oracle and the goal search error.

Each candidate costs one simulated pick-and-drag, far more than a model's prediction, so the
oracle's population is smaller than the model planners' (`ORACLE_POPULATION`, with half of it
as elites, as in Algorithm 1) and its iterations are capped (`ORACLE_MAX_ITERATIONS`);
`ropedyn plan --oracle-population` changes both.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from ropedyn.actions import ACTION_DIM, ACTION_HIGH, ACTION_LOW
from ropedyn.data.format import RopeData
from ropedyn.planning.cem import CEMConfig, CEMOptimizer
from ropedyn.planning.closed_loop import ClosedLoop, centreline_distance_m
from ropedyn.planning.goals import IDLE
from ropedyn.planning.rope_cost import GraspOnRope
from ropedyn.planning.trials import (
    ONE_STEP,
    OneStep,
    add_replay,
    kept_one_step,
    one_step_row,
    trial_seed,
)

if TYPE_CHECKING:
    from ropedyn.sim.rope import RopeSim

ORACLE_POPULATION = 10
ORACLE_MAX_ITERATIONS = 4


def oracle_cem(population: int = ORACLE_POPULATION, base: CEMConfig | None = None) -> CEMConfig:
    """The oracle's CEM settings: `base`'s, with `population` samples, half of them elites, and
    at most `ORACLE_MAX_ITERATIONS` iterations (fewer if `base` asks for fewer)."""
    base = base or CEMConfig()
    if isinstance(population, bool) or not isinstance(population, int) or population < 2:
        raise ValueError(f"population must be an integer >= 2, got {population!r}")
    iterations = min(base.max_iterations, ORACLE_MAX_ITERATIONS)
    return dataclasses.replace(
        base, population=population, elites=population // 2, max_iterations=iterations
    )


@dataclass
class OraclePlan:
    action: np.ndarray
    """The action to execute now, shape 4 (float64)."""
    sequence: np.ndarray
    """The lowest-cost sequence simulated, shape H x 4."""
    cost: float
    """Its mean centreline distance to the goal (m) after the H simulated actions."""
    final_mask: np.ndarray
    """The mask the simulator produced under `sequence`, 50 x 50 uint8."""
    iterations: int
    converged: bool
    simulated: int
    """Candidates simulated for this plan."""


class OraclePlanner:
    """CEM over pick-and-drag sequences, each candidate executed in the simulator.

    sim: the oracle's own `RopeSim` (its state is overwritten by every candidate), with the
    settings the data was simulated with. cem_config: see `oracle_cem`. horizon: H.
    """

    def __init__(
        self,
        sim: RopeSim,
        cem_config: CEMConfig | None = None,
        horizon: int = 1,
        generator: torch.Generator | None = None,
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        self.sim = sim
        self.config = cem_config or oracle_cem()
        self.horizon = horizon
        self.generator = generator or torch.Generator().manual_seed(0)
        low = torch.tensor(ACTION_LOW, dtype=torch.float32).expand(horizon, ACTION_DIM).clone()
        high = torch.tensor(ACTION_HIGH, dtype=torch.float32).expand(horizon, ACTION_DIM).clone()
        periodic = torch.tensor([False, False, False, True])
        self.optimizer = CEMOptimizer(self.config, low, high, self.generator, "cpu", periodic)

    def reset(self, seed: int | None = None) -> None:
        self.optimizer.reset()
        if seed is not None:
            self.generator.manual_seed(int(seed))

    def simulate(self, state: np.ndarray, sequence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The centreline and mask after executing `sequence` (H x 4) from `state`."""
        self.sim.set_state(state)
        for u in np.asarray(sequence, dtype=np.float64).reshape(-1, ACTION_DIM):
            self.sim.execute(u)
        return self.sim.centreline(), self.sim.observe()

    def plan(
        self, state: np.ndarray, current_mask: np.ndarray, goal_centreline: np.ndarray
    ) -> OraclePlan:
        """The sequence whose simulated outcome from `state` comes closest to the goal's rope.

        current_mask: the observed mask at `state` (the grasp constraint's rope pixels).
        """
        simulated = 0

        def cost(candidates: Tensor) -> Tensor:
            nonlocal simulated
            out = torch.empty(len(candidates), dtype=torch.float64)
            for i, sequence in enumerate(candidates.double().numpy()):
                line, _ = self.simulate(state, sequence)
                out[i] = centreline_distance_m(line, goal_centreline)
            simulated += len(candidates)
            return out

        mask = torch.as_tensor(np.asarray(current_mask), dtype=torch.float32)
        result = self.optimizer.optimize(cost, None, None, GraspOnRope(mask))
        sequence = result.best.double().numpy()
        _, final = self.simulate(state, sequence)
        return OraclePlan(
            action=sequence[0].copy(),
            sequence=sequence,
            cost=float(result.best_cost),
            final_mask=final.astype(np.uint8),
            iterations=result.iterations,
            converged=result.converged,
            simulated=simulated,
        )


def oracle_policy(oracle: OraclePlanner, loop: ClosedLoop, goal_centreline: np.ndarray):
    """A goal episode's policy: plan from the executing simulator's exact state (read, never
    changed: the oracle simulates in its own copy) and return the first action."""

    def policy(mask: np.ndarray, _j: int) -> np.ndarray:
        if not mask.any():  # the rope left the view: nothing to grasp
            return IDLE.copy()
        return oracle.plan(loop.sim.get_state(), mask, goal_centreline).action

    return policy


def run_oracle_one_step(
    oracle: OraclePlanner,
    data: RopeData,
    frames: np.ndarray,
    seed: int,
    loop: ClosedLoop,
    journal: Any = None,
) -> OneStep:
    """`trials.run_one_step` for the oracle: the same rows, with the oracle's exact prediction
    (the simulated mask) in place of a model's; journal as there."""
    return kept_one_step(
        frames, lambda i, t: _oracle_trial(oracle, data, i, t, seed, loop), journal
    )


def _oracle_trial(
    oracle: OraclePlanner, data: RopeData, i: int, t: int, seed: int, loop: ClosedLoop
) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    goal = torch.as_tensor(data.masks[t + 1]).float()
    oracle.reset(trial_seed(seed, ONE_STEP, i))
    start = time.perf_counter()
    plan = oracle.plan(data.sim_states[t], data.masks[t], data.centrelines[t + 1])
    seconds = time.perf_counter() - start
    truth = data.actions[t].astype(np.float64)
    predicted = torch.as_tensor(plan.final_mask).float()[None]
    _, truth_mask = oracle.simulate(data.sim_states[t], truth[None])
    truth_pred = torch.as_tensor(truth_mask).float()[None]
    row = one_step_row(i, t, plan.action, truth, predicted, truth_pred, goal, plan, seconds)
    row["simulated"] = plan.simulated
    simulated = add_replay(row, loop, data, t, plan.action)
    return row, plan.final_mask.astype(np.float32), simulated
