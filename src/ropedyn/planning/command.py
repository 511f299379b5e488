"""`ropedyn plan`: CEM planning trials of trained runs (paper Table I), in closed loop too.

    ropedyn plan --runs runs/lld runs/e2c --data rope.h5 --trials 100 --out results/plan

Writes OUT/plan.json (per run: action and state scores, closed-loop and multi-step metrics,
mean and std; model-free ground-truth and random baselines; the settings), OUT/trials.csv
(one row per run and trial) and OUT/overlay.png. See docs/planning.md.
"""

from __future__ import annotations

import argparse
import csv
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from ropedyn.evaluation.metrics import summarise
from ropedyn.planning.cem import CEMConfig

METRICS = ("iou", "chamfer_px", "centreline_m")
OVERLAY_CASES = 3
DEFAULT_MULTI_STEP_TRIALS = 20


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    add("--runs", nargs="+", required=True, metavar="RUN_DIR", help="trained run folders")
    add("--names", nargs="+", help="a name per run (default: the folder names)")
    add("--data", required=True, help="HDF5 dataset the trials come from")
    add("--out", required=True, help="output folder")
    add("--trials", type=int, default=100, help="one-step trials (paper: 100)")
    add("--split", choices=("test", "all"), default="test", help="episodes to draw trials from")
    add("--seed", type=int, default=0, help="the one seed: trial choice, CEM, random actions")
    add("--horizon", type=int, default=1, help="CEM horizon H (paper: 1)")
    add("--mode", choices=("latent", "image"), default="latent", help="multi-step prediction")
    add(
        "--closed-loop",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="execute plans in the simulator (default: when the data has simulator states)",
    )
    add(
        "--multi-step-trials",
        type=int,
        help=f"three-action MPC trials (0: none; default: {DEFAULT_MULTI_STEP_TRIALS}, or as "
        "many as the split has)",
    )
    add("--which", choices=("best", "last"), default="best", help="checkpoint to load")
    add("--device", default="cpu", help="torch device (default: cpu)")
    # One thread: a population of 100 small masks gains little from more, and on a shared
    # 2-core machine two threads made every prediction about ten times slower.
    add("--threads", type=int, default=1, help="torch CPU threads (0: torch's default; 1)")
    defaults = CEMConfig()
    add("--population", type=int, default=defaults.population, help="CEM samples N")
    add("--elites", type=int, default=defaults.elites, help="CEM elites K")
    add("--max-iterations", type=int, default=defaults.max_iterations)
    add("--kl-threshold", type=float, default=defaults.kl_threshold, help="CEM KL stop (nats)")


def run(args: argparse.Namespace) -> int:
    from ropedyn.cli import CommandError
    from ropedyn.data.format import load_dataset
    from ropedyn.planning import trials
    from ropedyn.planning.closed_loop import ClosedLoop
    from ropedyn.planning.planner import RopePlanner
    from ropedyn.training.run import load_run

    names = _check_args(args, CommandError)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    cem = CEMConfig(
        population=args.population,
        elites=args.elites,
        max_iterations=args.max_iterations,
        kl_threshold=args.kl_threshold,
    )
    data = load_dataset(args.data)
    closed = _closed_loop_wanted(args, data, CommandError)
    frames = trials.select_transitions(data, args.split, args.trials, args.seed)
    n_multi = _multi_step_count(args, data, closed, trials) if closed else 0
    starts = trials.select_transitions(data, args.split, n_multi, args.seed, k=trials.MULTI_STEPS)

    loop = base1 = base3 = None
    if closed:
        from ropedyn.sim.config import SimConfig
        from ropedyn.sim.rope import RopeSim

        loop = ClosedLoop(RopeSim(SimConfig.from_dict(data.settings["sim"])))
        base1 = trials.run_baselines(loop, data, frames, args.seed, steps=1)
        base3 = trials.run_baselines(loop, data, starts, args.seed, trials.MULTI_STEPS)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, rows, first = {}, [], None
    for name, run_dir in zip(names, args.runs, strict=True):
        model, config = load_run(run_dir, args.which, args.device)
        generator = torch.Generator(device=args.device).manual_seed(args.seed)
        planner = RopePlanner(model, cem, args.horizon, args.mode, generator, args.device)
        one = trials.run_one_step(planner, data, frames, args.seed, loop)
        multi = trials.run_multi_step(planner, loop, data, starts, args.seed) if n_multi else []
        results[name] = _summary(run_dir, config, one.rows, base1, multi, base3)
        rows += _csv_rows(name, one.rows, base1, multi, base3, starts)
        first = first or one
    report = {
        "runs": results,
        "baselines": _baselines(frames, data, base1, base3),
        "settings": _settings(args, names, cem, closed, frames, starts, data),
    }
    (out / "plan.json").write_text(json.dumps(report, indent=2) + "\n")
    _write_csv(out / "trials.csv", rows)
    _overlay(out / "overlay.png", data, frames, first, names[0])
    _print_table(results, report["baselines"])
    print(f"wrote {out / 'plan.json'}, {out / 'trials.csv'}, {out / 'overlay.png'}")
    return 0


