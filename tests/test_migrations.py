"""Configs of older versions read as the current version writes them (ropedyn.migrations)."""

from __future__ import annotations

import dataclasses

import pytest

from ropedyn import config as config_module
from ropedyn.config import RunConfig, get_preset
from ropedyn.migrations import ADDED_SINCE, MOVED, moved_key


def test_family_settings_live_in_sections_and_old_flat_configs_still_load() -> None:

    config = get_preset("tiny")
    d = config.to_dict()["model_config"]
    assert d["latent_dynamics"] == {"rank": 2} and len(d["image_dynamics"]["channels"]) == 7
    assert d["lld_skip"] == {"refiner_channels": 16}
    assert not set(MOVED) & set(d)  # no family field left flat
    # a config written before the sections existed: flat keys, no sections
    flat = config.to_dict()
    mc = flat["model_config"]
    for section in ("image_dynamics", "latent_dynamics", "lld_skip", "e2c"):
        values = mc.pop(section)
        for old, (sec, name) in MOVED.items():
            if sec == section:
                mc[old] = values[name]
    assert RunConfig.from_dict(flat) == config
    # the old dotted names still work as overrides
    again = config.with_overrides({"model_config.rank": 5, "model_config.refiner_channels": 3})
    assert again.model_config.latent_dynamics.rank == 5
    assert again.model_config.lld_skip.refiner_channels == 3
    with pytest.raises(ValueError, match="both rank and latent_dynamics.rank"):
        bad = config.to_dict()
        bad["model_config"]["rank"] = 3
        RunConfig.from_dict(bad)
    with pytest.raises(ValueError, match="model_config.latent_dynamics.rank"):
        config.with_overrides({"model_config.latent_dynamics.rank": 0})


def test_every_migration_names_a_config_class_and_its_fields() -> None:
    """A misspelt class or field here would let a config that lacks a real field fail to load
    (or let one load that should not)."""
    for name, added in ADDED_SINCE.items():
        cls = getattr(config_module, name)
        assert dataclasses.is_dataclass(cls), name
        assert set(added) <= {f.name for f in dataclasses.fields(cls)}, name
    fields = {f.name for f in dataclasses.fields(config_module.ModelConfig)}
    for old, (section, name) in MOVED.items():
        assert old not in fields and section in fields
        section_cls = type(getattr(config_module.ModelConfig(), section))
        assert name in {f.name for f in dataclasses.fields(section_cls)}


@pytest.mark.parametrize(
    ("section", "key"),
    [
        ("train", "lr_schedule"),  # added since: an older config lacks it
        ("model_config", "centreline"),
    ],
)
def test_a_config_written_before_a_field_existed_loads_with_its_default(section, key) -> None:
    config = get_preset("tiny")
    d = config.to_dict()
    del d[section][key]
    assert RunConfig.from_dict(d) == config  # the tiny preset keeps the default there


def test_a_field_that_was_always_there_is_still_required() -> None:
    d = get_preset("tiny").to_dict()
    del d["train"]["lr"]
    with pytest.raises(ValueError, match=r"train: missing key\(s\) lr"):
        RunConfig.from_dict(d)


def test_moved_key() -> None:
    assert moved_key("model_config.rank") == "model_config.latent_dynamics.rank"
    assert moved_key("model_config.dynamics_channels") == "model_config.image_dynamics.channels"
    assert moved_key("model_config.latent_state") == "model_config.latent_state"
    assert moved_key("train.rank") == "train.rank"  # only model_config's flat keys moved
