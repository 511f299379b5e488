"""One simulated episode: aligned arrays, the no-loop subset, exact replay from the data."""

from __future__ import annotations

import numpy as np
import pytest

from ropedyn.actions import ACTION_HIGH, ACTION_LOW
from ropedyn.sim import RopeSim, SimConfig
from ropedyn.sim.episodes import Episode, simulate_episode

from .helpers import is_connected8, touches_border

CONFIG = SimConfig(max_episode_actions=6)


@pytest.fixture(scope="module")
def short_sim() -> RopeSim:
    return RopeSim(CONFIG)


@pytest.fixture(scope="module")
def episode(short_sim: RopeSim) -> Episode:
    return simulate_episode(short_sim, seed=7, index=0)


def test_arrays_are_aligned(short_sim: RopeSim, episode: Episode) -> None:
    t = episode.n_transitions
    assert 1 <= t <= CONFIG.max_episode_actions
    assert episode.masks.shape == (t + 1, 50, 50) and episode.masks.dtype == np.uint8
    assert episode.actions.shape == (t + 1, 4) and episode.actions.dtype == np.float32
    assert episode.valid.shape == (t + 1,) and episode.valid.dtype == bool
    assert episode.centrelines.shape == (t + 1, CONFIG.n_segments + 1, 3)
    assert episode.sim_states.shape == (t + 1, short_sim.state_size)
    np.testing.assert_array_equal(episode.actions[-1], 0.0)
    assert not episode.valid[-1]
    u = episode.actions[:-1].astype(np.float64)
    assert np.all(u >= ACTION_LOW - 1e-6) and np.all(u <= ACTION_HIGH + 1e-6)


def test_every_frame_is_in_view_and_loop_free(short_sim: RopeSim, episode: Episode) -> None:
    for i, state in enumerate(episode.sim_states):
        short_sim.set_state(state)
        assert short_sim.in_view() and not short_sim.crossed(), f"frame {i}"
        mask = episode.masks[i]
        assert np.array_equal(short_sim.observe(), mask), f"frame {i}: mask is not its state's"
        np.testing.assert_array_equal(
            short_sim.centreline().astype(np.float32), episode.centrelines[i]
        )
        assert mask.sum() > 0 and is_connected8(mask) and not touches_border(mask), f"frame {i}"


def test_replay_from_the_data_is_exact(short_sim: RopeSim, episode: Episode) -> None:
    """Restoring sim_states[i] and executing the stored float32 actions[i] gives frame i + 1."""
    for i in range(episode.n_transitions):
        short_sim.set_state(episode.sim_states[i])
        result = short_sim.execute(episode.actions[i])
        assert result.valid == episode.valid[i], f"transition {i}"
        assert np.array_equal(short_sim.observe(), episode.masks[i + 1]), f"transition {i}"
        assert np.array_equal(short_sim.get_state(), episode.sim_states[i + 1]), f"transition {i}"


def test_episode_depends_on_seed_and_index_only(episode: Episode) -> None:
    other_sim = RopeSim(CONFIG)  # a fresh simulator, as in another worker process
    again = simulate_episode(other_sim, seed=7, index=0)
    for name, array in episode.to_arrays().items():
        assert np.array_equal(array, again.to_arrays()[name]), name
    assert not np.array_equal(
        simulate_episode(other_sim, seed=7, index=1).masks[0], episode.masks[0]
    )


def test_truncated_episode_ends_like_an_episode(episode: Episode) -> None:
    cut = episode.truncated(1)
    assert cut.n_transitions == 1 and not cut.valid[-1]
    np.testing.assert_array_equal(cut.actions[-1], 0.0)
    np.testing.assert_array_equal(cut.actions[0], episode.actions[0])
