"""`ropedyn demo`: the whole pipeline at small sizes, in one folder; a thin layer over
`ropedyn.pipelines.demo.run_demo` (which says what it runs)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ropedyn.commands import options
from ropedyn.errors import CommandError, SettingError
from ropedyn.pipelines.demo import DemoSettings, run_demo, summary_lines


def add_arguments(p: argparse.ArgumentParser) -> None:
    options.add_out(p, "output folder (default: demo-run)", default=Path("demo-run"))
    p.add_argument("--transitions", type=int, default=800, help="training transitions")
    p.add_argument("--test-transitions", type=int, default=200, help="held-out transitions")
    p.add_argument("--epochs", type=int, default=8, help="maximum epochs per training stage")
    p.add_argument("--trials", type=int, default=10, help="planning trials")
    p.add_argument("--workers", type=int, default=2, help="simulation processes")
    options.add_seed(p)
    p.add_argument(
        "--models",
        nargs="+",
        default=list(DemoSettings.models),
        help="models: the shipped weights of these, or with --train trained from scratch "
        "(default: lld global centreline)",
    )
    p.add_argument(
        "--train",
        action="store_true",
        help="simulate a training set and train from scratch at this small size (2-3 "
        "minutes on 2 cores), beside the shipped lld",
    )
    options.add_threads(p)
    options.add_set(p, "the simulator's SimConfig, as sim.FIELD (sim.settle_max_time=0.15)")


def check_args(args: argparse.Namespace) -> DemoSettings:
    """Every flag checked before anything is simulated; returns the demo's settings."""
    settings = DemoSettings(
        transitions=args.transitions,
        test_transitions=args.test_transitions,
        epochs=args.epochs,
        trials=args.trials,
        workers=args.workers,
        seed=args.seed,
        models=tuple(args.models),
        train=args.train,
        threads=args.threads,
        sim=_sim_overrides(args.set),
    )
    try:
        settings.check()
    except SettingError as err:
        raise options.as_flag(err) from None
    options.check_out_folder(args.out)
    return settings


def _sim_overrides(items: list[str]) -> dict:
    values = options.set_values(items)
    bad = sorted(k for k in values if not k.startswith("sim."))
    if bad:
        raise CommandError(f"--set {bad[0]}: demo sets simulator fields, as sim.FIELD")
    return {k[len("sim.") :]: v for k, v in values.items()}


def run(args: argparse.Namespace) -> int:
    settings = check_args(args)
    start = time.time()
    summary = run_demo(settings, args.out, log=lambda line: print(f"\n== {line}", flush=True))
    print(f"\ndemo finished in {time.time() - start:.0f} s; report: {summary['report']}")
    print("\n".join(summary_lines(summary)))
    return 0
