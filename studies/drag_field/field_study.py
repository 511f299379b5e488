"""Where a drag field loses: the rope's true motion against a run's field, one step ahead.

    python studies/drag_field/field_study.py --data test2k.h5 --run runs/warpflow20-s0 \
        --out results/field-study/field.json

`lld-warp` predicts x(t+1) as x(t) moved along a field computed on a coarse grid and
upsampled. The rope's true motion (`ropedyn.data.flow.rope_motion`) moves x(t) to within the
rasteriser's rounding of x(t+1). This scores, on held-out transitions (seed 0), x(t) moved by:

- nothing (`copy`) and by the true motion;
- the true motion as the field's own form can hold it: the least-squares fit of a G x G grid,
  bilinearly upsampled, to the motion at the rope's pixels at t+1 (a small weight elsewhere),
  for each G in `--grids`: whether the grid limits the field;
- with `--run` (an `lld-warp` run): the run's field, its error against the true motion on
  the rope's pixels at t+1 by distance from the grasp, and hybrids that take the true motion
  within r px of the grasp and the run's field beyond: where its error costs the IoU.

Every warp is cut at 0.5 (a moved binary mask; the run's own field too, so that the rows
compare fields, not thresholds), IoU and Chamfer distance against the stored x(t+1).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ropedyn.atomic import write_json_atomic
from ropedyn.machine import machine_info

# the transitions are drawn as the predictability study draws them (same seed, same frames)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "predictability"))
from predictability import choose_transitions  # noqa: E402

GRIDS = (7, 13, 25)
RADII_PX = (3.0, 6.0, 10.0)
"""Distances from the grasp (pixels) within which the hybrids take the true motion."""
BANDS_PX = ((0.0, 3.0), (3.0, 6.0), (6.0, 10.0), (10.0, float("inf")))


def grid_fit(motion: torch.Tensor, weight: torch.Tensor, grid: int) -> torch.Tensor:
    """The field on a `grid` x `grid` grid, upsampled bilinearly to the motion's size, nearest
    in weighted least squares to `motion` (F x 2 x H x W) with `weight` (F x H x W)."""
    f, _, h, w = motion.shape
    basis = torch.eye(grid * grid, dtype=motion.dtype).reshape(-1, 1, grid, grid)
    up = torch.nn.functional.interpolate(basis, (h, w), mode="bilinear", align_corners=False)
    up = up.reshape(grid * grid, h * w).T  # HW x G^2
    wt = weight.reshape(f, h * w)
    a = torch.einsum("pk,fp,pl->fkl", up, wt, up) + 1e-6 * torch.eye(grid * grid)
    b = torch.einsum("pk,fp,fcp->fkc", up, wt, motion.reshape(f, 2, h * w))
    values = torch.linalg.solve(a, b)  # F x G^2 x 2
    return torch.einsum("pk,fkc->fcp", up, values).reshape(f, 2, h, w)


def _scores(x0: torch.Tensor, x1: torch.Tensor, flow: torch.Tensor) -> dict[str, float]:
    from ropedyn.evaluation.metrics import chamfer_px, iou
    from ropedyn.models.lld_warp import DragWarp

    moved = DragWarp.sample(x0, DragWarp.pixel_grid(x0.shape[-1]) - flow)
    return {
        "iou": float(iou(moved, x1).mean()),
        "chamfer_px": float(chamfer_px(moved, x1).mean()),
    }


def run_field(run: str, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """The field an `lld-warp` run moves x(t) along, one step ahead: F x 2 x H x W pixels."""
    from ropedyn.training.run import load_run

    model, _ = load_run(run)
    if not hasattr(model, "field"):
        raise SystemExit(f"{run} is not an lld-warp run: it has no drag field")
    with torch.no_grad():
        batches = zip(x0.split(256), u.split(256), strict=True)
        return torch.cat([model.field(xb, ub) for xb, ub in batches])


def field_study(
    data_path: str, run: str | None = None, n: int = 600, seed: int = 0, grids=GRIDS
) -> dict[str, Any]:
    from ropedyn.data.flow import rope_motion
    from ropedyn.data.format import load_dataset

    data = load_dataset(data_path)
    frames = choose_transitions(data, n, seed)
    motion = torch.from_numpy(rope_motion(data, frames))
    x0 = torch.from_numpy(data.masks[frames].astype(np.float32))[:, None]
    x1 = torch.from_numpy(data.masks[frames + 1].astype(np.float32))[:, None]
    rope = x1[:, 0]
    out: dict[str, Any] = {
        "data": str(data_path),
        "transitions": int(len(frames)),
        "seed": seed,
        "copy": _scores(x0, x1, torch.zeros_like(motion)),
        "true_motion": _scores(x0, x1, motion),
        "grid_fit": {},
    }
    for g in grids:
        fit = grid_fit(motion, rope + 1e-3, g)
        row = _scores(x0, x1, fit)
        row["field_error_px2"] = float((((fit - motion) ** 2).sum(1) * rope).sum((1, 2)).mean())
        out["grid_fit"][str(g)] = row
    if run is not None:
        u = torch.from_numpy(data.actions[frames].astype(np.float32))
        out["run"] = _run_rows(run, x0, x1, u, motion)
    out["machine"] = machine_info()
    return out


def _run_rows(run, x0, x1, u, motion) -> dict[str, Any]:
    from ropedyn.models.lld_warp import DragWarp

    flow = run_field(run, x0, u)
    rope = x1[:, 0] > 0
    error = ((flow - motion) ** 2).sum(1)  # F x H x W, px^2
    pixels = DragWarp.pixel_grid(x0.shape[-1])[0]  # 2 x H x W
    dist = (pixels[None] - u[:, :2, None, None]).norm(dim=1)  # from the grasp, px
    true_size = motion.norm(dim=1)
    bands = []
    for lo, hi in BANDS_PX:
        where = rope & (dist >= lo) & (dist < hi)
        k = int(where.sum())
        bands.append(
            {
                "from_px": lo,
                "to_px": hi,
                "rope_pixels": k,
                "rms_error_px": float(error[where].mean().sqrt()) if k else float("nan"),
                "rms_true_motion_px": float(true_size[where].square().mean().sqrt())
                if k
                else float("nan"),
                "share_of_error": float(error[where].sum() / error[rope].sum()),
            }
        )
    hybrids = {}
    for r in RADII_PX:
        near = (dist < r)[:, None]
        hybrids[str(r)] = _scores(x0, x1, torch.where(near, motion, flow))
    return {
        "run": str(run),
        "field": _scores(x0, x1, flow),
        "field_error_px2": float((error * rope).sum((1, 2)).mean()),
        "rms_error_px": float(error[rope].mean().sqrt()),
        "bands": bands,
        "true_motion_within_r_px": hybrids,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="a simulated HDF5 file (with centrelines)")
    p.add_argument("--run", help="an lld-warp run folder whose field to score beside")
    p.add_argument("--transitions", type=int, default=600, help="held-out transitions")
    p.add_argument("--seed", type=int, default=0, help="seed of the transitions")
    p.add_argument("--grids", type=int, nargs="+", default=list(GRIDS), help="grid sides")
    p.add_argument("--out", required=True, help="JSON file to write")
    args = p.parse_args(argv)
    if args.transitions < 1:
        p.error("--transitions must be >= 1")
    if any(g < 1 or g > 50 for g in args.grids):
        p.error("--grids must lie in 1..50")
    torch.set_num_threads(1)
    result = field_study(args.data, args.run, args.transitions, args.seed, tuple(args.grids))
    print(f"{result['transitions']} transitions of {result['data']}")
    rows = [("copy", result["copy"]), ("true motion", result["true_motion"])]
    rows += [(f"true motion on a {g} grid", s) for g, s in result["grid_fit"].items()]
    if "run" in result:
        r = result["run"]
        rows.append((f"{r['run']}'s field", r["field"]))
        rows += [(f"  true within {k} px", s) for k, s in r["true_motion_within_r_px"].items()]
    for name, s in rows:
        print(f"{name:34s} IoU {s['iou']:.3f}  Chamfer {s['chamfer_px']:.3f} px")
    if "run" in result:
        for b in result["run"]["bands"]:
            print(
                f"rope {b['from_px']:.0f}-{b['to_px']:.0f} px from the grasp: {b['rope_pixels']}"
                f" pixels, error {b['rms_error_px']:.2f} px RMS (true motion "
                f"{b['rms_true_motion_px']:.2f}), {b['share_of_error']:.0%} of the error"
            )
    write_json_atomic(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
