"""Simulation speed: transitions per second of `ropedyn simulate` with 1 and with 2 workers.

    python benchmarks/simulate.py                    # 400 transitions per worker count
    python benchmarks/simulate.py --transitions 40   # a quick smoke run

Each worker count collects --transitions transitions with `ropedyn.sim.collect` into a
temporary folder, timed from the call to the finished file (process pool start-up and the
final HDF5 write included). Per action per core = wall time x workers / transitions, the
figure the simulation target budgets at 0.09 s. A direct in-process measurement (CPU seconds
per executed `RopeSim.execute`, retried actions included) is given beside it. The target
(docs/design.md, Targets) is 20,000 transitions in under 15 minutes on 2 cores; the projection
scales the 2-worker rate. Results go to benchmarks/results/simulate.json with the machine.
Measure on a quiet machine: other load on the cores slows the parallel run first.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from machine import machine_info, record  # benchmarks/machine.py, beside this script

RESULTS = Path(__file__).parent / "results" / "simulate.json"
TARGET_TRANSITIONS = 20_000
TARGET_SECONDS = 15 * 60


def machine() -> dict:
    import mujoco

    return machine_info(mujoco=mujoco.__version__, numpy=np.__version__)


def timed_collect(transitions: int, workers: int, seed: int) -> dict:
    """Wall time of one `collect` run and what it produced."""
    from ropedyn.data.format import load_dataset
    from ropedyn.sim import collect

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim.h5"
        start = time.perf_counter()
        collect(out, transitions, seed=seed, workers=workers, progress=False)
        wall = time.perf_counter() - start
        data = load_dataset(out)
    n = data.n_frames - data.n_episodes
    return {
        "workers": workers,
        "transitions": n,
        "wall_s": wall,
        "transitions_per_s": n / wall,
        "s_per_action_per_core": wall * workers / n,
        "valid_fraction": float(data.valid.sum()) / n,
        "episodes": data.n_episodes,
        "mean_episode_transitions": n / data.n_episodes,
    }


def direct_cost(episodes: int, seed: int) -> dict:
    """CPU seconds per executed action in this process (no pool, no file)."""
    from ropedyn.sim import RopeSim
    from ropedyn.sim.episodes import simulate_episode

    sim = RopeSim()
    calls = {"execute": 0, "missed": 0}
    execute = sim.execute

    def counting(u):
        result = execute(u)
        calls["execute"] += 1
        calls["missed"] += result.reason == "missed"
        return result

    sim.execute = counting  # count retried (undone) actions too: they cost time
    start = time.process_time()
    recorded = sum(simulate_episode(sim, seed, i).n_transitions for i in range(episodes))
    cpu = time.process_time() - start
    return {
        "episodes": episodes,
        "recorded_transitions": recorded,
        "executed_actions": calls["execute"],
        "missed_actions": calls["missed"],
        "cpu_s_per_executed_action": cpu / max(calls["execute"], 1),
        "cpu_s_per_recorded_transition": cpu / max(recorded, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=400, help="per worker count")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--direct-episodes", type=int, default=2, help="0 to skip")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON results file")
    args = parser.parse_args()

    import ropedyn.data.format  # noqa: F401  (imports torch: keep it out of the timings)

    info = machine()
    runs = [timed_collect(args.transitions, w, args.seed) for w in args.workers]
    direct = direct_cost(args.direct_episodes, args.seed) if args.direct_episodes else None

    print(
        f"{'workers':>7} {'transitions':>11} {'wall s':>8} {'trans/s':>8} "
        f"{'s/action/core':>13} {'valid':>6} {'ep. length':>10}"
    )
    for r in runs:
        print(
            f"{r['workers']:>7} {r['transitions']:>11} {r['wall_s']:>8.1f} "
            f"{r['transitions_per_s']:>8.2f} {r['s_per_action_per_core']:>13.3f} "
            f"{r['valid_fraction']:>6.2f} {r['mean_episode_transitions']:>10.1f}"
        )
    two = next((r for r in runs if r["workers"] == 2), runs[-1])
    projected = TARGET_TRANSITIONS / two["transitions_per_s"]
    verdict = "meets" if projected <= TARGET_SECONDS else "misses"
    print(
        f"projected {TARGET_TRANSITIONS} transitions on {two['workers']} workers: "
        f"{projected / 60:.1f} min ({verdict} the {TARGET_SECONDS // 60}-minute target)"
    )
    if direct:
        print(
            f"in-process: {direct['cpu_s_per_executed_action']:.3f} CPU s per executed action "
            f"({direct['executed_actions']} actions, {direct['missed_actions']} missed), "
            f"{direct['cpu_s_per_recorded_transition']:.3f} per recorded transition"
        )
    print(
        f"machine: {info['cpu']}, {info['cores_available']} cores, "
        f"load average {info['load_average_at_start']}"
    )

    result = {
        "machine": info,
        "settings": {"transitions": args.transitions, "seed": args.seed},
        "runs": runs,
        "direct": direct,
        "projection": {
            "transitions": TARGET_TRANSITIONS,
            "workers": two["workers"],
            "seconds": projected,
            "target_seconds": TARGET_SECONDS,
            "meets_target": projected <= TARGET_SECONDS,
        },
    }
    record(args.out, result)


if __name__ == "__main__":
    main()
