"""The simulated files under tests/fixtures/ are what the simulator makes now.

The learning tests read these files instead of simulating minutes of ropes on every run;
here the first transitions of each file are simulated again, so that a change to the
simulator (or to the data it writes) cannot leave the tests on ropes it no longer makes.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fixtures.make_fixtures import FIXTURES, sim_config
from ropedyn.data.format import load_dataset
from ropedyn.sim.collect import SIM_DATA_VERSION
from ropedyn.sim.episodes import simulate_episode
from ropedyn.sim.rope import RopeSim

STEPS = 3  # transitions simulated again per file


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_starts_as_the_simulator_starts_it_now(name: str) -> None:
    fixture = FIXTURES[name]
    data = load_dataset(fixture.path)
    config = sim_config(fixture)
    assert data.seed == fixture.seed and data.settings["transitions"] == fixture.transitions
    assert data.settings["sim_data_version"] == SIM_DATA_VERSION
    assert data.settings["sim"] == config.to_dict(), (
        f"{fixture.path.name} was simulated with other settings; "
        "rerun python tests/fixtures/make_fixtures.py"
    )
    # episode 0 cut after STEPS actions draws the same random numbers as the full episode
    again = simulate_episode(RopeSim(replace(config, max_episode_actions=STEPS)), fixture.seed, 0)
    frames = slice(0, STEPS + 1)
    stale = f"{fixture.path.name} is stale; rerun python tests/fixtures/make_fixtures.py"
    assert np.array_equal(data.masks[frames], again.masks), stale
    assert np.array_equal(data.actions[:STEPS], again.actions[:STEPS]), stale
    assert np.array_equal(data.centrelines[frames], again.centrelines), stale
