"""Small synthetic rope datasets built in code, shared by the data tests."""

from __future__ import annotations

import pytest

from ropedyn.data import RopeData
from synthetic import draw_rope, grasp_on_rope, make_data  # noqa: F401

SIZE = 50


@pytest.fixture
def data() -> RopeData:
    return make_data()


@pytest.fixture
def make_rope():
    """The `make_data` factory, for tests that need other episode layouts."""
    return make_data
