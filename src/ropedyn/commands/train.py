"""`ropedyn train`: train a model on an HDF5 dataset into a run folder, or resume it
(`ropedyn.training.train`).

    ropedyn train --data rope.h5 --out runs/lld --model lld --preset default --order two-stage

Rerunning the same command on an interrupted run folder continues from its last checkpoint.
Started by torchrun with several processes it trains with DistributedDataParallel, no flag
needed (docs/scale-out.md):

    torchrun --standalone --nproc-per-node 2 -m ropedyn train --data rope.h5 --out runs/lld
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ropedyn.commands import options
from ropedyn.config import (
    ACTION_LOSS_UNITS,
    DECODER_STARTS,
    IMAGE_LOSSES,
    LATENT_ACTIVATIONS,
    LR_SCHEDULES,
    ORDERS,
    PRED_ROLLOUTS,
    PRESET_NAMES,
    RunConfig,
    preset_for,
)
from ropedyn.errors import CommandError
from ropedyn.threads import resolve_threads

# flag -> config key; a flag left at None keeps the preset's value
OVERRIDES = {
    "order": "train.order",
    "epochs_autoencoder": "train.epochs_autoencoder",
    "epochs_dynamics": "train.epochs_dynamics",
    "epochs_joint": "train.epochs_joint",
    "epochs_finetune": "train.epochs_finetune",
    "lr_finetune": "train.lr_finetune",
    "patience": "train.patience",
    "batch_size": "train.batch_size",
    "lr": "train.lr",
    "lr_dynamics": "train.lr_dynamics",
    "lr_schedule": "train.lr_schedule",
    "lr_schedule_dynamics": "train.lr_schedule_dynamics",
    "augment": "train.augment",
    "seed": "train.seed",
    "device": "train.device",
    "threads": "train.num_threads",
    "latent_state": "model_config.latent_state",
    "latent_action": "model_config.latent_action",
    "image_loss": "model_config.image_loss",
    "latent_activation": "model_config.latent_activation",
    "pred_rollout": "model_config.pred_rollout",
    "theta_as_trig": "model_config.theta_as_trig",
    "action_loss_units": "model_config.action_loss_units",
    "encoder_coords": "model_config.encoder_coords",
    "decoder_refine": "model_config.decoder_refine",
    "decoder_start": "model_config.decoder_start",
    "window": "train.window",
    "init_autoencoder": "train.init_autoencoder",
    "augment_shift": "train.augment_shift",
    "augment_vflip": "train.augment_vflip",
    "augment_world": "train.augment_world",
    "w_action": "model_config.w_action",
    "w_dyn": "model_config.w_dyn",
    "w_pred": "model_config.w_pred",
    "dice_weight": "model_config.dice_weight",
    "pos_weight": "model_config.pos_weight",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ropedyn.models import MODEL_NAMES

    add = parser.add_argument
    parser.epilog = (
        "Launched by torchrun with several processes (torchrun --nproc-per-node N -m ropedyn "
        "train ...), train runs with DistributedDataParallel by itself: --batch-size stays the "
        "global batch, split across the processes; rank 0 writes the run folder. "
        "A flag without a default shown takes the value of --preset."
    )
    add("--data", required=True, help="HDF5 dataset file")
    options.add_out(parser, "run folder (created; resumed when it holds a run)")
    add("--model", default="lld", choices=MODEL_NAMES, help="model name (default: lld)")
    add("--preset", default="default", choices=PRESET_NAMES, help="preset (default: default)")
    add("--order", choices=ORDERS, help="two-stage (paper) or joint")
    add("--epochs", type=int, help="maximum epochs of every stage")
    add("--epochs-autoencoder", type=int, help="maximum epochs of the autoencoder stage")
    add("--epochs-dynamics", type=int, help="maximum epochs of the dynamics stage")
    add("--epochs-joint", type=int, help="maximum epochs of joint training")
    add(
        "--epochs-finetune",
        type=int,
        help="two-stage: epochs of joint fine-tuning after the dynamics stage (0: none)",
    )
    add("--patience", type=int, help="epochs without improvement before a stage stops (0: off)")
    add("--batch-size", type=int, help="windows per optimiser step")
    add("--lr", type=float, help="Adam learning rate")
    add("--lr-dynamics", type=float, help="learning rate of the dynamics stage (0: --lr)")
    add("--lr-finetune", type=float, help="learning rate of fine-tuning (0: --lr-dynamics)")
    add("--lr-schedule", choices=LR_SCHEDULES, help="per stage: constant or cosine decay")
    add(
        "--lr-schedule-dynamics",
        choices=LR_SCHEDULES,
        help="the dynamics stage's schedule (default: --lr-schedule)",
    )
    add("--w-action", type=float, help="lambda_1, weight of the action loss (paper: 450)")
    add("--w-dyn", type=float, help="lambda_2, weight of the dynamics loss (paper: 900)")
    add("--w-pred", type=float, help="lambda_3, weight of the prediction loss (paper: 10)")
    add("--dice-weight", type=float, help="weight of a soft Dice term per mask (0: none)")
    add("--pos-weight", type=float, help="how many times a rope pixel counts in image losses (1)")
    add("--latent-state", type=int, help="p, latent state size (paper: 80)")
    add("--latent-action", type=int, help="q, latent action size (paper: 80)")
    add("--image-loss", choices=IMAGE_LOSSES, help="summed BCE (reference) or squared error")
    add("--latent-activation", choices=LATENT_ACTIVATIONS, help="state encoder's last activation")
    add("--pred-rollout", choices=PRED_ROLLOUTS, help="dynamics stage: one-step or latent rollout")
    add("--theta-as-trig", action=argparse.BooleanOptionalAction, help="theta as (cos, sin)")
    add("--action-loss-units", choices=ACTION_LOSS_UNITS, help="units of the action loss")
    add(
        "--encoder-coords",
        action=argparse.BooleanOptionalAction,
        help="state encoder also sees each pixel's column and row",
    )
    add(
        "--decoder-refine",
        type=int,
        metavar="N",
        help="decoder ends in N channels and a 3x3 conv at 50 x 50 (0: the paper's)",
    )
    add(
        "--decoder-start",
        type=int,
        choices=DECODER_STARTS,
        metavar="SIDE",
        help="side of the map the decoder's FC writes: 3 (the paper's), 5, 9, 15 or 27",
    )
    add("--window", type=int, help="transitions per training window (k)")
    add(
        "--init-autoencoder",
        metavar="RUN",
        help="start from RUN's autoencoders (a run folder or pretrained:NAME), skip their stage",
    )
    add("--augment", action=argparse.BooleanOptionalAction, help="shift/flip training windows")
    add("--augment-shift", type=int, help="largest translation in pixels (0: none)")
    add("--augment-vflip", action=argparse.BooleanOptionalAction, help="vertical flips too")
    add(
        "--augment-world",
        type=int,
        metavar="N",
        help="N rigid copies of each training episode, turned and moved on the table (0: none)",
    )
    options.add_seed(parser, default=None)
    options.add_device(parser)
    options.add_threads(parser)
    add("--no-progress", action="store_true", help="no progress bar")
    add("--no-tensorboard", action="store_true", help="no TensorBoard logs")
    add("--force-new", action="store_true", help="discard a run already in --out")
    add("--max-epochs-this-call", type=int, help="stop after this many epochs (resumable)")
    options.add_set(parser, "the run config, as section.field (model_config.rank=4, train.lr=1e-3)")


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The preset with the command line's overrides applied."""
    overrides: dict[str, Any] = {"model": args.model}
    if args.epochs is not None:
        for stage in ("autoencoder", "dynamics", "joint"):
            overrides[f"train.epochs_{stage}"] = args.epochs
    for flag, key in OVERRIDES.items():
        if getattr(args, flag) is not None:
            overrides[key] = getattr(args, flag)
    if args.no_progress:
        overrides["train.progress"] = False
    if args.no_tensorboard:
        overrides["train.tensorboard"] = False
    sets = options.set_values(args.set)
    for key, flag in (("preset", "--preset"), ("model", "--model")):
        if key in sets:  # a run records its preset and model: they come from the flags alone
            raise CommandError(f"--set {key}: choose it with {flag}; a run records the one it used")
    overrides.update(sets)  # --set wins over the named flags
    return preset_for(args.preset, args.model).with_overrides(overrides)


