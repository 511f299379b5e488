"""Batched multi-step prediction over windows, and the per-step metrics of those predictions.

Two rollout modes, both the model's own (`LatentDynamicsModel.rollout`):

- 'image' (the paper's multi-step prediction): x_pred(t+1) from x_pred(t) and the true u(t),
  decoding and re-encoding the predicted mask at every step.
- 'latent': encode x(0) once and step in latent space, decoding each state for the output.

A baseline (`ropedyn.evaluation.baselines`) has the same `rollout` method and goes through the
same functions; having no parameters, it runs on the device of the masks.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch
from torch import nn

from ropedyn.actions import check_action_tensor
from ropedyn.camera import Camera
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation.baselines import CopyBaseline
from ropedyn.evaluation.centreline import centreline_error_m, empty_centreline_penalty_m
from ropedyn.evaluation.metrics import chamfer_px, empty_masks, iou, pixel_bce, pixel_mse
from ropedyn.masks import MASK_SHAPE, check_masks
from ropedyn.models.base import MODES, LatentDynamicsModel

METRICS = ("iou", "chamfer_px", "mse", "bce")
"""Metrics of every evaluation; `centreline_m` and `centreline_m_all` are added where the data
has centrelines, and `evaluate_windows` adds the 0/1 score `empty`."""

Predictor = LatentDynamicsModel | CopyBaseline
"""What the rollout functions accept: anything with `rollout(x0, u, mode)` and nn.Module's
train/eval switch."""


def module_device(model: nn.Module, default: torch.device | str = "cpu") -> torch.device:
    """The device of the module's first parameter (or buffer); `default` when it has none."""
    for tensor in (*model.parameters(), *model.buffers()):
        return tensor.device
    return torch.device(default)


@contextmanager
def eval_mode(model: nn.Module) -> Iterator[nn.Module]:
    """model.eval() and torch.no_grad() inside the block; the training flag restored after."""
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            yield model
    finally:
        model.train(was_training)


def predict_windows(
    model: Predictor,
    masks: torch.Tensor,
    actions: torch.Tensor,
    mode: str = "image",
    batch_size: int = 256,
) -> torch.Tensor:
    """k-step predictions of windows: B x k x 1 x 50 x 50 probabilities.

    masks: B x T x 1 x 50 x 50 with T >= 1 (a window's masks x(0..k); only x(0) is used);
    actions: B x k x 4, the true actions u(0..k-1). Runs under torch.no_grad and in eval mode
    (restored afterwards), in chunks of batch_size windows moved to the model's device (a
    model without parameters, such as a baseline, runs on the device of `masks`); the result
    lies on the device of `masks`."""
    if mode not in MODES:
        raise ValueError(f"mode={mode!r}: must be one of {', '.join(MODES)}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be at least 1, got {batch_size}")
    masks = check_masks(masks, "masks", 2)
    actions = check_action_tensor(actions, "actions", 2)
    if masks.shape[0] != actions.shape[0] or masks.shape[1] < 1:
        raise ValueError(
            f"masks B x T x 1 x 50 x 50 (T >= 1) and actions B x k x 4 disagree: "
            f"{tuple(masks.shape)} and {tuple(actions.shape)}"
        )
    device = module_device(model, masks.device)
    out = []
    with eval_mode(model):
        for lo in range(0, masks.shape[0], batch_size):
            x0 = masks[lo : lo + batch_size, 0].to(device)  # C x 1 x 50 x 50
            u = actions[lo : lo + batch_size].to(device)  # C x k x 4
            out.append(model.rollout(x0, u, mode=mode).to(masks.device))
    if not out:  # B = 0
        return masks.new_zeros((0, actions.shape[1], *masks.shape[2:]))
    return torch.cat(out)


