"""The planning study: costs, horizons and models, each planned on the same trials.

    python studies/planning/planning.py --data test2k.h5 --split all \
        --run lld=runs/lld --costs bce blur chamfer latent --horizons 1 \
        --out results/plan-study/costs

Chooses the one-step trials and the goal trials once from the seed, runs the model-free
references on them once (ground truth, the mean of random on-rope actions, no-op), then plans
every (run, cost, horizon) combination, with one CEM population, on exactly those trials
(`ropedyn.pipelines.planning.plan_each`), so that candidates differ only in what is studied.
Each combination is written to OUT/NAME-COST-HH[-NN].json as soon as it finishes (the
runs.NAME entry of plan.json, its wall time and the machine) and skipped when that file
exists, so an interrupted study resumes.
OUT/baselines.json holds the references and the settings, OUT/summary.md one table of all.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from ropedyn.atomic import write_text_atomic
from ropedyn.pipelines.planning import plan_each
from ropedyn.planning.cem import CEMConfig
from ropedyn.planning.protocol import PlanStudy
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
