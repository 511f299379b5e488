"""One simulator per test module: building it is cheap, but tests share it to stay fast."""

from __future__ import annotations

import pytest

from ropedyn.sim import RopeSim, SimConfig


@pytest.fixture(scope="module")
def sim() -> RopeSim:
    """A simulator with the default settings; each test lays or resets the rope it needs."""
    return RopeSim(SimConfig())
