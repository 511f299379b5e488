"""Scale-out throughput: simulation with the local process pool and with Ray, 1 and 2 workers;
training with 1 and 2 gloo processes (DistributedDataParallel, benchmarks/scale_train.py).

    python benchmarks/scale.py                    # both sections
    python benchmarks/scale.py --only simulation --transitions 40   # a quick smoke run

Each configuration collects --transitions transitions with `ropedyn.sim.collect` (same seed,
so the same episodes) into a temporary folder. Pool runs are timed from the call to the
finished file, pool start-up included, as benchmarks/simulate.py does. A Ray run starts a
local cluster of that many CPUs first (timed apart, as `cluster_start_s`: on a real cluster it
is paid once, not per collection), then times `collect` on it from the call to the finished
file, the workers' start-up (importing ropedyn and MuJoCo) included. Every run's file is
checked to hold the same arrays as the first one.

Results go to benchmarks/results/scale.json as {"machine": ..., "simulation": ...,
"training": ...}; each section is one function of the parsed arguments returning a dict.
Measure on a quiet machine: other load on the cores slows the parallel runs first.
"""

from __future__ import annotations

import argparse
import hashlib
import tempfile
import time
from pathlib import Path

import numpy as np

from machine import machine_info, record  # benchmarks/machine.py, beside this script

RESULTS = Path(__file__).parent / "results" / "scale.json"
BACKENDS = ("pool", "ray")
ARRAYS = ("masks", "actions", "valid", "episode_starts", "centrelines", "sim_states")


def machine() -> dict:
    import mujoco
    import ray

    return machine_info(mujoco=mujoco.__version__, numpy=np.__version__, ray=ray.__version__)


def _timed_collect(out: Path, args: argparse.Namespace, workers: int, address: str | None) -> dict:
    from ropedyn.data.format import load_dataset
    from ropedyn.sim import collect

    start = time.perf_counter()
    collect(
        out, args.transitions, seed=args.seed, workers=workers, progress=False, ray_address=address
    )
    wall = time.perf_counter() - start
    data = load_dataset(out)
    n = data.n_frames - data.n_episodes
    return {
        "workers": workers,
        "transitions": n,
        "episodes": data.n_episodes,
        "wall_s": wall,
        "transitions_per_s": n / wall,
        "data_digest": {k: hashlib.sha256(getattr(data, k).tobytes()).hexdigest() for k in ARRAYS},
    }


def simulation_run(backend: str, workers: int, args: argparse.Namespace) -> dict:
    """One collection of args.transitions transitions with `backend` ("pool" or "ray")."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim.h5"
        if backend == "pool":
            return {"backend": backend, **_timed_collect(out, args, workers, None)}
        from ropedyn.distributed.ray_cluster import connect

        start = time.perf_counter()
        with connect(None, num_cpus=workers):
            started = time.perf_counter() - start
            run = _timed_collect(out, args, workers, "local")  # uses the cluster just started
        return {"backend": backend, "cluster_start_s": started, **run}


def simulation_figures(args: argparse.Namespace) -> dict:
    """Transitions per second of each backend at each worker count, and whether the files agree."""
    runs = [simulation_run(b, w, args) for b in BACKENDS for w in args.workers]
    same = all(r["data_digest"] == runs[0]["data_digest"] for r in runs)
    for r in runs:
        del r["data_digest"]  # compared above; not a figure
    return {
        "settings": {"transitions": args.transitions, "seed": args.seed, "workers": args.workers},
        "runs": runs,
        "same_data_in_every_run": same,
    }


def print_simulation(figures: dict) -> None:
    print(
        f"{'backend':>7} {'workers':>7} {'transitions':>11} {'wall s':>8} {'trans/s':>8} "
        f"{'cluster start s':>15}"
    )
    for r in figures["runs"]:
        start = f"{r['cluster_start_s']:.1f}" if "cluster_start_s" in r else "-"
        print(
            f"{r['backend']:>7} {r['workers']:>7} {r['transitions']:>11} {r['wall_s']:>8.1f} "
            f"{r['transitions_per_s']:>8.2f} {start:>15}"
        )
    print("same data in every run:", figures["same_data_in_every_run"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("simulation", "training"), help="one section only")
    parser.add_argument("--transitions", type=int, default=200, help="per configuration")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=300, help="training: synthetic episodes")
    parser.add_argument("--steps", type=int, default=10, help="training: actions per episode")
    parser.add_argument("--epochs", type=int, default=3, help="training: epochs of each stage")
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 2], help="gloo ranks")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON results file")
    args = parser.parse_args()

    import ropedyn.data.format  # noqa: F401  (imports torch: keep it out of the timings)
    from scale_train import print_training, training_figures  # beside this script

    result = {"machine": machine()}
    if args.only in (None, "simulation"):
        result["simulation"] = simulation_figures(args)
        print_simulation(result["simulation"])
    if args.only in (None, "training"):
        result["training"] = training_figures(args)
        print_training(result["training"])
    info = result["machine"]
    print(
        f"machine: {info['cpu']}, {info['cores_available']} cores, "
        f"load average {info['load_average_at_start']}"
    )
    record(args.out, result)


if __name__ == "__main__":
    main()
