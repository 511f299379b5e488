"""A small simulated file with simulator states, for the planning tests that run the closed
loop (`ropedyn plan`, the oracle)."""

import pytest

from ropedyn.data.format import load_dataset
from ropedyn.sim.collect import collect
from ropedyn.sim.config import SimConfig


@pytest.fixture(scope="session")
def data_file(tmp_path_factory):
    """30 transitions in 10 episodes of 3 (8 train, 1 val, 1 test), every grasp on the rope.
    Settling after an action stops after 0.15 s of simulated time (the default allows 1 s), a
    third of the simulation's cost: the rope may still creep, which changes nothing these tests
    check (replays restore the whole state, velocities too)."""
    path = tmp_path_factory.mktemp("plan") / "rope.h5"
    config = SimConfig(max_episode_actions=3, p_off_rope=0.0, settle_max_time=0.15)
    collect(path, transitions=30, seed=0, workers=1, config=config, progress=False)
    data = load_dataset(path)
    assert data.n_episodes == 10 and data.valid.sum() == 30  # the trials below need them all
    return path
