"""The predictability study: the same drag from the exact state and from states moved a little."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ropedyn.experiments.predictability import SHIFTS_MM, choose_transitions, main, shift_rope
from ropedyn.sim.collect import collect


@pytest.fixture(scope="module")
def ropes(tmp_path_factory):
    return collect(tmp_path_factory.mktemp("pred") / "ropes.h5", 24, seed=3, progress=False)


def test_shift_rope_moves_the_whole_rope_rigidly() -> None:
    from ropedyn.sim.rope import RopeSim

    sim = RopeSim()
    sim.reset(np.random.default_rng(0))
    before = sim.centreline().copy()
    shift_rope(sim, np.array([0.01, -0.004]))
    after = sim.centreline()
    np.testing.assert_allclose(
        after[:, :2] - before[:, :2], [[0.01, -0.004]] * len(before), atol=1e-9
    )
    np.testing.assert_allclose(after[:, 2], before[:, 2], atol=1e-12)


def test_replays_are_exact_and_outcomes_drift_with_the_shift(ropes, tmp_path) -> None:
    out = tmp_path / "p.json"
    assert main(["--data", str(ropes), "--transitions", "8", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["transitions"] == 8 and result["exact_matches_stored_masks"] == 1.0
    rows = {r["shift_mm"]: r for r in result["twins"]}
    assert sorted(rows) == sorted(SHIFTS_MM)
    control = rows[0.0]  # the same state twice: the simulator is deterministic
    assert control["mask_before_identical"] == 1.0
    assert (
        control["after_iou_all"]["mean"] == 1.0 and control["after_chamfer_px_all"]["mean"] == 0.0
    )
    assert rows[2.0]["before_iou"]["mean"] < 1.0  # 2 mm shows in the mask ...
    assert rows[2.0]["after_iou_all"]["mean"] < rows[0.1]["after_iou_all"]["mean"]  # and after
    assert 0.0 <= result["copy"]["iou"]["mean"] < 1.0
    # x(t) moved by the rope's true motion lands nearer x(t+1) than x(t) itself does
    moved = result["true_motion_warp"]
    assert moved["iou"]["mean"] > result["copy"]["iou"]["mean"]
    assert moved["chamfer_px"]["mean"] < result["copy"]["chamfer_px"]["mean"]
    assert "machine" in result


def test_transitions_are_valid_seeded_and_bounded(ropes) -> None:
    from ropedyn.data.format import load_dataset

    data = load_dataset(ropes)
    a, b = choose_transitions(data, 5, seed=1), choose_transitions(data, 5, seed=1)
    assert np.array_equal(a, b) and len(set(a.tolist())) == 5
    assert data.valid[a].all()
    assert len(choose_transitions(data, 10_000, seed=1)) == int(data.valid.sum())


def test_true_motion_warp_of_a_still_rope_is_the_rope(ropes) -> None:
    """With the centreline of t+1 set to that of t (no motion), the warp returns x(t)."""
    from dataclasses import replace

    from ropedyn.data.format import load_dataset
    from ropedyn.experiments.predictability import true_motion_warp

    data = load_dataset(ropes)
    frames = choose_transitions(data, 4, seed=0)
    still = data.centrelines.copy()
    still[frames + 1] = still[frames]
    moved = true_motion_warp(replace(data, centrelines=still), frames)
    assert np.array_equal(moved, data.masks[frames] > 0)
