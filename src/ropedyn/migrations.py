"""Configs saved by older versions of ropedyn, read as the current version writes them.

A run folder's config.json and every checkpoint carry the config they were trained with, and
the shipped weights and older run folders must keep loading. Two kinds of change are read
back here, and `ropedyn.config` applies them whenever it reads a config (`RunConfig.from_dict`)
or an override (`with_overrides`, `--set`):

- `MOVED`: fields that moved from the flat `ModelConfig` into a family's section;
- `ADDED_SINCE`: fields added later, which an older config lacks and which then take their
  defaults, the values every run before them used.

Nothing here imports the config classes: the sections are named by their class names, so
`ropedyn.config` can import this module and not the other way round.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

MOVED: dict[str, tuple[str, str]] = {
    "dynamics_channels": ("image_dynamics", "channels"),
    "dynamics_action_hidden": ("image_dynamics", "action_hidden"),
    "rank": ("latent_dynamics", "rank"),
    "refiner_channels": ("lld_skip", "refiner_channels"),
}
"""Flat `model_config` key -> (section, field) it moved to."""

ADDED_SINCE: dict[str, tuple[str, ...]] = {
    "ModelConfig": (
        "e2c",  # E2C's settings were fixed class attributes until then
        "image_dynamics",
        "latent_dynamics",
        "lld_skip",
        "encoder_coords",
        "decoder_refine",
        "decoder_start",
        "lld_warp",
        "pos_weight",
        "centreline",
    ),
    "WarpConfig": (
        "mask_channels",
        "detach_context",
        "flow_weight",
        "unet_channels",
        "crop",
        "crop_channels",
    ),
    "CentrelineConfig": ("drawing",),
    "TrainConfig": (
        "augment_world",
        "lr_schedule",
        "lr_final",
        "lr_schedule_dynamics",
        "epochs_finetune",
        "lr_finetune",
        "checkpoint_minutes",  # runs before it checkpointed at epochs' ends only
    ),
}
"""Config class name -> the fields a saved config of it may lack."""


def may_lack(section: str) -> tuple[str, ...]:
    """The fields a saved config of the class named `section` may lack."""
    return ADDED_SINCE.get(section, ())


def moved_key(key: str) -> str:
    """An override's dotted key under its current name: `model_config.rank` ->
    `model_config.latent_dynamics.rank`; any other key unchanged."""
    old = key.removeprefix("model_config.")
    if key.startswith("model_config.") and old in MOVED:
        return "model_config." + ".".join(MOVED[old])
    return key


def move_into_sections(d: dict[str, Any], defaults: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """A `model_config` dict with the MOVED flat keys put into their sections (a new dict;
    `d` itself is not changed); `d` itself when it has none. defaults: returns the current
    `ModelConfig` as a dict, whose section values fill a section given only in part (called
    only then). A key given both flat and in its section is an error naming both."""
    if not any(k in d for k in MOVED):
        return d
    defaults_now = defaults()
    d = dict(d)
    for old, (section, name) in MOVED.items():
        if old in d:
            sub = dict(d.get(section) or {})
            if name in sub:
                raise ValueError(f"model_config: both {old} and {section}.{name} are given")
            sub[name] = d.pop(old)
            d[section] = sub
    for section in {s for s, _ in MOVED.values()}:
        if section in d:
            d[section] = {**defaults_now[section], **d[section]}
    return d
