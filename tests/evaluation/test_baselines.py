"""The copy baseline: x(0) repeated, scored by the same rollout code as a model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from ropedyn.data.format import load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation import evaluate_windows, predict_windows
from ropedyn.evaluation.baselines import (
    BASELINES,
    COPY_SIGMA,
    COPY_THRESHOLD,
    CalibratedCopyBaseline,
    CopyBaseline,
    gaussian_blur,
)
from ropedyn.evaluation.calibration import calibrate_copy

ROOT = Path(__file__).resolve().parents[2]


def test_copy_rollout_repeats_the_first_mask() -> None:
    g = torch.Generator().manual_seed(0)
    x0 = (torch.rand(3, 1, 50, 50, generator=g) > 0.8).to(torch.uint8)
    u = torch.rand(3, 4, 4, generator=g) * torch.tensor([50.0, 50.0, 0.15, 6.28])
    pred = CopyBaseline().rollout(x0, u)
    assert pred.shape == (3, 4, 1, 50, 50) and pred.dtype == torch.float32
    for t in range(4):
        assert torch.equal(pred[:, t], x0.float())
    assert torch.equal(CopyBaseline().rollout(x0, u, mode="latent"), pred)
    assert BASELINES == {"copy": CopyBaseline, "copy_calibrated": CalibratedCopyBaseline}
    with pytest.raises(ValueError, match="disagree"):
        CopyBaseline().rollout(x0[:2], u)
    with pytest.raises(ValueError, match="mode='pixels'"):
        CopyBaseline().rollout(x0, u, mode="pixels")
    with pytest.raises(ValueError, match="x0 must have shape"):
        CopyBaseline().rollout(x0[:, 0], u)


def test_copy_baseline_scores_x0_against_each_true_frame(camera_rope_file) -> None:
    data = load_dataset(camera_rope_file)
    windows = RopeWindows(data, k=10, split="all")
    indices = np.arange(0, len(windows), 3)  # 10 of the 30 windows
    masks, actions = windows.batch(indices)
    # predict_windows treats it like a model (no parameters: it runs where the masks are)
    pred = predict_windows(CopyBaseline(), masks, actions, batch_size=4)
    assert torch.equal(pred, masks[:, :1].expand(-1, 10, -1, -1, -1))
    scores, kept = evaluate_windows(CopyBaseline(), windows, indices, batch_size=4, keep=[0, 9])
    assert set(scores) == {"iou", "chamfer_px", "mse", "bce", "empty"}
    starts = windows.starts[indices]
    x0 = data.masks[starts] > 0.5  # N x 50 x 50
    for k in range(1, 11):
        xk = data.masks[starts + k] > 0.5
        inter = (x0 & xk).sum(axis=(1, 2))
        union = (x0 | xk).sum(axis=(1, 2))
        np.testing.assert_allclose(scores["iou"][:, k - 1].numpy(), inter / union, rtol=1e-6)
        mse = (x0 != xk).mean(axis=(1, 2))  # binary masks: the squared error is the XOR
        np.testing.assert_allclose(scores["mse"][:, k - 1].numpy(), mse, rtol=1e-6)
    assert torch.all(scores["empty"] == 0)  # every true mask shows the rope
    assert torch.equal(kept[1], pred[9])
    # the rope moves: copying gets worse with the horizon
    iou = scores["iou"].mean(dim=0)
    assert iou[0] > iou[-1] and iou[0] < 1


def test_blur_keeps_mass_and_spreads_a_pixel() -> None:
    x = torch.zeros(1, 1, 50, 50)
    x[0, 0, 25, 25] = 1.0
    b = gaussian_blur(x, 1.0)
    assert b.sum().item() == pytest.approx(1.0, abs=1e-6)  # away from the border
    assert b[0, 0, 25, 25] < 1.0 and b[0, 0, 25, 26] == pytest.approx(b[0, 0, 26, 25].item())
    assert b[0, 0, 25, 26] > b[0, 0, 25, 27] > 0
    assert torch.equal(gaussian_blur(x, 0.0), x)


def test_calibrated_copy_is_the_copy_blurred_and_checked() -> None:
    x0 = torch.zeros(2, 1, 50, 50)
    x0[:, 0, 20, 10:40] = 1.0  # a straight rope
    u = torch.tensor([[[25.0, 25.0, 0.05, 1.0]]]).expand(2, 3, 4)
    pred = CalibratedCopyBaseline(1.0, 0.2).rollout(x0, u)
    assert pred.shape == (2, 3, 1, 50, 50)
    assert torch.allclose(pred[:, 1], gaussian_blur(x0, 1.0))
    assert (pred > 0.2).sum() > (x0 > 0.5).sum() * 3  # thicker than the copy
    assert CalibratedCopyBaseline().sigma == COPY_SIGMA
    with pytest.raises(ValueError, match="threshold must lie in"):
        CalibratedCopyBaseline(1.0, 1.0)
    with pytest.raises(ValueError, match="sigma must be"):
        CalibratedCopyBaseline(-1.0, 0.5)


def test_calibrate_copy_finds_the_dilation_that_pays(camera_rope_file) -> None:
    """On a file, the chosen pair scores the best IoU of the grid, and the raw copy is in it."""
    windows = RopeWindows(load_dataset(camera_rope_file), k=1, split="all")
    chosen = calibrate_copy(windows, sigmas=(0.0, 1.0), grid=(0.2, 0.5))
    ious = np.array(chosen["iou_step1"])
    i, j = chosen["sigmas"].index(chosen["sigma"]), chosen["grid"].index(chosen["threshold"])
    assert ious[i, j] == ious.max() and chosen["n_windows"] == len(windows)
    assert chosen["iou_step1_best"] == ious[i, j]  # the chosen pair's score, reported once
    masks, _ = windows.batch(np.arange(len(windows)))
    scores, _ = evaluate_windows(CopyBaseline(), windows, np.arange(len(windows)))
    assert chosen["iou_step1_copy"] == pytest.approx(scores["iou"][:, 0].double().mean().item())


def test_shipped_calibration_is_the_studys_choice() -> None:
    chosen = json.loads((ROOT / "results" / "copy_calibrated" / "calibration.json").read_text())
    assert (chosen["sigma"], chosen["threshold"]) == (COPY_SIGMA, COPY_THRESHOLD)
    assert chosen["split"] == "val" and chosen["data"] == "train20k.h5"
