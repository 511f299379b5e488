"""ropedyn.training: the training loop, checkpoints and run folders.

from ropedyn.training import train, load_run
history = train(get_preset("default"), "rope.h5", "runs/lld")
model, config = load_run("runs/lld", which="best")
"""

from ropedyn.training.checkpoint import (
    CheckpointError,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from ropedyn.training.run import (
    RunFolderError,
    load_run,
    read_run_config,
    resolve_device,
    train,
)
from ropedyn.training.trainer import Trainer, TrainingError, stage_plan

__all__ = [
    "CheckpointError",
    "RunFolderError",
    "Trainer",
    "TrainingError",
    "load_checkpoint",
    "load_run",
    "model_from_checkpoint",
    "read_run_config",
    "resolve_device",
    "save_checkpoint",
    "stage_plan",
    "train",
]
