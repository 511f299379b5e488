"""MuJoCo rope scene, pick-and-drag execution, camera and mask rasteriser, episode collection.

`SimConfig` (settings), `RopeSim` (the simulator), `RopeEnv` (a gymnasium wrapper) and
`collect` (parallel dataset collection). `RopeEnv` is imported on first use (gymnasium is only
needed for it). `collect` is imported eagerly: the function shares its module's name, and a
later import of the submodule would otherwise shadow a lazily provided function with the module.
"""

from __future__ import annotations

import importlib
from typing import Any

from ropedyn.sim.collect import collect
from ropedyn.sim.config import SimConfig
from ropedyn.sim.rope import ActionResult, RopeSim

__all__ = ["ActionResult", "RopeEnv", "RopeSim", "SimConfig", "collect"]


def __getattr__(name: str) -> Any:
    if name == "RopeEnv":
        return importlib.import_module("ropedyn.sim.env").RopeEnv
    raise AttributeError(f"module 'ropedyn.sim' has no attribute {name!r}")
