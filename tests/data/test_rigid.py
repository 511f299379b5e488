"""Rigid copies of simulated episodes (`ropedyn.data.rigid`) and `train.augment_world`.

The simulator's side (a turned and moved scene gives the turned and moved outcome) is tested in
tests/sim/test_symmetry.py; these tests check that the copies are that transform, drawn as the
simulator draws, kept inside the view, reproducible, and only made from training episodes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ropedyn.camera import Camera
from ropedyn.config import TrainConfig
from ropedyn.data.format import DatasetError, RopeData, load_dataset
from ropedyn.data.rigid import RigidMotion, rigid_copies, select_episodes, with_rigid_copies
from ropedyn.data.windows import split_frames
from ropedyn.errors import Note
from ropedyn.sim.config import SimConfig
from ropedyn.sim.raster import MaskRasteriser
from ropedyn.training.run import training_windows


@pytest.fixture(scope="module")
def sim_data(short_ropes) -> RopeData:
    # short episodes, so that the file splits by episode (about 20 of them)
    return load_dataset(short_ropes)


def _pairwise(lines: np.ndarray) -> np.ndarray:
    xy = lines[..., :2].astype(np.float64)
    return np.linalg.norm(xy[..., :, None, :] - xy[..., None, :, :], axis=-1)


def test_copies_are_rigid_motions_drawn_as_the_simulator_draws(sim_data: RopeData) -> None:
    copies = rigid_copies(sim_data, 2, seed=0, episodes=np.arange(3))
    assert copies.made == copies.wanted == 6
    source = select_episodes(sim_data, np.repeat(np.arange(3), 2))  # copy order: e0 e0 e1 ...
    assert copies.data.n_frames == source.n_frames
    assert np.array_equal(copies.data.episode_starts, source.episode_starts)
    assert np.array_equal(copies.data.valid, source.valid)
    # Distances along and across the rope, and the heights, are those of the source frames ...
    assert np.allclose(_pairwise(copies.data.centrelines), _pairwise(source.centrelines), atol=1e-5)
    assert np.allclose(copies.data.centrelines[..., 2], source.centrelines[..., 2], atol=1e-6)
    # ... but the rope did move: no copy is its source.
    moved = np.abs(copies.data.centrelines - source.centrelines).max(axis=(1, 2))
    assert (moved > 1e-3).all()
    # The masks are the simulator's rasteriser on the moved centrelines, inside its view margin.
    sim = SimConfig.from_dict(sim_data.settings["sim"])
    camera = Camera.from_dict(sim_data.camera)
    raster = MaskRasteriser.from_config(camera, sim)
    for i in range(0, copies.data.n_frames, 7):
        assert np.array_equal(copies.data.masks[i], raster.rasterise(copies.data.centrelines[i]))
    px = camera.project(copies.data.centrelines.astype(np.float64))
    assert px.min() >= sim.view_margin_px and px.max() <= 50 - sim.view_margin_px
    assert copies.data.sim_states is None


def test_actions_move_with_the_rope(sim_data: RopeData) -> None:
    copies = rigid_copies(sim_data, 2, seed=1, episodes=np.arange(4))
    source = select_episodes(sim_data, np.repeat(np.arange(4), 2))
    camera = Camera.from_dict(sim_data.camera)
    height = sim_data.settings["sim"]["rope_radius"]
    valid = source.valid
    assert valid.sum() > 10

    def seen_from_the_rope(data: RopeData) -> tuple[np.ndarray, np.ndarray]:
        """Grasp point's distance to every vertex; drag direction against the rope's end-to-end."""
        table = camera.backproject(data.actions[valid, :2].astype(np.float64), height)[:, :2]
        lines = data.centrelines[valid, :, :2].astype(np.float64)
        axis = lines[:, -1] - lines[:, 0]
        heading = data.actions[valid, 3].astype(np.float64) - np.arctan2(axis[:, 1], axis[:, 0])
        return np.linalg.norm(lines - table[:, None], axis=-1), np.mod(heading, 2 * math.pi)

    (dist_copy, drag_copy), (dist_source, drag_source) = map(
        seen_from_the_rope, (copies.data, source)
    )
    assert np.allclose(dist_copy, dist_source, atol=1e-4)
    turn = np.abs(drag_copy - drag_source)
    assert np.allclose(np.minimum(turn, 2 * math.pi - turn), 0.0, atol=1e-4)
    assert np.array_equal(copies.data.actions[valid, 2], source.actions[valid, 2])  # l


def test_rigid_motion_maps_points_and_actions_consistently() -> None:
    camera = Camera.from_config(SimConfig())
    motion = RigidMotion(math.pi / 2, np.array([0.0, 0.0]), np.array([0.1, 0.0]))
    assert np.allclose(motion.points(np.array([[1.0, 0.0], [0.0, 2.0]])), [[0.1, 1.0], [-1.9, 0.0]])
    centre = camera.project(np.array([0.0, 0.0, 0.006]))
    u = motion.actions(np.array([centre[0], centre[1], 0.1, 1.5 * math.pi + 0.25]), camera, 0.006)
    assert np.allclose(u[:2], camera.project(np.array([0.1, 0.0, 0.006])))
    assert u[2] == pytest.approx(0.1) and u[3] == pytest.approx(0.25)  # theta wraps into [0, 2 pi)


def test_copies_are_reproducible_per_episode(sim_data: RopeData) -> None:
    both = rigid_copies(sim_data, 1, seed=5, episodes=np.array([0, 1]))
    alone = rigid_copies(sim_data, 1, seed=5, episodes=np.array([1]))
    n0 = int(both.data.episode_starts[1])
    assert np.array_equal(both.data.masks[n0:], alone.data.masks)
    assert np.array_equal(both.data.actions[n0:], alone.data.actions)
    again = rigid_copies(sim_data, 1, seed=5, episodes=np.array([0, 1]))
    assert np.array_equal(again.data.centrelines, both.data.centrelines)
    other = rigid_copies(sim_data, 1, seed=6, episodes=np.array([0, 1]))
    assert not np.array_equal(other.data.centrelines, both.data.centrelines)


def test_data_without_centrelines_is_refused_by_name(sim_data: RopeData) -> None:
    bare = dataclasses.replace(sim_data, centrelines=None)
    with pytest.raises(DatasetError, match="centrelines"):
        rigid_copies(bare, 1, seed=0)
    with pytest.raises(ValueError, match="copies"):
        rigid_copies(sim_data, -1, seed=0)
    with pytest.raises(DatasetError, match="episode 99"):
        rigid_copies(sim_data, 1, seed=0, episodes=np.array([99]))


def test_training_windows_copy_training_episodes_only(sim_data: RopeData) -> None:
    plain_train, plain_val = training_windows(sim_data, TrainConfig(augment=False), k=1)
    train, val = training_windows(sim_data, TrainConfig(augment=False, augment_world=2), k=1)
    assert np.array_equal(val.starts, plain_val.starts) and val.data is sim_data
    episodes = split_frames(sim_data).episodes["train"]
    data, made = with_rigid_copies(sim_data, episodes, 2, seed=0)
    assert made.made == made.wanted  # these short episodes always fit somewhere
    assert train.data.n_frames == data.n_frames == 3 * select_episodes(sim_data, episodes).n_frames
    assert len(train) == 3 * len(plain_train)
    # the first windows are the file's own training windows, unchanged
    first = plain_train.batch(np.arange(len(plain_train)))[0]
    assert np.array_equal(train.batch(np.arange(len(plain_train)))[0], first)


def test_augment_world_is_validated() -> None:
    with pytest.raises(ValueError, match="augment_world"):
        TrainConfig(augment_world=-1)


def test_configs_saved_before_augment_world_load_without_it() -> None:
    from ropedyn.config import RunConfig, get_preset

    default = get_preset("default")
    assert default.train.augment_world > 0  # the preset trains on copies now
    saved = default.to_dict()
    del saved["train"]["augment_world"]  # as runs trained before it was added wrote it
    config = RunConfig.from_dict(saved)
    assert config.train.augment_world == 0  # they were trained without copies
    assert config == dataclasses.replace(
        default, train=dataclasses.replace(default.train, augment_world=0)
    )


def test_train_sets_augment_world() -> None:
    from ropedyn.cli import build_parser
    from ropedyn.commands.train import config_from_args
    from ropedyn.config import get_preset

    def augment_world(*flags: str) -> int:
        argv = ["train", "--data", "x.h5", "--out", "r", *flags]
        return config_from_args(build_parser("train").parse_args(argv)).train.augment_world

    assert augment_world("--set", "train.augment_world=7") == 7
    assert augment_world("--set", "train.augment_world=0") == 0
    assert augment_world() == get_preset("default").train.augment_world
    assert augment_world("--preset", "tiny") == 0


def test_files_that_cannot_be_copied_train_on_their_own_frames_with_a_note(
    sim_data: RopeData,
) -> None:
    few = select_episodes(sim_data, np.arange(3))  # too few episodes to split by episode
    bare = dataclasses.replace(sim_data, centrelines=None)  # as an imported file is
    for data, why in ((few, "split by frames"), (bare, "no centrelines")):
        plain_train, plain_val = training_windows(data, TrainConfig(augment=False), k=1)
        with pytest.warns(Note, match=f"augment_world 2: no rigid copies.*{why}"):
            train, val = training_windows(data, TrainConfig(augment=False, augment_world=2), k=1)
        assert train.data is data and np.array_equal(train.starts, plain_train.starts)
        assert np.array_equal(val.starts, plain_val.starts)
