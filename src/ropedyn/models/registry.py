"""Models by name: `build_model("lld", ModelConfig())`.

A model module registers its builders with `@register_model(name)`; the package's __init__
imports every built-in model module, so importing anything from `ropedyn.models` fills
`MODEL_NAMES`. Built in: `lld` (ours), `global` (globally linear), `lld-noact` (no action
autoencoder); the baselines add `e2c` and `e2c++`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ropedyn.config import declare_model

if TYPE_CHECKING:
    from ropedyn.config import ModelConfig
    from ropedyn.models.base import LatentDynamicsModel

Builder = Callable[["ModelConfig"], "LatentDynamicsModel"]
_BUILDERS: dict[str, Builder] = {}
MODEL_NAMES: list[str] = []
"""Registered names, in registration order (filled when ropedyn.models is imported)."""


def register_model(
    name: str, presets: dict[str, dict[str, Any]] | None = None
) -> Callable[[Builder], Builder]:
    """Decorator: register `builder(model_config) -> LatentDynamicsModel` under `name`.

    presets: preset name -> the config keys (`RunConfig.with_overrides` form) this family
    sets on top of that shared preset (`ropedyn.config.preset_for`)."""

    def wrap(builder: Builder) -> Builder:
        if name in _BUILDERS:
            raise ValueError(f"model name {name!r} is already registered")
        _BUILDERS[name] = builder
        MODEL_NAMES.append(name)
        declare_model(name, presets)  # RunConfig checks names without importing torch
        return builder

    return wrap


MAX_PARAMETERS = 1_000_000_000
"""The largest model built: 4 GB of float32 weights (the paper's lld has 116 M parameters; a
latent state of 300, beyond the sizes the paper found useful, 764 M)."""


def _on_meta(name: str, model_config: ModelConfig) -> LatentDynamicsModel:
    """Model `name` built on torch's meta device: shapes only, no memory allocated, and the
    global RNG left as it was."""
    import torch

    if name not in _BUILDERS:
        raise ValueError(f"model={name!r}: must be one of {', '.join(MODEL_NAMES)}")
    with torch.random.fork_rng(devices=[]), torch.device("meta"):
        return _BUILDERS[name](model_config)


def parameter_count(name: str, model_config: ModelConfig) -> int:
    """The parameters model `name` would have, counted on the meta device (`_on_meta`)."""
    return sum(p.numel() for p in _on_meta(name, model_config).parameters())


def state_shapes(name: str, model_config: ModelConfig) -> dict[str, tuple[int, ...]]:
    """The state dict's entries and their shapes of model `name`, from the meta device: what a
    checkpoint's weights must hold to load into it."""
    state = _on_meta(name, model_config).state_dict()
    return {key: tuple(value.shape) for key, value in state.items()}


def build_model(name: str, model_config: ModelConfig) -> LatentDynamicsModel:
    """A freshly initialised model (uses the global torch RNG: seed before calling).

    Raises ValueError, before allocating anything, for a model of more than MAX_PARAMETERS."""
    n = parameter_count(name, model_config)
    if n > MAX_PARAMETERS:
        raise ValueError(
            f"model {name} with latent_state={model_config.latent_state}, latent_action="
            f"{model_config.latent_action} would have {n:,} parameters ({4 * n / 1e9:,.0f} GB "
            f"of float32 weights); at most {MAX_PARAMETERS:,} are built"
        )
    return _BUILDERS[name](model_config)
