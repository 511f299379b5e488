"""The mask threshold chosen on validation windows (`ropedyn calibrate`) and used by evaluate."""

from __future__ import annotations

import json
import os
import re
import shutil

import pytest
import torch
from torch import nn

from ropedyn.cli import main
from ropedyn.data.format import load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation.calibration import (
    FILE,
    GRID,
    CalibrationError,
    calibrate_threshold,
    read_threshold,
)


class FaintCopy(nn.Module):
    """Predicts x(t) at probability `level` for every step: an under-confident copy."""

    def __init__(self, level: float) -> None:
        super().__init__()
        self.level = level

    def rollout(self, x0: torch.Tensor, u: torch.Tensor, mode: str = "image") -> torch.Tensor:
        return (self.level * x0)[:, None].expand(-1, u.shape[1], -1, -1, -1)


def test_threshold_is_the_grid_value_of_best_one_step_iou(camera_rope_file) -> None:
    windows = RopeWindows(load_dataset(camera_rope_file), 1, "val")
    result = calibrate_threshold(FaintCopy(0.3), windows)
    # below 0.3 the prediction is the copy; above it, empty (IoU 0): ties go nearest 0.5
    assert result["threshold"] == 0.25 and result["grid"] == list(GRID)
    ious = dict(zip(result["grid"], result["iou_step1"], strict=True))
    assert ious[0.1] == ious[0.25] > 0.1 and ious[0.3] == ious[0.5] == 0.0
    assert result["iou_step1_at_0.5"] == 0.0 and result["n_windows"] == len(windows)
    assert calibrate_threshold(FaintCopy(0.9), windows)["threshold"] == 0.5  # all tie
    with pytest.raises(CalibrationError, match="must lie in"):
        calibrate_threshold(FaintCopy(0.9), windows, grid=(0.5, 1.0))


def without_figures(monkeypatch) -> None:
    """`evaluate` skips drawing its PNGs (seconds a call; tests/evaluation/test_command.py
    draws and checks them): these tests read metrics.json, written before the figures."""
    from ropedyn.evaluation import protocol

    monkeypatch.setattr(protocol, "draw_figures", lambda out: None)


def test_calibrate_then_evaluate_uses_the_runs_threshold(
    tmp_path, camera_rope_file, tiny_runs, capsys, monkeypatch
) -> None:
    without_figures(monkeypatch)
    run = tmp_path / "lld"
    shutil.copytree(tiny_runs[0], run)
    assert read_threshold(run) == (0.5, "default")
    assert main(["calibrate", "--run", str(run), "--data", str(camera_rope_file)]) == 0
    saved = json.loads((run / FILE).read_text())
    assert saved["threshold"] in GRID and saved["split"] == "val"
    assert saved["iou_step1"][GRID.index(saved["threshold"])] == max(saved["iou_step1"])
    assert f"threshold {saved['threshold']:.2f}" in capsys.readouterr().out

    def empty_at(threshold: float | None, name: str) -> tuple[dict, list[float]]:
        if threshold is not None:
            (run / FILE).write_text(json.dumps({"threshold": threshold}))
        out = tmp_path / name
        args = ["evaluate", "--runs", str(run), "--data", str(camera_rope_file), "--out", str(out)]
        assert main([*args, "--split", "all", "--steps", "2", "--max-windows", "6"]) == 0
        entry = json.loads((out / "metrics.json").read_text())["runs"]["lld"]
        return entry["threshold"], entry["empty_fraction"]

    used, _ = empty_at(None, "calibrated")
    assert used == {"value": saved["threshold"], "source": str(run / FILE)}
    (used, high), (_, low) = empty_at(0.999, "high"), empty_at(0.001, "low")
    assert used["value"] == 0.999
    assert high == [1.0, 1.0] and low == [0.0, 0.0]  # a 1-epoch model's outputs lie in between


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not a readable calibration file"),
        ('{"other": 1}', "no 'threshold' in it"),
        ('{"threshold": 1.5}', r"must lie in \(0, 1\), got 1.5"),
        ('{"threshold": "0.3"}', "must be a number"),
    ],
)
def test_a_broken_calibration_file_is_named(
    tmp_path, camera_rope_file, tiny_runs, capsys, content, message
) -> None:
    run = tmp_path / "lld"
    shutil.copytree(tiny_runs[0], run)
    (run / FILE).write_text(content)
    args = ["evaluate", "--runs", str(run), "--data", str(camera_rope_file)]
    assert main([*args, "--out", str(tmp_path / "e"), "--split", "all"]) == 2
    err = capsys.readouterr().err
    assert str(run / FILE) in err and re.search(message, err)
    assert not (tmp_path / "e").exists()  # nothing written before the check


