"""The ten-step evaluation protocol's pieces (docs/design.md, Evaluation), as functions on
data: which windows, per-step summaries, the baseline entries, metrics.json / metrics.csv and
the figures drawn from them. `ropedyn evaluate` (`ropedyn.commands.evaluate`) strings them
together; the files are described there and in docs/evaluation.md.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ropedyn.atomic import atomic_path, json_sha256, read_npz, write_npz_atomic, write_text_atomic
from ropedyn.evaluation.intervals import RESAMPLES, episode_intervals
from ropedyn.evaluation.intervals import SEED as BOOTSTRAP_SEED


def select_windows(n: int, max_windows: int | None) -> np.ndarray:
    """Indices 0..n-1, or max_windows of them evenly spaced (first and last included)."""
    if max_windows is None or max_windows >= n:
        return np.arange(n, dtype=np.int64)
    if max_windows < 1:
        raise ValueError(f"max_windows must be at least 1, got {max_windows}")
    # Spacing (n - 1) / (m - 1) >= 1, so the rounded positions are distinct.
    return np.round(np.linspace(0, n - 1, max_windows)).astype(np.int64)


def summarise_steps(
    scores: dict[str, torch.Tensor], episodes: np.ndarray | None = None
) -> dict[str, Any]:
    """name -> N x k scores -> name -> {"mean": [k], "std": [k]} over the windows; with the
    episode of each window (N,), also "ci": [k] 95% intervals of the mean that resample whole
    episodes (`ropedyn.evaluation.intervals`).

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
        if episodes is not None:
            entry["ci"] = episode_intervals(values.double().numpy(), episodes)
        out[name] = entry
    return out


PAIRED = {"iou": "higher", "chamfer_px": "lower"}
"""The metrics compared window by window with `copy` (`paired_difference`), and which way is
better."""


def paired_difference(
    scores: dict[str, torch.Tensor],
    reference: dict[str, torch.Tensor],
    episodes: np.ndarray | None = None,
) -> dict[str, dict[str, list]]:
    """A run's scores minus a reference's (`copy`) on the same windows, per PAIRED metric.

    metric -> {"diff": [k] mean of run - reference, "se": [k] its standard error over the
    windows (the paired one: std of the differences / sqrt n, which treats overlapping
    windows as independent), "better_fraction": [k] the fraction of windows where the run is
    strictly better, "n": [k] windows where both are finite; with the episode of each window
    (N,), "ci": [k] the 95% interval of the difference resampling whole episodes}. Null where
    fewer than two windows are finite."""
    out: dict[str, dict[str, list]] = {}
    for metric, better in PAIRED.items():
        if metric not in scores or metric not in reference:
            continue
        diff = (scores[metric] - reference[metric]).double()  # N x k
        entry: dict[str, list] = {"diff": [], "se": [], "better_fraction": [], "n": []}
        for column in diff.T:
            d = column[torch.isfinite(column)]
            n = int(d.numel())
            entry["n"].append(n)
            if n < 2:
                for key in ("diff", "se", "better_fraction"):
                    entry[key].append(None)
                continue
            wins = (d > 0) if better == "higher" else (d < 0)
            entry["diff"].append(float(d.mean()))
            entry["se"].append(float(d.std(unbiased=True) / math.sqrt(n)))
            entry["better_fraction"].append(float(wins.double().mean()))
        if episodes is not None:
            entry["ci"] = episode_intervals(diff.numpy(), episodes)
        out[metric] = entry
    return out


def baseline_entry(
    name: str,
    steps: list[int],
    scores: dict[str, torch.Tensor],
    episodes: np.ndarray | None = None,
    threshold: dict | None = None,
) -> dict:
    """A baseline's metrics.json entry: a run's keys, null where a run has a trained model.
    threshold: where its predictions were cut (its `cut()`)."""
    return {
        "run_dir": None,
        "model": name,
        "threshold": threshold,
        "steps": steps,
        **summarise_steps(scores, episodes),
        "reconstruction": None,
        "latent_units": None,
        "vs_copy": None,
        "vs_copy_calibrated": None,
    }


