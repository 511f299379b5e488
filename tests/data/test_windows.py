"""Window starts, episode splits and the RopeWindows dataset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedyn.data import RopeWindows, split_episodes, split_frames, window_starts
from ropedyn.data.windows import SPLITS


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


def old_split_starts(data, k, split):
    """The split before blocks of frames existed: by episode, always."""
    return window_starts(data, k, split_episodes(data.n_episodes)[split])


def test_files_with_enough_episodes_keep_their_split_exactly(make_rope) -> None:
    rng = np.random.default_rng(5)
    for n in (8, 9, 10, 23, 60):
        lengths = tuple(int(v) for v in rng.integers(2, 14, n))
        invalid = tuple(int(v) for v in rng.choice(sum(lengths), 6, replace=False))
        data = make_rope(lengths, invalid=invalid, extras=False)
        assert split_frames(data).by == "episodes"
        for k in (1, 2, 3, 10):
            for split in SPLITS:
                expected = old_split_starts(data, k, split)
                assert split_frames(data).starts(data, k, split).tolist() == expected.tolist()
                if expected.size:
                    assert RopeWindows(data, k=k, split=split).starts.tolist() == expected.tolist()
    data = make_rope((5,) * 10, invalid=())  # pinned: the windows existing results were made on
    assert RopeWindows(data, split="val").starts.tolist() == [40, 41, 42, 43]
    assert RopeWindows(data, split="test").starts.tolist() == [45, 46, 47, 48]
    assert len(RopeWindows(data, split="train")) == 32


def test_one_long_episode_is_split_in_blocks_with_a_gap_of_k(make_rope) -> None:
    data = make_rope((200,), invalid=(7, 100), extras=False)
    split = split_frames(data)
    assert split.by == "frames" and split.n_episodes == 1
    (t0, t1), (v0, v1), (s0, s1) = (split.blocks[name] for name in ("train", "val", "test"))
    assert (t0, t1 == v0, v1 == s0, s1) == (0, True, True, 200)
    transitions = window_starts(data, 1)  # 197 valid: 158 / 19 / 20 by the episode rounding
    assert v0 == transitions[158] and s0 == transitions[177]
    for k in (1, 3, 10):
        starts = {name: split.starts(data, k, name) for name in ("train", "val", "test")}
        frames = {name: set((s[:, None] + np.arange(k + 1)).ravel()) for name, s in starts.items()}
        assert not frames["train"] & frames["val"] and not frames["val"] & frames["test"]
        assert not frames["train"] & frames["test"]
        assert starts["train"].max() == v0 - k - 1  # the k starts before a block are the gap
        assert starts["val"].min() == v0 and starts["val"].max() == s0 - k - 1
        assert starts["test"].min() == s0 and starts["test"].max() == 200 - k - 1
        everything = np.concatenate(list(starts.values()))
        assert np.isin(everything, window_starts(data, k)).all()
        assert len(window_starts(data, k)) - len(everything) <= 2 * k + 2 * k  # gaps, invalid
        assert split.starts(data, k, "all").tolist() == window_starts(data, k).tolist()
    ds = RopeWindows(data, k=2, split="val")
    assert ds.starts.tolist() == split.starts(data, 2, "val").tolist()
    assert ds.episodes.tolist() == [0]


def test_few_episodes_are_split_in_blocks_inside_episodes(make_rope) -> None:
    data = make_rope((40, 30, 50), invalid=(3,), extras=False)  # 3 episodes: test would be empty
    assert split_episodes(3)["test"].size == 0
    split = split_frames(data)
    assert split.by == "frames"
    of_frame = data.episode_of_frame()
    for k in (1, 4):
        for name in ("train", "val", "test"):
            starts = split.starts(data, k, name)
            assert starts.size and (of_frame[starts] == of_frame[starts + k]).all()
    assert split.episodes["test"].tolist() == [2] and split.episodes["all"].tolist() == [0, 1, 2]
    assert "blocks of frames" in split.describe("val")


def test_a_block_without_windows_says_so(make_rope) -> None:
    data = make_rope((30,), invalid=(), extras=False)
    message = r"split 'test' has no windows of 5 .*\(frames 26\.\.29 of 30: too few episodes"
    with pytest.raises(ValueError, match=message):
        RopeWindows(data, k=5, split="test")
