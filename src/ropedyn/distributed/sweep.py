"""A grid of train (+ evaluate) jobs: every combination of the given config values.

    from ropedyn.distributed.sweep import grid_jobs, run_sweep
    jobs = grid_jobs(get_preset("default"), {"model_config.latent_state": [20, 80],
                                              "train.seed": [0, 1]}, "train.h5", "sweep")
    summary = run_sweep(jobs, "sweep", workers=2)                # or ray_address="auto"

Each combination is one `ropedyn.distributed.jobs.TrainJob` whose run folder is
OUT/KEY-VALUE_KEY-VALUE (as `ropedyn train` writes it), so a rerun resumes unfinished runs and
keeps finished ones. With a held-out file every run is evaluated beside `copy` in its folder;
OUT/sweep.json and OUT/sweep.md gather the grid's results.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ropedyn.atomic import write_json_atomic, write_text_atomic
from ropedyn.config import RunConfig, for_model
from ropedyn.distributed.jobs import JobsFailed, TrainJob, run_jobs


def run_name(values: dict[str, Any]) -> str:
    """'latent_state-20_seed-1' for {'model_config.latent_state': 20, 'train.seed': 1};
    a list value joins with 'x' (channels [8, 16] -> '8x16')."""
    parts = []
    for key, value in values.items():
        text = "x".join(map(str, value)) if isinstance(value, list) else str(value)
        parts.append(f"{key.rsplit('.', 1)[-1]}-{re.sub(r'[^A-Za-z0-9.+-]+', '', text)}")
    return "_".join(parts) or "base"


def grid_points(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """Every combination of `grid`'s values, as {key: value}, in `itertools.product` order
    (the order of `grid_jobs`' jobs)."""
    return [dict(zip(grid, combo, strict=True)) for combo in itertools.product(*grid.values())]


def grid_jobs(
    base: RunConfig,
    grid: dict[str, list[Any]],
    data: str | Path,
    out: str | Path,
    test: str | Path | None = None,
) -> list[TrainJob]:
    """One TrainJob per combination of `grid`'s values (config keys as `with_overrides` takes
    them, 'model' included); a bad key or value is a ValueError naming it, before any runs."""
    for key, values in grid.items():
        if not values:
            raise ValueError(f"grid {key}: no values")
        if len(set(map(json.dumps, values))) != len(values):
            raise ValueError(f"grid {key}: a value is given twice")
    jobs = []
    for values in grid_points(grid):
        start = base
        if values.get("model", base.model) != base.model:  # that family's preset keys too
            start = for_model(base, values["model"])
        config = start.with_overrides(values)  # ValueError names an unknown key or bad value
        name = run_name(values)
        run_dir = Path(out) / name
        jobs.append(
            TrainJob(name, config.to_dict(), str(data), str(run_dir), evaluate_on=str(test or ""))
        )
    names = [j.name for j in jobs]
    if len(set(names)) != len(names):
        raise ValueError("two grid points give the same run name; use distinct values")
    return jobs


def run_sweep(
    jobs: list[TrainJob],
    out: str | Path,
    grid: dict[str, list[Any]],
    workers: int = 1,
    ray_address: str | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the grid's jobs (`grid_jobs(..., grid, ...)`, in its order); write OUT/sweep.json and
    OUT/sweep.md (also when some failed: the finished ones are kept and the error is raised
    after the files are written)."""
    from ropedyn.results import ResultSet

    with ResultSet(out, "sweep") as written:  # one sweep per folder; its summary as one set
        summary, failure = _sweep(jobs, written.staging, grid, workers, ray_address, log)
    if failure is not None:
        raise failure
    return summary


def _sweep(jobs, staging: Path, grid, workers, ray_address, log) -> tuple[dict, JobsFailed | None]:
    """Run the jobs and stage sweep.json and sweep.md; returns the summary and the failure to
    raise once they are published, if any."""
    failure = None
    try:
        results = run_jobs(jobs, workers, ray_address, log)
    except JobsFailed as err:
        results, failure = err.results, err
    rows = []
    for job, values in zip(jobs, grid_points(grid), strict=True):  # jobs: grid_jobs(grid)
        result = results.get(job.name)
        rows.append(
            {
                "run": job.name,
                "values": values,
                "result": None if result is None else asdict(result),
            }
        )
    summary = {"grid": grid, "runs": rows}
    write_json_atomic(staging / "sweep.json", summary)
    write_text_atomic(staging / "sweep.md", table(summary))
    return summary, failure


def table(summary: dict[str, Any]) -> str:
    """Markdown: each run's grid values, epochs, training minutes and, when evaluated, IoU
    and Chamfer at steps 1 and 10 beside `copy`'s."""
    keys = list(summary["grid"])
    head = [*keys, "epochs", "train min", "IoU@1", "IoU@10", "Chamfer@1", "Chamfer@10"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    copy = None
    for row in summary["runs"]:
        cells = [str(row["values"][k]) for k in keys]
        result = row["result"]
        if result is None:
            lines.append("| " + " | ".join(cells + ["failed"] + [""] * 5) + " |")
            continue
        cells += [str(result["epochs"]), f"{result['train_seconds'] / 60:.1f}"]
        ev = result.get("evaluation")
        if ev:
            run = ev[row["run"]]
            copy = ev["copy"]
            cells += [
                f"{run['iou'][0]:.3f}",
                f"{run['iou'][-1]:.3f}",
                f"{run['chamfer_px'][0]:.3f}",
                f"{run['chamfer_px'][-1]:.3f}",
            ]
        else:
            cells += ["-"] * 4
        lines.append("| " + " | ".join(cells) + " |")
    if copy is not None:
        cells = ["`copy`"] + [""] * (len(keys) - 1) + ["", ""]
        cells += [
            f"{copy['iou'][0]:.3f}",
            f"{copy['iou'][-1]:.3f}",
            f"{copy['chamfer_px'][0]:.3f}",
            f"{copy['chamfer_px'][-1]:.3f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
