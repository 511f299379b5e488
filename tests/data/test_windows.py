"""Window starts, episode splits and the RopeWindows dataset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedyn.data import RopeWindows, split_episodes, window_starts


def test_window_starts_exact(data):
    # episodes [0..5) and [5..9); transition 2 invalid; frames 4 and 8 are episode ends
    assert window_starts(data, 1).tolist() == [0, 1, 3, 5, 6, 7]
    assert window_starts(data, 2).tolist() == [0, 5, 6]
    assert window_starts(data, 3).tolist() == [5]
    assert window_starts(data, 4).tolist() == []
    assert window_starts(data, 1, episodes=np.array([0])).tolist() == [0, 1, 3]
    assert window_starts(data, 3, episodes=np.array([0])).tolist() == []
    with pytest.raises(ValueError, match="at least 1"):
        window_starts(data, 0)


def test_window_longer_than_data(make_rope):
    assert window_starts(make_rope((3,), invalid=()), 5).tolist() == []


def test_split_deterministic_and_disjoint():
    s = split_episodes(10)
    assert s["train"].tolist() == list(range(8))
    assert s["val"].tolist() == [8] and s["test"].tolist() == [9]
    for n in (1, 2, 3, 7, 23, 100):
        s, t = split_episodes(n), split_episodes(n)
        parts = [s["train"], s["val"], s["test"]]
        assert all(np.array_equal(s[k], t[k]) for k in s)
        assert np.array_equal(np.concatenate(parts), np.arange(n)) and len(s["train"]) >= 1
        assert s["all"].tolist() == list(range(n))
    assert split_episodes(1)["val"].size == 0
    assert split_episodes(4, (0.5, 0.25, 0.25))["val"].tolist() == [2]
    with pytest.raises(ValueError, match="summing to 1"):
        split_episodes(10, (0.5, 0.1, 0.1))


def test_dataset_shapes_and_batch(make_rope):
    data = make_rope((6, 5, 7, 4, 6), invalid=(2, 13))
    ds = RopeWindows(data, k=2, split="all")
    assert ds.starts.tolist() == window_starts(data, 2).tolist() and len(ds) == len(ds.starts)
    masks, actions = ds[0]
    assert masks.shape == (3, 1, 50, 50) and masks.dtype == torch.float32
    assert actions.shape == (2, 4) and actions.dtype == torch.float32
    t = int(ds.starts[1])
    assert ds.window_frames(1).tolist() == [t, t + 1, t + 2]
    np.testing.assert_array_equal(ds[1][0][:, 0].numpy(), data.masks[t : t + 3])
    np.testing.assert_array_equal(ds[1][1].numpy(), data.actions[t : t + 2])
    idx = np.array([3, 0, len(ds) - 1, 3])
    bm, ba = ds.batch(idx)
    assert bm.shape == (4, 3, 1, 50, 50) and ba.shape == (4, 2, 4)
    for j, i in enumerate(idx):
        m, a = ds[int(i)]
        assert torch.equal(bm[j], m) and torch.equal(ba[j], a)
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_splits_use_their_episodes(make_rope):
    data = make_rope((5,) * 10, invalid=())
    train, val = RopeWindows(data, split="train"), RopeWindows(data, split="val")
    assert data.episode_of_frame()[train.starts].max() == 7
    assert set(data.episode_of_frame()[val.starts]) == {8}
    with pytest.raises(ValueError, match="split 'test' has no windows of 5"):
        RopeWindows(data, k=5, split="test")
    with pytest.raises(ValueError, match="split must be one of"):
        RopeWindows(data, split="holdout")


def test_augmentation_reproducible(make_rope):
    data = make_rope((8, 8, 8), invalid=())
    a = RopeWindows(data, k=2, split="all", augment=True, seed=4)
    b = RopeWindows(data, k=2, split="all", augment=True, seed=4)
    for i in range(len(a)):
        assert torch.equal(a[i][0], b[i][0]) and torch.equal(a[i][1], b[i][1])
    plain = RopeWindows(data, k=2, split="all")
    assert any(not torch.equal(a[i][0], plain[i][0]) for i in range(len(a)))
    first = [a[i][1] for i in range(len(a))]
    a.set_epoch(1)
    assert any(not torch.equal(a[i][1], first[i]) for i in range(len(a)))
    a.set_epoch(0)
    assert all(torch.equal(a[i][1], first[i]) for i in range(len(a)))
    idx = np.arange(len(a))
    x = a.batch(idx, np.random.default_rng(1))
    y = a.batch(idx, np.random.default_rng(1))
    assert torch.equal(x[0], y[0]) and torch.equal(x[1], y[1])
    assert torch.equal(a.batch(idx)[0], plain.batch(idx)[0])  # no rng: no augmentation
    # one transform per window: every frame keeps its rope pixel count
    assert torch.equal(x[0].sum(dim=(2, 3, 4)), plain.batch(idx)[0].sum(dim=(2, 3, 4)))
