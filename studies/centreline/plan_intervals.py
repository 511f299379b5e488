"""95% intervals, resampling whole episodes, of a plan run's per-trial results.

    python studies/centreline/plan_intervals.py --plan results/centreline/plan-sealed \
        --data sealed2k.h5

Reads PLAN/trials.csv (one row per run and trial) and the data file's episodes, and writes
PLAN/intervals.json: for every run, the one-step closed-loop IoU and its difference from
doing nothing (the same trials), and each goal distance's success rate, each with its mean and
interval (`ropedyn.evaluation.intervals`).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from ropedyn.atomic import write_json_atomic
from ropedyn.data.format import load_dataset
from ropedyn.evaluation.intervals import RESAMPLES, SEED, episode_intervals


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan", type=Path, required=True)
    parser.add_argument("--data", required=True)
    args = parser.parse_args(argv)
    episode_of = load_dataset(args.data).episode_of_frame()
    rows = list(csv.DictReader((args.plan / "trials.csv").open()))
    out: dict = {"resamples": RESAMPLES, "seed": SEED, "runs": {}}
    for run in sorted({r["run"] for r in rows}):
        mine = [r for r in rows if r["run"] == run]
        entry: dict = {}
        one = [r for r in mine if r["kind"] == "one_step"]
        if one:
            episodes = episode_of[[int(r["frame"]) for r in one]]
            iou = np.array([float(r["sim_iou"]) for r in one])
            gain = iou - np.array([float(r["no_op_iou"]) for r in one])
            entry["one_step_iou"] = _stat(iou, episodes)
            entry["one_step_iou_minus_no_op"] = _stat(gain, episodes)
        for kind in sorted({r["kind"] for r in mine if r["kind"].startswith("goal_")}):
            goal = [r for r in mine if r["kind"] == kind]
            success = np.array([r["success_at"] != "" for r in goal], dtype=np.float64)
            entry[f"{kind}_success"] = _stat(success, episode_of[[int(r["frame"]) for r in goal]])
        out["runs"][run] = entry
    write_json_atomic(args.plan / "intervals.json", out)
    print(f"wrote {args.plan / 'intervals.json'}")
    return 0


def _stat(values: np.ndarray, episodes: np.ndarray) -> dict:
    return {
        "mean": float(values.mean()),
        "ci": episode_intervals(values, episodes)[0],
        "trials": int(len(values)),
        "episodes": int(len(np.unique(episodes))),
    }


if __name__ == "__main__":
    raise SystemExit(main())
