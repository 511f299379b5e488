"""Intervals that resample whole episodes."""

import numpy as np
import pytest

from ropedyn.evaluation.intervals import episode_intervals


def test_interval_covers_the_true_mean_about_95_percent_of_the_time() -> None:
    rng = np.random.default_rng(1)
    hits, trials = 0, 200
    for _ in range(trials):
        # 30 episodes of 8 windows each, sharing an episode effect (as overlapping windows do)
        effect = rng.normal(0.0, 1.0, 30)
        values = np.repeat(effect, 8) + rng.normal(0.0, 0.3, 240)
        episodes = np.repeat(np.arange(30), 8)
        low, high = episode_intervals(values, episodes, resamples=400, seed=0)[0]
        hits += low <= 0.0 <= high
    assert 0.88 <= hits / trials <= 0.99, hits


def test_copies_within_an_episode_do_not_narrow_the_interval() -> None:
    rng = np.random.default_rng(2)
    one = rng.normal(size=(20, 3))
    single = episode_intervals(one, np.arange(20))
    repeated = episode_intervals(np.repeat(one, 9, axis=0), np.repeat(np.arange(20), 9))
    np.testing.assert_allclose(repeated, single)
    # an interval that treats the 180 windows as independent would be three times narrower
    naive = 1.96 * np.repeat(one, 9, axis=0).std(axis=0) / np.sqrt(180)
    width = np.diff(np.array(repeated), axis=1)[:, 0]
    assert (width > 2 * 2 * naive).all()


def test_nan_is_left_out_and_too_few_episodes_give_none() -> None:
    values = np.array([[1.0, np.nan], [2.0, np.nan], [3.0, 5.0], [4.0, np.nan]])
    out = episode_intervals(values, np.array([0, 1, 2, 3]))
    assert out[1] is None and 1.0 <= out[0][0] <= out[0][1] <= 4.0
    with pytest.raises(ValueError, match="one entry per row"):
        episode_intervals(values, np.array([0, 1]))


def test_same_input_same_interval() -> None:
    values = np.random.default_rng(3).normal(size=(50, 2))
    episodes = np.arange(50) // 5
    assert episode_intervals(values, episodes) == episode_intervals(values, episodes)
