"""How the planning upper bound depends on its search: the oracle's one-step result against its
population.

    python studies/oracle/population.py --data test2k.h5 --trials 30 --populations 5 10 20 40

The oracle (`ropedyn.planning.oracle`) plans each one-step trial x(t) -> x(t+1) of the file
(split `all`, chosen from --seed as `ropedyn plan` chooses them) with each population in turn,
at most 4 CEM iterations, every candidate simulated from the exact state. Per population it
records the executed action's centreline distance to the goal, IoU, success (within 2 cm), the
candidates simulated and the seconds per plan, with 95% intervals over episodes, beside doing
nothing. Each population's entry is written to OUT as soon as it is done and kept on a rerun,
so an interrupted study resumes. Decides on the development file only.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ropedyn.atomic import write_json_atomic
from ropedyn.data.format import load_dataset
from ropedyn.evaluation.intervals import episode_intervals
from ropedyn.machine import machine_info
from ropedyn.planning.closed_loop import ClosedLoop, compare
from ropedyn.planning.goals import SUCCESS_M
from ropedyn.planning.oracle import OraclePlanner, oracle_cem, run_oracle_one_step
from ropedyn.planning.trials import select_transitions
from ropedyn.sim.config import SimConfig
from ropedyn.sim.rope import RopeSim
from ropedyn.threads import set_threads

ROOT = Path(__file__).resolve().parents[2]


def _stat(values, episodes) -> dict:
    values = np.asarray(values, dtype=np.float64)
    return {"mean": float(values.mean()), "ci": episode_intervals(values, episodes)[0]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--populations", type=int, nargs="+", default=[5, 10, 20, 40])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "oracle" / "population.json")
    args = parser.parse_args(argv)
    set_threads(1)
    data = load_dataset(args.data)
    frames = select_transitions(data, "all", args.trials, args.seed)
    episodes = data.episode_of_frame()[frames]
    config = SimConfig.from_dict(data.settings["sim"])
    loop = ClosedLoop(RopeSim(config))
    done = json.loads(args.out.read_text()) if args.out.is_file() else {}
    if done and done.get("frames") != frames.tolist():
        raise SystemExit(f"{args.out} holds other trials; move it away or pass another --out")
    no_op = [
        compare(data.masks[t], data.centrelines[t], data.masks[t + 1], data.centrelines[t + 1])
        for t in frames
    ]
    out = {
        "data": str(args.data),
        "trials": args.trials,
        "seed": args.seed,
        "frames": frames.tolist(),
        "success_m": SUCCESS_M,
        "machine": machine_info(),
        "no_op": {
            "centreline_m": _stat([s["centreline_m"] for s in no_op], episodes),
            "iou": _stat([s["iou"] for s in no_op], episodes),
            "success_rate": _stat([s["centreline_m"] <= SUCCESS_M for s in no_op], episodes),
        },
        "populations": done.get("populations", {}),
    }
    for population in args.populations:
        if str(population) in out["populations"]:
            print(f"population {population}: done before, kept")
            continue
        cem = oracle_cem(population)
        oracle = OraclePlanner(RopeSim(config), cem)
        start = time.perf_counter()
        rows = run_oracle_one_step(oracle, data, frames, args.seed, loop).rows
        line = [r["sim_centreline_m"] for r in rows]
        out["populations"][str(population)] = {
            "elites": cem.elites,
            "max_iterations": cem.max_iterations,
            "simulated_per_plan": float(np.mean([r["simulated"] for r in rows])),
            "seconds_per_plan": float(np.mean([r["plan_seconds"] for r in rows])),
            "centreline_m": _stat(line, episodes),
            "iou": _stat([r["sim_iou"] for r in rows], episodes),
            "success_rate": _stat([d <= SUCCESS_M for d in line], episodes),
            "wall_s": time.perf_counter() - start,
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.out, out)
        e = out["populations"][str(population)]
        print(
            f"population {population}: centreline {100 * e['centreline_m']['mean']:.2f} cm, "
            f"IoU {e['iou']['mean']:.3f}, success {e['success_rate']['mean']:.2f}, "
            f"{e['seconds_per_plan']:.1f} s per plan",
            flush=True,
        )
    write_json_atomic(args.out, out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
