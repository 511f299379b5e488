"""`ropedyn calibrate`: choose a run's mask threshold on validation data (calibration.json).

    ropedyn calibrate --run runs/lld                   # the run's own training file, split val
    ropedyn calibrate --run runs/lld --data other.h5 --split val

Predicts one step from every window of the split and keeps the grid threshold
(`ropedyn.evaluation.calibration.GRID`, 0.10-0.70) of highest mean IoU; writes it, with the IoU
of every grid value, to RUN/calibration.json, which `ropedyn evaluate` then uses for that run.
Choose it on the training file's validation split, never on the file you report.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ropedyn.commands import options
from ropedyn.data.windows import SPLITS
from ropedyn.errors import CommandError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    add("--run", required=True, help="trained run folder")
    add("--data", help="HDF5 dataset file (default: the file the run was trained on)")
    add("--split", choices=SPLITS, default="val", help="default: val")
    options.add_checkpoint(parser)
    options.add_device(parser)
    options.add_threads(parser)


def training_file(run: Path) -> str:
    """The data file named in RUN/config.json; a CommandError when it names none."""
    path = run / "config.json"
    try:
        data = json.loads(path.read_text()).get("data")
    except (OSError, ValueError, AttributeError) as err:
        message = f"{path}: cannot read the run's training file ({err}): give --data"
        raise CommandError(message) from None
    if not data:
        raise CommandError(f"{path} names no training file: give --data")
    return str(data)


def run(args: argparse.Namespace) -> int:
    from ropedyn.data.format import load_dataset
    from ropedyn.evaluation.calibration import FILE, calibrate_run, summary
    from ropedyn.training.run import resolve_device

    run_dir = Path(args.run)
    if not run_dir.is_dir():
        raise CommandError(f"{run_dir}: no such run folder")
    options.check_run(run_dir, args.checkpoint)
    options.set_threads(args.threads)
    device = resolve_device(args.device)
    data_path = args.data or training_file(run_dir)
    windows = options.open_windows(load_dataset(data_path), 1, args.split, data_path)
    result = calibrate_run(run_dir, data_path, args.split, args.checkpoint, device, windows)
    print(f"{run_dir}: {summary(result)}; wrote {run_dir / FILE}")
    return 0
