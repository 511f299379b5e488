"""The planning study as one function: Table I's one-step trials and the multi-step goals.

`run_study(study, data, runs)` chooses the trials from `study.seed`, runs the model-free
references once (ground truth, random, no-op), then each model's planner; it returns every
per-trial result, for `report` to summarise and write. No flags, files or printing here:
`ropedyn plan` (`ropedyn.commands.plan`) is a thin layer over it, and so can any other
experiment be.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ropedyn.data.format import RopeData
from ropedyn.errors import SettingError
from ropedyn.planning import goals
from ropedyn.planning import trials as table1
from ropedyn.planning.cem import CEMConfig
from ropedyn.planning.closed_loop import ClosedLoop
from ropedyn.planning.oracle import (
    ORACLE_POPULATION,
    OraclePlanner,
    oracle_cem,
    oracle_policy,
    run_oracle_one_step,
)
from ropedyn.planning.planner import RopePlanner
from ropedyn.planning.rope_cost import DEFAULT_COST


@dataclass
class PlanStudy:
    """What to run; every field lands in plan.json's settings."""

    trials: int = 100
    """One-step trials (paper Table I: 100)."""
    split: str = "test"
    seed: int = 0
    horizon: int = 1
    mode: str = "latent"
    cost: str = DEFAULT_COST
    cem: CEMConfig = field(default_factory=CEMConfig)
    closed_loop: bool = True
    random_draws: int = table1.RANDOM_DRAWS
    """Random on-rope actions per one-step trial; the random reference is their mean."""
    goal_steps: tuple[int, ...] = goals.GOAL_STEPS
    goal_trials: int = goals.DEFAULT_GOAL_TRIALS
    max_actions: int = goals.MAX_ACTIONS
    success_m: float = goals.SUCCESS_M
    device: str = "cpu"
    oracle: bool = False
    """Also plan with the simulator as the model (`oracle`): the planning upper bound."""
    oracle_population: int = ORACLE_POPULATION
    """The oracle's CEM samples per iteration (`oracle.oracle_cem`)."""

    def __post_init__(self) -> None:
        """SettingError naming the first bad field (`ropedyn plan` says it of the flag)."""
        for name in ("trials", "horizon", "random_draws", "max_actions"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SettingError(name, f" must be at least 1 (an integer), got {value!r}")
        if self.goal_trials < 0:
            raise SettingError("goal_trials", f" must be >= 0, got {self.goal_trials}")
        steps = list(self.goal_steps)
        if any(k < 1 for k in steps) or len(set(steps)) != len(steps):
            raise SettingError("goal_steps", f" must be distinct integers >= 1, got {steps}")
        if self.oracle and not self.closed_loop:
            raise SettingError(
                "oracle",
                ": the oracle simulates from stored simulator states, so it needs the closed loop",
            )
        try:
            oracle_cem(self.oracle_population, self.cem)
        except ValueError as err:
            text = " " + str(err).removeprefix("population ")
            raise SettingError("oracle_population", text) from None
        if not self.success_m > 0:
            raise SettingError("success_m", f" must be > 0, got {self.success_m}")
        if self.closed_loop and self.goal_trials > 0 and steps and self.max_actions < max(steps):
            raise SettingError(
                "max_actions",
                f" {self.max_actions} is less than the goal distance k = {max(steps)}: even the "
                "true actions could not reach such a goal; allow at least k actions",
            )


@dataclass
class RunResult:
    one_step: table1.OneStep
    goals: dict[int, list[goals.Episode]] = field(default_factory=dict)


@dataclass
class StudyResult:
    study: PlanStudy
    frames: np.ndarray
    goal_frames: dict[int, np.ndarray]
    episode_of: np.ndarray | None = None
    """The episode of every frame of the data (`RopeData.episode_of_frame`): the clusters the
    report's intervals resample; None gives no intervals."""
    runs: dict[str, RunResult] = field(default_factory=dict)
    baselines: table1.Baselines | None = None
    goal_baselines: dict[str, dict[int, list[goals.Episode]]] = field(default_factory=dict)
    """'ground_truth', 'random', 'no_op' -> k -> one episode per trial."""
    oracle: RunResult | None = None
    """The simulator-as-model planner's trials, when the study asks for it."""


def choose_trials(study: PlanStudy, data: RopeData) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The one-step frames and, per goal distance k, the start frames (ValueError if too few)."""
    frames = table1.select_transitions(data, study.split, study.trials, study.seed)
    n_goals = study.goal_trials if study.closed_loop else 0
    starts = {
        k: table1.select_transitions(data, study.split, n_goals, study.seed, k=k)
        for k in (study.goal_steps if n_goals else ())
    }
    return frames, starts


def _goal_seed(study: PlanStudy, kind: int, k: int, i: int) -> int:
    return table1.trial_seed(study.seed, kind, i, k)


def run_references(result: StudyResult, data: RopeData, loop: ClosedLoop, journal=None) -> None:
    """Ground truth, random and no-op on every trial (model-free, so run once for all runs);
    journal: a `journal.Scope` that keeps each finished trial and gives back those it kept."""
    study = result.study
    result.baselines = table1.run_baselines(
        loop, data, result.frames, study.seed, study.random_draws, journal
    )

    def truth(k: int, i: int, s: int):
        return goals.replay_policy(data.actions[s : s + k]), min(k, study.max_actions)

    def random(k: int, i: int, s: int):
        rng = np.random.default_rng(_goal_seed(study, table1.GOAL_RANDOM, k, i))
        return goals.random_policy(rng), study.max_actions

    policies = {
        "ground_truth": truth,
        "random": random,
        "no_op": lambda k, i, s: (None, study.max_actions),
    }
    refs: dict[str, dict[int, list[goals.Episode]]] = {name: {} for name in policies}
    for k, starts in result.goal_frames.items():
        for name in policies:
            refs[name][k] = []
        for i, s in enumerate(starts):
            for name, policy_of in policies.items():

                def episode(k=k, i=i, s=s, policy_of=policy_of) -> goals.Episode:
                    policy, actions = policy_of(k, i, s)
                    return goals.run_episode(loop, data, s, k, policy, actions, study.success_m)

                found = episode() if journal is None else journal.episode(k, i, episode, name)
                refs[name][k].append(found)
    result.goal_baselines = refs


def _goal_episodes(result: StudyResult, data: RopeData, loop, episode_policy, journal) -> dict:
    """k -> the goal episodes of one planner; episode_policy(k, i, start) reseeds it and
    gives its policy; journal: a `journal.Scope` keeping each finished episode, or None."""
    study = result.study
    out: dict[int, list[goals.Episode]] = {}
    for k, starts in result.goal_frames.items():
        out[k] = []
        for i, s in enumerate(starts):

            def episode(k=k, i=i, s=s) -> goals.Episode:
                policy = episode_policy(k, i, s)
                return goals.run_episode(
                    loop, data, s, k, policy, study.max_actions, study.success_m
                )

            out[k].append(episode() if journal is None else journal.episode(k, i, episode))
    return out


def run_model(
    result: StudyResult, data: RopeData, model, loop: ClosedLoop | None, journal=None
) -> RunResult:
    """One model's one-step trials and goal episodes, with a planner seeded from the study.
    journal: a `journal.Scope` that keeps each finished trial and gives back those it kept."""
    study = result.study
    generator = torch.Generator(device=study.device).manual_seed(study.seed)
    planner = RopePlanner(
        model, study.cem, study.horizon, study.mode, generator, study.device, cost=study.cost
    )
    out = RunResult(table1.run_one_step(planner, data, result.frames, study.seed, loop, journal))

    def policy(k: int, i: int, s: int):
        planner.reset(_goal_seed(study, table1.GOAL, k, i))
        return goals.mpc_policy(planner, data.masks[s + k])

    out.goals = _goal_episodes(result, data, loop, policy, journal)
    return out


def run_oracle(result: StudyResult, data: RopeData, loop: ClosedLoop, journal=None) -> RunResult:
    """The oracle on the study's trials: one-step, then every goal episode, seeded as a run;
    journal as `run_model`'s."""
    from ropedyn.sim.rope import RopeSim

    study = result.study
    generator = torch.Generator().manual_seed(study.seed)
    cem = oracle_cem(study.oracle_population, study.cem)
    oracle = OraclePlanner(RopeSim(loop.sim.config), cem, study.horizon, generator)
    one_step = run_oracle_one_step(oracle, data, result.frames, study.seed, loop, journal)
    out = RunResult(one_step)

    def policy(k: int, i: int, s: int):
        oracle.reset(_goal_seed(study, table1.GOAL, k, i))
        return oracle_policy(oracle, loop, data.centrelines[s + k])

    out.goals = _goal_episodes(result, data, loop, policy, journal)
    return out


def run_study(
    study: PlanStudy, data: RopeData, models: dict, progress=None, journals: dict | None = None
) -> StudyResult:
    """Every trial of `study` on `data` for each model in `models` (name -> model, eval mode).

    progress(message) is called before each stage, if given. journals: planner name (a
    model's, "oracle" or "references") -> `journal.Scope`, whose kept trials are taken as
    they are and which keeps each new one, so that a study cut short resumes (`ropedyn plan`).
    """
    journals = journals or {}
    frames, starts = choose_trials(study, data)
    result = StudyResult(study, frames, starts, data.episode_of_frame())
    loop = None
    if study.closed_loop:
        from ropedyn.sim.config import SimConfig
        from ropedyn.sim.rope import RopeSim

        loop = ClosedLoop(RopeSim(SimConfig.from_dict(data.settings["sim"])))
        if progress:
            progress(f"references: ground truth, random, no-op{_kept(journals, 'references')}")
        run_references(result, data, loop, journals.get("references"))
        if study.oracle:
            if progress:
                pop, kept = study.oracle_population, _kept(journals, "oracle")
                progress(f"oracle: the simulator as the model, population {pop}{kept}")
            ticking = _Ticking(journals.get("oracle"), "oracle", _trials(result), progress)
            result.oracle = run_oracle(result, data, loop, ticking)
    for name, model in models.items():
        if progress:
            progress(f"planning with {name}{_kept(journals, name)}")
        ticking = _Ticking(journals.get(name), name, _trials(result), progress)
        result.runs[name] = run_model(result, data, model, loop, ticking)
    return result


def _trials(result: StudyResult) -> int:
    """A planner's trials in the study: one-step trials and goal episodes."""
    return len(result.frames) + sum(len(s) for s in result.goal_frames.values())


class _Ticking:
    """A planner's journal scope (or none) that also says how far the planner has come, at
    most once every `every` seconds and at its last trial: a study can take an hour."""

    def __init__(self, scope, name: str, total: int, progress, every: float = 60.0) -> None:
        self.scope, self.name, self.total, self.progress = scope, name, total, progress
        self.every, self.done = every, 0
        self.start = self.said = time.monotonic()

    def one_step(self, i: int, compute):
        return self._tick(compute() if self.scope is None else self.scope.one_step(i, compute))

    def episode(self, k: int, i: int, compute):
        found = compute() if self.scope is None else self.scope.episode(k, i, compute)
        return self._tick(found)

    def _tick(self, value):
        self.done += 1
        now = time.monotonic()
        if self.progress and (now - self.said >= self.every or self.done == self.total):
            self.said = now
            self.progress(
                f"  {self.name}: {self.done} of {self.total} trials, {now - self.start:.0f} s"
            )
        return value


def _kept(journals: dict, name: str) -> str:
    """ ", N trials kept from before" when that planner's journal holds some, else ""."""
    scope = journals.get(name)
    if scope is None or not scope.kept:
        return ""
    return f" ({scope.kept} trial{'s' * (scope.kept != 1)} kept from an earlier call)"
