"""`ropedyn reproduce`: simulate, train every compared model and the ablations, evaluate,
plan and write DIR/report.md; a thin layer over `ropedyn.pipelines.reproduce` (which says
what each stage does). Rerunning the same command resumes where it stopped."""

from __future__ import annotations

import argparse
import time

from ropedyn.commands import options
from ropedyn.pipelines.reproduce import run_reproduce
from ropedyn.pipelines.scales import SCALES


def add_arguments(p: argparse.ArgumentParser) -> None:
    options.add_out(p, "output folder (data, runs, evaluate, plan, report.md)")
    p.add_argument(
        "--scale",
        choices=tuple(SCALES),
        default="small",
        help="small: 2,000 transitions, about 40 minutes on 2 cores; full: 20,000, the README's "
        "results (hours); tiny: seconds, for tests (default: small)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="simulation processes and training jobs at a time, one thread each (default 2)",
    )
    options.add_ray(p, "run the simulation and the training jobs")
    p.add_argument(
        "--partial",
        action="store_true",
        help="train nothing: evaluate, plan and report the runs finished so far (safe while "
        "another reproduce trains in the same folder)",
    )
    options.add_threads(p)


def run(args: argparse.Namespace) -> int:
    options.check_out_folder(args.out)
    options.check_ray(args.ray)
    options.check_workers(args.workers, args.ray)
    options.check_threads(args.threads)
    start = time.time()
    run_reproduce(
        SCALES[args.scale],
        args.out,
        args.workers,
        args.ray,
        log=_print,
        partial=args.partial,
        threads=args.threads,
    )
    print(
        f"\nreproduce finished in {(time.time() - start) / 60:.1f} min; report: "
        f"{args.out / 'report.md'}"
    )
    return 0


def _print(line: str) -> None:
    print(line, flush=True)
