"""`ropedyn plan`: the planning study of trained runs (paper Table I, and multi-step goals).

    ropedyn plan --runs runs/lld runs/e2c --data rope.h5 --trials 100 --out results/plan
    ropedyn plan --runs runs/lld --oracle --data rope.h5 --out results/plan   # + upper bound

Parses and checks the flags, loads the runs, and hands over to `protocol.run_study`; `report`
writes OUT/plan.json (docs/planning.md), OUT/trials.csv, OUT/overlay.png and, with goals,
OUT/episode.png and OUT/success.png.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch

from ropedyn.commands import options
from ropedyn.errors import CommandError, SettingError
from ropedyn.models.base import MODES
from ropedyn.planning import goals
from ropedyn.planning.cem import CEMConfig
from ropedyn.planning.journal import FOLDER, Journal
from ropedyn.planning.oracle import ORACLE_MAX_ITERATIONS, ORACLE_POPULATION
from ropedyn.planning.rope_cost import COSTS, DEFAULT_COST
from ropedyn.planning.trials import RANDOM_DRAWS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    options.add_runs(
        parser,
        required=False,
        help="trained run folders, in the order to report them (none: only the references, "
        "with --oracle)",
    )
    add("--data", required=True, help="HDF5 dataset the trials come from")
    options.add_out(parser, "output folder")
    add("--trials", type=int, default=100, help="one-step trials (paper: 100)")
    add("--split", choices=("test", "all"), default="test", help="episodes to draw trials from")
    options.add_seed(parser, help="the one seed: trial choice, CEM, random actions")
    add("--horizon", type=int, default=1, help="CEM horizon H, actions per plan (paper: 1)")
    add("--mode", choices=MODES, default="latent", help="multi-step prediction")
    add("--cost", choices=COSTS, default=DEFAULT_COST, help="planning cost (docs/planning.md)")
    add(
        "--closed-loop",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="execute plans in the simulator (default: when the data has simulator states)",
    )
    add(
        "--random-draws",
        type=int,
        default=RANDOM_DRAWS,
        help=f"random on-rope actions per one-step trial (default {RANDOM_DRAWS})",
    )
    add(
        "--goal-steps",
        type=int,
        nargs="*",
        default=list(goals.GOAL_STEPS),
        metavar="K",
        help="goal distances in true actions, planned in closed loop with replanning "
        "(default: 3 5; none: no goal trials)",
    )
    add(
        "--goal-trials",
        type=int,
        help=f"trials per goal distance (default {goals.DEFAULT_GOAL_TRIALS}, or as many as "
        "the split has)",
    )
    add("--max-actions", type=int, default=goals.MAX_ACTIONS, help="actions per goal episode")
    add(
        "--success-m",
        type=float,
        default=goals.SUCCESS_M,
        help="success: mean centreline distance to the goal at most this, in m",
    )
    options.add_checkpoint(parser, "--which")  # --which: its older spelling
    options.add_device(parser)
    # A population of 100 small masks gains little from a second thread, and beside a busy
    # process two threads make every prediction far slower (docs/reliability.md, "Threads on a
    # busy machine"), which `auto` avoids.
    options.add_threads(parser)
    defaults = CEMConfig()
    add("--population", type=int, default=defaults.population, help="CEM samples N")
    add("--elites", type=int, default=defaults.elites, help="CEM elites K")
    add(
        "--max-iterations",
        type=int,
        default=defaults.max_iterations,
        help="CEM iteration cap (the KL stop usually ends a plan sooner)",
    )
    add("--kl-threshold", type=float, default=defaults.kl_threshold, help="CEM KL stop (nats)")
    add(
        "--oracle",
        action="store_true",
        help="also plan with the simulator as the model, each candidate simulated from the "
        "exact state: the planning upper bound, baselines.oracle (needs simulator states)",
    )
    add(
        "--oracle-population",
        type=int,
        default=ORACLE_POPULATION,
        help=f"the oracle's CEM samples per iteration, half of them elites, at most "
        f"{ORACLE_MAX_ITERATIONS} iterations (each sample is one simulated drag)",
    )
    options.add_set(
        parser, "the CEM's CEMConfig, as cem.field (cem.alpha=0.1, cem.max_resamples=5)"
    )


def run(args: argparse.Namespace) -> int:
    from ropedyn.results import ResultSet

    names = _check_args(args)
    out = Path(args.out)
    options.check_out_folder(out)
    with ResultSet(out, "plan") as results:  # one writer; the set published at the end
        code = _plan(args, names, out, results.staging)
    # published: the trials kept for a rerun of a call cut short have served
    Journal(out / FOLDER).remove()
    return code


def _journals(out: Path, study, data_path: str, runs: dict[str, str], which: str) -> dict:
    """Planner name -> its journal scope, keyed by everything its trials depend on."""
    from ropedyn.planning.journal import study_scopes
    from ropedyn.training.run import data_fingerprint

    sha = data_fingerprint(data_path)["data_sha256"]
    return study_scopes(Journal(out / FOLDER), study, sha, runs, which)


def _plan(args: argparse.Namespace, names: list[str], out: Path, staging: Path) -> int:
    from ropedyn.data.format import load_dataset
    from ropedyn.planning import report
    from ropedyn.planning.protocol import run_study
    from ropedyn.training.run import load_run, resolve_device

    options.set_threads(args.threads)
    device = resolve_device(args.device)
    data = load_dataset(args.data)
    study = _study(args, data, device)
    models, configs = {}, {}
    for name, run_dir in zip(names, args.runs, strict=True):
        models[name], configs[name] = load_run(run_dir, args.checkpoint, device)
    run_dirs = dict(zip(names, args.runs, strict=True))
    journals = _journals(out, study, args.data, run_dirs, args.checkpoint)
    try:
        result = run_study(study, data, models, lambda m: print(m, flush=True), journals)
    except ValueError as exc:  # too few trials in the split
        raise CommandError(str(exc)) from exc
    plan = report.build_report(result, data, args.data, run_dirs, configs, args.checkpoint)
    written = report.write_outputs(staging, result, data, plan)
    print(report.format_tables(plan))
    written = [out / Path(f).relative_to(staging) for f in written]
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _check_args(args: argparse.Namespace) -> list[str]:
    from ropedyn.planning.protocol import PlanStudy

    try:  # the study's own checks, before any file is read (goal trials: their default later)
        PlanStudy(
            trials=args.trials,
            horizon=args.horizon,
            random_draws=args.random_draws,
            max_actions=args.max_actions,
            goal_steps=tuple(args.goal_steps),
            goal_trials=0 if args.goal_trials is None else args.goal_trials,
            success_m=args.success_m,
            oracle=args.oracle,
            oracle_population=args.oracle_population,
        )
    except SettingError as err:
        raise options.as_flag(err) from None
    if not args.runs and not args.oracle:
        raise CommandError("nothing to plan with: give --runs, or --oracle for the upper bound")
    options.check_threads(args.threads)
    for run_dir in args.runs:
        options.check_run(run_dir, args.checkpoint)
    names = args.names or [Path(r).name for r in args.runs]
    if len(names) != len(args.runs):
        raise CommandError(f"--names gives {len(names)} names for {len(args.runs)} runs")
    if len(set(names)) != len(names):
        raise CommandError(f"run names must be distinct, got {names}; pass --names")
    return names


def _study(args: argparse.Namespace, data, device: torch.device):
    from ropedyn.planning.protocol import PlanStudy
    from ropedyn.planning.trials import candidate_frames

    try:
        named = {
            "population": args.population,
            "elites": args.elites,
            "max_iterations": args.max_iterations,
            "kl_threshold": args.kl_threshold,
        }
        sets = options.set_values(args.set)
        bad = sorted(k for k in sets if not k.startswith("cem."))
        if bad:
            raise CommandError(f"--set {', '.join(bad)}: plan sets CEMConfig fields, as cem.FIELD")
        sets = {k[len("cem.") :]: v for k, v in sets.items()}
        known = {f.name for f in dataclasses.fields(CEMConfig)}
        unknown = sorted(set(sets) - known)
        if unknown:
            raise CommandError(
                f"--set cem.{unknown[0]}: CEMConfig has no such field ({', '.join(sorted(known))})"
            )
        cem = CEMConfig(**{**named, **sets})
    except ValueError as exc:
        raise CommandError(str(exc)) from exc
    closed = _closed_loop_wanted(args, data)
    if args.oracle and not closed:
        raise CommandError(
            "--oracle simulates every candidate from the trial's stored simulator state, so "
            "it needs the closed loop (a file simulated by ropedyn, without --no-closed-loop)"
        )
    goal_trials = args.goal_trials
    if goal_trials is None:  # the default, capped by what the split holds for the longest k
        longest = max(args.goal_steps, default=1)
        available = len(candidate_frames(data, args.split, longest))
        goal_trials = min(goals.DEFAULT_GOAL_TRIALS, available)
        if closed and args.goal_steps and available == 0:
            raise CommandError(
                f"--goal-steps {longest}: split {args.split!r} has no run of {longest} consecutive "
                "valid transitions to take a goal from; ask for a smaller k (or --goal-steps "
                "with no value for none)"
            )
        if closed and args.goal_steps and goal_trials < goals.DEFAULT_GOAL_TRIALS:
            print(
                f"note: {goal_trials} goal trials per k, not {goals.DEFAULT_GOAL_TRIALS}: split "
                f"{args.split!r} holds only {available} runs of {longest} valid transitions"
            )
    return PlanStudy(
        trials=args.trials,
        split=args.split,
        seed=args.seed,
        horizon=args.horizon,
        mode=args.mode,
        cost=args.cost,
        cem=cem,
        closed_loop=closed,
        random_draws=args.random_draws,
        goal_steps=tuple(args.goal_steps),
        goal_trials=goal_trials,
        max_actions=args.max_actions,
        success_m=args.success_m,
        device=str(device),
        oracle=args.oracle,
        oracle_population=args.oracle_population,
    )


def _closed_loop_wanted(args, data) -> bool:
    missing = [
        what
        for what, ok in (
            ("sim_states", data.sim_states is not None),
            ("centrelines", data.centrelines is not None),
            ("settings['sim']", "sim" in data.settings),
        )
        if not ok
    ]
    if args.closed_loop and missing:
        raise CommandError(
            f"{args.data} has no {', '.join(missing)} (not simulated by ropedyn?), so the "
            "closed loop cannot restore the trials' simulator states; pass --no-closed-loop"
        )
    if args.closed_loop is None and missing:
        print(f"note: {args.data} has no {', '.join(missing)}; running without the simulator")
    return not missing if args.closed_loop is None else bool(args.closed_loop)
