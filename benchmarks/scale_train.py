"""Scale-out training throughput: the default preset with 1 and 2 gloo processes (torchrun).

    python benchmarks/scale_train.py                      # 300 episodes, 3 epochs per stage
    python benchmarks/scale_train.py --episodes 60 --epochs 2   # a quick smoke run

Each configuration is one `torchrun --standalone --nproc-per-node N -m ropedyn train` of the
default preset (two stages, global batch 64 whatever N) on the same synthetic file
(`threads.synthetic_file`: smooth rope-like curves, --episodes episodes of --steps actions),
one torch thread per process, on the CPU. With N = 1 torchrun sets WORLD_SIZE=1 and `train`
takes its plain single-process path, so both counts pay the same launcher start-up. The
figure is the trainer's own `samples_per_s` of metrics.csv (training windows over the epoch's
wall time, validation included), the median over each stage's epochs after its first (which
pays the warm-up); the launch's wall time is recorded too.

Results go to benchmarks/results/scale_train.json as {"machine": ..., "training": ...}.
`training_figures(args)` is the section that benchmarks/scale.py can call beside its
`simulation_figures`. Measure on a quiet machine: with N processes on N cores, any other load
slows the distributed run first.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import machine_info, record  # benchmarks/machine.py, beside this script
from threads import synthetic_file  # benchmarks/threads.py: the synthetic ropes

RESULTS = Path(__file__).parent / "results" / "scale_train.json"
STAGES = ("autoencoder", "dynamics")


def machine() -> dict:
    import torch

    return machine_info(torch=torch.__version__)


def training_run(data: Path, out: Path, processes: int, args: argparse.Namespace) -> dict:
    """One torchrun of the default preset with `processes` gloo processes; its figures."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    command += ["--nproc-per-node", str(processes), "-m", "ropedyn", "train"]
    command += ["--data", str(data), "--out", str(out), "--preset", "default"]
    command += ["--epochs", str(args.epochs), "--patience", "0", "--seed", str(args.seed)]
    command += ["--threads", "1", "--device", "cpu"]
    command += ["--set", "train.progress=false", "--set", "train.tensorboard=false"]
    load = os.getloadavg()[0]
    start = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True, env=env)
    wall = time.perf_counter() - start
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    figures = {"processes": processes, "wall_s": round(wall, 2), "load_before": round(load, 2)}
    for stage in STAGES:
        epochs = [float(r["samples_per_s"]) for r in rows if r["stage"] == stage]
        figures[stage] = {
            "epoch_samples_per_s": epochs,
            "samples_per_s": statistics.median(epochs[1:] or epochs),
        }
    figures["final_val_total"] = float(rows[-1]["val_total"])
    return figures


def training_figures(args: argparse.Namespace) -> dict:
    """Throughput of each process count in args.processes, and speed-ups over the first.

    args: episodes, steps, epochs, seed, processes (as `main` parses them)."""
    from ropedyn.config import get_preset
    from ropedyn.data.format import load_dataset
    from ropedyn.data.windows import RopeWindows

    preset = get_preset("default").train
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        data = synthetic_file(Path(tmp) / "rope.h5", args.episodes, args.steps, args.seed)
        windows = len(RopeWindows(load_dataset(data), k=preset.window, split="train"))
        for n in args.processes:
            runs.append(training_run(data, Path(tmp) / f"run{n}", n, args))
    base = runs[0]
    for run in runs:
        run["speedup"] = {
            s: round(run[s]["samples_per_s"] / base[s]["samples_per_s"], 2) for s in STAGES
        }
    return {
        "preset": "default",
        "global_batch": preset.batch_size,
        "train_windows": windows,
        "episodes": args.episodes,
        "steps": args.steps,
        "epochs_per_stage": args.epochs,
        "threads_per_process": 1,
        "backend": "gloo",
        "runs": runs,
    }


def print_training(figures: dict) -> None:
    batch, windows = figures["global_batch"], figures["train_windows"]
    print(f"default preset, {windows} training windows, global batch {batch}")
    for run in figures["runs"]:
        stages = ", ".join(
            f"{s} {run[s]['samples_per_s']:.0f} samples/s (x{run['speedup'][s]})" for s in STAGES
        )
        print(f"  {run['processes']} process(es): {stages}; wall {run['wall_s']} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=300, help="synthetic episodes")
    parser.add_argument("--steps", type=int, default=10, help="actions per episode")
    parser.add_argument("--epochs", type=int, default=3, help="epochs of each stage")
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON results file")
    args = parser.parse_args()
    results = {"machine": machine(), "training": training_figures(args)}
    results["machine"]["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    print_training(results["training"])
    record(args.out, results)


if __name__ == "__main__":
    main()
