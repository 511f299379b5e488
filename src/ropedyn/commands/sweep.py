"""`ropedyn sweep`: train (and evaluate) every combination of a grid of config values, one
after another, in local processes, or as Ray tasks (`ropedyn.distributed.sweep`).

    ropedyn sweep --data train.h5 --test test.h5 --out sweeps/p --preset default \
        --grid model_config.latent_state=20,80 --grid train.seed=0,1 --workers 2

Rerunning the same command resumes: finished runs are kept, interrupted ones continue.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ropedyn.commands import options
from ropedyn.config import PRESET_NAMES, preset_for
from ropedyn.errors import CommandError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="training data file (.h5)")
    p.add_argument("--test", help="held-out data file: evaluate every run beside copy")
    options.add_out(p, "sweep folder: one run folder per grid point, sweep.json, sweep.md")
    p.add_argument("--model", default="lld", help="model of every run unless the grid varies it")
    p.add_argument(
        "--preset", default="default", choices=PRESET_NAMES, help="config preset of every run"
    )
    p.add_argument(
        "--grid",
        action="append",
        required=True,
        metavar="KEY=V1,V2",
        help="a config key and its values (repeatable; every combination is a run): "
        "comma-separated, or a JSON list such as [[8,16],[16,32]]",
    )
    options.add_set(p, "every run's config (section.field=value)")
    p.add_argument("--workers", type=int, default=1, help="runs at a time (default 1)")
    options.add_ray(p, "run the jobs")


def parse_grid(items: list[str]) -> dict[str, list[Any]]:
    """['train.seed=0,1', 'model=["lld","global"]'] -> {'train.seed': [0, 1], 'model': [...]}."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or not raw:
            raise CommandError(f"--grid {item!r}: expected KEY=V1,V2, e.g. train.seed=0,1")
        if key in grid:
            raise CommandError(f"--grid {key} is given twice")
        values = options.parse_value(raw)
        if not isinstance(values, list):
            values = [options.parse_value(v.strip()) for v in raw.split(",")]
        grid[key] = values
    return grid


def run(args: argparse.Namespace) -> int:
    from ropedyn.distributed.sweep import grid_jobs, run_sweep

    options.check_out_folder(args.out)
    options.check_ray(args.ray)
    options.check_workers(args.workers, args.ray)
    for flag in ("data", "test"):
        path = getattr(args, flag)
        if path is not None and not Path(path).is_file():
            raise CommandError(f"--{flag} {path}: no such data file")
    grid = parse_grid(args.grid)
    overrides = {"model": args.model, "train.progress": False, **options.set_values(args.set)}
    try:
        base = preset_for(args.preset, args.model).with_overrides(overrides)
        jobs = grid_jobs(base, grid, args.data, args.out, args.test)
    except ValueError as err:
        raise CommandError(f"--grid/--set: {err}") from None
    print(f"sweep: {len(jobs)} runs -> {args.out}", flush=True)
    run_sweep(jobs, args.out, grid, args.workers, args.ray, log=lambda m: print(m, flush=True))
    print((args.out / "sweep.md").read_text())
    return 0
