"""`ropedyn simulate`: collect pick-and-drag episodes into one HDF5 dataset, resumably
(`ropedyn.sim.collect`), with local worker processes or, with --ray, on a Ray cluster
(docs/scale-out.md)."""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

from ropedyn.commands import options
from ropedyn.errors import CommandError
from ropedyn.sim.config import SimConfig


def add_arguments(p: argparse.ArgumentParser) -> None:
    options.add_out(p, "dataset file to write (.h5)")
    p.add_argument("--transitions", type=int, default=1000, help="transitions to collect")
    options.add_seed(p)
    p.add_argument(
        "--workers",
        type=int,
        default=max(1, min(os.cpu_count() or 1, 8)),
        help="simulation processes (default: the CPU count, at most 8)",
    )
    options.add_ray(p, "simulate the episodes")
    p.add_argument(
        "--max-episode-actions",
        type=int,
        default=None,
        help=f"actions per episode before a reset (default {SimConfig.max_episode_actions})",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    options.add_set(p, "the simulator's SimConfig (n_segments=30, p_off_rope=0.2; 'sim.' optional)")


def run(args: argparse.Namespace) -> int:
    from ropedyn.sim.collect import EpisodeFailed, collect

    out: Path = args.out
    options.check_outside_package(out)
    if out.is_dir():
        raise CommandError(f"--out {out} is a folder; give the dataset file to write")
    if out.exists() and not args.overwrite:
        raise CommandError(f"{out} already exists; pass --overwrite to replace it")
    if args.transitions < 1:
        raise CommandError(f"--transitions must be >= 1, got {args.transitions}")
    options.check_workers(args.workers, args.ray)
    overrides = {}
    if args.max_episode_actions is not None:
        overrides["max_episode_actions"] = args.max_episode_actions
    overrides.update(options.set_values(args.set, prefix="sim."))
    defaults = dataclasses.asdict(SimConfig())
    config = SimConfig.from_dict({**defaults, **overrides})  # ValueError names a bad field
    options.check_ray(args.ray)  # before anything is simulated or written
    try:
        collect(
            out,
            args.transitions,
            args.seed,
            args.workers,
            config,
            progress=not args.no_progress,
            ray_address=args.ray,
        )
    except EpisodeFailed as err:
        raise CommandError(str(err)) from err
    except ConnectionError as err:  # ray.init: no cluster at that address
        if args.ray is None:
            raise
        raise CommandError(f"cannot reach the Ray cluster at {args.ray}: {err}") from err
    print(f"wrote {out}")
    return 0
