"""The field study: the rope's true motion, on the field's grid, and against a run's field."""

from __future__ import annotations

import json

import pytest
import torch

from ropedyn.config import get_preset
from ropedyn.models import build_model
from ropedyn.training.checkpoint import save_checkpoint

from .helpers import load_study

field_study = load_study("drag_field", "field_study")
grid_fit, main = field_study.grid_fit, field_study.main


def test_a_grid_fit_keeps_what_its_grid_can_hold() -> None:
    torch.manual_seed(0)
    weight = torch.ones(2, 50, 50)
    smooth = grid_fit(torch.randn(2, 2, 13, 13), torch.ones(2, 13, 13), 13)  # a 13-grid field
    smooth = torch.nn.functional.interpolate(smooth, (50, 50), mode="bilinear")
    # a field the grid can hold comes back nearly exactly; a field it cannot, only roughly
    assert float((grid_fit(smooth, weight, 13) - smooth).abs().max()) < 1e-3
    rough = torch.randn(2, 2, 50, 50)
    coarse, fine = grid_fit(rough, weight, 7), grid_fit(rough, weight, 25)
    assert (coarse - rough).square().mean() > (fine - rough).square().mean() > 0.1
    # weights choose where it must fit: pixels of weight 1 among ones of weight 1e-3
    where = torch.zeros(2, 50, 50)
    where[:, 20:23, 10:40] = 1
    fit = grid_fit(rough, where + 1e-3, 7)
    on, off = where.bool()[:, None].expand_as(rough), ~where.bool()[:, None].expand_as(rough)
    assert (fit - rough)[on].square().mean() < (fit - rough)[off].square().mean()


def test_the_study_scores_the_true_motion_its_grids_and_a_run(small_rope_file, tmp_path) -> None:
    config = get_preset("tiny").with_overrides({"model": "lld-warp", "train.device": "cpu"})
    torch.manual_seed(0)
    model = build_model("lld-warp", config.model_config)
    run = tmp_path / "run"
    save_checkpoint(
        run / "checkpoints" / "best.pt", {"config": config.to_dict(), "model": model.state_dict()}
    )
    out = tmp_path / "f.json"
    argv = ["--data", str(small_rope_file), "--run", str(run), "--grids", "5", "13"]
    argv += ["--out", str(out)]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert result["transitions"] > 10 and "machine" in result
    copy, true = result["copy"], result["true_motion"]
    assert true["iou"] > copy["iou"] + 0.1 and true["chamfer_px"] < copy["chamfer_px"]
    grids = result["grid_fit"]
    assert set(grids) == {"5", "13"}
    assert grids["13"]["field_error_px2"] < grids["5"]["field_error_px2"]
    assert grids["13"]["iou"] > copy["iou"]
    r = result["run"]
    # an untrained field copies x(t): its error is the true motion's size, all of it
    assert r["field"] == pytest.approx(copy)
    assert sum(b["share_of_error"] for b in r["bands"]) == pytest.approx(1.0)
    for b in r["bands"]:
        if b["rope_pixels"]:
            assert b["rms_error_px"] == pytest.approx(b["rms_true_motion_px"], rel=1e-5)
    # the truth within a radius of the grasp moves what the drag moves: nearer x(t+1)
    hybrids = r["true_motion_within_r_px"]
    assert hybrids["10.0"]["iou"] >= hybrids["3.0"]["iou"] >= copy["iou"] - 1e-9
    assert hybrids["10.0"]["iou"] > copy["iou"]


def test_bad_arguments_and_runs_without_a_field(small_rope_file, tmp_path) -> None:
    with pytest.raises(SystemExit):
        main(["--data", str(small_rope_file), "--grids", "0", "--out", str(tmp_path / "x.json")])
    config = get_preset("tiny").with_overrides({"model": "lld", "train.device": "cpu"})
    model = build_model("lld", config.model_config)
    run = tmp_path / "lld"
    save_checkpoint(
        run / "checkpoints" / "best.pt", {"config": config.to_dict(), "model": model.state_dict()}
    )
    argv = ["--data", str(small_rope_file), "--run", str(run), "--grids", "5"]
    with pytest.raises(SystemExit, match="not an lld-warp run"):
        main([*argv, "--out", str(tmp_path / "y.json")])
