"""The centreline error's time per sample (`ropedyn.evaluation.centreline_error_m`).

    python benchmarks/centreline_error.py [--reps 5]

Every evaluation scores each predicted mask against the true centreline. A sharp prediction
lights a few dozen pixels; a blurry one (an undertrained model, the paper's preset early on,
E2C) lights most of the 2,500, and its d(C -> P) term compares every dense centreline point
with every lit pixel. The error looks first at the lit pixels near the centreline (`_BAND`),
which is exact. This times it on the centrelines of every frame but the first of
tests/fixtures/held-out-150.h5 (150 simulated transitions), with three kinds of mask (sharp:
the simulator's; blurry: 70% of the pixels lit at random; sparse: 10% lit), against the same
computation over every lit pixel (the band made unbounded), and checks that both give the
same errors. Results go to benchmarks/results/centreline_error.json with the machine they
were measured on.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from machine import (  # benchmarks/machine.py, beside this script
    machine_info,
    median_ms_per_item,
    record,
)
from ropedyn.camera import Camera
from ropedyn.data.format import load_dataset
from ropedyn.evaluation import centreline as metric

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "centreline_error.json"
DATA = ROOT / "tests" / "fixtures" / "held-out-150.h5"


def per_sample_ms(
    masks: torch.Tensor, lines, camera, height, reps: int
) -> tuple[float, np.ndarray]:
    """Median milliseconds per sample over `reps` calls, and the errors."""
    ms, errors = median_ms_per_item(
        lambda: metric.centreline_error_m(masks, lines, camera, height), len(masks), reps
    )
    return ms, errors.numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5, help="timed calls per kind of mask")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    data = load_dataset(DATA)
    n = len(data.centrelines) - 1  # one mask per transition's next frame, as evaluations score
    lines = np.asarray(data.centrelines[1 : n + 1], dtype=np.float64)
    camera, height = Camera.from_dict(data.camera), metric.rope_height(data.settings)
    rng = np.random.default_rng(0)
    kinds = {
        "sharp": torch.as_tensor(np.asarray(data.masks[1 : n + 1], dtype=np.float32)),
        "blurry": torch.from_numpy((rng.random((n, 50, 50)) < 0.7).astype(np.float32)),
        "sparse": torch.from_numpy((rng.random((n, 50, 50)) < 0.1).astype(np.float32)),
    }
    report = {"samples": n, "reps": args.reps, "band_m": metric._BAND, "kinds": {}}
    for name, masks in kinds.items():
        band_ms, band_err = per_sample_ms(masks, lines, camera, height, args.reps)
        saved, metric._BAND = metric._BAND, float("inf")  # every lit pixel, as before the band
        try:
            full_ms, full_err = per_sample_ms(masks, lines, camera, height, args.reps)
        finally:
            metric._BAND = saved
        diff = float(np.nanmax(np.abs(band_err - full_err)))
        report["kinds"][name] = {
            "lit_pixels_mean": float((masks > 0.5).sum(dim=(1, 2)).float().mean()),
            "ms_per_sample": band_ms,
            "ms_per_sample_every_pixel": full_ms,
            "max_abs_difference_m": diff,
        }
        print(
            f"{name:7s} {report['kinds'][name]['lit_pixels_mean']:7.1f} lit pixels: "
            f"{band_ms:.2f} ms a sample (every lit pixel: {full_ms:.2f} ms), "
            f"largest difference {diff:.1e} m"
        )
    report["machine"] = machine_info(numpy=np.__version__)
    record(args.out, report)


if __name__ == "__main__":
    main()
