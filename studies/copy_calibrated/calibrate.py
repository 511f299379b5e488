"""Choose `copy_calibrated`'s blur and threshold on the training file's validation split.

    python studies/copy_calibrated/calibrate.py --data train20k.h5

Writes results/copy_calibrated/calibration.json: the step-1 IoU of x(t), blurred by each
Gaussian of `calibration.COPY_SIGMAS` pixels and cut at each threshold of the grid, against
x(t+1) over every one-step window of the file's validation split, and the chosen pair
(`calibration.calibrate_copy`). The package's `baselines.COPY_SIGMA` and `COPY_THRESHOLD` are
this file's choice (a test checks that they agree). Decides on the validation split only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ropedyn.atomic import write_json_atomic
from ropedyn.data.format import load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation.calibration import calibrate_copy
from ropedyn.machine import machine_info
from ropedyn.threads import set_threads

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "results" / "copy_calibrated" / "calibration.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="the training file (its validation split)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    set_threads(1)
    windows = RopeWindows(load_dataset(args.data), 1, "val", augment=False)
    result = calibrate_copy(windows)
    result.update(data=Path(args.data).name, split="val", machine=machine_info())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out, result)
    print(
        f"blur {result['sigma']} px, threshold {result['threshold']}: step-1 IoU "
        f"{result['iou_step1_best']:.4f} on "
        f"{result['n_windows']} windows (the raw copy: {result['iou_step1_copy']:.4f})"
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