def centreline_camera(data: Any) -> tuple[Any, dict[str, Any]]:
    """The dataset's Camera for centreline errors, or None, and what metrics.json records."""
    from ropedyn.camera import Camera

    if data.centrelines is None:
        return None, {"available": False, "reason": "the data has no centrelines"}
    try:
        return Camera.from_dict(data.camera), {"available": True}
    except (KeyError, TypeError, ValueError) as err:
        return None, {"available": False, "reason": f"no usable camera in the data ({err!r})"}


def clean(value: Any) -> Any:
    """NaN and inf -> None, so metrics.json is strict JSON."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_results(out: Path, metrics: dict[str, Any]) -> None:
    """DIR/metrics.json and DIR/metrics.csv (run, step, metric, mean, std; empty for null).

    The CSV has the runs and then the baselines (under their names, e.g. `copy`), every
    per-step metric, and `empty_fraction` (its fraction as the mean, no std)."""
    from ropedyn.evaluation.tables import entries

    metrics = clean(metrics)
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    with atomic_path(out / "metrics.csv") as tmp, open(tmp, "w", newline="") as fh:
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


def centreline_setup(data: Any) -> tuple[Any, float, dict[str, Any]]:
    """(camera or None, rope height in m, what metrics.json records under data.centreline_m)."""
    from ropedyn.evaluation.centreline import (
        DEFAULT_SPACING,
        empty_centreline_penalty_m,
        rope_height,
    )

    camera, centreline = centreline_camera(data)
    height = rope_height(data.settings)
    if camera is not None:
        centreline.update(height_m=height, spacing_m=DEFAULT_SPACING, threshold=0.5)
        centreline["empty_penalty_m"] = empty_centreline_penalty_m(camera, height)
    return camera, height, centreline


def model_entry(
    model: Any,
    windows: Any,
    indices: np.ndarray,
    mode: str,
    batch_size: int,
    camera: Any,
    height: float,
    keep: np.ndarray,
    copy_scores: dict[str, torch.Tensor] | None = None,
    threshold: float = 0.5,
    episodes: np.ndarray | None = None,
    calibrated_copy_scores: dict[str, torch.Tensor] | None = None,
) -> tuple[dict[str, Any], np.ndarray, dict[str, torch.Tensor]]:
    """One model's metrics.json entry (steps, per-step metrics, reconstruction, latent units;
    with copy_scores, `copy`'s per-window scores on the same windows, also "vs_copy", the
    `paired_difference`; no "vs_first", which `evaluate_runs` adds, and no run_dir or name)
    over windows[indices], its predictions of the windows at positions `keep` of `indices`:
    C x k x 50 x 50, and its per-window scores (metric -> N x k). Its predicted and
    reconstructed pixels are rope above `threshold`. episodes: each window's episode (N,),
    for intervals that resample whole episodes ("ci"). calibrated_copy_scores: those of
    `copy_calibrated`, for "vs_copy_calibrated" as "vs_copy"."""
    from ropedyn.evaluation.reconstruction import reconstruction_summary
    from ropedyn.evaluation.rollouts import evaluate_windows

    scores, pred = evaluate_windows(
        model, windows, indices, mode, batch_size, camera, height, keep=keep, threshold=threshold
    )
    entry = {
        "steps": list(range(1, windows.k + 1)),
        **summarise_steps(scores, episodes),
        **reconstruction_summary(model, windows, indices, batch_size, threshold),
    }
    if copy_scores is not None:
        entry["vs_copy"] = paired_difference(scores, copy_scores, episodes)
    if calibrated_copy_scores is not None:
        entry["vs_copy_calibrated"] = paired_difference(scores, calibrated_copy_scores, episodes)
    return entry, pred[:, :, 0].numpy(), scores


def baseline_entries(
    windows: Any,
    indices: np.ndarray,
    mode: str,
    batch_size: int,
    camera: Any,
    height: float,
    keep: np.ndarray,
    episodes: np.ndarray | None = None,
    copy_calibration: dict | None = None,
) -> tuple[dict[str, Any], list[np.ndarray], dict[str, dict[str, torch.Tensor]]]:
    """Every baseline's entry (`baseline_entry`) and predictions, as `model_entry` gives them,
    and each one's per-window scores (name -> metric -> N x k). copy_calibration: {"sigma",
    "threshold", "source"} of `copy_calibrated` (default: the shipped `COPY_SIGMA`,
    `COPY_THRESHOLD`). Each baseline says where its predictions are cut (`cut()`)."""
    from ropedyn.evaluation.baselines import BASELINES, CalibratedCopyBaseline
    from ropedyn.evaluation.rollouts import evaluate_windows

    steps = list(range(1, windows.k + 1))
    entries, kept, raw = {}, [], {}
    for name, kind in BASELINES.items():
        if kind is CalibratedCopyBaseline and copy_calibration:  # chosen on another file
            c = copy_calibration
            baseline = kind(c["sigma"], c["threshold"], c["source"])
        else:
            baseline = kind()
        scores, pred = evaluate_windows(
            baseline, windows, indices, mode, batch_size, camera, height, keep, baseline.threshold
        )
        entries[name] = baseline_entry(name, steps, scores, episodes, baseline.cut())
        kept.append(pred[:, :, 0].numpy())
        raw[name] = scores
    return entries, kept, raw


def write_comparison(
    out: Path,
    windows: Any,
    windows_kept: np.ndarray,
    names: list[str],
    predictions: list[np.ndarray],
    baseline_names: list[str],
    baseline_predictions: list[np.ndarray],
) -> None:
    """DIR/comparison.npz: the truth of windows[windows_kept] and each run's and baseline's
    predictions of them (each C x k x 50 x 50)."""
    truth = windows.batch(windows_kept)[0][:, :, 0].numpy()  # C x (k+1) x 50 x 50
    arrays = {
        "truth": truth.astype(np.uint8),
        "predictions": np.stack(predictions).astype(np.float32),  # R x C x k x 50 x 50
        "names": np.asarray(names),
        "baseline_predictions": np.stack(baseline_predictions).astype(np.float32),
        "baseline_names": np.asarray(baseline_names),
        "windows": windows_kept,
        "starts": windows.starts[windows_kept],
    }
    with atomic_path(out / "comparison.npz") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


N_CASES = 3
"""Windows drawn in the comparison figure, evenly spaced over the evaluated ones."""


@dataclass(frozen=True)
class EvaluationSettings:
    """How a ten-step evaluation runs; saved as metrics.json's "evaluation" entry."""

    steps: int = 10
    split: str = "test"
    mode: str = "image"
    checkpoint: str = "best"
    max_windows: int | None = None
    batch_size: int = 256
    threshold: float | None = None
    """Binarise every run at this; None: each run's own (`calibration.read_threshold`)."""
    copy_calibration: dict | None = None
    """`copy_calibrated`'s {"sigma", "threshold", "source"}; None: the shipped values."""


