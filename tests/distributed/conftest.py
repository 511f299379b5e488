"""A small synthetic dataset file for the job-graph tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from ropedyn.data.format import save_dataset
from synthetic import make_rope_data


@pytest.fixture(scope="session")
def tiny_h5(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """10 episodes of up to 6 transitions: 8 train, 1 val, 1 test episodes."""
    path = tmp_path_factory.mktemp("data") / "rope.h5"
    save_dataset(path, make_rope_data(n_episodes=10, steps=6, seed=3))
    return path


@pytest.fixture(scope="session")
def long_h5(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 episodes of 12 transitions: ten-step windows to evaluate on."""
    path = tmp_path_factory.mktemp("data") / "long.h5"
    save_dataset(path, make_rope_data(n_episodes=3, steps=12, seed=4))
    return path
