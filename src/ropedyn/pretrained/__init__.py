"""Weights trained by this project on its own simulated data, shipped in the package.

    from ropedyn import pretrained
    model, config = pretrained.load("default")      # the README's `lld` (default preset)
    pretrained.names()                              # ('default', 'global', 'centreline')

and `--run pretrained:NAME` / `--runs pretrained:NAME` wherever a command takes a run folder.
Each entry of `manifest.json` holds its file (safetensors: tensors only, nothing executable),
its sha256 and size, the RunConfig it was trained with, and how it was made: the commands and
seeds, the data settings, and the code version. `load` checks the digest before it reads a
byte of weights. `python -m ropedyn.pretrained.export` writes an entry from a run folder.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

from ropedyn.atomic import file_sha256 as sha256  # the digest the manifest records

PREFIX = "pretrained:"
MANIFEST = "manifest.json"


def _folder() -> Path:
    return Path(str(resources.files(__name__)))


def manifest() -> dict[str, Any]:
    """The parsed manifest.json: {"format": 1, "weights": {NAME: ENTRY}}."""
    return json.loads((_folder() / MANIFEST).read_text())


def names() -> tuple[str, ...]:
    return tuple(manifest()["weights"])


def entry(name: str) -> dict[str, Any]:
    weights = manifest()["weights"]
    if name not in weights:
        raise ValueError(f"no pretrained weights named {name!r}; shipped: {', '.join(weights)}")
    return weights[name]


def path(name: str) -> Path:
    """The weights file of `name`, after checking its size and sha256 against the manifest."""
    e = entry(name)
    file = _folder() / e["file"]
    if not file.is_file():
        raise FileNotFoundError(f"pretrained weights {name!r}: {file} is missing")
    if file.stat().st_size != e["bytes"] or sha256(file) != e["sha256"]:
        raise ValueError(
            f"pretrained weights {name!r}: {file} does not match its manifest entry (sha256 "
            f"{e['sha256'][:12]}..., {e['bytes']} bytes); reinstall ropedyn"
        )
    return file


def is_pretrained(run: str | Path) -> bool:
    """True for a run spec of the form 'pretrained:NAME'."""
    return str(run).startswith(PREFIX)


def load(name: str, device: str = "cpu"):
    """(model in eval mode on `device`, RunConfig) of the shipped weights `name`."""
    from safetensors.torch import load_file

    from ropedyn.config import RunConfig
    from ropedyn.devices import resolve_device
    from ropedyn.models import build_model
    from ropedyn.training.checkpoint import check_finite_weights, load_model_state

    if is_pretrained(name):
        name = str(name)[len(PREFIX) :]
    device = resolve_device(device)
    e = entry(name)
    file = path(name)
    config = RunConfig.from_dict(e["config"])
    state = load_file(str(file), device="cpu")
    check_finite_weights(state, file)
    model = build_model(config.model, config.model_config)
    load_model_state(model, state, file)
    return model.to(device).eval(), config
