"""`ropedyn evaluate`: per-step multi-step prediction metrics of trained runs.

What is measured: docs/design.md, Evaluation.

    ropedyn evaluate --runs runs/lld runs/e2c++ runs/e2c --data rope.h5 --split test \\
        --steps 10 --out eval/

Every run predicts the same windows (k = --steps consecutive valid transitions of the split;
`--split all` takes every window of the file, for a file held out as a whole) from x(0) and the
true actions, and so does every baseline (`ropedyn.evaluation.baselines`: `copy` repeats x(0),
`copy_calibrated` repeats it blurred and cut where validation data chose).
Writes, results first and figures drawn from them:

    DIR/metrics.json    {"runs": {NAME: ENTRY}, "baselines": {"copy": ENTRY, "copy_calibrated":
                         ENTRY}, "data": {...},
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
entry counts empty predictions (no pixel above the threshold) per step. A run's predictions
are binarised above its own threshold, chosen on validation data by `ropedyn calibrate` and
kept in RUN/calibration.json (0.5 where there is none; --threshold sets one for every run),
recorded in its entry as "threshold": {"value", "source"}. A run's entry also has its
autoencoder's reconstruction of the evaluated windows' true frames and its live latent units
(`ropedyn.evaluation.reconstruction`); a baseline has none (null). --max-windows N keeps N
windows evenly spaced over the split (in order).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ropedyn.commands import options
from ropedyn.data.windows import SPLITS
from ropedyn.errors import CommandError
from ropedyn.evaluation.baselines import BASELINES
from ropedyn.evaluation.rollouts import MODES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    options.add_runs(parser)
    add("--data", required=True, help="HDF5 dataset file")
    add("--split", choices=SPLITS, default="test", help="default: test")
    add("--steps", type=int, default=10, help="prediction steps k (default: 10)")
    options.add_out(parser, "output folder (created)")
    add("--mode", choices=MODES, default="image", help="rollout mode (default: image, the paper's)")
    add("--max-windows", type=int, help="evaluate at most N windows, evenly spaced")
    options.add_checkpoint(parser)
    options.add_device(parser)
    add("--batch-size", type=int, default=256, help="windows per batch (default: 256)")
    add(
        "--threshold",
        type=float,
        help="binarise every run's predictions above this (default: each run's calibration.json"
        " from `ropedyn calibrate`, else 0.5)",
    )
    add(
        "--calibrate-copy",
        metavar="FILE",
        help="choose copy_calibrated's blur and threshold on this file's validation split "
        "(default: the shipped values, chosen on the default training file's)",
    )
    options.add_threads(parser)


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


def run(args: argparse.Namespace) -> int:
    from ropedyn.results import ResultSet

    out = Path(args.out)
    options.check_out_folder(out)
    with ResultSet(out, "evaluate") as results:  # one writer; the set published at the end
        return _evaluate(args, out, results.staging)


def _evaluate(args: argparse.Namespace, out: Path, staging: Path) -> int:
    from ropedyn.data.format import load_dataset
    from ropedyn.evaluation import protocol
    from ropedyn.evaluation.calibration import CalibrationError, check_threshold, read_threshold
    from ropedyn.evaluation.tables import (
        calibrated_copy_table,
        copy_table,
        first_run_table,
        reconstruction_table,
        step_tables,
    )
    from ropedyn.training.run import resolve_device

    names = run_names(args.runs, args.names)
    for r in args.runs:  # every folder checked before any work
        options.check_run(r, args.checkpoint)
    if args.batch_size < 1:
        raise CommandError(f"--batch-size must be at least 1, got {args.batch_size}")
    options.set_threads(args.threads)
    device = resolve_device(args.device)  # a device this machine lacks fails before any work
    data = load_dataset(args.data)
    windows = options.open_windows(data, args.steps, args.split, args.data)
    if args.max_windows is not None and args.max_windows < 1:
        raise CommandError(f"--max-windows must be at least 1, got {args.max_windows}")
    threshold = None
    if args.threshold is not None:
        try:
            threshold = check_threshold(args.threshold, "--threshold")
        except CalibrationError as err:
            raise CommandError(str(err)) from None
    for r in args.runs:  # a broken calibration file fails before any work
        try:
            read_threshold(r)
        except CalibrationError as err:
            raise CommandError(str(err)) from None
    copy_calibration = None
    if args.calibrate_copy is not None:
        copy_calibration = _calibrate_copy(args.calibrate_copy)
        print(
            f"copy_calibrated: blur {copy_calibration['sigma']} px, threshold "
            f"{copy_calibration['threshold']} (step-1 IoU {copy_calibration['iou_step1_best']:.3f}"
            f" on the validation split of {args.calibrate_copy})"
        )
    settings = protocol.EvaluationSettings(
        steps=args.steps,
        split=args.split,
        mode=args.mode,
        checkpoint=args.checkpoint,
        max_windows=args.max_windows,
        batch_size=args.batch_size,
        threshold=threshold,
        copy_calibration=copy_calibration,
    )
    runs = {}
    for run_dir, name in zip(args.runs, names, strict=True):
        model, config = options.load_checked_run(run_dir, args.checkpoint, device)
        runs[name] = (model, config, run_dir)

    def report(name: str, entry: dict[str, Any]) -> None:
        iou = entry["iou"]["mean"]
        print(f"{name}: IoU step 1 {iou[0]:.3f}, step {args.steps} {iou[-1]:.3f}")

    kept = Path(args.out) / protocol.KEPT  # each run's results, for an evaluation run again
    result = protocol.evaluate_runs(runs, data, windows, settings, args.data, report, kept)
    metrics = result.metrics
    print()
    printed = protocol.clean(metrics)  # once, for every table below
    print(step_tables(printed))
    print()
    print(copy_table(printed))
    print()
    calibrated = calibrated_copy_table(printed)
    if calibrated:
        print(calibrated)
        print()
    against_first = first_run_table(printed)
    if against_first:
        print(against_first)
        print()
    print(reconstruction_table(printed))
    print()
    result.write(staging)
    print(f"wrote {out / 'metrics.json'}, metrics.csv, metrics.png, comparison.png")
    return 0


def _calibrate_copy(path: str) -> dict[str, Any]:
    """copy_calibrated's {"sigma", "threshold", "source", "iou_step1_best"} from the validation
    split of the file at `path`."""
    from ropedyn.data.format import load_dataset
    from ropedyn.evaluation.calibration import calibrate_copy

    data = load_dataset(path)
    windows = options.open_windows(data, 1, "val", path)
    chosen = calibrate_copy(windows)
    return {
        "sigma": chosen["sigma"],
        "threshold": chosen["threshold"],
        "source": f"{path} (validation split)",
        "iou_step1_best": chosen["iou_step1_best"],
    }
