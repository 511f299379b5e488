"""The predictability study's parts: the rope moved rigidly, the transitions drawn, the rope's
true motion applied to x(t)."""

from __future__ import annotations

import numpy as np

from .helpers import load_study

predictability = load_study("predictability", "predictability")
choose_transitions, shift_rope = predictability.choose_transitions, predictability.shift_rope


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


def test_transitions_are_valid_seeded_and_bounded(small_rope_file) -> None:
    from ropedyn.data.format import load_dataset

    data = load_dataset(small_rope_file)
    a, b = choose_transitions(data, 5, seed=1), choose_transitions(data, 5, seed=1)
    assert np.array_equal(a, b) and len(set(a.tolist())) == 5
    assert data.valid[a].all()
    assert len(choose_transitions(data, 10_000, seed=1)) == int(data.valid.sum())


def test_true_motion_warp_of_a_still_rope_is_the_rope(small_rope_file) -> None:
    """With the centreline of t+1 set to that of t (no motion), the warp returns x(t)."""
    from dataclasses import replace

    from ropedyn.data.format import load_dataset

    data = load_dataset(small_rope_file)
    frames = choose_transitions(data, 4, seed=0)
    still = data.centrelines.copy()
    still[frames + 1] = still[frames]
    moved = predictability.true_motion_warp(replace(data, centrelines=still), frames)
    assert np.array_equal(moved, data.masks[frames] > 0)
