"""Latent states of a frozen state encoder, kept by frame so that each is computed once.

In the dynamics stage of two-stage training the state encoder is frozen, yet encoding all
k + 1 masks of each window again in every batch would take much of a dynamics step of the
default model on a CPU, for values that do not change during the stage
(docs/studies/training-speed.md).
A `LatentCache` encodes every mask a dataset's batches can hold once, when the stage first
uses the dataset (`fill`: its frames, and their mirrors when it flips), in fixed chunks in key
order, so an uninterrupted run and a resumed one hold the same bits. Batches then look their
latents up by the keys of `RopeWindows.keyed_batch`; masks without a key (shifted or flipped
vertically: new masks every epoch) are encoded with their batch. The encoder has no batch
statistics or dropout, so a kept latent is the latent its batch would have computed, up to the
float rounding of another batch size.

A cache is valid for one set of encoder weights: the trainer makes a new one when a dynamics
stage starts (and on resume) and drops it when the stage ends.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ropedyn.models import LatentDynamicsModel

CHUNK = 256
"""Masks encoded at a time by `fill`; part of what makes the kept bits (not the values)."""


class LatentCache:
    """Latent states (n_keys, p) of one dataset's masks under one frozen encoder."""

    def __init__(self, n_keys: int) -> None:
        if n_keys < 1:
            raise ValueError(f"a latent cache needs at least one key, got n_keys={n_keys}")
        self.n_keys = int(n_keys)
        self.values: torch.Tensor | None = None  # (n_keys, p), allocated at the first encoding
        self.filled = np.zeros(self.n_keys, dtype=bool)
        self.encoded = 0  # masks run through the encoder, for tests and reports

    def fill(self, model: LatentDynamicsModel, dataset: Any, device: torch.device) -> None:
        """Encode every key of `dataset.frame_keys()` not yet kept, CHUNK masks at a time."""
        keys = np.asarray(dataset.frame_keys(), dtype=np.int64)
        keys = keys[~self.filled[keys]]
        for i in range(0, len(keys), CHUNK):
            part = keys[i : i + CHUNK]
            self._store(part, self._run(model, dataset.keyed_masks(part).to(device)))

    def encode(
        self, model: LatentDynamicsModel, masks: torch.Tensor, keys: np.ndarray
    ) -> torch.Tensor:
        """Latent states (B, T, p) of masks (B, T, 1, 50, 50) with keys (B, T) (-1: no key),
        without a graph. Kept keys are looked up; the other masks are encoded, and those with
        a key kept."""
        keys = np.asarray(keys, dtype=np.int64)
        b, t = masks.shape[:2]
        if keys.shape != (b, t):
            raise ValueError(f"keys must have shape {(b, t)} for masks {tuple(masks.shape)}")
        if keys.size and (keys.min() < -1 or keys.max() >= self.n_keys):
            got = f"{keys.min()}..{keys.max()}"
            raise ValueError(f"keys must lie in [-1, {self.n_keys}), got {got}")
        flat = keys.reshape(-1)
        todo = flat < 0
        todo[~todo] = ~self.filled[flat[~todo]]
        new = None
        if todo.any():
            rows = torch.from_numpy(np.flatnonzero(todo)).to(masks.device)
            new = self._run(model, masks.reshape(b * t, *masks.shape[2:])[rows])
            keyed = flat[todo] >= 0
            if keyed.any():
                self._store(flat[todo][keyed], new[torch.from_numpy(keyed).to(new.device)])
        out = self.values.new_empty(b * t, self.values.shape[-1])
        if new is not None:
            out[torch.from_numpy(np.flatnonzero(todo)).to(out.device)] = new
        hit = ~todo
        if hit.any():
            rows = torch.from_numpy(np.flatnonzero(hit)).to(out.device)
            out[rows] = self.values[torch.from_numpy(flat[hit]).to(out.device)]
        return out.view(b, t, -1)

    def _run(self, model: LatentDynamicsModel, masks: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            g = model.encode(masks)
        self.encoded += len(masks)
        if self.values is None:
            self.values = g.new_zeros(self.n_keys, g.shape[-1])
        return g

    def _store(self, keys: np.ndarray, values: torch.Tensor) -> None:
        # a key twice among `keys` (a frame in two windows of one batch) gets equal values
        self.values[torch.from_numpy(keys).to(self.values.device)] = values
        self.filled[keys] = True
