"""A synthetic dataset with centrelines and a camera, and two tiny runs trained on it.

The rope is the shared follow-the-leader chain (tests/synthetic.py), laid out
in pixel coordinates; its nodes are back-projected onto the table through the simulator's camera
to give the centrelines, and the masks are rasterised from those centrelines by the simulator's
rasteriser, so masks, centrelines and camera agree as in simulated data (no MuJoCo run).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ropedyn.config import get_preset
from ropedyn.data.format import save_dataset
from synthetic import make_camera_data, make_rope_data


@pytest.fixture(scope="session")
def camera_rope_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """10 episodes of 12 transitions: 8 train, 1 val, 1 test episode (3 windows of 10)."""
    path = tmp_path_factory.mktemp("eval-data") / "rope.h5"
    save_dataset(path, make_camera_data())
    return path


@pytest.fixture(scope="session")
def plain_rope_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The training tests' dataset: no centrelines, no camera; episodes of up to 6 actions."""
    path = tmp_path_factory.mktemp("eval-plain") / "rope.h5"
    save_dataset(path, make_rope_data(n_episodes=10, steps=6, seed=3))
    return path


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory: pytest.TempPathFactory, camera_rope_file: Path) -> list[Path]:
    """Two tiny-preset runs, 1 epoch per stage: `lld` (ours) and `global`, in folders of those
    names."""
    from ropedyn.training.run import train

    root = tmp_path_factory.mktemp("eval-runs")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    runs = []
    try:
        for model in ("lld", "global"):
            config = get_preset("tiny").with_overrides(
                {
                    "model": model,
                    "train.device": "cpu",
                    "train.num_threads": 1,
                    "train.epochs_autoencoder": 1,
                    "train.epochs_dynamics": 1,
                }
            )
            train(config, camera_rope_file, root / model)
            runs.append(root / model)
    finally:
        torch.set_num_threads(before)
    return runs
