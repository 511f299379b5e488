"""How many symmetric copies the centreline dynamics should average when it plans: 4, 2 or 1.

    python studies/centreline/plan_copies.py --train-data train20k.h5 --data test2k.h5 \
        --copies 1 2 4 --out studies/centreline/results/copies

Each copy is one pass of the network, and the planner's cost is almost all network passes. For
each count: the rollout error and step-1 IoU of the shipped model on the training file's
validation split (as the network study scores them), and `ropedyn plan` on the development
file with the horizon study's settings (H = 1, 30 one-step trials, 20 goals 3 and 5 actions
away, one thread), written to OUT/C{n}/. Its plan.json and scores.json are kept; the figures
and trials.csv beside them are not cited. Four copies is the default, so C4 repeats the
horizon study's H = 1 run (`results/horizon/H1`), timed in the same hour as the others.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from ropedyn import pretrained
from ropedyn.atomic import write_json_atomic
from ropedyn.cli import main as ropedyn
from ropedyn.data.format import load_dataset
from ropedyn.machine import machine_info
from ropedyn.models.centreline.dynamics import RopeDynamics

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import one_step_iou, rollout_errors_mm  # noqa: E402

PLAN = ["--trials", "30", "--goal-steps", "3", "5", "--goal-trials", "20", "--threads", "1"]
"""The horizon study's flags (H = 1, the default), beside --runs, --data, --split, --out."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-data", required=True, help="its validation split scores")
    parser.add_argument("--data", required=True, help="the development file planned on")
    parser.add_argument("--copies", type=int, nargs="+", default=[1, 2, 4], choices=[1, 2, 4])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "copies")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    model, _ = pretrained.load("centreline")
    train = load_dataset(args.train_data)
    for n in args.copies:
        RopeDynamics.copies = n
        start = time.perf_counter()
        rollout, one_step = (
            rollout_errors_mm(model, train, "val"),
            one_step_iou(model, train, "val"),
        )
        result = {
            "study": "centreline planning copies",
            "copies": n,
            "decided_on": f"{args.train_data}, validation split; {args.data} (planning)",
            "rollout": rollout,
            "one_step": one_step,
            "score_seconds": round(time.perf_counter() - start, 1),
            "machine": machine_info(),
        }
        out = args.out / f"C{n}"
        command = ["plan", "--runs", "pretrained:centreline", "--names", "centreline"]
        command += ["--data", args.data, "--split", "all", "--out", str(out), *PLAN]
        if ropedyn(command) != 0:
            return 1
        write_json_atomic(out / "scores.json", result)
        print(
            f"copies {n}: step 1 {result['rollout']['vertex_error_mm'][0]:.2f} mm, "
            f"IoU@1 {result['one_step']['iou']:.3f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