def run(args: argparse.Namespace) -> int:
    from ropedyn.distributed import torch_ddp
    from ropedyn.training.checkpoint import CheckpointError
    from ropedyn.training.run import RunFolderError, train
    from ropedyn.training.trainer import TrainingError

    for flag in ("epochs", "max_epochs_this_call"):  # 0 would train nothing, and say so
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise CommandError(f"--{flag.replace('_', '-')} must be at least 1, got {value}")
    options.check_outside_package(Path(args.out))
    config = config_from_args(args)  # validated: no folder exists before the config is good
    if config.train.num_threads == "auto":  # decided now, and the run records the count
        count, why = resolve_threads("auto")
        print(f"threads: {count} ({why})", file=sys.stderr)
        config = config.with_overrides({"train.num_threads": count})
    try:
        history = train(config, args.data, args.out, args.force_new, args.max_epochs_this_call)
    except TrainingError as err:
        raise CommandError(str(err)) from err
    except (RunFolderError, CheckpointError, torch_ddp.PeerError) as err:  # hints: train()'s args
        raise options.in_flags(err, {"force_new=True": "--force-new"}) from None
    if not torch_ddp.is_main():  # under torchrun: one summary, rank 0's
        return 0
    for stage in dict.fromkeys(row["stage"] for row in history):
        rows = [r for r in history if r["stage"] == stage]
        best = min(rows, key=lambda r: r["val_total"])
        terms = ", ".join(
            f"{k[4:]} {best[k]:.4g}" for k in best if k.startswith("val_") and best[k] is not None
        )
        print(f"{stage}: {len(rows)} epochs, best epoch {best['epoch']}: val {terms}")
    print(f"run folder: {args.out} (checkpoints/best.pt, metrics.csv)")
    if args.max_epochs_this_call is None:  # trained to the end: choose its mask threshold
        calibrate_finished_run(args.out, args.data, config.train.device)
    return 0


def calibrate_finished_run(run_dir: str, data: str, device: str) -> None:
    """RUN/calibration.json from the training file's validation split (`ropedyn calibrate`),
    or a note saying why not (a file too small to have one)."""
    from ropedyn.evaluation.calibration import FILE, calibrate_run, summary
    from ropedyn.training.run import resolve_device

    try:
        result = calibrate_run(run_dir, data, "val", "best", resolve_device(device))
    except ValueError as err:
        print(f"note: no mask threshold chosen ({err}); evaluate will use 0.5")
        return
    print(f"mask {summary(result)}: {Path(run_dir) / FILE}")
