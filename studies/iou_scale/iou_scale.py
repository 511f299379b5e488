"""What an IoU means on this rope: the IoU and Chamfer distance of the same rope moved a little.

    python studies/iou_scale/iou_scale.py --data test2k.h5 --run runs/ae \
        --out results/iou-scale.json

The simulated rope is one to two pixels wide in the 50x50 mask, so IoU falls fast with small
errors. This redraws every frame's centreline (`--every`-th frame) moved by d millimetres in a
random direction (seed 0) with the simulator's rasteriser and scores it against the stored mask.
That gives the IoU and Chamfer distance of a rope drawn exactly right but d mm off. With `--run`
it also scores that run's reconstruction decode(encode(x)) of the same frames. Besides IoU and
Chamfer it gives the share of predicted rope pixels within one pixel (8-neighbourhood) of a true
one, and the share of true pixels within one pixel of a predicted one.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import torch

from ropedyn.atomic import write_json_atomic
from ropedyn.machine import machine_info

SHIFTS_MM = (0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0)


def _scores(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    from ropedyn.evaluation.metrics import chamfer_px, iou

    p = torch.from_numpy(np.asarray(pred, dtype=np.float32))
    t = torch.from_numpy(np.asarray(truth, dtype=np.float32))

    def near(a: torch.Tensor, b: torch.Tensor) -> float:
        """Share of a's pixels within one pixel of one of b's, averaged over masks."""
        grown = torch.nn.functional.max_pool2d(b[:, None], 3, 1, 1)[:, 0] > 0.5
        hits = ((a > 0.5) & grown).flatten(1).sum(1).float()
        return float((hits / (a > 0.5).flatten(1).sum(1).clamp(min=1)).mean())

    return {
        "iou": float(iou(p, t).mean()),
        "chamfer_px": float(chamfer_px(p, t).mean()),
        "precision_1px": near(p, t),
        "recall_1px": near(t, p),
    }


def iou_scale(data_path: str, run: str | None = None, every: int = 2) -> dict[str, Any]:
    from ropedyn.camera import Camera
    from ropedyn.data.format import load_dataset
    from ropedyn.data.rigid import RigidMotion
    from ropedyn.sim.config import SimConfig
    from ropedyn.sim.raster import MaskRasteriser

    data = load_dataset(data_path)
    if data.centrelines is None:
        raise SystemExit(f"{data_path} has no centrelines: it needs a simulated file")
    sim = SimConfig.from_dict(data.settings["sim"])
    camera = Camera.from_dict(data.camera)
    raster = MaskRasteriser.from_config(camera, sim)
    frames = np.arange(0, data.n_frames, every)
    truth = data.masks[frames]
    rows = []
    redrawn = np.stack([raster.rasterise(data.centrelines[i]) for i in frames])
    rows.append({"shift_mm": 0.0, **_scores(redrawn, truth)})
    rng = np.random.default_rng(0)
    for mm in SHIFTS_MM:
        angles = rng.uniform(0, 2 * np.pi, len(frames))
        moved = []
        for i, a in zip(frames, angles, strict=True):
            offset = mm / 1000 * np.array([np.cos(a), np.sin(a)])
            motion = RigidMotion(0.0, np.zeros(2), offset)
            moved.append(raster.rasterise(motion.centrelines(data.centrelines[i])))
        rows.append({"shift_mm": mm, **_scores(np.stack(moved), truth)})
    out: dict[str, Any] = {
        "data": str(data_path),
        "frames": int(len(frames)),
        "rope_pixels_mean": float(truth.reshape(len(truth), -1).sum(1).mean()),
        "moved_rope": rows,
        "machine": machine_info(),
    }
    if run is not None:
        from ropedyn.training.run import load_run

        model, _ = load_run(run)
        x = torch.from_numpy(truth.astype(np.float32))[:, None]
        with torch.no_grad():
            recon = torch.cat([model.decode(model.encode(b)) for b in x.split(256)])[:, 0]
        out["run"] = str(run)
        out["reconstruction"] = _scores((recon > 0.5).numpy(), truth)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="a simulated HDF5 file (with centrelines)")
    p.add_argument("--run", help="a run folder whose reconstruction to score beside")
    p.add_argument("--every", type=int, default=2, help="score every n-th frame")
    p.add_argument("--out", required=True, help="JSON file to write")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    result = iou_scale(args.data, args.run, args.every)
    for row in result["moved_rope"]:
        print(
            f"moved {row['shift_mm']:4.1f} mm: IoU {row['iou']:.3f}  Chamfer "
            f"{row['chamfer_px']:.3f} px  within 1 px {row['precision_1px']:.3f} / "
            f"{row['recall_1px']:.3f}"
        )
    if "reconstruction" in result:
        r = result["reconstruction"]
        print(
            f"{result['run']} reconstruction: IoU {r['iou']:.3f}  Chamfer {r['chamfer_px']:.3f} px"
            f"  within 1 px {r['precision_1px']:.3f} / {r['recall_1px']:.3f}"
        )
    write_json_atomic(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
