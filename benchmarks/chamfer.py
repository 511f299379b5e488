"""The Chamfer distance's time per pair of masks (`ropedyn.evaluation.chamfer_px`).

    python benchmarks/chamfer.py [--reps 5]

Every evaluation scores each predicted mask against the true one in the symmetric Chamfer
distance, and the planner's `chamfer` cost scores every candidate of a population. Each
directed term needs the distance to the nearest pixel of one mask at the lit pixels of the
other only (`squared_distance_to_mask(..., at=...)`), a few per cent of the image for a sharp
rope. This times it on the masks of tests/fixtures/held-out-150.h5 (each frame against the
next), with three kinds of prediction (sharp: the simulator's; blurry: 70% of the pixels lit
at random; sparse: 10%), against the same distances taken from the transform at every pixel,
and checks that both give the same values. Results go to benchmarks/results/chamfer.json
with the machine they were measured on.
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
from ropedyn.data.format import load_dataset
from ropedyn.evaluation import metrics

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "chamfer.json"
DATA = ROOT / "tests" / "fixtures" / "held-out-150.h5"


def every_pixel_chamfer(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """chamfer_px's value from the transform at every pixel (both masks non-empty)."""
    pb, tb = pred > 0.5, target > 0.5
    d_to_t = metrics.squared_distance_to_mask(tb).sqrt()
    d_to_p = metrics.squared_distance_to_mask(pb).sqrt()
    forward = torch.where(pb, d_to_t, 0.0).sum(dim=(1, 2)) / pb.sum(dim=(1, 2))
    backward = torch.where(tb, d_to_p, 0.0).sum(dim=(1, 2)) / tb.sum(dim=(1, 2))
    return 0.5 * (forward + backward)


def per_pair_ms(fn, pred, target, reps: int) -> tuple[float, torch.Tensor]:
    """Median milliseconds per pair over `reps` calls, and the values."""
    return median_ms_per_item(lambda: fn(pred, target), len(pred), reps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5, help="timed calls per kind of mask")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    masks = torch.as_tensor(np.asarray(load_dataset(DATA).masks, dtype=np.float32))
    target = masks[1:]
    n = len(target)
    rng = np.random.default_rng(0)
    kinds = {
        "sharp": masks[:-1],
        "blurry": torch.from_numpy((rng.random((n, 50, 50)) < 0.7).astype(np.float32)),
        "sparse": torch.from_numpy((rng.random((n, 50, 50)) < 0.1).astype(np.float32)),
    }
    report = {"pairs": n, "reps": args.reps, "threads": args.threads, "kinds": {}}
    for name, pred in kinds.items():
        ms, value = per_pair_ms(metrics.chamfer_px, pred, target, args.reps)
        full_ms, full = per_pair_ms(every_pixel_chamfer, pred, target, args.reps)
        diff = float((value - full).abs().max())
        report["kinds"][name] = {
            "lit_pixels_mean": float((pred > 0.5).sum(dim=(1, 2)).float().mean()),
            "ms_per_pair": ms,
            "ms_per_pair_every_pixel": full_ms,
            "max_abs_difference_px": diff,
        }
        print(
            f"{name:7s} {report['kinds'][name]['lit_pixels_mean']:7.1f} lit pixels: "
            f"{ms:.3f} ms a pair (every pixel: {full_ms:.3f} ms), largest difference {diff:.1e} px"
        )
    report["machine"] = machine_info(numpy=np.__version__, torch=torch.__version__)
    record(args.out, report)


if __name__ == "__main__":
    main()
