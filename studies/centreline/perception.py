"""Which perception reads the centreline off a mask better: classical or learned.

    python studies/centreline/perception.py --data train20k.h5 --split val \
        [--run RUN] --out studies/centreline/results/perception.json

Scored on frames of --data's split (the training file's validation split decides): the mean
vertex error (mm, the better of the two orderings; per vertex along the rope, and per frame
median and 90th percentile), and how well the perceived centreline, drawn again, gives the
mask back (IoU with the mask it was read from): the error a redrawing model adds to every
prediction. The classical perception needs no training; --run adds a trained run's learned one.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from ropedyn.atomic import write_json_atomic
from ropedyn.config import preset_for
from ropedyn.data.format import load_dataset
from ropedyn.data.windows import split_frames
from ropedyn.evaluation.metrics import iou
from ropedyn.machine import machine_info
from ropedyn.models import build_model
from ropedyn.models.centreline.geometry import align_to


def score(model, data, frames: np.ndarray, batch: int = 256) -> dict:
    errors, redraw, seconds = [], [], 0.0
    with torch.no_grad():
        for i in range(0, len(frames), batch):
            part = frames[i : i + batch]
            x = torch.from_numpy(data.masks[part]).float()[:, None]
            truth = model.file_centrelines(torch.from_numpy(data.centrelines[part]))
            start = time.perf_counter()
            seen = model.perceive(x)
            seconds += time.perf_counter() - start
            errors.append((align_to(truth, seen) - truth).norm(dim=-1) * 1000)
            redraw.append(iou(model.draw(seen), x))
    err = torch.cat(errors)
    per_frame = err.mean(1)
    return {
        "frames": int(len(frames)),
        "vertex_error_mm": float(err.mean()),
        "frame_median_mm": float(per_frame.median()),
        "frame_p90_mm": float(per_frame.quantile(0.9)),
        "by_vertex_mm": [round(float(v), 2) for v in err.mean(0)],
        "redraw_iou": float(torch.cat(redraw).mean()),
        "ms_per_frame": round(1000 * seconds / len(frames), 3),
    }


def learned_perception(run: str):
    """A centreline model with the learned perception of `run`'s best checkpoint (only its
    perception's weights are read, so a run whose dynamics predate a change still loads)."""
    checkpoint = torch.load(Path(run) / "checkpoints" / "best.pt", weights_only=True)
    config = preset_for("default", "centreline").with_overrides(
        {"model_config.centreline.perception": "learned"}
    )
    model = build_model("centreline", config.model_config)
    state = {k: v for k, v in checkpoint["model"].items() if k.startswith("perception.")}
    model.load_state_dict(state, strict=False)
    return model.eval()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--run", help="a trained centreline run with learned perception")
    parser.add_argument("--max-frames", type=int, default=2000)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    data = load_dataset(args.data)
    split = split_frames(data)
    if split.blocks is None:
        episodes = split.episodes[args.split]
        frames = np.flatnonzero(np.isin(data.episode_of_frame(), episodes))
    else:
        first, end = split.blocks[args.split]
        frames = np.arange(first, end)
    frames = frames[np.linspace(0, len(frames) - 1, min(args.max_frames, len(frames))).astype(int)]
    classical = build_model("centreline", preset_for("default", "centreline").model_config).eval()
    result = {
        "study": "centreline perception",
        "decided_on": f"{args.data}, {args.split} split",
        "classical": score(classical, data, frames),
        "machine": machine_info(),
    }
    if args.run:
        result["learned"] = {"run": args.run, **score(learned_perception(args.run), data, frames)}
    write_json_atomic(args.out, result)
    for name in ("classical", "learned"):
        if name in result:
            r = result[name]
            print(f"{name}: {r['vertex_error_mm']:.2f} mm, redraw IoU {r['redraw_iou']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
