"""One home for each shared basic (STYLE 12): masks and BCE, action bounds, the image size,
the rollout modes, the atomic write and the camera."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import ropedyn
from ropedyn import actions, masks
from ropedyn.data import format as data_format
from ropedyn.evaluation import metrics, rollouts
from ropedyn.models import base
from ropedyn.planning import planner, rope_cost

SRC = Path(ropedyn.__file__).parent


def sources_matching(pattern: str) -> list[str]:
    """Files under src/ropedyn (relative names) with a line matching the regex `pattern`."""
    regex = re.compile(pattern, re.MULTILINE)
    return sorted(
        str(path.relative_to(SRC)) for path in SRC.rglob("*.py") if regex.search(path.read_text())
    )


def test_the_bce_of_planning_and_evaluation_is_one_function() -> None:
    g = torch.Generator().manual_seed(0)
    pred = torch.rand(5, 1, 50, 50, generator=g)
    pred[0, 0, :3] = 0.0  # clamped to eps: finite
    pred[1, 0, :3] = 1.0
    goal = (torch.rand(50, 50, generator=g) > 0.7).float()
    planning = rope_cost.bce_to_goal(pred, goal)
    evaluation = metrics.pixel_bce(pred, goal.expand(5, 50, 50))
    torch.testing.assert_close(planning, evaluation, rtol=0, atol=0)
    torch.testing.assert_close(masks.pixel_bce(pred[:, 0], goal), planning, rtol=0, atol=0)
    assert torch.isfinite(planning).all()
    # The formula is written once, in ropedyn.masks.
    assert sources_matching(r"log1p\(-") == ["masks.py"]


def test_one_mask_coercer_family_names_the_argument() -> None:
    one = torch.zeros(50, 50)
    for shape in [(50, 50), (1, 50, 50), (1, 1, 50, 50)]:
        assert masks.as_mask(one.reshape(shape)).shape == (50, 50)
    assert masks.as_mask(np.zeros((1, 50, 50), dtype=np.uint8), "goal").dtype == torch.uint8
    with pytest.raises(ValueError, match=r"goal must be one 50 x 50 mask, got shape \(2, 50, 50\)"):
        masks.as_mask(torch.zeros(2, 50, 50), "goal")
    assert masks.as_mask_batch(one, "pred").shape == (1, 50, 50)
    assert masks.as_mask_batch(torch.zeros(3, 1, 50, 50, dtype=torch.bool), "pred").dtype == (
        torch.float32
    )
    with pytest.raises(ValueError, match=r"pred must have shape B x 50 x 50 or B x 1 x 50 x 50"):
        masks.as_mask_batch(one, "pred", single=False)
    with pytest.raises(TypeError, match="target must be a torch.Tensor"):
        masks.as_mask_batch(np.zeros((50, 50)), "target")
    # The modules that take masks use these, not copies of their own.
    assert rope_cost.as_mask is masks.as_mask and planner.as_mask is masks.as_mask
    assert base.check_masks is masks.check_masks and base.MASK_SHAPE is masks.MASK_SHAPE
    assert not hasattr(metrics, "_as_batch") and not hasattr(rope_cost, "_as_mask")
    assert not hasattr(planner, "_mask")


def test_action_bounds_live_in_actions() -> None:
    u = np.array([[25.0, 25.0, 0.1, 1.0], [51.0, 0.0, 0.1, 0.0], [np.nan, 0.0, 0.1, 0.0]])
    assert data_format.actions_in_bounds is actions.actions_in_bounds
    assert actions.actions_in_bounds(u).tolist() == [True, False, False]
    with pytest.raises(actions.ActionError, match=r"action x=51 at index \(1,\) is outside"):
        actions.validate_actions(u[:2])
    assert base.check_actions is actions.check_action_tensor
    with pytest.raises(ValueError, match=r"u must have shape B x 4 as \(x, y, l, theta\)"):
        actions.check_action_tensor(torch.zeros(2, 3), "u", 1)


def test_image_size_and_modes_are_defined_once() -> None:
    assert sources_matching(r"^\s*IMAGE_SIZE\s*=") == ["actions.py"]
    assert sources_matching(r"^\s*MODES\s*=") == ["models/base.py"]
    assert rollouts.MODES is base.MODES and planner.MODES is base.MODES
    assert base.MODES == ("image", "latent")  # the order `ropedyn evaluate --mode` lists


def test_only_the_atomic_module_renames_files() -> None:
    assert sources_matching(r"os\.replace\(") == ["atomic.py"]


def test_evaluation_and_the_camera_load_no_mujoco() -> None:
    code = (
        "import sys, ropedyn.evaluation, ropedyn.camera, ropedyn.masks, ropedyn.actions;"
        "assert 'mujoco' not in sys.modules, 'mujoco was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_the_camera_is_one_class_under_both_names() -> None:
    from ropedyn.camera import Camera
    from ropedyn.sim.camera import Camera as SimCamera

    assert SimCamera is Camera
    assert sources_matching(r"^\s*from ropedyn\.sim\.camera import") in ([], ["sim/collect.py"])
    assert not sources_matching(r"TYPE_CHECKING:.*\n\s*from ropedyn\.(sim\.)?camera import")
