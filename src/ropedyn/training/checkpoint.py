"""Checkpoints: plain dicts of tensors and primitives, loaded without unpickling objects.

A checkpoint is written with `torch.save` to a temporary file and renamed into place
(`ropedyn.atomic`), so a crash or a full disk never leaves a half-written file, and read back
with `torch.load(weights_only=True)`, which refuses anything but tensors, containers and
primitives (a file that would run code is reported as refused, not as corrupt). Layout:

    kind            "ropedyn-checkpoint"
    format_version  FORMAT_VERSION
    config          RunConfig.to_dict()
    model           model state dict
    ... and, in RUN_DIR/checkpoints/last.pt, the trainer's state (optimizer, stage, epoch,
    best weights of the stage, RNG states, loss history); see Trainer.state_dict.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path
from typing import Any

import torch

from ropedyn.atomic import atomic_path
from ropedyn.config import RunConfig, config_differences
from ropedyn.models import LatentDynamicsModel, build_model

KIND = "ropedyn-checkpoint"
FORMAT_VERSION = 2
"""2: the networks of the linear latent, (cos, sin) theta and the `lld-skip` refiner (config keys
that version 1 lacks); a version 1 checkpoint is refused with a message naming both."""


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, foreign, of another version or another config."""


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write payload (plus kind and format_version) atomically to path.

    A full disk raises OSError(ENOSPC) naming path, with no temporary file left behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        # A file object, not a path: torch then raises the OSError of a failed write itself
        # instead of its own "unexpected pos" RuntimeError.
        torch.save({"kind": KIND, "format_version": FORMAT_VERSION, **payload}, fh)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read and check a checkpoint; raises FileNotFoundError or CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        # weights_only refuses arbitrary objects; name the object instead of torch's long text
        # ("Unsupported global: GLOBAL x.Y" for a class, "unsupported GLOBAL posix.system
        # whose module posix is blocked" for a function such as os.system)
        found = re.search(r"unsupported (?:global: )?GLOBAL (\S+)", str(err), re.IGNORECASE)
        if found is not None:
            raise CheckpointError(
                f"{path} holds objects other than tensors and primitives ({found.group(1)}); "
                "refused as unsafe, since loading it would run arbitrary code"
            ) from err
        raise CheckpointError(f"{path} is not a readable checkpoint (corrupt?)") from err
    except Exception as err:  # truncated zip, random bytes, ...
        raise CheckpointError(f"{path} is not a readable checkpoint (corrupt?): {err}") from err
    if not isinstance(ckpt, dict) or ckpt.get("kind") != KIND:
        found = ckpt.get("kind") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path} is not a ropedyn checkpoint (kind={found!r})")
    version = ckpt.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format_version {version!r}; "
            f"this ropedyn reads format_version {FORMAT_VERSION}"
        )
    for key in ("config", "model"):
        if key not in ckpt:
            raise CheckpointError(f"{path} has no {key!r} entry")
    return ckpt


def checkpoint_config(ckpt: dict[str, Any], path: str | Path = "checkpoint") -> RunConfig:
    """The RunConfig a checkpoint was written with."""
    try:
        return RunConfig.from_dict(ckpt["config"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: its config is not valid here: {err}") from err


def check_same_config(ckpt: dict[str, Any], config: RunConfig, path: str | Path) -> None:
    """Raise CheckpointError listing the fields where config differs from the checkpoint's."""
    # parsed first, so that keys added since it was written take their defaults on both sides
    diff = config_differences(checkpoint_config(ckpt, path).to_dict(), config.to_dict())
    if diff:
        raise CheckpointError(f"{path} was written with another config: " + "; ".join(diff))


def load_model_state(model: LatentDynamicsModel, state: dict, path: str | Path) -> None:
    """load_state_dict(strict) with the mismatch reported as a CheckpointError."""
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the model: {err}") from err


def check_finite_weights(state: dict[str, Any], path: str | Path) -> None:
    """Raise CheckpointError naming the tensors of a state dict that hold NaN or inf.

    A model with such weights predicts NaN (or nothing) everywhere, so scoring it would only
    report garbage; a run that diverged is refused where it is loaded."""
    tensors = {k: v for k, v in state.items() if torch.is_tensor(v) and v.is_floating_point()}
    bad = [name for name, v in tensors.items() if not bool(torch.isfinite(v).all())]
    if bad:
        shown = ", ".join(bad[:3]) + (", ..." if len(bad) > 3 else "")
        raise CheckpointError(
            f"{path}: {len(bad)} of {len(tensors)} weight tensors hold NaN or infinite values "
            f"({shown}); the run diverged or the file was damaged, so its model would predict "
            "nothing useful: retrain it, or load the run's other checkpoint"
        )


def check_state_fits(state: Any, config: RunConfig, path: str | Path) -> None:
    """Raise CheckpointError, before the model is built, when the checkpoint's weights are not
    a state dict of dense tensors, or not the entries and shapes its config's model has (a
    small file whose config names a huge model would otherwise build it first)."""
    from ropedyn.models.registry import state_shapes

    if not isinstance(state, dict):
        raise CheckpointError(
            f"{path}: its 'model' entry is a {type(state).__name__}, not a dict of weight tensors"
        )
    for key, value in state.items():
        if not isinstance(key, str) or not torch.is_tensor(value):
            raise CheckpointError(
                f"{path}: its 'model' entry holds {key!r}: {type(value).__name__}; weights must "
                "be tensors named by strings"
            )
        if value.layout != torch.strided:
            raise CheckpointError(f"{path}: weight {key!r} is a {value.layout} tensor, not dense")
    expected = state_shapes(config.model, config.model_config)
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    shapes = [
        f"{k} {tuple(state[k].shape)} where the model has {expected[k]}"
        for k in expected
        if k in state and tuple(state[k].shape) != expected[k]
    ]
    problems = []
    for label, items in (("missing", missing), ("unexpected", unexpected), ("shapes", shapes)):
        if items:
            problems.append(
                f"{label}: " + ", ".join(items[:3]) + (", ..." if len(items) > 3 else "")
            )
    if problems:
        raise CheckpointError(
            f"{path}: its weights do not fit the {config.model} model its config describes "
            f"({'; '.join(problems)})"
        )


def model_from_checkpoint(
    path: str | Path, map_location: str | torch.device = "cpu"
) -> tuple[LatentDynamicsModel, RunConfig]:
    """Build the model a checkpoint describes and load its weights (eval mode).

    Raises CheckpointError for weights with NaN or inf (`check_finite_weights`)."""
    ckpt = load_checkpoint(path, map_location)
    config = checkpoint_config(ckpt, path)
    check_state_fits(ckpt["model"], config, path)  # before anything is allocated
    check_finite_weights(ckpt["model"], path)
    model = build_model(config.model, config.model_config)
    load_model_state(model, ckpt["model"], path)
    return model.to(map_location).eval(), config