def _check_args(args: argparse.Namespace, error: type[Exception]) -> list[str]:
    for flag in ("trials", "horizon"):
        if getattr(args, flag) < 1:
            raise error(f"--{flag} must be at least 1, got {getattr(args, flag)}")
    if args.multi_step_trials is not None and args.multi_step_trials < 0:
        raise error(f"--multi-step-trials must be >= 0, got {args.multi_step_trials}")
    for run_dir in args.runs:
        if not Path(run_dir).is_dir():
            raise error(f"run folder not found: {run_dir}")
    names = args.names or [Path(r).name for r in args.runs]
    if len(names) != len(args.runs):
        raise error(f"--names gives {len(names)} names for {len(args.runs)} runs")
    if len(set(names)) != len(names):
        raise error(f"run names must be distinct, got {names}; pass --names")
    return names


def _closed_loop_wanted(args, data, error: type[Exception]) -> bool:
    missing = [
        what
        for what, ok in (
            ("sim_states", data.sim_states is not None),
            ("centrelines", data.centrelines is not None),
            ("settings['sim']", "sim" in data.settings),
        )
        if not ok
    ]
    if args.closed_loop and missing:
        raise error(
            f"{args.data} has no {', '.join(missing)} (not simulated by ropedyn?), so the "
            "closed loop cannot restore the trials' simulator states; pass --no-closed-loop"
        )
    if args.closed_loop is None and missing:
        print(f"note: {args.data} has no {', '.join(missing)}; running without the simulator")
    return not missing if args.closed_loop is None else bool(args.closed_loop)


def _multi_step_count(args, data, closed: bool, trials) -> int:
    """--multi-step-trials as given (checked later), else the default capped by the split."""
    if args.multi_step_trials is not None:
        return args.multi_step_trials
    available = len(trials.candidate_frames(data, args.split, trials.MULTI_STEPS))
    return min(DEFAULT_MULTI_STEP_TRIALS, available)


def _stats(rows: list[dict], key: str) -> dict[str, float]:
    return summarise(torch.tensor([float(r[key]) for r in rows]))


def _outcome_stats(outcomes) -> dict:
    values = {m: summarise(torch.tensor([getattr(o, m) for o in outcomes])) for m in METRICS}
    return {**values, "valid_fraction": float(np.mean([o.valid for o in outcomes]))}


def _summary(run_dir, config, rows, base1, multi, base3) -> dict:
    from ropedyn.planning.closed_loop import normalised_scores

    keys = ("action_score", "action_score_wrapped", "state_score", "state_score_sum")
    keys += ("state_score_true_action", "cost", "iterations", "plan_seconds")
    out = {"run_dir": str(run_dir), "model": config.model, "preset": config.preset}
    out.update({k: _stats(rows, k) for k in keys})
    out["closed_loop"] = out["multi_step"] = None
    if base1 is not None:
        planned = {m: [r[f"sim_{m}"] for r in rows] for m in METRICS}
        out["closed_loop"] = {m: summarise(torch.tensor(planned[m])) for m in METRICS}
        out["closed_loop"]["valid_fraction"] = float(np.mean([r["sim_valid"] for r in rows]))
        out["closed_loop"]["normalised"] = normalised_scores(
            planned["iou"], [o.iou for o in base1.random], [o.iou for o in base1.truth]
        )
    if multi:
        out["multi_step"] = _outcome_stats(multi)
        out["multi_step"]["normalised"] = normalised_scores(
            [o.iou for o in multi], [o.iou for o in base3.random], [o.iou for o in base3.truth]
        )
    return out


