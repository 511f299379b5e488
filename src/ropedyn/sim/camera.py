"""Moved to `ropedyn.camera` (pure numpy, no MuJoCo); this name stays importable."""

from ropedyn.camera import Camera

__all__ = ["Camera"]
