"""What the centreline studies share: scoring a centreline run on a split of a file."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ropedyn.data.format import RopeData
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation.metrics import iou
from ropedyn.models.centreline import CentrelineModel
from ropedyn.models.centreline.geometry import vertex_distances


def rollout_errors_mm(
    model: CentrelineModel, data: RopeData, split: str, steps: int = 10, batch: int = 256
) -> dict[str, Any]:
    """Mean vertex error (mm) per step of the dynamics rolled from each window's true first
    centreline on their own predictions, beside copying the first centreline."""
    windows = RopeWindows(data, k=steps, split=split)
    errors, copies = [], []
    with torch.no_grad():
        for i in range(0, len(windows), batch):
            idx = np.arange(i, min(i + batch, len(windows)))
            frames = windows.starts[idx][:, None] + np.arange(steps + 1)
            truth = model.file_centrelines(torch.from_numpy(data.centrelines[frames]))
            actions = torch.from_numpy(data.actions[frames[:, :-1]])
            lines, row, copy = truth[:, 0], [], []
            for t in range(steps):
                lines = model.predict_lines(lines, actions[:, t])
                row.append(vertex_distances(lines, truth[:, t + 1]))
                copy.append(vertex_distances(truth[:, 0], truth[:, t + 1]))
            errors.append(torch.stack(row, 1))
            copies.append(torch.stack(copy, 1))
    err, cp = torch.cat(errors) * 1000, torch.cat(copies) * 1000
    return {
        "windows": len(windows),
        "vertex_error_mm": err.mean(0).tolist(),
        "copy_vertex_error_mm": cp.mean(0).tolist(),
    }


def one_step_iou(
    model: CentrelineModel, data: RopeData, split: str, max_windows: int = 1000, batch: int = 128
) -> dict[str, Any]:
    """Step-1 IoU of the model's prediction (perceived from the mask, predicted, drawn, cut at
    0.5) against the true next mask, beside `copy`, on evenly spaced windows of a split."""
    windows = RopeWindows(data, k=1, split=split)
    chosen = np.unique(np.linspace(0, len(windows) - 1, min(max_windows, len(windows))).astype(int))
    ours, copy = [], []
    with torch.no_grad():
        for i in range(0, len(chosen), batch):
            frames = windows.starts[chosen[i : i + batch]]
            x = torch.from_numpy(data.masks[frames]).float()[:, None]
            x_next = torch.from_numpy(data.masks[frames + 1]).float()[:, None]
            u = torch.from_numpy(data.actions[frames])
            pred = (model.step(x, u) > 0.5).float()
            ours.append(iou(pred, x_next))
            copy.append(iou(x, x_next))
    return {
        "windows": int(len(chosen)),
        "iou": float(torch.cat(ours).mean()),
        "copy_iou": float(torch.cat(copy).mean()),
    }