def _baselines(frames, data, base1, base3) -> dict:
    from ropedyn.planning.trials import action_scores

    truth = {"closed_loop": None, "multi_step": None}
    rand = {"closed_loop": None, "multi_step": None, "action_score": None}
    rand["action_score_wrapped"] = None
    if base1 is not None:
        truth["closed_loop"] = _outcome_stats(base1.truth)
        rand["closed_loop"] = _outcome_stats(base1.random)
        executed = np.stack([o.actions[0] for o in base1.random])
        raw, wrapped = action_scores(executed, data.actions[frames])
        rand["action_score"] = summarise(torch.tensor(raw))
        rand["action_score_wrapped"] = summarise(torch.tensor(wrapped))
    if base3 is not None and base3.truth:
        truth["multi_step"] = _outcome_stats(base3.truth)
        rand["multi_step"] = _outcome_stats(base3.random)
    return {"ground_truth": truth, "random": rand}


def _settings(args, names, cem, closed, frames, starts, data) -> dict:
    return {
        "data": str(args.data),
        "runs": dict(zip(names, map(str, args.runs), strict=True)),
        "which": args.which,
        "split": args.split,
        "trials": args.trials,
        "multi_step_trials": len(starts),
        "multi_step_actions": 3,
        "seed": args.seed,
        "horizon": args.horizon,
        "mode": args.mode,
        "cem": asdict(cem),
        "closed_loop": closed,
        "device": str(args.device),
        "torch_threads": torch.get_num_threads(),
        "frames": [int(t) for t in frames],
        "multi_step_frames": [int(s) for s in starts],
        "action_units": "x, y px; l m; theta rad (raw difference; wrapped in *_wrapped)",
        "state_score": "pixel MSE, mean over the 2500 pixels (state_score_sum: the sum)",
    }


def _csv_rows(name, rows, base1, multi, base3, starts) -> list[dict]:
    out = []
    for i, row in enumerate(rows):
        r = {"run": name, "kind": "one_step", **row}
        if base1 is not None:
            r.update(_baseline_cells(base1, i, row["sim_iou"]))
        out.append(r)
    for i, o in enumerate(multi):
        r = {"run": name, "kind": "multi_step", "trial": i, "frame": int(starts[i])}
        r.update({f"sim_{m}": getattr(o, m) for m in METRICS} | {"sim_valid": o.valid})
        out.append(r | _baseline_cells(base3, i, o.iou))
    return out


def _baseline_cells(base, i: int, planned_iou: float) -> dict:
    truth, rand = base.truth[i], base.random[i]
    cells = {f"truth_{m}": getattr(truth, m) for m in METRICS}
    cells.update({f"random_{m}": getattr(rand, m) for m in METRICS})
    den = truth.iou - rand.iou
    cells["normalised_iou"] = (planned_iou - rand.iou) / den if abs(den) >= 1e-9 else ""
    return cells


def _write_csv(path: Path, rows: list[dict]) -> None:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(rows)


def _overlay(path: Path, data, frames, one, name: str) -> None:
    from ropedyn.planning.figures import OverlayCase, overlay_figure, pixels_per_metre

    cases = []
    for i, t in enumerate(frames[:OVERLAY_CASES]):
        row = one.rows[i]
        cases.append(
            OverlayCase(
                label=f"{name}, frame {int(t)}",
                current=data.masks[t],
                true_next=data.masks[t + 1],
                predicted=one.predictions[i],
                true_action=data.actions[t].astype(np.float64),
                planned_action=np.array([row[f"planned_{n}"] for n in "xylt"]),
                simulated=one.simulated[i],
            )
        )
    overlay_figure(cases, pixels_per_metre(data.camera), path)


def _print_table(results: dict, baselines: dict) -> None:
    def pm(d: dict | None, key: str) -> str:
        if d is None or d.get(key) is None:
            return "-"
        v = d[key]
        return f"{v['mean']:.4g} +- {v['std']:.2g}" if "std" in v else f"{v['mean']:.3g}"

    header = ("", "action score", "state score", "IoU 1 step", "normalised", "IoU 3 steps")
    print(f"{header[0]:<16}" + "".join(f"{h:>19}" for h in header[1:]))
    lines = {
        name: (pm(r, "action_score"), pm(r, "state_score"), pm(r["closed_loop"], "iou"))
        + (pm(r["closed_loop"], "normalised"), pm(r["multi_step"], "iou"))
        for name, r in results.items()
    }
    for which in ("ground_truth", "random"):
        b = baselines[which]
        if b["closed_loop"] is not None:
            cells = (pm(b, "action_score"), "-", pm(b["closed_loop"], "iou"), "-")
            lines[which] = cells + (pm(b["multi_step"], "iou"),)
    for name, cells in lines.items():
        print(f"{name:<16}" + "".join(f"{c:>19}" for c in cells))
