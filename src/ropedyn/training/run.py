"""Run folders: `train` creates or resumes one, `load_run` reads a trained model back.

    RUN_DIR/config.json            the resolved RunConfig (plus the data file it was run on)
    RUN_DIR/checkpoints/last.pt    model, optimizer, stage, epoch, RNG states, history
    RUN_DIR/checkpoints/best.pt    model weights of the best validation epoch so far
    RUN_DIR/metrics.csv            one row per epoch
    RUN_DIR/tb/                    TensorBoard scalars

Calling `train` again on a folder with last.pt continues the run where it stopped, provided
the config is the same (device, threads and display settings may differ).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch

from ropedyn.config import RunConfig, TrainConfig
from ropedyn.data.format import RopeData, load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.models import LatentDynamicsModel, build_model
from ropedyn.training.checkpoint import (
    CheckpointError,
    check_same_config,
    load_checkpoint,
    model_from_checkpoint,
)
from ropedyn.training.trainer import Trainer

RUN_FILES = ("config.json", "checkpoints", "metrics.csv", "tb")


def resolve_device(name: str) -> torch.device:
    """'auto' -> CUDA when available, else CPU; 'cuda' without CUDA is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device='cuda' was asked for, but this torch build sees no CUDA device")
    return torch.device(name)


def train(
    config: RunConfig,
    data_path: str | Path,
    run_dir: str | Path,
    force_new: bool = False,
    max_epochs_this_call: int | None = None,
) -> list[dict[str, Any]]:
    """Train (or resume) a run; returns its history, one dict per epoch so far.

    force_new: discard an existing run in run_dir instead of resuming it.
    max_epochs_this_call: stop after this many epochs (the run stays resumable)."""
    data_path, run_dir = Path(data_path), Path(run_dir)
    if not data_path.is_file():
        raise FileNotFoundError(f"data file not found: {data_path}")
    last = run_dir / "checkpoints" / "last.pt"
    resume = None
    if force_new:
        for name in RUN_FILES:  # only what a run writes; anything else in the folder stays
            path = run_dir / name
            shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
    elif last.exists():
        resume = load_checkpoint(last)
        try:
            check_same_config(resume, config, last)
        except CheckpointError as err:
            raise CheckpointError(
                f"{err}. Rerun with the original settings to resume, or pass --force-new "
                f"(force_new=True) to start a new run in {run_dir}"
            ) from None

    device = resolve_device(config.train.device)
    if config.train.num_threads > 0:
        torch.set_num_threads(config.train.num_threads)
    torch.manual_seed(config.train.seed)  # initialisation; the trainer owns later randomness
    model = build_model(config.model, config.model_config).to(device)
    if config.train.init_autoencoder and resume is None:
        init_autoencoder(model, config, config.train.init_autoencoder)
    train_set, val_set = training_windows(load_dataset(data_path), config.train)

    run_dir.mkdir(parents=True, exist_ok=True)
    _write_json(run_dir / "config.json", {**config.to_dict(), "data": str(data_path)})
    trainer = Trainer(model, config, train_set, val_set, device=device, run_dir=run_dir)
    if resume is not None:
        trainer.load_state_dict(resume)  # load_state_dict moves tensors to the model's device
    return trainer.fit(max_epochs_this_call=max_epochs_this_call)


def training_windows(
    data: RopeData, train: TrainConfig, k: int | None = None
) -> tuple[RopeWindows, RopeWindows]:
    """The train split's windows, augmented as `train` says, and the val split's, plain.

    k: transitions per window; None takes `train.window`."""
    k = train.window if k is None else k
    train_set = RopeWindows(
        data,
        k=k,
        split="train",
        augment=train.augment,
        seed=train.seed,
        max_shift=train.augment_shift,
        vflip=train.augment_vflip,
    )
    return train_set, RopeWindows(data, k=k, split="val", augment=False, seed=train.seed)


AUTOENCODER_FIELDS = (
    "latent_state",
    "latent_action",
    "latent_activation",
    "encoder_channels",
    "decoder_channels",
    "action_hidden",
    "normalize_action_input",
    "theta_as_trig",
)
"""ModelConfig fields that must agree for one run's autoencoders to be another's."""


def init_autoencoder(model: LatentDynamicsModel, config: RunConfig, source: str | Path) -> None:
    """Load the state (and action) autoencoders of `source` (a run folder or a checkpoint
    file) into `model`. Raises ValueError naming what differs when they are not the same
    networks, FileNotFoundError / CheckpointError when the source is missing or unreadable."""
    path = Path(source)
    if path.is_dir():
        path = path / "checkpoints" / "best.pt"
    if not path.is_file():
        raise FileNotFoundError(f"init_autoencoder: no checkpoint at {path}")
    donor, donor_config = model_from_checkpoint(path)
    differ = [
        f"{name}: {getattr(donor_config.model_config, name)!r} there, "
        f"{getattr(config.model_config, name)!r} here"
        for name in AUTOENCODER_FIELDS
        if getattr(donor_config.model_config, name) != getattr(config.model_config, name)
    ]
    if differ:
        raise ValueError(f"init_autoencoder {path}: other autoencoders ({'; '.join(differ)})")
    mine, theirs = model.module_groups(), donor.module_groups()
    parts = [name for name in model.AUTOENCODER_PARTS if name in mine]
    missing = [name for name in parts if name not in theirs]
    if missing:
        raise ValueError(
            f"init_autoencoder {path}: its {donor_config.model} model has no {', '.join(missing)}"
        )
    for name in parts:
        try:
            mine[name].load_state_dict(theirs[name].state_dict())
        except RuntimeError as err:
            raise ValueError(f"init_autoencoder {path}: {name} does not fit: {err}") from None


def load_run(
    run_dir: str | Path, which: str = "best", device: str | torch.device = "cpu"
) -> tuple[LatentDynamicsModel, RunConfig]:
    """The model of a run folder ('best' or 'last' checkpoint), in eval mode, and its config."""
    if which not in ("best", "last"):
        raise ValueError(f"which={which!r}: must be 'best' or 'last'")
    return model_from_checkpoint(Path(run_dir) / "checkpoints" / f"{which}.pt", device)


def read_run_config(run_dir: str | Path) -> RunConfig:
    """RunConfig from RUN_DIR/config.json."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no config.json in run folder {run_dir}")
    d = json.loads(path.read_text())
    d.pop("data", None)
    return RunConfig.from_dict(d)


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)
