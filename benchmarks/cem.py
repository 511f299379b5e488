"""The CEM optimiser's own time per converged plan, with a cost that costs nothing.

    python benchmarks/cem.py [--reps 30] [--threads 1]

A plan's time is its model calls plus the optimiser's arithmetic (sampling, wrapping the
angle, the elites' fit and the KL stop); this measures the second alone: `CEMOptimizer` with
the planner's defaults (N = 100, K = 50, H = 1, the action box, theta periodic) minimising a
quadratic distance to a fixed action, from a uniform start, until the KL stop. It is the floor
under any model's plan time at these settings. Results go to benchmarks/results/cem.json with
the machine they were measured on.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from machine import machine_info, record  # benchmarks/machine.py, beside this script
from ropedyn.actions import ACTION_HIGH, ACTION_LOW
from ropedyn.planning.cem import CEMConfig, CEMOptimizer

RESULTS = Path(__file__).parent / "results" / "cem.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=30, help="timed plans")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    low = torch.tensor(ACTION_LOW, dtype=torch.float32)[None]  # H x 4, H = 1
    high = torch.tensor(ACTION_HIGH, dtype=torch.float32)[None]
    target = low + 0.3 * (high - low)
    config = CEMConfig()
    periodic = torch.tensor([False, False, False, True])

    def cost(candidates: torch.Tensor) -> torch.Tensor:
        return ((candidates - target) / (high - low)).pow(2).sum(dim=(1, 2))

    seconds, iterations = [], []
    for rep in range(-2, args.reps):  # two warm-up plans
        optimizer = CEMOptimizer(
            config, low, high, torch.Generator().manual_seed(rep), "cpu", periodic
        )
        start = time.perf_counter()
        result = optimizer.optimize(cost)
        if rep >= 0:
            seconds.append(time.perf_counter() - start)
            iterations.append(result.iterations)
    report = {
        "cem": {"population": config.population, "elites": config.elites, "horizon": 1},
        "kl_threshold": config.kl_threshold,
        "reps": args.reps,
        "median_s": statistics.median(seconds),
        "iterations_median": statistics.median(iterations),
        "seconds_per_iteration": sum(seconds) / sum(iterations),
        "machine": machine_info(torch=torch.__version__, torch_threads=torch.get_num_threads()),
    }
    print(
        f"CEM alone, N={config.population}, K={config.elites}, H=1: median "
        f"{1000 * report['median_s']:.1f} ms per plan, {report['iterations_median']} iterations, "
        f"{1000 * report['seconds_per_iteration']:.2f} ms per iteration"
    )
    record(args.out, report)


if __name__ == "__main__":
    main()
