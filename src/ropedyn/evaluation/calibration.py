"""The probability above which a run's predicted pixels count as rope, chosen on validation data.

A model predicts per-pixel probabilities; IoU, Chamfer distance, the centreline error and the
count of empty predictions need a mask, and take the pixels above a threshold. 0.5 is the
natural choice for a calibrated model, but where a rope one to two pixels wide may have moved
a model trained with summed BCE spreads its probability over several pixels, each below 0.5:
the default's one-step predictions leave much of the true rope below 0.5
(docs/studies/threshold.md). `calibrate_threshold` picks, from a fixed grid, the threshold
that gives the highest mean one-step IoU on windows of the *training* file's validation
split, never on the held-out file; `ropedyn calibrate RUN` writes it to RUN/calibration.json,
and `ropedyn evaluate` then binarises that run's predictions (and its reconstructions) there.
A run without the file is binarised at 0.5.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ropedyn.atomic import write_json_atomic
from ropedyn.evaluation.metrics import iou

DEFAULT_THRESHOLD = 0.5
GRID = tuple(round(0.1 + 0.05 * i, 2) for i in range(13))  # 0.10, 0.15, ..., 0.70
FILE = "calibration.json"


class CalibrationError(ValueError):
    """A calibration file that is unreadable or holds no valid threshold."""


def check_threshold(value: Any, where: str) -> float:
    """`value` as a float in (0, 1); a CalibrationError naming `where` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationError(f"{where}: the threshold must be a number, got {value!r}")
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise CalibrationError(f"{where}: the threshold must lie in (0, 1), got {value!r}")
    return float(value)


def calibrate_threshold(
    model: Any, windows: Any, grid: tuple[float, ...] = GRID, batch_size: int = 256
) -> dict[str, Any]:
    """The grid threshold of highest mean one-step IoU over every window of `windows` (the first
    transition of each), with the IoU of every grid value; ties go to the value nearest 0.5."""
    from ropedyn.evaluation.rollouts import predict_windows

    if len(windows) == 0:
        raise ValueError("calibration needs at least one window, got none")
    grid = tuple(check_threshold(t, "grid") for t in grid)
    totals = torch.zeros(len(grid), dtype=torch.float64)
    for lo in range(0, len(windows), batch_size):
        masks, actions = windows.batch(np.arange(lo, min(lo + batch_size, len(windows))))
        pred = predict_windows(model, masks[:, :2], actions[:, :1], "latent", batch_size)[:, 0]
        for i, t in enumerate(grid):
            totals[i] += iou(pred, masks[:, 1], t).double().sum()
    means = (totals / len(windows)).tolist()
    best = max(range(len(grid)), key=lambda i: (round(means[i], 12), -abs(grid[i] - 0.5)))
    return {
        "threshold": grid[best],
        "grid": list(grid),
        "iou_step1": means,
        "iou_step1_at_0.5": float(iou_at(means, grid, DEFAULT_THRESHOLD)),
        "n_windows": int(len(windows)),
    }


COPY_SIGMAS = (0.0, 0.5, 0.75, 1.0, 1.5, 2.0)
"""The blurs (pixels) `calibrate_copy` tries; 0 is the raw copy."""


def calibrate_copy(
    windows: Any,
    sigmas: tuple[float, ...] = COPY_SIGMAS,
    grid: tuple[float, ...] = GRID,
    batch_size: int = 1024,
) -> dict[str, Any]:
    """`copy_calibrated`'s blur and threshold: the pair of highest mean one-step IoU of the
    blurred x(t) against x(t+1) over every window of `windows`, as `calibrate_threshold`
    chooses a run's threshold (ties: the smaller blur, then the threshold nearest 0.5)."""
    from ropedyn.evaluation.baselines import gaussian_blur

    if len(windows) == 0:
        raise ValueError("calibration needs at least one window, got none")
    grid = tuple(check_threshold(t, "grid") for t in grid)
    totals = torch.zeros(len(sigmas), len(grid), dtype=torch.float64)
    for lo in range(0, len(windows), batch_size):
        masks, _ = windows.batch(np.arange(lo, min(lo + batch_size, len(windows))))
        for i, sigma in enumerate(sigmas):
            blurred = gaussian_blur(masks[:, 0], sigma)
            for j, t in enumerate(grid):
                totals[i, j] += iou(blurred, masks[:, 1], t).double().sum()
    means = (totals / len(windows)).tolist()
    pairs = [(i, j) for i in range(len(sigmas)) for j in range(len(grid))]
    best = max(pairs, key=lambda p: (round(means[p[0]][p[1]], 12), -p[0], -abs(grid[p[1]] - 0.5)))
    return {
        "sigma": float(sigmas[best[0]]),
        "threshold": grid[best[1]],
        "iou_step1_best": means[best[0]][best[1]],
        "sigmas": [float(s) for s in sigmas],
        "grid": list(grid),
        "iou_step1": means,
        "iou_step1_copy": means[sigmas.index(0.0)][grid.index(DEFAULT_THRESHOLD)]
        if 0.0 in sigmas and DEFAULT_THRESHOLD in grid
        else None,
        "n_windows": int(len(windows)),
    }


