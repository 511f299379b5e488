"""Models by name: `build_model("lld", ModelConfig())`.

A model module registers its builders with `@register_model(name)`; the package's __init__
imports every built-in model module, so importing anything from `ropedyn.models` fills
`MODEL_NAMES`. Built in: `lld` (ours), `global` (globally linear), `lld-noact` (no action
autoencoder); the baselines add `e2c` and `e2c++`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ropedyn.config import ModelConfig
    from ropedyn.models.base import LatentDynamicsModel

Builder = Callable[["ModelConfig"], "LatentDynamicsModel"]
_BUILDERS: dict[str, Builder] = {}
MODEL_NAMES: list[str] = []
"""Registered names, in registration order (filled when ropedyn.models is imported)."""


def register_model(name: str) -> Callable[[Builder], Builder]:
    """Decorator: register `builder(model_config) -> LatentDynamicsModel` under `name`."""

    def wrap(builder: Builder) -> Builder:
        if name in _BUILDERS:
            raise ValueError(f"model name {name!r} is already registered")
        _BUILDERS[name] = builder
        MODEL_NAMES.append(name)
        return builder

    return wrap


def build_model(name: str, model_config: ModelConfig) -> LatentDynamicsModel:
    """A freshly initialised model (uses the global torch RNG: seed before calling)."""
    if name not in _BUILDERS:
        raise ValueError(f"model={name!r}: must be one of {', '.join(MODEL_NAMES)}")
    return _BUILDERS[name](model_config)
