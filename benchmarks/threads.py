"""Tiny-preset training epochs with 1 and 2 torch threads, on an idle and on a busy machine.

    python benchmarks/threads.py                  # every setting, 4 epochs each
    python benchmarks/threads.py --epochs 2 --limit-s 30

Why: on a shared 2-core machine, training with torch's default of 2 threads beside one other
busy process took 66-72 s per tiny epoch, against 0.3-0.4 s with one thread (issue 10). Each
setting runs in a fresh process (OpenMP reads OMP_WAIT_POLICY when torch is imported): 1
thread; 2 threads; 2 threads with OMP_WAIT_POLICY=PASSIVE (waiting threads sleep instead of
spinning). Each runs once alone and once beside a busy process this script starts (a pure
Python loop, one core). Epochs come from `ropedyn.training.train` on a small synthetic file
(10 episodes of 6 actions: 8 train episodes, 48 windows, batch 8). A setting stops after
--limit-s seconds of epochs, so the slow ones cost at most that. Results, with the machine and
its load average before each setting (other processes may be running), go to
benchmarks/results/threads.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from machine import machine_info, record  # benchmarks/machine.py, beside this script

RESULTS = Path(__file__).parent / "results" / "threads.json"
SETTINGS = {  # name -> (torch threads, extra environment)
    "1-thread": (1, {}),
    "2-threads": (2, {}),
    "2-threads-passive": (2, {"OMP_WAIT_POLICY": "PASSIVE"}),
}
BUSY_LOOP = "while True:\n    pass\n"


def synthetic_file(path: Path, episodes: int = 10, steps: int = 6, seed: int = 0) -> Path:
    """Episodes of smooth random curves (rope-like masks) and random on-rope actions."""
    from ropedyn.data.format import RopeData, save_dataset

    rng = np.random.default_rng(seed)
    rr, cc = np.mgrid[0:50, 0:50] + 0.5
    t = np.linspace(0.0, 1.0, 100)
    masks, actions, valid = [], [], []
    for _ in range(episodes):
        for step in range(steps + 1):
            rows = rng.uniform(18, 32) + rng.uniform(2, 6) * np.sin(
                2 * np.pi * t + rng.uniform(0, 3)
            )
            cols = rng.uniform(10, 16) + rng.uniform(20, 26) * t
            d2 = (rr[..., None] - rows) ** 2 + (cc[..., None] - cols) ** 2
            mask = (d2.min(axis=-1) <= 2.5).astype(np.uint8)
            r, c = np.argwhere(mask)[rng.integers(int(mask.sum()))]
            last = step == steps
            masks.append(mask)
            actions.append([0, 0, 0, 0] if last else [c + 0.5, r + 0.5, 0.05, rng.uniform(0, 6)])
            valid.append(not last)
    save_dataset(
        path,
        RopeData(
            masks=np.stack(masks),
            actions=np.asarray(actions, dtype=np.float32),
            valid=np.asarray(valid),
            episode_starts=np.arange(episodes, dtype=np.int64) * (steps + 1),
            source="simulation",
            settings={"generator": "benchmarks/threads.py"},
        ),
    )
    return path


def worker(data: Path, threads: int, epochs: int, limit_s: float) -> dict:
    """Train the tiny preset one epoch per call until `epochs` or `limit_s`; epoch seconds."""
    import torch

    from ropedyn.config import get_preset
    from ropedyn.training import train

    config = get_preset("tiny").with_overrides(
        {
            "train.device": "cpu",
            "train.num_threads": threads,
            "train.epochs_autoencoder": epochs,
            "train.epochs_dynamics": 0,
            "train.patience": 0,
        }
    )
    seconds: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        while len(seconds) < epochs and time.perf_counter() - start < limit_s:
            history = train(config, data, Path(tmp) / "run", max_epochs_this_call=1)
            seconds.append(history[-1]["seconds"])
    return {
        "torch_threads": torch.get_num_threads(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "(unset)"),
        "epoch_seconds": seconds,
        "stopped_at_limit": len(seconds) < epochs,
    }


def run_setting(data: Path, name: str, busy: bool, epochs: int, limit_s: float) -> dict:
    threads, extra = SETTINGS[name]
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OMP_WAIT_POLICY")}
    env.update(extra)
    load_before = list(os.getloadavg())
    competitor = subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) if busy else None
    try:
        if competitor is not None:
            time.sleep(1.0)  # let it take its core
        argv = [sys.executable, __file__, "--worker", "--data", str(data), "--threads"]
        argv += [str(threads), "--epochs", str(epochs), "--limit-s", str(limit_s)]
        out = subprocess.run(argv, env=env, check=True, capture_output=True, text=True)
    finally:
        if competitor is not None:
            competitor.kill()
            competitor.wait()
    result = json.loads(out.stdout.strip().splitlines()[-1])
    times = result["epoch_seconds"]
    return {
        "setting": name,
        "busy_process": busy,
        **result,
        "median_epoch_s": round(statistics.median(times), 3),
        "after_first_median_s": round(statistics.median(times[1:] or times), 3),
        "load_average_before": [round(v, 2) for v in load_before],
    }


def summary(runs: list[dict]) -> dict:
    """Per condition (alone, beside the busy process) and setting: the first epoch (warm-up
    included), the median and the slowest of the later ones, and that median against 1
    thread's in the same condition."""
    out: dict[str, dict] = {}
    for row in runs:
        cond = out.setdefault("beside_busy_process" if row["busy_process"] else "alone", {})
        later = row["epoch_seconds"][1:] or row["epoch_seconds"]
        cond[row["setting"]] = {
            "first_s": row["epoch_seconds"][0],
            "median_s": row["after_first_median_s"],
            "max_s": max(later),
        }
    for cond in out.values():
        one = cond.get("1-thread", {}).get("median_s")
        for entry in cond.values():
            entry["median_vs_1_thread"] = round(entry["median_s"] / one, 1) if one else None
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--epochs", type=int, default=4, help="epochs per setting")
    p.add_argument("--limit-s", type=float, default=45.0, help="stop a setting after this")
    p.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS))
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--note", default="", help="what else the machine was running, for the record")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--threads", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        print(json.dumps(worker(args.data, args.threads, args.epochs, args.limit_s)))
        return

    import torch

    results = {"machine": machine_info(torch=torch.__version__), "note": args.note, "runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        data = synthetic_file(Path(tmp) / "rope.h5")
        for busy in (False, True):
            for name in args.settings:
                row = run_setting(data, name, busy, args.epochs, args.limit_s)
                results["runs"].append(row)
                print(
                    f"{name:18s} busy={busy!s:5s} epochs {row['epoch_seconds']} s "
                    f"(load before {row['load_average_before'][0]})",
                    flush=True,
                )
    results["machine"]["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    results["summary"] = summary(results["runs"])
    record(args.out, results)


if __name__ == "__main__":
    main()
