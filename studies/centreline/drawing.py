"""How a predicted centreline should become the next mask: redrawn, or x(t)'s pixels moved.

    python studies/centreline/drawing.py --run RUN --data train20k.h5 --split val \
        --out studies/centreline/results/drawing.json

One trained centreline run, its weights shared by both drawings ('redraw': the simulator's
rasterisation of the predicted centreline; 'move': x(t)'s own pixels moved along the predicted
motion), scored ten steps ahead in both rollout modes on --data's split (the training file's
validation split decides), beside `copy`: IoU and Chamfer distance per step, cut at 0.5.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ropedyn.atomic import write_json_atomic
from ropedyn.data.format import load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation.baselines import CopyBaseline
from ropedyn.evaluation.rollouts import evaluate_windows
from ropedyn.machine import machine_info
from ropedyn.models import build_model
from ropedyn.training.run import load_run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    trained, config = load_run(args.run)
    data = load_dataset(args.data)
    windows = RopeWindows(data, k=args.steps, split=args.split)
    every = np.arange(len(windows))
    result = {
        "study": "centreline drawing",
        "run": args.run,
        "decided_on": f"{args.data}, {args.split} split",
        "windows": len(windows),
        "drawings": {},
        "machine": machine_info(),
    }
    with torch.no_grad():
        for mode in ("image", "latent"):
            copy, _ = evaluate_windows(CopyBaseline(), windows, every, mode=mode)
            result.setdefault("copy", {})[mode] = _means(copy)
            for drawing in ("redraw", "move"):
                cfg = config.with_overrides({"model_config.centreline.drawing": drawing})
                model = build_model("centreline", cfg.model_config)
                model.load_state_dict(trained.state_dict())
                scores, _ = evaluate_windows(model.eval(), windows, every, mode=mode)
                result["drawings"].setdefault(drawing, {})[mode] = _means(scores)
                print(drawing, mode, "IoU", [round(v, 3) for v in _means(scores)["iou"]])
    write_json_atomic(args.out, result)
    return 0


def _means(scores: dict) -> dict:
    return {k: [float(v) for v in scores[k].float().nanmean(0)] for k in ("iou", "chamfer_px")}


if __name__ == "__main__":
    raise SystemExit(main())