@dataclass
class Evaluation:
    """`evaluate_runs`'s result: metrics.json's tree and what the comparison figure draws."""

    metrics: dict[str, Any]
    windows: Any
    case_windows: np.ndarray
    predictions: list[np.ndarray]
    baseline_predictions: list[np.ndarray]

    def publish(self, out: str | Path) -> None:
        """`write` as one result set in `out` (`ropedyn.results.ResultSet`): readers see the
        old set or the new one, never a mix."""
        from ropedyn.results import ResultSet

        with ResultSet(out, "evaluate") as results:
            self.write(results.staging)

    def write(self, out: Path) -> None:
        """metrics.json, metrics.csv, comparison.npz and both figures into `out` (created);
        `publish` writes them as a result set."""
        out.mkdir(parents=True, exist_ok=True)
        write_results(out, self.metrics)
        names = list(self.metrics["runs"])
        write_comparison(
            out,
            self.windows,
            self.case_windows,
            names,
            self.predictions,
            list(self.metrics["baselines"]),
            self.baseline_predictions,
        )
        draw_figures(out)


def evaluate_runs(
    runs: dict[str, tuple[Any, Any, Any]],
    data: Any,
    windows: Any,
    settings: EvaluationSettings,
    data_path: Any = None,
    progress: Any = None,
    kept: str | Path | None = None,
) -> Evaluation:
    """The ten-step evaluation of every run and baseline on the same windows.

    runs: name -> (model in eval mode, its RunConfig, its run folder); windows: the split's
    `RopeWindows` of settings.steps transitions. progress(name, entry) is called after each run.
    Every run is compared window by window with `copy` ("vs_copy") and every run after the
    first with the first ("vs_first"), so that two models' difference comes with its paired
    standard error. kept: a folder (`KEPT` in an output folder) where each run's entry, its
    per-window scores and its drawn predictions are kept, and from where a run evaluated again
    alike (the same weights, data file, settings, threshold and code: `RunResults`) is taken
    instead of computed; None keeps nothing."""
    from ropedyn.evaluation.baselines import BASELINES
    from ropedyn.evaluation.calibration import read_threshold

    taken = sorted(set(runs) & set(BASELINES))
    if taken:
        raise ValueError(f"run name {taken[0]!r} is the name of a baseline that is always reported")
    indices = select_windows(len(windows), settings.max_windows)
    cases = select_windows(len(indices), N_CASES)  # positions into indices
    camera, height, centreline = centreline_setup(data)
    how = (settings.mode, settings.batch_size, camera, height, cases)
    episodes = data.episode_of_frame()[windows.starts[indices]]  # for the intervals
    # the baselines first: every run is then compared with `copy` window by window
    baselines, kept_baselines, raw = baseline_entries(
        windows, indices, *how, episodes, settings.copy_calibration
    )
    results: dict[str, Any] = {}
    predictions = []
    first = None
    digest = _data_digest(data_path)
    store = None if kept is None or not digest else RunResults(kept)
    for name, (model, config, run_dir) in runs.items():
        if settings.threshold is not None:
            threshold, source = settings.threshold, "--threshold"
        else:
            threshold, source = read_threshold(run_dir)
        key = _run_key(run_dir, settings, digest, indices, threshold)
        found = None if store is None or key is None else store.get(name, key)
        if found is None:
            entry, pred, scores = model_entry(
                model,
                windows,
                indices,
                *how,
                copy_scores=raw["copy"],
                threshold=threshold,
                episodes=episodes,
                calibrated_copy_scores=raw["copy_calibrated"],
            )
            if store is not None and key is not None:
                store.put(name, key, entry, pred, scores)
        else:
            entry, pred, scores = found
        if first is not None:
            diff = paired_difference(scores, first[1], episodes)
            entry = {**entry, "vs_first": {"run": first[0], **diff}}
        first = first or (name, scores)
        results[name] = {
            "run_dir": str(run_dir),
            "model": config.model,
            "threshold": {"value": threshold, "source": source},
            **entry,
        }
        predictions.append(pred)
        if progress is not None:
            progress(name, entry)
    if store is not None:
        store.keep_only()
    metrics = {
        "runs": results,
        "baselines": baselines,
        "data": {
            "path": str(data_path),
            **digest,
            "split": settings.split,
            "n_windows": int(len(indices)),
            "n_windows_in_split": int(len(windows)),
            "window_starts": windows.starts[indices].tolist(),
            "centreline_m": centreline,
        },
        "evaluation": {
            **asdict(settings),
            "comparison_windows": indices[cases].tolist(),
            "intervals": {
                "kind": "95% cluster bootstrap over episodes",
                "resamples": RESAMPLES,
                "seed": BOOTSTRAP_SEED,
                "episodes": int(len(np.unique(episodes))),
            },
        },
    }
    return Evaluation(metrics, windows, indices[cases], predictions, kept_baselines)


