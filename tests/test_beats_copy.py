"""A model trained for half a minute on simulated ropes beats copying the input on held-out ropes.

The data is simulated with MuJoCo (tests/fixtures/, checked against the simulator by
tests/test_fixtures.py): 500 training transitions (seed 0) and 150 held-out ones (seed 12345,
another seed than training). `lld-skip` with a tiny autoencoder, whose refiner starts
as an exact copy of x(t), is trained for 10 + 12 epochs (the dynamics at a rate of 3e-3); it
must then predict the next mask better than `copy` (x(t+1) = x(t)) in the symmetric Chamfer
distance and in the centreline error, at step 1. If it learnt nothing about the actions' effect
it would score exactly as `copy` (the refiner's start), and fail.

Measured for this budget (training seeds 0, 1, 2; ratio to copy's score, lower is better):
Chamfer 0.931, 0.936, 0.974 and centreline error 0.945, 0.948, 0.981, in 27 s of training at
one thread. The earlier budget of 10 + 25 epochs at the tiny preset's rate scored 0.966 and
0.968 at seed 0 in twice the time. Its IoU (0.30-0.32) stays below copy's 0.325 at this size:
a few epochs move the dragged part in roughly the right direction, but not confidently enough
to add pixels above 0.5 (the full-size runs are in docs/studies/).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedyn.config import get_preset
from ropedyn.data.format import load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation.baselines import CopyBaseline
from ropedyn.evaluation.rollouts import evaluate_windows
from ropedyn.sim.camera import Camera
from ropedyn.training.run import load_run, train


@pytest.fixture(scope="module")
def rope_files(train_ropes, held_out_ropes):
    return train_ropes, held_out_ropes


@pytest.mark.slow
def test_trained_model_beats_copy_at_step_one(rope_files, tmp_path) -> None:
    train_file, test_file = rope_files
    config = get_preset("tiny").with_overrides(
        {
            "model": "lld-skip",
            "train.epochs_autoencoder": 10,
            "train.epochs_dynamics": 12,
            "train.lr_dynamics": 3e-3,
            "train.batch_size": 16,
            "model_config.refiner_channels": 8,
            "model_config.dice_weight": 100.0,
        }
    )
    train(config, train_file, tmp_path / "run")
    model, _ = load_run(tmp_path / "run")
    test = load_dataset(test_file)
    windows = RopeWindows(test, k=1, split="all")
    camera, every = Camera.from_dict(test.camera), np.arange(len(windows))
    with torch.no_grad():
        ours, _ = evaluate_windows(model, windows, every, mode="image", camera=camera)
        copy, _ = evaluate_windows(CopyBaseline(), windows, every, mode="image", camera=camera)
    for metric in ("chamfer_px", "centreline_m"):
        ours_v = float(ours[metric][:, 0].nanmean())
        copy_v = float(copy[metric][:, 0].nanmean())
        assert ours_v < 0.985 * copy_v, (metric, ours_v, copy_v)
    assert float(ours["empty"][:, 0].float().mean()) == 0.0  # no rope erased
    assert np.isfinite(float(ours["iou"][:, 0].mean()))


@pytest.mark.slow
def test_centreline_model_beats_copy_at_step_one_in_iou(rope_files, tmp_path) -> None:
    """The centreline model (classical perception, a small network along the rope) trained
    for a few epochs on the same 500 transitions predicts the held-out next masks better than
    copying them, in IoU as well. Its untrained network moves the rope at random, and one that
    learnt nothing of the drag would redraw the unmoved rope, at most as well as `copy`."""
    train_file, test_file = rope_files
    config = get_preset("tiny").with_overrides(
        {
            "model": "centreline",
            "model_config.centreline.hidden": 32,
            "model_config.centreline.layers": 3,
            "train.window": 2,
            "train.epochs_dynamics": 12,
            "train.batch_size": 16,
            "train.lr": 2e-3,
        }
    )
    train(config, train_file, tmp_path / "run")
    model, _ = load_run(tmp_path / "run")
    test = load_dataset(test_file)
    windows = RopeWindows(test, k=1, split="all")
    every = np.arange(len(windows))
    with torch.no_grad():
        ours, _ = evaluate_windows(model, windows, every, mode="image")
        copy, _ = evaluate_windows(CopyBaseline(), windows, every, mode="image")
    ours_iou, copy_iou = float(ours["iou"][:, 0].mean()), float(copy["iou"][:, 0].mean())
    assert ours_iou > copy_iou + 0.03, (ours_iou, copy_iou)
