"""`ropedyn evaluate`: per-step multi-step prediction metrics of trained runs (SPEC section 7).

    ropedyn evaluate --runs runs/lld runs/e2c++ runs/e2c --data rope.h5 --split test \\
        --steps 10 --out eval/

Every run predicts the same windows (k = --steps consecutive valid transitions of the split;
`--split all` takes every window of the file, for a file held out as a whole) from x(0) and the
true actions, and so does every baseline (`ropedyn.evaluation.baselines`: `copy` repeats x(0)).
Writes, results first and figures drawn from them:

    DIR/metrics.json    {"runs": {NAME: ENTRY}, "baselines": {"copy": ENTRY}, "data": {...},
                         "evaluation": {...}}; ENTRY: {"steps": [1..k], METRIC: {"mean": [k],
                         "std": [k]}, "empty": [k], "empty_fraction": [k], "reconstruction":
                         {...}, "latent_units": {...}}; null where a value is undefined
    DIR/metrics.csv     long format: run, step, metric, mean, std (baselines as runs)
    DIR/comparison.npz  truth and each run's and baseline's predictions of three windows
    DIR/metrics.png     each metric against the step, all runs and baselines
    DIR/comparison.png  rows t = 0..k; per window a column group: truth, each run, each baseline

Metrics (docs/evaluation.md): iou, chamfer_px (pixels), mse and bce (per-pixel means) and, where
the data has centrelines and a camera, centreline_m (metres, `ropedyn.evaluation.centreline`):
its mean and std leave out empty predictions, which are counted per step in
"empty_predictions"; centreline_m_all charges them `empty_centreline_penalty_m` instead. Every
entry counts empty predictions (no pixel above 0.5) per step. A run's entry also has its
autoencoder's reconstruction of the evaluated windows' true frames and its live latent units
(`ropedyn.evaluation.reconstruction`); a baseline has none (null). --max-windows N keeps N
windows evenly spaced over the split (in order).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ropedyn.cli import CommandError
from ropedyn.config import DEVICES
from ropedyn.data.windows import SPLITS
from ropedyn.evaluation.baselines import BASELINES
from ropedyn.evaluation.predict import add_threads_argument
from ropedyn.evaluation.rollouts import MODES

N_CASES = 3  # windows in the comparison figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    add("--runs", nargs="+", required=True, help="run folders, in the order to report them")
    add("--data", required=True, help="HDF5 dataset file")
    add("--split", choices=SPLITS, default="test", help="default: test")
    add("--steps", type=int, default=10, help="prediction steps k (default: 10)")
    add("--out", required=True, help="output folder (created)")
    add("--mode", choices=MODES, default="image", help="rollout mode (default: image, the paper's)")
    add("--max-windows", type=int, help="evaluate at most N windows, evenly spaced")
    add("--names", nargs="+", help="one name per run (default: the run folders' names)")
    add("--checkpoint", choices=("best", "last"), default="best", help="default: best")
    add("--device", choices=DEVICES, default="auto", help="auto: CUDA when available, else CPU")
    add("--batch-size", type=int, default=256, help="windows per batch (default: 256)")
    add_threads_argument(parser)


def select_windows(n: int, max_windows: int | None) -> np.ndarray:
    """Indices 0..n-1, or max_windows of them evenly spaced (first and last included)."""
    if max_windows is None or max_windows >= n:
        return np.arange(n, dtype=np.int64)
    if max_windows < 1:
        raise CommandError(f"--max-windows must be at least 1, got {max_windows}")
    # Spacing (n - 1) / (m - 1) >= 1, so the rounded positions are distinct.
    return np.round(np.linspace(0, n - 1, max_windows)).astype(np.int64)


def run_names(runs: list[str], names: list[str] | None) -> list[str]:
    if names is not None and len(names) != len(runs):
        raise CommandError(f"--names gives {len(names)} names for {len(runs)} runs")
    names = names or [Path(r).resolve().name for r in runs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise CommandError(f"run names must be unique, {', '.join(twice)} repeats: use --names")
    taken = [n for n in names if n in BASELINES]
    if taken:
        raise CommandError(
            f"run name {taken[0]!r} is the name of a baseline that is always reported: use --names"
        )
    return names


def summarise_steps(scores: dict[str, torch.Tensor]) -> dict[str, Any]:
    """name -> N x k scores -> name -> {"mean": [k], "std": [k]} over the windows.

    NaN scores (empty predictions of centreline_m) are left out and counted per step in
    "empty_predictions"; a step with no value left has mean and std null. The 0/1 score
    "empty" (`evaluate_windows`) becomes "empty": [k] counts and "empty_fraction": [k]."""
    from ropedyn.evaluation.metrics import summarise

    out: dict[str, Any] = {}
    for name, values in scores.items():
        if name == "empty":
            counts = [int(c) for c in (values > 0.5).sum(dim=0)]
            n = values.shape[0]
            out["empty"] = counts
            out["empty_fraction"] = [c / n if n else None for c in counts]
            continue
        entry: dict[str, list] = {"mean": [], "std": [], "empty_predictions": []}
        for column in values.T:
            finite = column[~torch.isnan(column)]
            stats = summarise(finite) if finite.numel() else {"mean": None, "std": None}
            entry["mean"].append(stats["mean"])
            entry["std"].append(stats["std"])
            entry["empty_predictions"].append(int(column.numel() - finite.numel()))
        if name != "centreline_m":
            del entry["empty_predictions"]
        out[name] = entry
    return out


def run(args: argparse.Namespace) -> int:
    from ropedyn.data.format import load_dataset
    from ropedyn.evaluation.centreline import (
        DEFAULT_SPACING,
        empty_centreline_penalty_m,
        rope_height,
    )
    from ropedyn.evaluation.predict import check_run, load_model, open_windows, set_threads
    from ropedyn.evaluation.reconstruction import reconstruction_summary
    from ropedyn.evaluation.rollouts import evaluate_windows
    from ropedyn.evaluation.tables import reconstruction_table, step_tables

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out} is a file, not a folder")
    names = run_names(args.runs, args.names)
    for r in args.runs:  # every folder checked before any work
        check_run(r, args.checkpoint)
    if args.batch_size < 1:
        raise CommandError(f"--batch-size must be at least 1, got {args.batch_size}")
    set_threads(args.threads)
    data = load_dataset(args.data)
    windows = open_windows(data, args.steps, args.split, args.data)
    indices = select_windows(len(windows), args.max_windows)
    cases = select_windows(len(indices), N_CASES)  # positions into indices
    camera, centreline = _camera(data)
    height = rope_height(data.settings)
    if camera is not None:
        centreline.update(height_m=height, spacing_m=DEFAULT_SPACING, threshold=0.5)
        centreline["empty_penalty_m"] = empty_centreline_penalty_m(camera, height)

    steps = list(range(1, args.steps + 1))
    results: dict[str, Any] = {}
    kept = []
    for run_dir, name in zip(args.runs, names, strict=True):
        model, config = load_model(run_dir, args.checkpoint, args.device)
        scores, pred = evaluate_windows(
            model, windows, indices, args.mode, args.batch_size, camera, height, keep=cases
        )
        results[name] = {
            "run_dir": str(run_dir),
            "model": config.model,
            "steps": steps,
            **summarise_steps(scores),
            **reconstruction_summary(model, windows, indices, args.batch_size),
        }
        kept.append(pred[:, :, 0].numpy())  # C x k x 50 x 50
        iou = results[name]["iou"]["mean"]
        print(f"{name}: IoU step 1 {iou[0]:.3f}, step {args.steps} {iou[-1]:.3f}")
    baselines: dict[str, Any] = {}
    kept_baselines = []
    for name, baseline in BASELINES.items():
        scores, pred = evaluate_windows(
            baseline(), windows, indices, args.mode, args.batch_size, camera, height, keep=cases
        )
        baselines[name] = baseline_entry(name, steps, scores)
        kept_baselines.append(pred[:, :, 0].numpy())

    out.mkdir(parents=True, exist_ok=True)
    metrics = {
        "runs": results,
        "baselines": baselines,
        "data": {
            "path": str(args.data),
            "split": args.split,
            "n_windows": int(len(indices)),
            "n_windows_in_split": int(len(windows)),
            "window_starts": windows.starts[indices].tolist(),
            "centreline_m": centreline,
        },
        "evaluation": {
            "steps": args.steps,
            "mode": args.mode,
            "checkpoint": args.checkpoint,
            "max_windows": args.max_windows,
            "comparison_windows": indices[cases].tolist(),
        },
    }
    write_results(out, metrics)
    print()
    print(step_tables(_clean(metrics)))
    print()
    print(reconstruction_table(_clean(metrics)))
    print()
    truth = windows.batch(indices[cases])[0][:, :, 0].numpy()  # C x (k+1) x 50 x 50
    np.savez_compressed(
        out / "comparison.npz",
        truth=truth.astype(np.uint8),
        predictions=np.stack(kept).astype(np.float32),  # R x C x k x 50 x 50
        names=np.asarray(names),
        baseline_predictions=np.stack(kept_baselines).astype(np.float32),  # Bl x C x k x 50 x 50
        baseline_names=np.asarray(list(baselines)),
        windows=indices[cases],
        starts=windows.starts[indices[cases]],
    )
    draw_figures(out)
    print(f"wrote {out / 'metrics.json'}, metrics.csv, metrics.png, comparison.png")
    return 0


def baseline_entry(name: str, steps: list[int], scores: dict[str, torch.Tensor]) -> dict:
    """A baseline's metrics.json entry: a run's keys, null where a run has a trained model."""
    return {
        "run_dir": None,
        "model": name,
        "steps": steps,
        **summarise_steps(scores),
        "reconstruction": None,
        "latent_units": None,
    }


def _camera(data: Any) -> tuple[Any, dict[str, Any]]:
    """The dataset's Camera for centreline errors, or None, and what metrics.json records."""
    from ropedyn.sim.camera import Camera

    if data.centrelines is None:
        return None, {"available": False, "reason": "the data has no centrelines"}
    try:
        return Camera.from_dict(data.camera), {"available": True}
    except (KeyError, TypeError, ValueError) as err:
        return None, {"available": False, "reason": f"no usable camera in the data ({err!r})"}


