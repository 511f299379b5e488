"""plan.json, trials.csv, the printed table and the figures of a planning study (`protocol`).

The layout of plan.json is documented in docs/planning.md; every number there is computed here
from the per-trial results, nothing else.
"""

from __future__ import annotations

import csv
import io
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from ropedyn.atomic import write_json_atomic, write_text_atomic
from ropedyn.evaluation.intervals import RESAMPLES, SEED, episode_intervals
from ropedyn.evaluation.metrics import summarise
from ropedyn.planning.closed_loop import normalised_scores
from ropedyn.planning.goals import summarise_episodes
from ropedyn.planning.oracle import oracle_cem
from ropedyn.planning.protocol import RunResult, StudyResult
from ropedyn.planning.trials import action_scores

METRICS = ("iou", "chamfer_px", "centreline_m")
OVERLAY_CASES = 3
_ONE_STEP_KEYS = ("action_score", "action_score_wrapped", "state_score", "state_score_sum")
_ONE_STEP_KEYS += ("state_score_true_action", "cost", "iterations", "plan_seconds")


def _stats(values) -> dict[str, float]:
    return summarise(torch.tensor(np.asarray(values, dtype=np.float64)))


def _ci(values, frames, result: StudyResult) -> list[float] | None:
    """The 95% interval of the mean of per-trial `values` (trials at `frames`), resampling
    whole episodes; None without episode ids or with fewer than two episodes."""
    if result.episode_of is None:
        return None
    episodes = result.episode_of[np.asarray(frames, dtype=np.int64)]
    return episode_intervals(np.asarray(values, dtype=np.float64), episodes)[0]


def _with_ci(values, frames, result: StudyResult) -> dict:
    return {**_stats(values), "ci": _ci(values, frames, result)}


def _goals(result: StudyResult, episodes_by_k: dict[int, list]) -> dict[str, dict] | None:
    if not episodes_by_k:
        return None
    out = {}
    for k, episodes in episodes_by_k.items():
        entry = summarise_episodes(episodes, result.study.max_actions)
        frames = [e.frame for e in episodes]
        reached = [float(e.success_at is not None) for e in episodes]
        entry["success_rate_ci"] = _ci(reached, frames, result)
        out[str(k)] = entry
    return out


def run_summary(result: StudyResult, name: str, run_dir, config) -> dict:
    """plan.json's runs.NAME."""
    out = {"run_dir": str(run_dir), "model": config.model, "preset": config.preset}
    out.update(_planner_summary(result, result.runs[name]))
    return out


def oracle_summary(result: StudyResult) -> dict | None:
    """plan.json's baselines.oracle: the fields of a run, with the oracle's search settings."""
    if result.oracle is None:
        return None
    cem = oracle_cem(result.study.oracle_population, result.study.cem)
    out = {
        "model": "simulator",
        "population": cem.population,
        "elites": cem.elites,
        "max_iterations": cem.max_iterations,
        "simulated_per_plan": _stats([r["simulated"] for r in result.oracle.one_step.rows]),
    }
    out.update(_planner_summary(result, result.oracle))
    return out


def _planner_summary(result: StudyResult, run: RunResult) -> dict:
    rows = run.one_step.rows
    out = {k: _stats([r[k] for r in rows]) for k in _ONE_STEP_KEYS}
    out["closed_loop"] = None
    base = result.baselines
    if base is not None:
        planned = {m: [r[f"sim_{m}"] for r in rows] for m in METRICS}
        closed = {m: _with_ci(planned[m], result.frames, result) for m in METRICS}
        closed["valid_fraction"] = float(np.mean([r["sim_valid"] for r in rows]))
        truth = base.per_trial("truth", "iou")
        closed["normalised"] = normalised_scores(
            planned["iou"], base.per_trial("random", "iou"), truth
        )
        closed["normalised_vs_no_op"] = normalised_scores(
            planned["iou"], base.per_trial("no_op", "iou"), truth
        )
        closed["iou_minus_no_op"] = _with_ci(
            np.asarray(planned["iou"]) - base.per_trial("no_op", "iou"), result.frames, result
        )
        out["closed_loop"] = closed
    out["goals"] = _goals(result, run.goals)
    return out


