"""The study scripts under studies/, loaded from their files: they are scripts, not a package,
and `ropedyn` never imports them."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

STUDIES = Path(__file__).resolve().parents[2] / "studies"


def load_study(study: str, script: str) -> ModuleType:
    """studies/STUDY/SCRIPT.py as a module (loaded once, under a name of its own)."""
    name = f"study_{study}_{script}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, STUDIES / study / f"{script}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # before running it: its dataclasses look themselves up
        spec.loader.exec_module(module)
    return sys.modules[name]