KEPT = ".per-run"
"""An evaluation's output folder keeps each run's results in OUT/.per-run/ (`RunResults`)."""


def _data_digest(data_path: Any) -> dict[str, Any]:
    """{"bytes", "sha256"} of the data file, or {} without one."""
    if data_path is None or not Path(data_path).is_file():
        return {}
    from ropedyn.training.run import data_fingerprint

    found = data_fingerprint(data_path)
    return {"bytes": found["data_bytes"], "sha256": found["data_sha256"]}


def _run_key(run_dir, settings, digest, indices, threshold) -> dict[str, Any] | None:
    """What one run's evaluation depends on, or None for a run whose weights cannot be named
    (`checkpoint_fingerprint`): such a run is always evaluated."""
    from ropedyn.training.run import checkpoint_fingerprint, code_fingerprint

    try:
        weights = checkpoint_fingerprint(run_dir, settings.checkpoint)
    except (OSError, ValueError, TypeError):
        return None
    return {
        "code": code_fingerprint(),
        "settings": asdict(settings),
        "data": digest,
        "windows": np.asarray(indices).tolist(),
        "threshold": threshold,
        "weights": weights,
    }


class RunResults:
    """Each evaluated run's entry (without "vs_first", which depends on the first run), its
    per-window scores and its drawn predictions, one .npz file per run under a digest of its
    key (`np.load(allow_pickle=False)`: arrays and JSON text, nothing unpickled)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.used: set[str] = set()

    def _path(self, name: str, key: dict[str, Any]) -> Path:
        import re

        safe = re.sub(r"[^A-Za-z0-9_.+-]", "_", name)
        return self.folder / f"{safe}-{json_sha256(key)[:16]}.npz"

    def get(self, name: str, key: dict[str, Any]):
        """(entry, predictions, scores) kept for this run under this key, or None (none kept,
        or a damaged file: evaluated again)."""
        path = self._path(name, key)
        self.used.add(path.name)
        z = read_npz(path)
        if z is None:
            return None
        try:
            scores = {m: torch.from_numpy(z[f"score_{m}"]) for m in json.loads(str(z["scores"]))}
            return json.loads(str(z["entry"])), z["predictions"], scores
        except (KeyError, ValueError):  # an array missing, or text that is not JSON
            return None

    def put(self, name: str, key: dict[str, Any], entry: dict, predictions, scores) -> None:
        path = self._path(name, key)
        self.used.add(path.name)
        arrays = {f"score_{m}": v.numpy() for m, v in scores.items()}
        arrays.update(
            entry=np.asarray(json.dumps(entry)),
            scores=np.asarray(json.dumps(list(scores))),
            predictions=np.asarray(predictions),
        )
        write_npz_atomic(path, arrays)

    def keep_only(self) -> None:
        """Remove what this evaluation did not use (other runs, settings or weights)."""
        if self.folder.is_dir():
            for path in self.folder.glob("*.npz"):
                if path.name not in self.used:
                    path.unlink(missing_ok=True)


def fresh_metrics(
    out: str | Path,
    run_dirs: dict[str, Path],
    data_path: str | Path | None = None,
    settings: EvaluationSettings | None = None,
) -> dict[str, Any] | None:
    """OUT/metrics.json when evaluating again would give it back, else None: it belongs to a
    complete result set (`ropedyn.results.complete_set`), covers these runs in this order, is
    newer than every run's checkpoints/best.pt, and (when given) was computed on the same data
    file, by its SHA-256, with the same settings. A missing, cut, mixed or unreadable set is
    not fresh: it is redone."""
    from ropedyn.results import complete_set

    path = Path(out) / "metrics.json"
    if complete_set(out, ("metrics.json",)) is None:
        return None
    try:
        metrics = json.loads(path.read_text())
        runs = list(metrics["runs"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        return None
    written = path.stat().st_mtime
    if runs != list(run_dirs) or any(
        (Path(d) / "checkpoints" / "best.pt").stat().st_mtime > written for d in run_dirs.values()
    ):
        return None
    if data_path is not None:
        from ropedyn.training.run import data_fingerprint

        recorded = (metrics.get("data") or {}).get("sha256")
        if recorded != data_fingerprint(data_path)["data_sha256"]:
            return None
    if settings is not None:
        recorded = metrics.get("evaluation") or {}
        if any(recorded.get(k) != v for k, v in asdict(settings).items()):
            return None
    return metrics


def evaluate_run_folders(
    run_dirs: dict[str, Path], data_path: str | Path, out: str | Path, settings: EvaluationSettings
) -> dict[str, Any]:
    """Evaluate these run folders' checkpoints (settings.checkpoint) on the data file into
    `out` (`Evaluation.write`); returns metrics.json's tree."""
    from ropedyn.data.format import load_dataset
    from ropedyn.data.windows import RopeWindows
    from ropedyn.training.run import load_run

    data = load_dataset(data_path)
    windows = RopeWindows(data, settings.steps, settings.split)
    runs = {}
    for name, run_dir in run_dirs.items():
        model, config = load_run(run_dir, settings.checkpoint, "cpu")
        runs[name] = (model, config, run_dir)
    result = evaluate_runs(runs, data, windows, settings, data_path, kept=Path(out) / KEPT)
    result.publish(out)
    return result.metrics