def _clean(value: Any) -> Any:
    """NaN and inf -> None, so metrics.json is strict JSON."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_results(out: Path, metrics: dict[str, Any]) -> None:
    """DIR/metrics.json and DIR/metrics.csv (run, step, metric, mean, std; empty for null).

    The CSV has the runs and then the baselines (under their names, e.g. `copy`), every
    per-step metric, and `empty_fraction` (its fraction as the mean, no std)."""
    from ropedyn.evaluation.tables import entries

    metrics = _clean(metrics)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    with open(out / "metrics.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["run", "step", "metric", "mean", "std"])
        for name, result in entries(metrics):
            for metric, entry in result.items():
                if metric == "empty_fraction":
                    entry = {"mean": entry, "std": [None] * len(entry)}
                if not isinstance(entry, dict) or "mean" not in entry:
                    continue
                for i, step in enumerate(result["steps"]):
                    mean, std = (entry[key][i] for key in ("mean", "std"))
                    blank = ["" if v is None else v for v in (mean, std)]
                    writer.writerow([name, step, metric, *blank])


def draw_figures(out: Path) -> None:
    """metrics.png from metrics.json and comparison.png from comparison.npz, both in `out`."""
    from ropedyn.evaluation.figures import draw_comparison, draw_metric_curves

    metrics = json.loads((out / "metrics.json").read_text())
    draw_metric_curves(metrics, out / "metrics.png")
    with np.load(out / "comparison.npz") as z:
        cases = zip(z["windows"], z["starts"], strict=True)
        labels = [f"window {w} (frame {s})" for w, s in cases]
        names = [str(n) for n in z["names"]]
        preds = z["predictions"]
        if "baseline_predictions" in z.files:  # files written before baselines have none
            names += [str(n) for n in z["baseline_names"]]
            preds = np.concatenate([preds, z["baseline_predictions"]])
        draw_comparison(z["truth"], preds, names, out / "comparison.png", labels)