def iou_at(means: list[float], grid: tuple[float, ...], t: float) -> float:
    """The mean IoU of grid value t (NaN where t is not on the grid)."""
    return means[grid.index(t)] if t in grid else math.nan


def read_threshold(run: str | Path) -> tuple[float, str]:
    """(threshold, where it came from) for a run folder: its calibration.json's, else 0.5
    ("default"); shipped weights ('pretrained:NAME') their manifest entry's, else 0.5; a
    checkpoint file has no folder and gets 0.5."""
    from ropedyn import pretrained

    if pretrained.is_pretrained(run):
        name = str(run)[len(pretrained.PREFIX) :]
        chosen = pretrained.entry(name).get("calibration")
        if chosen is None:
            return DEFAULT_THRESHOLD, "default"
        return check_threshold(chosen.get("threshold"), f"{run} (manifest)"), f"{run} (manifest)"
    path = Path(run) / FILE
    if not Path(run).is_dir() or not path.exists():
        return DEFAULT_THRESHOLD, "default"
    return read_calibration(path)["threshold"], str(path)


def read_calibration(path: str | Path) -> dict[str, Any]:
    """A calibration.json's contents, its threshold checked; a CalibrationError naming the
    file when it is unreadable or holds no valid threshold."""
    path = Path(path)
    try:
        payload = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CalibrationError(f"{path}: not a readable calibration file ({err})") from None
    if not isinstance(payload, dict) or "threshold" not in payload:
        raise CalibrationError(f"{path}: no 'threshold' in it; run `ropedyn calibrate` again")
    payload["threshold"] = check_threshold(payload["threshold"], str(path))
    return payload


def calibrate_run(
    run_dir: str | Path,
    data_path: str | Path,
    split: str = "val",
    checkpoint: str = "best",
    device: str = "cpu",
    windows: Any = None,
) -> dict[str, Any]:
    """Choose a run folder's threshold on `split` of `data_path` and write RUN/calibration.json;
    returns what was written. `windows`: that split's one-step `RopeWindows`, when the caller
    has opened them already. A ValueError when the split has no one-step window."""
    from ropedyn.data.format import load_dataset
    from ropedyn.data.windows import RopeWindows
    from ropedyn.training.run import load_run

    if windows is None:
        windows = RopeWindows(load_dataset(data_path), 1, split, augment=False)
    model, _ = load_run(run_dir, checkpoint, device)
    result = calibrate_threshold(model, windows)
    result.update({"data": str(data_path), "split": split, "checkpoint": checkpoint})
    write_calibration(run_dir, result)
    return result


def calibrate_after_training(
    run_dir: str | Path, data_path: str | Path, device: str = "cpu"
) -> dict[str, Any] | None:
    """What every way of training does when a run finishes: calibrate it on its training
    file's validation split (`calibrate_run`). Kept as it is when RUN/calibration.json is
    newer than checkpoints/best.pt, as a resumed run that was already finished is; None when
    the file has no validation window (a file too small to split)."""
    run_dir = Path(run_dir)
    path, best = run_dir / FILE, run_dir / "checkpoints" / "best.pt"
    if path.is_file() and best.is_file() and path.stat().st_mtime_ns >= best.stat().st_mtime_ns:
        return read_calibration(path)
    try:
        return calibrate_run(run_dir, data_path, "val", "best", device)
    except ValueError as err:
        if isinstance(err, CalibrationError):
            raise
        return None


def summary(result: dict[str, Any]) -> str:
    """One line: the threshold and the one-step IoUs behind it."""
    return (
        f"threshold {result['threshold']:.2f} (one-step IoU {max(result['iou_step1']):.3f} on "
        f"{result['n_windows']} {result['split']} windows of {result['data']}; "
        f"{result['iou_step1_at_0.5']:.3f} at 0.5)"
    )


def write_calibration(run_dir: str | Path, result: dict[str, Any]) -> Path:
    """RUN/calibration.json, written atomically."""
    check_threshold(result.get("threshold"), "calibration")
    path = Path(run_dir) / FILE
    write_json_atomic(path, result)
    return path
