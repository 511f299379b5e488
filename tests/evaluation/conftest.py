"""A synthetic dataset with centrelines and a camera, and two tiny runs trained on it.

The rope is the training tests' follow-the-leader chain (tests/training/synthetic.py), laid out
in pixel coordinates; its nodes are back-projected onto the table through the simulator's camera
to give the centrelines, and the masks are rasterised from those centrelines by the simulator's
rasteriser, so masks, centrelines and camera agree as in simulated data (no MuJoCo run).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ropedyn.config import get_preset
from ropedyn.data.format import RopeData, save_dataset
from ropedyn.sim.camera import Camera
from ropedyn.sim.config import SimConfig
from ropedyn.sim.raster import MaskRasteriser
from training.synthetic import PX_PER_M, drag, initial_chain, make_rope_data


def make_camera_data(n_episodes: int = 10, steps: int = 12, seed: int = 0) -> RopeData:
    """n_episodes episodes of exactly `steps` valid transitions (drags that would leave the view
    are redrawn), with centrelines (F, 20, 3), the camera and settings["sim"]."""
    config = SimConfig()
    camera = Camera.from_config(config)
    raster = MaskRasteriser(
        camera, config.rope_radius, config.mask_halfwidth, config.supersample, 0.3
    )
    rng = np.random.default_rng(seed)
    masks, lines, actions, valid, starts = [], [], [], [], []
    for _ in range(n_episodes):
        starts.append(len(masks))
        nodes = initial_chain(rng)
        for step in range(steps + 1):
            line = camera.backproject(nodes, config.rope_radius)  # (20, 3) metres
            masks.append(raster.rasterise(line))
            lines.append(line)
            if step == steps:
                actions.append([0.0, 0.0, 0.0, 0.0])
                valid.append(False)
                break
            for _ in range(100):  # small drags near the centre: a valid one comes quickly
                j = int(rng.integers(len(nodes)))
                l, theta = rng.uniform(0.01, 0.05), rng.uniform(0, 2 * np.pi)
                moved = drag(nodes, j, l * PX_PER_M * np.array([np.cos(theta), -np.sin(theta)]))
                if (moved > 4).all() and (moved < 46).all():
                    break
            actions.append([*nodes[j], l, theta])
            valid.append(True)
            nodes = moved
    return RopeData(
        masks=np.stack(masks),
        actions=np.asarray(actions, dtype=np.float32),
        valid=np.asarray(valid),
        episode_starts=np.asarray(starts, dtype=np.int64),
        centrelines=np.stack(lines).astype(np.float32),
        source="simulation",
        seed=seed,
        settings={"sim": config.to_dict(), "generator": "tests.evaluation.conftest"},
        camera=camera.to_dict(),
    )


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
