"""Training windows: k consecutive valid transitions of one episode, and the train/val/test split.

A window starting at frame t holds masks t..t+k and actions t..t+k-1. Splits are in time order
(the paper split its data 80/20 in time order) and share no frame:

- by episode, when the file has enough episodes that every split with a non-zero fraction
  gets one (8 or more for 80/10/10): no episode is shared between train, val and test;
- by blocks of frames otherwise (one long episode, as an imported reference folder may be, or
  too few episodes): the file's valid transitions are divided in time order by the same
  rounding, and a split holds the frames from its first valid transition to the next split's
  first. A window must lie inside its split's block, so the k windows that would cross a
  boundary are dropped (a gap of k window starts between blocks); the blocks themselves do
  not depend on k, so the test frames of 10-step evaluation are never training frames of
  1-step training.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from ropedyn.data.augment import augment_batch, augment_window, flip_masks_horizontal
from ropedyn.data.format import RopeData

SPLITS = ("train", "val", "test", "all")
FRACTIONS = (0.8, 0.1, 0.1)


def split_episodes(
    n_episodes: int, fractions: tuple[float, float, float] = FRACTIONS
) -> dict[str, np.ndarray]:
    """Deterministic split of episode indices 0..E-1 in time order.

    The first fractions[0] of episodes are "train", the next fractions[1] "val", the rest
    "test" (rounded half up; train keeps at least one episode, so with few episodes val or
    test may be empty). "all" holds every episode. Values are (n,) int64 arrays.
    """
    if n_episodes < 1:
        raise ValueError(f"split_episodes needs at least one episode, got {n_episodes}")
    f = tuple(float(x) for x in fractions)
    if len(f) != 3 or min(f) < 0 or abs(sum(f) - 1) > 1e-6 or f[0] == 0:
        raise ValueError(
            f"fractions must be three non-negative numbers summing to 1 with train > 0, got "
            f"{fractions}"
        )
    # Rounded cumulative boundaries; the epsilon keeps 0.1 * 10 + 0.8 * 10 from rounding down.
    b1 = min(max(1, math.floor(f[0] * n_episodes + 0.5 + 1e-9)), n_episodes)
    b2 = min(max(b1, math.floor((f[0] + f[1]) * n_episodes + 0.5 + 1e-9)), n_episodes)
    idx = np.arange(n_episodes, dtype=np.int64)
    return {"train": idx[:b1], "val": idx[b1:b2], "test": idx[b2:], "all": idx}


def window_starts(data: RopeData, k: int, episodes: np.ndarray | None = None) -> np.ndarray:
    """Frames t whose transitions t..t+k-1 are all valid and inside one episode in `episodes`.

    Returns (N,) int64 in increasing order. `episodes` None means every episode.
    """
    if k < 1:
        raise ValueError(f"window length k must be at least 1, got {k}")
    # An episode's last frame is never valid, so k valid transitions in a row cannot cross an
    # episode boundary; the transition mask is applied anyway in case of hand-built flags.
    ok = (data.valid & data.transition_mask()).astype(np.int64)
    csum = np.concatenate([[0], np.cumsum(ok)])
    run = csum[k:] - csum[:-k]  # run[t] = ok[t:t+k].sum(), for t = 0..F-k
    starts = np.flatnonzero(run == k).astype(np.int64)
    if episodes is not None:
        starts = starts[np.isin(data.episode_of_frame()[starts], np.asarray(episodes))]
    return starts


@dataclass(frozen=True)
class Split:
    """Which frames each split of one file may use (module docstring).

    by: "episodes" or "frames" (blocks of frames, for files with too few episodes).
    episodes: split -> (n,) int64 episode indices; by frames, the episodes a block overlaps.
    blocks: by frames, split -> (first frame, end frame) of its block; None by episodes.
    """

    n_frames: int
    n_episodes: int
    by: str
    episodes: dict[str, np.ndarray]
    blocks: dict[str, tuple[int, int]] | None = None

    def starts(self, data: RopeData, k: int, split: str) -> np.ndarray:
        """Window starts (N,) int64 of `split`: k valid transitions inside its episodes or
        its block."""
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if self.blocks is None:
            return window_starts(data, k, None if split == "all" else self.episodes[split])
        starts = window_starts(data, k)
        first, end = self.blocks[split]
        return starts[(starts >= first) & (starts + k < end)]  # frames t..t+k in the block

    def describe(self, split: str) -> str:
        """What `split` holds, for messages: "1 of 10 episodes", or its block of frames."""
        if self.blocks is None or split == "all":
            return f"{len(self.episodes[split])} of {self.n_episodes} episodes"
        first, end = self.blocks[split]
        what = f"frames {first}..{end - 1}" if end > first else "no frames"
        return (
            f"{what} of {self.n_frames}: too few episodes ({self.n_episodes}) to split by "
            "episode, so the split is by blocks of frames"
        )


def split_frames(data: RopeData, fractions: tuple[float, float, float] = FRACTIONS) -> Split:
    """The split of `data`: by episode (`split_episodes`) when every split with a non-zero
    fraction gets an episode, else by contiguous blocks of frames (module docstring)."""
    by_episode = split_episodes(data.n_episodes, fractions)
    wanted = [name for name, f in zip(("val", "test"), fractions[1:], strict=True) if f > 0]
    if all(by_episode[name].size for name in wanted):
        return Split(data.n_frames, data.n_episodes, "episodes", by_episode)
    transitions = window_starts(data, 1)  # frames of the valid transitions, in time order
    parts = split_episodes(max(len(transitions), 1), fractions)
    firsts = [
        int(transitions[parts[name][0]]) if parts[name].size and transitions.size else None
        for name in ("val", "test")
    ]
    test_start = data.n_frames if firsts[1] is None else firsts[1]
    val_start = test_start if firsts[0] is None else firsts[0]
    blocks = {
        "train": (0, val_start),
        "val": (val_start, test_start),
        "test": (test_start, data.n_frames),
        "all": (0, data.n_frames),
    }
    of_frame = data.episode_of_frame()
    episodes = {
        name: np.unique(of_frame[first:end]).astype(np.int64)
        for name, (first, end) in blocks.items()
    }
    return Split(data.n_frames, data.n_episodes, "frames", episodes, blocks)


class RopeWindows(Dataset):
    """Windows of k transitions as tensors for training and evaluation.

    Item i -> (masks (k + 1, 1, 50, 50) float32, actions (k, 4) float32). With augment=True
    each item gets one random shift/flip from a generator seeded by (seed, epoch, i), so a run
    is reproducible and `set_epoch` gives a fresh draw each epoch.
    """

    def __init__(
        self,
        data: RopeData,
        k: int = 1,
        split: str = "train",
        augment: bool = False,
        seed: int = 0,
        fractions: tuple[float, float, float] = FRACTIONS,
        max_shift: int = 10,
        hflip: bool = True,
        vflip: bool = True,
    ) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        self.data = data
        self.k = int(k)
        self.split = split
        self.augment = augment
        self.seed = int(seed)
        self.max_shift = max_shift
        self.hflip, self.vflip = hflip, vflip
        self.epoch = 0
        self.splits = split_frames(data, fractions)
        self.episodes = self.splits.episodes[split]
        self.starts = self.splits.starts(data, self.k, split)
        if len(self.starts) == 0:
            raise ValueError(
                f"split {split!r} has no windows of {self.k} consecutive valid transitions "
                f"({self.splits.describe(split)}; "
                f"{int(data.valid.sum())} valid transitions in the dataset)"
            )
        self._offsets = np.arange(self.k + 1, dtype=np.int64)
        # `keyed_motion`'s ragged table (`rope_motion_on_rope`), made at first use
        self._motion: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._motion_row: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.starts)

    def set_epoch(self, epoch: int) -> None:
        """Choose the augmentation draw: same (seed, epoch, i), same transform."""
        self.epoch = int(epoch)

    def window_frames(self, i: int) -> np.ndarray:
        """Frame indices (k + 1,) of window i, e.g. to look up centrelines or sim states."""
        return self.starts[self._index(i)] + self._offsets

    def _index(self, i: int) -> int:
        n = len(self.starts)
        if not -n <= i < n:
            raise IndexError(f"window index {i} out of range for {n} windows")
        return int(i) % n

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        i = self._index(i)
        frames = self.starts[i] + self._offsets
        masks = self.data.masks[frames]  # (k + 1, 50, 50) uint8
        actions = self.data.actions[frames[:-1]]  # (k, 4) float32
        if self.augment:
            rng = np.random.default_rng([self.seed, self.epoch, i])
            masks, actions = augment_window(
                masks, actions, rng, self.max_shift, self.hflip, self.vflip
            )
        return _to_tensors(masks, actions)

    def batch(
        self, indices: np.ndarray, rng: np.random.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Windows `indices` (B,) at once -> masks (B, k + 1, 1, 50, 50), actions (B, k, 4).

        Skips DataLoader overhead in training loops. Augmented (one transform per window,
        drawn from `rng`) only when the dataset has augment=True and `rng` is given.
        """
        masks, actions, _ = self.keyed_batch(indices, rng)
        return masks, actions

    @property
    def n_keys(self) -> int:
        """The number of distinct frame keys (`keyed_batch`): each frame, plain and mirrored."""
        return 2 * self.data.n_frames

    def frame_keys(self) -> np.ndarray:
        """Every key (`keyed_batch`) this dataset's batches can carry, sorted (K,) int64: its
        windows' frames, and their mirrors when it augments with horizontal flips."""
        frames = np.unique(self.starts[:, None] + self._offsets)
        if self.augment and self.hflip:
            return np.sort(np.concatenate([2 * frames, 2 * frames + 1]))
        return 2 * frames

    def keyed_masks(self, keys: np.ndarray) -> torch.Tensor:
        """The masks (K, 1, 50, 50) float32 of keys (K,) (none -1): stored frames, mirrored
        for odd keys."""
        keys = np.asarray(keys, dtype=np.int64)
        if keys.size and (keys.min() < 0 or keys.max() >= self.n_keys):
            raise ValueError(f"keys must lie in [0, {self.n_keys}), got {keys.min()}..{keys.max()}")
        masks = self.data.masks[keys // 2]
        masks = np.where((keys % 2 == 1)[:, None, None], flip_masks_horizontal(masks), masks)
        return torch.from_numpy(np.ascontiguousarray(masks, dtype=np.float32)).unsqueeze(1)

    def keyed_motion(self, keys: np.ndarray) -> torch.Tensor:
        """The rope's true motion (`ropedyn.data.flow`) over each transition of windows whose
        mask keys (`keyed_batch`) are `keys` (B, k + 1): B x k x 2 x 50 x 50 float32 pixels,
        mirrored with the masks; NaN where the motion is unknown (a shifted or vertically
        flipped window, key -1), and off the rope at t+1 (where losses weight it by zero).
        Computed for all the dataset's windows at first use, only at the rope's pixels, which
        takes a small fraction of the time and memory that the motion at every pixel would."""
        from ropedyn.data.flow import mirror_motion, rope_motion_on_rope

        keys = np.asarray(keys, dtype=np.int64)
        if keys.ndim != 2 or keys.shape[1] != self.k + 1:
            raise ValueError(f"keys must have shape (B, {self.k + 1}), got {keys.shape}")
        if self._motion is None:
            frames = np.unique(self.starts[:, None] + self._offsets[:-1])
            self._motion_row = np.full(self.data.n_frames, -1, dtype=np.int64)
            self._motion_row[frames] = np.arange(len(frames))
            starts, pixels, values = rope_motion_on_rope(self.data, frames)
            self._motion = (starts, pixels, values.astype(np.float16))
        now, known = keys[:, :-1], (keys[:, :-1] >= 0) & (keys[:, 1:] >= 0)
        rows = self._motion_row[np.where(known, now // 2, 0)]
        if (known & (rows < 0)).any():
            raise ValueError("keys name a transition outside this dataset's windows")
        starts, pixels, values = self._motion
        h, w = self.data.masks.shape[-2:]
        motion = np.full((*now.shape, 2, h * w), np.nan, dtype=np.float32)  # (B, k, 2, HW)
        flat, which = motion.reshape(-1, 2, h * w), np.flatnonzero(known)
        first, count = starts[rows.ravel()[which]], np.diff(starts)[rows.ravel()[which]]
        entry = np.repeat(first - np.cumsum(count) + count, count) + np.arange(count.sum())
        flat[np.repeat(which, count), :, pixels[entry]] = values[entry]
        motion = motion.reshape(*now.shape, 2, h, w)
        mirrored = (now % 2 == 1) & known
        motion = np.where(mirrored[..., None, None, None], mirror_motion(motion), motion)
        return torch.from_numpy(np.ascontiguousarray(motion))

    TARGETS = ("centrelines", "motion")
    """Targets that `keyed_target` gives, where the file has them."""

    def has_target(self, name: str) -> bool:
        """Whether `keyed_target(name, ...)` can give values for this file."""
        from ropedyn.data.flow import has_centrelines

        if name == "motion":
            return has_centrelines(self.data)
        return name == "centrelines" and self.data.centrelines is not None

    def keyed_target(self, name: str, keys: np.ndarray) -> torch.Tensor:
        """A target of the masks whose keys (`keyed_batch`) are `keys` (B, T): 'centrelines',
        B x T x V x 3 float32 metres, mirrored with the masks (world x -> -x, which is the
        image's left-right mirror under this camera); NaN for key -1 (a shifted or vertically
        flipped mask, whose rope is no rigid motion of the stored one). 'motion': the windows'
        `keyed_motion`, keys (B, k + 1)."""
        if name not in self.TARGETS:
            raise ValueError(f"unknown target {name!r}: must be one of {', '.join(self.TARGETS)}")
        if not self.has_target(name):
            raise ValueError(f"this file has no {name} (a file of masks only)")
        if name == "motion":
            return self.keyed_motion(keys)
        keys = np.asarray(keys, dtype=np.int64)
        if keys.size and keys.max() >= self.n_keys:
            raise ValueError(f"keys must lie below {self.n_keys}, got {keys.max()}")
        lines = self.data.centrelines[np.maximum(keys, 0) // 2].astype(np.float32)
        lines[..., 0] = np.where((keys % 2 == 1)[..., None], -lines[..., 0], lines[..., 0])
        lines[keys < 0] = np.nan
        return torch.from_numpy(np.ascontiguousarray(lines))

    def keyed_batch(
        self, indices: np.ndarray, rng: np.random.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
        """`batch`, drawing the same transforms from `rng`, and each mask's key (B, k + 1) int64:
        2 f for stored frame f, 2 f + 1 for it mirrored in x, -1 for a mask that is neither
        (shifted or flipped vertically). Equal keys are equal masks, so what a fixed function
        computes from a mask can be kept by key (`ropedyn.training.latents`)."""
        indices = np.asarray(indices, dtype=np.int64)
        n = len(self.starts)
        if indices.size and (indices.min() < -n or indices.max() >= n):
            raise IndexError(f"window indices must lie in [-{n}, {n}) for {n} windows")
        frames = self.starts[indices][:, None] + self._offsets  # (B, k + 1)
        masks = self.data.masks[frames]  # (B, k + 1, 50, 50)
        actions = self.data.actions[frames[:, :-1]]  # (B, k, 4)
        keys = 2 * frames
        if self.augment and rng is not None:
            masks, actions, mirrored, plain = augment_batch(
                masks, actions, rng, self.max_shift, self.hflip, self.vflip, with_flips=True
            )
            keys = np.where(plain[:, None], keys + mirrored[:, None], -1)
        masks, actions = _to_tensors(masks, actions)
        return masks, actions, keys


def _to_tensors(masks: np.ndarray, actions: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., T, 50, 50) masks -> (..., T, 1, 50, 50) float32; actions -> float32."""
    m = torch.from_numpy(np.ascontiguousarray(masks, dtype=np.float32)).unsqueeze(-3)
    return m, torch.from_numpy(np.ascontiguousarray(actions, dtype=np.float32))