def step_metrics(
    pred: torch.Tensor,
    truth: torch.Tensor,
    centrelines: np.ndarray | None = None,
    camera: Camera | None = None,
    height: float = 0.006,
    threshold: float = 0.5,
) -> dict[str, torch.Tensor]:
    """Per-window, per-step metrics of predictions against the true masks x(1..k); a predicted
    pixel is rope above `threshold` (`ropedyn.evaluation.calibration`).

    pred, truth: B x k x 1 x 50 x 50 (truth binary). centrelines: B x k x V x 3 true centrelines
    of x(1..k), metres (with camera, adds 'centreline_m', NaN for empty predictions, and
    'centreline_m_all', where empty predictions score `empty_centreline_penalty_m`).
    Returns name -> B x k tensors: iou, chamfer_px (pixels), mse, bce (per-pixel means)."""
    if pred.shape != truth.shape or pred.ndim != 5:
        raise ValueError(
            f"pred and truth must both be B x k x 1 x 50 x 50, got {tuple(pred.shape)} and "
            f"{tuple(truth.shape)}"
        )
    b, k = pred.shape[:2]
    p, t = pred.reshape(b * k, *pred.shape[2:]), truth.reshape(b * k, *truth.shape[2:])
    scores = {
        "iou": iou(p, t, threshold),
        "chamfer_px": chamfer_px(p, t, threshold),
        "mse": pixel_mse(p, t),
        "bce": pixel_bce(p, t),
    }
    if centrelines is not None and camera is not None:
        lines = np.asarray(centrelines).reshape(b * k, *np.shape(centrelines)[2:])
        line_error = centreline_error_m(p, lines, camera, height, threshold)
        penalty = empty_centreline_penalty_m(camera, height)
        scores["centreline_m"] = line_error
        scores["centreline_m_all"] = torch.nan_to_num(line_error, nan=penalty)
    return {name: value.reshape(b, k) for name, value in scores.items()}


def evaluate_windows(
    model: Predictor,
    windows: RopeWindows,
    indices: np.ndarray,
    mode: str = "image",
    batch_size: int = 256,
    camera: Camera | None = None,
    height: float = 0.006,
    keep: np.ndarray | None = None,
    threshold: float = 0.5,
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Metrics of k-step rollouts of windows `indices` (N,), k = windows.k, chunk by chunk.

    Only one chunk of predictions is held at a time. camera: add 'centreline_m' and
    'centreline_m_all' (needs windows.data.centrelines). keep: positions into `indices` whose
    predictions to return; threshold: as in `step_metrics`. Returns (name -> N x k tensors as
    in `step_metrics`, plus 'empty': 1.0 where the prediction has no pixel above threshold,
    else 0.0; kept predictions len(keep) x k x 1 x 50 x 50)."""
    indices = np.asarray(indices, dtype=np.int64)
    keep = np.asarray([] if keep is None else keep, dtype=np.int64)
    lines_all = windows.data.centrelines if camera is not None else None
    steps = np.arange(1, windows.k + 1)
    parts: dict[str, list[torch.Tensor]] = {}
    kept = torch.zeros(len(keep), windows.k, *MASK_SHAPE)
    for lo in range(0, len(indices), batch_size):
        chunk = indices[lo : lo + batch_size]
        masks, actions = windows.batch(chunk)  # B x (k+1) x 1 x 50 x 50, B x k x 4
        pred = predict_windows(model, masks, actions, mode, batch_size)
        lines = None
        if lines_all is not None:
            lines = lines_all[windows.starts[chunk][:, None] + steps]  # B x k x V x 3
        scores = step_metrics(pred, masks[:, 1:], lines, camera, height, threshold)
        empty = empty_masks(pred.flatten(0, 1), threshold)
        scores["empty"] = empty.view(pred.shape[:2]).to(pred.dtype)
        for name, value in scores.items():
            parts.setdefault(name, []).append(value)
        here = (keep >= lo) & (keep < lo + len(chunk))
        kept[here] = pred[keep[here] - lo]
    return {name: torch.cat(values) for name, values in parts.items()}, kept
