"""The data-amount study's subset script: the first episodes of a file, never over an old one."""

from __future__ import annotations

import numpy as np
import pytest

from ropedyn.data import RopeData, load_dataset, save_dataset
from synthetic import make_data

from .helpers import load_study

main = load_study("data_amount", "subset").main


def assert_same(a: RopeData, b: RopeData) -> None:
    for name in ("masks", "actions", "valid", "episode_starts", "centrelines", "sim_states"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("source", "seed", "settings", "camera"):
        assert getattr(a, name) == getattr(b, name), name


def test_subset_writes_the_first_episodes(tmp_path) -> None:
    both = RopeData.concat([make_data((5, 4), seed=1), make_data((3,), invalid=(), seed=2)], seed=3)
    out = tmp_path / "half.h5"
    save_dataset(tmp_path / "all.h5", both)
    assert main(["--data", str(tmp_path / "all.h5"), "--episodes", "2", "--out", str(out)]) == 0
    assert_same(load_dataset(out), both.first_episodes(2))
    with pytest.raises(SystemExit):  # an existing file is never overwritten
        main(["--data", str(tmp_path / "all.h5"), "--episodes", "1", "--out", str(out)])
    assert_same(load_dataset(out), both.first_episodes(2))
