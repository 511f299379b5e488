"""The planning study: costs, horizons and models, each planned on the same trials.

    python -m ropedyn.experiments.planning --data test2k.h5 --split all \
        --run lld=runs/lld --costs bce blur chamfer latent --horizons 1 \
        --out results/plan-study/costs

Chooses the one-step trials and the goal trials once from the seed, runs the model-free
references on them once (ground truth, the mean of random on-rope actions, no-op), then plans
every (run, cost, horizon) combination, with one CEM population, on exactly those trials
(`protocol.run_model`), so that candidates differ only in what is studied. Each combination
is written to OUT/NAME-COST-HH[-NN].json as soon as it finishes (the runs.NAME entry of
plan.json, its wall time and the machine) and skipped when that file exists, so an
interrupted study resumes.
OUT/baselines.json holds the references and the settings, OUT/summary.md one table of all.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

from ropedyn.atomic import write_json_atomic, write_text_atomic
from ropedyn.machine import machine_info
from ropedyn.planning import report
from ropedyn.planning.cem import CEMConfig
from ropedyn.planning.protocol import PlanStudy, StudyResult, choose_trials, run_model
from ropedyn.planning.rope_cost import COSTS


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--split", choices=("test", "all"), default="test")
    p.add_argument("--run", action="append", required=True, metavar="NAME=RUN_DIR")
    p.add_argument("--costs", nargs="+", choices=COSTS, default=["bce"])
    p.add_argument("--horizons", nargs="+", type=int, default=[1])
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--goal-trials", type=int, default=20)
    p.add_argument("--goal-steps", nargs="+", type=int, default=[3, 5])
    p.add_argument("--max-actions", type=int, default=10)
    p.add_argument("--population", type=int, default=100, help="CEM samples N")
    p.add_argument("--elites", type=int, default=50, help="CEM elites K")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", required=True)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from ropedyn.data.format import load_dataset

    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    runs = dict(item.split("=", 1) for item in args.run)
    study = PlanStudy(
        trials=args.trials,
        split=args.split,
        seed=args.seed,
        goal_steps=tuple(args.goal_steps),
        goal_trials=args.goal_trials,
        max_actions=args.max_actions,
        cem=CEMConfig(population=args.population, elites=args.elites),
    )
    suffix = "" if (args.population, args.elites) == (100, 50) else f"-N{args.population}"
    candidates = {
        f"{name}-{cost}-H{h}{suffix}": (run_dir, {"cost": cost, "horizon": h})
        for name, run_dir in runs.items()
        for cost in args.costs
        for h in args.horizons
    }
    refs, summaries = plan_each(study, load_dataset(args.data), args.data, candidates, args.out)
    table = summary_table(summaries, refs["baselines"])
    write_text_atomic(Path(args.out) / "summary.md", table + "\n")
    print(table)
    return 0


def plan_each(
    study: PlanStudy,
    data,
    data_path: str | Path,
    candidates: dict[str, tuple[str, dict]],
    out: str | Path,
    log=print,
) -> tuple[dict, dict[str, dict]]:
    """Plan every candidate on the same trials; returns (OUT/baselines.json's tree, label ->
    the candidate's entry).

    candidates: label -> (run folder or 'pretrained:NAME', PlanStudy fields to change for it,
    e.g. {"cost": "bce", "horizon": 2}; "goals": False plans the one-step trials only). The
    references run once, each candidate's entry is written to OUT/LABEL.json as soon as it is
    done and read back instead of planned again when it exists."""
    from ropedyn.planning.closed_loop import ClosedLoop
    from ropedyn.planning.protocol import run_references
    from ropedyn.sim.config import SimConfig
    from ropedyn.sim.rope import RopeSim
    from ropedyn.training.run import load_run

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    refs_path = out / "baselines.json"
    if refs_path.is_file() and all((out / f"{label}.json").is_file() for label in candidates):
        log("plan: every candidate was planned before, kept")
        read = {label: json.loads((out / f"{label}.json").read_text()) for label in candidates}
        return json.loads(refs_path.read_text()), read
    frames, starts = choose_trials(study, data)
    result = StudyResult(study, frames, starts)
    loop = ClosedLoop(RopeSim(SimConfig.from_dict(data.settings["sim"])))
    run_dirs = {label: run_dir for label, (run_dir, _) in candidates.items()}
    start = time.perf_counter()
    log("plan: references (ground truth, random, no-op) on every trial ...")
    run_references(result, data, loop)  # cheap next to planning, and deterministic
    refs = {
        "baselines": report.baselines_summary(result, data),
        "settings": report.settings(result, data_path, run_dirs, "best"),
        "seconds": time.perf_counter() - start,
        "machine": machine_info(),
    }
    write_json_atomic(refs_path, refs)
    summaries = {}
    for label, (run_dir, changes) in candidates.items():
        path = out / f"{label}.json"
        if path.exists():
            summaries[label] = json.loads(path.read_text())
            log(f"plan {label}: done before, kept")
            continue
        log(f"plan {label}: planning ...")
        changes = dict(changes)
        with_goals = changes.pop("goals", True)
        model, config = load_run(run_dir, "best", "cpu")
        combo = dataclasses.replace(
            result,
            study=dataclasses.replace(study, **changes),
            goal_frames=result.goal_frames if with_goals else {},
            runs={},
        )
        t0 = time.perf_counter()
        combo.runs[label] = run_model(combo, data, model, loop)
        entry = report.run_summary(combo, label, run_dir, config)
        entry.update(seconds=time.perf_counter() - t0, machine=machine_info(), **changes)
        write_json_atomic(path, entry)
        summaries[label] = entry
        log(f"plan {label}: {entry['seconds']:.0f} s")
    return refs, summaries


def summary_table(summaries: dict, baselines: dict) -> str:
    """Markdown: one-step closed-loop IoU and normalised scores, goal success and error."""
    ks = sorted({k for s in summaries.values() if s["goals"] for k in s["goals"]}, key=int)
    head = ["policy", "IoU 1 step", "- no-op", "norm. random", "norm. no-op"]
    for k in ks:
        head += [f"k={k} success", f"k={k} cm", f"k={k} actions"]
    head.append("plan s")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def row(name, closed, goals, plan_s):
        cells = [name]
        if closed is None:
            cells += ["-"] * 4
        else:
            gain = closed.get("iou_minus_no_op")
            cells.append(f"{closed['iou']['mean']:.3f}")
            cells.append(f"{gain['mean']:+.3f}" if gain else "-")
            for key in ("normalised", "normalised_vs_no_op"):
                v = closed.get(key)
                cells.append(f"{v['mean']:.2f}" if v and v.get("mean") is not None else "-")
        for k in ks:
            g = (goals or {}).get(k)
            if g is None:
                cells += ["-"] * 3
            else:
                cells.append(f"{g['success_rate']:.2f}")
                cells.append(f"{100 * g['centreline_m']['mean']:.2f}")
                cells.append(f"{g['actions_taken']['mean']:.1f}")
        cells.append(plan_s)
        return "| " + " | ".join(cells) + " |"

    for name, s in summaries.items():
        lines.append(row(name, s["closed_loop"], s["goals"], f"{s['plan_seconds']['mean']:.2f}"))
    for name, b in baselines.items():
        lines.append(row(name, b["closed_loop"], b["goals"], "-"))
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