def baselines_summary(result: StudyResult, data) -> dict:
    """plan.json's baselines: ground_truth, random (mean of its draws per trial), no_op."""
    base = result.baselines
    out = {w: {"closed_loop": None} for w in ("ground_truth", "random", "no_op")}
    out["random"].update({"action_score": None, "action_score_wrapped": None})
    if base is not None:
        for which, key in (("ground_truth", "truth"), ("random", "random"), ("no_op", "no_op")):
            closed = {m: _with_ci(base.per_trial(key, m), result.frames, result) for m in METRICS}
            if key != "no_op":
                outcomes = base.truth if key == "truth" else [o for d in base.random for o in d]
                closed["valid_fraction"] = float(np.mean([o.valid for o in outcomes]))
            out[which]["closed_loop"] = closed
        out["random"]["draws_per_trial"] = len(base.random[0]) if base.random else 0
        truth = data.actions[result.frames].astype(np.float64)
        draws = np.stack([[o.actions[0] for o in d] for d in base.random])  # trials x draws x 4
        raw, wrapped = action_scores(draws, truth[:, None, :])
        out["random"]["action_score"] = _stats(raw.mean(axis=1))
        out["random"]["action_score_wrapped"] = _stats(wrapped.mean(axis=1))
    for which in out:
        out[which]["goals"] = _goals(result, result.goal_baselines.get(which, {}))
    oracle = oracle_summary(result)
    if oracle is not None:
        out["oracle"] = oracle
    return out


def settings(result: StudyResult, data_path, run_dirs: dict, which: str) -> dict:
    study = result.study
    return {
        "data": str(data_path),
        "runs": {name: str(path) for name, path in run_dirs.items()},
        "which": which,
        "split": study.split,
        "trials": study.trials,
        "seed": study.seed,
        "horizon": study.horizon,
        "mode": study.mode,
        "cost": study.cost,
        "cem": asdict(study.cem),
        "closed_loop": study.closed_loop,
        "random_draws": study.random_draws,
        "goal_steps": list(result.goal_frames),
        "goal_trials": {str(k): len(v) for k, v in result.goal_frames.items()},
        "max_actions": study.max_actions,
        "success_m": study.success_m,
        "device": str(study.device),
        "intervals": f"95%, resampling whole episodes ({RESAMPLES} resamples, seed {SEED}): "
        "closed_loop.*.ci and goals.K.success_rate_ci",
        "oracle": study.oracle,
        "oracle_population": study.oracle_population if study.oracle else None,
        "torch_threads": torch.get_num_threads(),
        "frames": [int(t) for t in result.frames],
        "goal_frames": {str(k): [int(s) for s in v] for k, v in result.goal_frames.items()},
        "action_units": "x, y px; l m; theta rad (raw difference; wrapped in *_wrapped)",
        "state_score": "pixel MSE, mean over the 2500 pixels (state_score_sum: the sum)",
        "normalised": "per-trial (planned - zero) / (truth - zero) on closed-loop IoU; zero is "
        "the mean of the random draws (normalised) or doing nothing (normalised_vs_no_op)",
    }


def build_report(result: StudyResult, data, data_path, run_dirs: dict, configs: dict, which):
    runs = {n: run_summary(result, n, run_dirs[n], configs[n]) for n in result.runs}
    return {
        "runs": runs,
        "baselines": baselines_summary(result, data),
        "settings": settings(result, data_path, run_dirs, which),
    }


# -- trials.csv ------------------------------------------------------------------------------


def csv_rows(result: StudyResult) -> list[dict]:
    """One row per one-step trial and run, then one per goal episode and policy."""
    out, base = [], result.baselines
    planners = dict(result.runs)
    if result.oracle is not None:
        planners["oracle"] = result.oracle
    for name, run in planners.items():
        for i, row in enumerate(run.one_step.rows):
            r = {"run": name, "kind": "one_step", **row}
            if base is not None:
                for which, key in (("truth", "truth"), ("random", "random"), ("no_op", "no_op")):
                    r.update({f"{which}_{m}": float(base.per_trial(key, m)[i]) for m in METRICS})
            out.append(r)
    policies = {name: run.goals for name, run in planners.items()}
    policies.update(result.goal_baselines)
    for name, by_k in policies.items():
        for k, episodes in by_k.items():
            for i, e in enumerate(episodes):
                out.append(
                    {
                        "run": name,
                        "kind": f"goal_{k}",
                        "trial": i,
                        "frame": e.frame,
                        "success_at": "" if e.success_at is None else e.success_at,
                        "actions_taken": e.actions_taken,
                        **{f"sim_{m}": e.final[m] for m in METRICS},
                        "start_centreline_m": e.start["centreline_m"],
                    }
                )
    return out


def write_csv(path: Path, rows: list[dict]) -> None:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields, restval="")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buffer.getvalue())


def write_json(path: Path, report: dict) -> None:
    write_json_atomic(path, report)


def write_outputs(folder: Path, result: StudyResult, data, report: dict) -> list[Path]:
    """plan.json, trials.csv and the figures into `folder` (created); returns the paths. A
    command writes them into its `ropedyn.results.ResultSet`'s staging folder."""
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "plan.json", report)
    write_csv(folder / "trials.csv", csv_rows(result))
    return [
        folder / "plan.json",
        folder / "trials.csv",
        *write_figures(folder, result, data, report),
    ]


