"""The reference layout end to end: import-reference -> train -> predict, evaluate, plan.

The folder holds two long rope episodes of the evaluation tests' camera data (a chain dragged
in the table plane, rasterised by the simulator's camera and rasteriser), 1,100 transitions,
written as the reference layout writes them: one image sequence and one action file, with no
episode boundaries. Two rows are invalid and the row between the episodes is flagged valid, so
the importer must find three boundaries itself; four episodes are too few to split 80/10/10 by
episode, so the split is by blocks of frames. Every command runs with its default flags,
except `train` (the tiny preset, one epoch per stage) and `plan`, which has no simulator
states to execute plans from (--no-closed-loop) and no goals without them (--goal-steps with
no value), and plans with a small CEM of two iterations.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ropedyn.cli import main
from ropedyn.data import load_dataset, split_frames, write_reference_layout
from synthetic import make_camera_data

STEPS = 550  # transitions per episode: the test block then holds over 100 valid ones
INVALID = (100, 300)


def reference_folder(path):
    data = make_camera_data(n_episodes=2, steps=STEPS, seed=0)
    actions, valid = data.actions.copy(), data.valid.copy()
    boundary = STEPS  # the first episode's last frame: its row leads into the other episode
    r, c = np.argwhere(data.masks[boundary])[0]
    actions[boundary] = (c + 0.5, r + 0.5, 0.05, 1.0)
    valid[boundary] = True  # flagged valid, as a layout without episodes would have it
    valid[list(INVALID)] = False
    return write_reference_layout(path, data.masks, actions, valid)


@pytest.mark.slow
def test_import_train_evaluate_plan_with_default_flags(tmp_path, capsys) -> None:
    folder = reference_folder(tmp_path / "ref")
    h5 = tmp_path / "ref.h5"
    assert main(["import-reference", str(folder), "--out", str(h5)]) == 0
    data = load_dataset(h5)
    assert data.episode_starts.tolist() == [0, 101, 301, STEPS + 1]
    assert data.settings["n_jumps"] == 1 and not data.valid[STEPS]
    split = split_frames(data)
    assert split.by == "frames"
    test_start = split.blocks["test"][0]

    run = tmp_path / "run"
    argv = ["train", "--data", str(h5), "--out", str(run), "--preset", "tiny", "--epochs", "1"]
    assert main(argv) == 0
    assert "autoencoder: 1 epochs" in capsys.readouterr().out

    png = tmp_path / "rollout.png"
    argv = ["predict", "--run", str(run), "--data", str(h5), "--index", "0", "--out", str(png)]
    assert main(argv) == 0 and png.stat().st_size > 0  # the test split's first 10-step window

    out = tmp_path / "evaluate"
    assert main(["evaluate", "--runs", str(run), "--data", str(h5), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    starts = metrics["data"]["window_starts"]
    assert len(starts) >= 50 and min(starts) >= test_start  # 10-step windows of the test block

    plan = tmp_path / "plan"
    argv = ["plan", "--runs", str(run), "--data", str(h5), "--out", str(plan)]
    # the default trials and split; a small, short CEM, since what is checked is which
    # trials an imported file gives, not how well they are planned
    argv += ["--population", "10", "--elites", "5", "--max-iterations", "2"]
    assert main([*argv, "--no-closed-loop", "--goal-steps"]) == 0
    report = json.loads((plan / "plan.json").read_text())
    frames = report["settings"]["frames"]
    assert len(frames) == 100 and min(frames) >= test_start
    assert "error" not in capsys.readouterr().err