def test_threshold_flag_overrides_and_is_checked(
    tmp_path, camera_rope_file, tiny_runs, capsys, monkeypatch
) -> None:
    without_figures(monkeypatch)
    args = ["evaluate", "--runs", str(tiny_runs[0]), "--data", str(camera_rope_file)]
    assert main([*args, "--out", str(tmp_path / "bad"), "--threshold", "1.5"]) == 2
    assert "--threshold: the threshold must lie in (0, 1)" in capsys.readouterr().err
    out = tmp_path / "fixed"
    fixed = ["--split", "all", "--steps", "2", "--max-windows", "2", "--threshold", "0.3"]
    assert main([*args, "--out", str(out), *fixed]) == 0
    entry = json.loads((out / "metrics.json").read_text())["runs"][tiny_runs[0].name]
    assert entry["threshold"] == {"value": 0.3, "source": "--threshold"}


def test_calibrate_needs_a_run_and_data(tmp_path, capsys) -> None:
    assert main(["calibrate", "--run", str(tmp_path / "none")]) == 2
    assert "no such run folder" in capsys.readouterr().err


def test_train_chooses_the_threshold_when_it_finishes(tmp_path, camera_rope_file, capsys) -> None:
    args = ["train", "--data", str(camera_rope_file), "--preset", "tiny", "--device", "cpu"]
    cut = tmp_path / "cut"
    assert main([*args, "--out", str(cut), "--epochs", "1", "--max-epochs-this-call", "1"]) == 0
    assert not (cut / FILE).exists()  # unfinished: nothing to calibrate yet
    assert main([*args, "--out", str(cut), "--epochs", "1"]) == 0  # resumed to the end
    assert "mask threshold" in capsys.readouterr().out
    saved = json.loads((cut / FILE).read_text())
    assert saved["data"] == str(camera_rope_file) and saved["split"] == "val"
    assert read_threshold(cut) == (saved["threshold"], str(cut / FILE))


def test_calibrate_after_training_keeps_a_newer_file_and_redoes_an_older(
    tmp_path, camera_rope_file
) -> None:
    from ropedyn.config import get_preset
    from ropedyn.evaluation.calibration import calibrate_after_training
    from ropedyn.training import train

    config = get_preset("tiny").with_overrides({"train.device": "cpu", "train.num_threads": 1})
    run = tmp_path / "run"
    train(config, camera_rope_file, run)
    first = calibrate_after_training(run, camera_rope_file)
    assert first is not None and json.loads((run / FILE).read_text()) == first
    # newer than best.pt: kept as it is, even when it says something else
    (run / FILE).write_text(json.dumps({**first, "threshold": 0.65}))
    assert calibrate_after_training(run, camera_rope_file)["threshold"] == 0.65
    best = run / "checkpoints" / "best.pt"

    def later(path, than):  # explicit times: a file system's clock may tick coarsely
        t = than.stat().st_mtime_ns + 10**9
        os.utime(path, ns=(t, t))

    later(best, run / FILE)  # a new best after it: chosen again
    assert calibrate_after_training(run, camera_rope_file) == first
    (run / FILE).write_text(json.dumps({"threshold": 7}))
    later(run / FILE, best)
    with pytest.raises(CalibrationError, match="must lie in"):
        calibrate_after_training(run, camera_rope_file)
