"""A small synthetic dataset file and a tiny-preset config for the training tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from ropedyn.config import RunConfig, get_preset
from ropedyn.data.format import save_dataset
from synthetic import make_rope_data


@pytest.fixture(scope="session")
def rope_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """10 episodes of up to 6 transitions: 8 train, 1 val, 1 test episodes."""
    path = tmp_path_factory.mktemp("data") / "rope.h5"
    save_dataset(path, make_rope_data(n_episodes=10, steps=6, seed=3))
    return path


@pytest.fixture
def tiny_config() -> RunConfig:
    """The tiny preset on the CPU with one thread: deterministic and quick."""
    return get_preset("tiny").with_overrides({"train.device": "cpu", "train.num_threads": 1})