# -- printed table ---------------------------------------------------------------------------


def _pm(d: dict | None, key: str, digits: int = 3) -> str:
    if d is None or d.get(key) is None:
        return "-"
    v = d[key]
    if v.get("mean") is None:
        return "-"
    return f"{v['mean']:.{digits}f} +- {v['std']:.2f}" if "std" in v else f"{v['mean']:.3f}"


def format_tables(report: dict) -> str:
    """The one-step table (Table I and closed loop) and the goal table, as printed."""
    runs, base = report["runs"], report["baselines"]
    lines = ["one-step goals (closed-loop IoU; normalised: 0 = random / no-op, 1 = truth)"]
    head = ("", "action score", "IoU", "centreline cm", "norm. random", "norm. no-op")
    lines.append(f"{head[0]:<14}" + "".join(f"{h:>18}" for h in head[1:]))

    def cm(d):
        if d is None:
            return "-"
        c = d["centreline_m"]
        return f"{100 * c['mean']:.2f} +- {100 * c['std']:.2f}"

    for name, r in runs.items():
        c = r["closed_loop"]
        cells = (_pm(r, "action_score", 1), _pm(c, "iou"), cm(c))
        cells += (_pm(c, "normalised", 2), _pm(c, "normalised_vs_no_op", 2))
        lines.append(f"{name:<14}" + "".join(f"{x:>18}" for x in cells))
    for which in ("oracle", "ground_truth", "random", "no_op"):
        if which not in base:
            continue
        c = base[which]["closed_loop"]
        if c is not None:
            norm = ("-", "-")
            if which == "oracle":
                norm = (_pm(c, "normalised", 2), _pm(c, "normalised_vs_no_op", 2))
            cells = (_pm(base[which], "action_score", 1), _pm(c, "iou"), cm(c), *norm)
            lines.append(f"{which:<14}" + "".join(f"{x:>18}" for x in cells))
    policies = {n: r["goals"] for n, r in runs.items() if r["goals"]}
    policies.update({w: base[w]["goals"] for w in base if base[w]["goals"]})
    if policies:
        ks = list(next(iter(policies.values())))
        lines.append("")
        lines.append(
            "multi-step goals (success: centreline within "
            f"{100 * report['settings']['success_m']:.0f} cm; success rate, final "
            "centreline cm, actions taken)"
        )
        lines.append(f"{'':<14}" + "".join(f"{'k = ' + k:>30}" for k in ks))
        for name, by_k in policies.items():
            cells = []
            for k in ks:
                g = by_k[k]
                cells.append(
                    f"{g['success_rate']:.2f} {100 * g['centreline_m']['mean']:6.2f} "
                    f"{g['actions_taken']['mean']:5.1f}"
                )
            lines.append(f"{name:<14}" + "".join(f"{c:>30}" for c in cells))
    return "\n".join(lines)


# -- figures ---------------------------------------------------------------------------------


def write_figures(out: Path, result: StudyResult, data, report: dict) -> list[Path]:
    """overlay.png (one-step trials of the first run), and with goals episode.png and
    success.png. Returns the paths written."""
    from ropedyn.planning.figures import (
        OverlayCase,
        episode_figure,
        overlay_figure,
        pixels_per_metre,
        success_figure,
    )

    ppm = pixels_per_metre(data.camera)
    name, run = next(iter(result.runs.items()), ("oracle", result.oracle))
    cases = []
    for i, t in enumerate(result.frames[:OVERLAY_CASES]):
        row = run.one_step.rows[i]
        cases.append(
            OverlayCase(
                label=f"{name}, frame {int(t)}",
                current=data.masks[t],
                true_next=data.masks[t + 1],
                predicted=run.one_step.predictions[i],
                true_action=data.actions[t].astype(np.float64),
                planned_action=np.array([row[f"planned_{n}"] for n in "xylt"]),
                simulated=run.one_step.simulated[i],
            )
        )
    paths = [overlay_figure(cases, ppm, out / "overlay.png")]
    if run.goals:
        k = max(run.goals)
        episode = run.goals[k][0]
        paths.append(
            episode_figure(
                episode,
                data.masks[episode.frame],
                data.masks[episode.frame + k],
                ppm,
                f"{name}, goal k = {k} from frame {episode.frame}",
                out / "episode.png",
            )
        )
        curves = {n: r["goals"] for n, r in report["runs"].items() if r["goals"]}
        curves.update({w: b["goals"] for w, b in report["baselines"].items() if b["goals"]})
        paths.append(success_figure(curves, out / "success.png"))
    return paths
