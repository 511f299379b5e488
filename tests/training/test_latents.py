"""The dynamics stage's cache of frozen-encoder latents: keys, values, and the same run."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedyn.data import RopeWindows, load_dataset
from ropedyn.data.augment import flip_masks_horizontal
from ropedyn.models import build_model
from ropedyn.training.latents import LatentCache
from ropedyn.training.trainer import Trainer

FLIPS_ONLY = {
    "train.augment": True,
    "train.augment_shift": 0,
    "train.augment_vflip": False,
    "train.window": 3,
    "model_config.pred_rollout": "latent",
}


def windows(rope_file, augment=True, shift=0, vflip=False, k=3):
    data = load_dataset(rope_file)
    return RopeWindows(data, k=k, augment=augment, max_shift=shift, vflip=vflip)


def test_keys_name_the_stored_frame_or_its_mirror(rope_file) -> None:
    ds = windows(rope_file)
    idx = np.arange(len(ds))
    masks, actions, keys = ds.keyed_batch(idx, np.random.default_rng(0))
    plain_masks, plain_actions = ds.batch(idx, np.random.default_rng(0))  # the same draws
    assert torch.equal(masks, plain_masks) and torch.equal(actions, plain_actions)
    assert keys.shape == masks.shape[:2] and keys.min() >= 0 and keys.max() < ds.n_keys
    stored = ds.data.masks[keys // 2]
    expected = np.where((keys % 2 == 1)[..., None, None], flip_masks_horizontal(stored), stored)
    assert np.array_equal(masks[:, :, 0].numpy(), expected)
    assert 0 < (keys % 2).mean() < 1  # both plain and mirrored windows were drawn
    _, _, unaugmented = ds.keyed_batch(idx)  # no generator: stored frames, even keys
    assert np.array_equal(unaugmented, 2 * (ds.starts[:, None] + np.arange(4)))


def test_shifted_or_vertically_flipped_masks_have_no_key(rope_file) -> None:
    ds = windows(rope_file, shift=3, vflip=True)
    masks, _, keys = ds.keyed_batch(np.arange(len(ds)), np.random.default_rng(1))
    assert (keys == -1).any()
    keyed = keys >= 0  # windows left unshifted and not flipped vertically keep their keys
    stored = ds.data.masks[keys[keyed] // 2]
    mirror = (keys[keyed] % 2 == 1)[:, None, None]
    expected = np.where(mirror, flip_masks_horizontal(stored), stored)
    assert np.array_equal(masks[:, :, 0].numpy()[keyed], expected)


def test_cache_gives_the_encoders_latents_and_encodes_each_key_once(rope_file, tiny_config) -> None:
    torch.manual_seed(0)
    model = build_model("lld", tiny_config.model_config).eval()
    ds = windows(rope_file)
    keys_all = ds.frame_keys()
    assert np.array_equal(keys_all, np.unique(keys_all)) and (keys_all % 2 == 1).any()
    assert np.array_equal(windows(rope_file, augment=False).frame_keys(), keys_all[::2])
    cache = LatentCache(ds.n_keys)
    cache.fill(model, ds, torch.device("cpu"))
    assert cache.encoded == len(keys_all) and cache.filled.sum() == len(keys_all)
    cache.fill(model, ds, torch.device("cpu"))  # nothing new to encode
    assert cache.encoded == len(keys_all)
    idx = np.arange(len(ds))
    masks, _, keys = ds.keyed_batch(idx, np.random.default_rng(0))
    flat = masks.reshape(-1, *masks.shape[2:])
    with torch.no_grad():
        direct = model.encode(flat).view(*masks.shape[:2], -1)
    looked_up = cache.encode(model, masks, keys)
    assert torch.allclose(looked_up, direct, atol=1e-5) and not looked_up.requires_grad
    assert cache.encoded == len(keys_all)  # every mask was kept
    unkeyed = np.full_like(keys, -1)  # masks without a key are always encoded
    assert torch.allclose(cache.encode(model, masks, unkeyed), direct, atol=1e-5)
    assert cache.encoded == len(keys_all) + keys.size
    lazy = LatentCache(ds.n_keys)  # without fill, a batch's keys are encoded and kept
    assert torch.allclose(lazy.encode(model, masks, keys), direct, atol=1e-5)
    assert lazy.filled.sum() == len(np.unique(keys)) and lazy.encoded == keys.size
    assert torch.equal(lazy.encode(model, masks, keys), lazy.encode(model, masks, keys))
    assert lazy.encoded == keys.size
    with pytest.raises(ValueError, match="keys must have shape"):
        cache.encode(model, masks, keys[:, :2])
    with pytest.raises(ValueError, match=r"keys must lie in \[-1, "):
        cache.encode(model, masks, keys + ds.n_keys)
    with pytest.raises(ValueError, match=r"keys must lie in \[0, "):
        ds.keyed_masks(np.array([-1]))
    with pytest.raises(ValueError, match="at least one key"):
        LatentCache(0)


def test_loss_with_latents_equals_loss_that_encodes(rope_file, tiny_config) -> None:
    torch.manual_seed(0)
    config = tiny_config.with_overrides({"model_config.pred_rollout": "latent"})
    model = build_model("lld", config.model_config)
    masks, actions = windows(rope_file).batch(np.arange(6), np.random.default_rng(0))
    with torch.no_grad():
        g = model.encode(masks.reshape(-1, *masks.shape[2:])).view(*masks.shape[:2], -1)
    plain = model.loss(masks, actions, "dynamics")
    cached = model.loss(masks, actions, "dynamics", latents=g)
    assert plain.keys() == cached.keys()
    assert all(torch.allclose(plain[k], cached[k], rtol=1e-5) for k in plain)
    with pytest.raises(ValueError, match="latents are for the dynamics stage"):
        model.loss(masks, actions, "joint", latents=g)
    with pytest.raises(ValueError, match="latents must have shape"):
        model.loss(masks, actions, "dynamics", latents=g[:, :2])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["lld", "global", "lld-skip"])
def test_cached_run_is_the_run_that_encodes_every_batch(rope_file, tiny_config, name) -> None:
    config = tiny_config.with_overrides({**FLIPS_ONLY, "model": name})
    data = load_dataset(rope_file)
    histories, caches = [], []
    for cache_latents in (True, False):
        torch.manual_seed(0)
        model = build_model(name, config.model_config)
        train_set = RopeWindows(data, k=3, augment=True, max_shift=0, vflip=False)
        val_set = RopeWindows(data, k=3, split="val")
        trainer = Trainer(model, config, train_set, val_set, cache_latents=cache_latents)
        seen: list[LatentCache] = []
        original = trainer._latent_cache

        def spy(dataset, stage, which, original=original, seen=seen):
            cache = original(dataset, stage, which)
            if cache is not None and cache not in seen:
                seen.append(cache)
            return cache

        trainer._latent_cache = spy
        histories.append(trainer.fit())
        caches.append(seen)
    cached, plain = histories
    assert [r["stage"] for r in cached] == [r["stage"] for r in plain]
    for a, b in zip(cached, plain, strict=True):
        for key in a:
            if key.startswith(("train_", "val_")):
                assert a[key] == pytest.approx(b[key], rel=1e-4, abs=1e-6), (key, a["stage"])
    assert caches[1] == []  # cache_latents=False never makes one
    train_cache = caches[0][0]
    windows_seen = 2 * len(train_set) * 4  # two dynamics epochs of four masks a window
    # each of the dataset's keys encoded once, when the stage began, not in every batch
    assert train_cache.encoded == len(train_set.frame_keys()) < windows_seen
