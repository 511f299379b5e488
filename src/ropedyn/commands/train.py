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
import json
import sys
import warnings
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
from ropedyn.errors import CommandError, Note
from ropedyn.threads import resolve_threads

NAMED = {"seed": "train.seed", "device": "train.device", "threads": "train.num_threads"}
"""The config keys with a named flag of their own: what every run chooses."""
OLD_FLAGS = {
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
    "augment_shift": "train.augment_shift",
    "augment_vflip": "train.augment_vflip",
    "augment_world": "train.augment_world",
    "w_action": "model_config.w_action",
    "w_dyn": "model_config.w_dyn",
    "w_pred": "model_config.w_pred",
    "dice_weight": "model_config.dice_weight",
    "pos_weight": "model_config.pos_weight",
}
"""Flags of earlier versions, each one config key: still read (so older command lines and
the studies' rerun commands work), not shown in --help, each use a note naming its --set."""
OLD_SWITCHES = {
    "no_progress": ("train.progress", False),
    "no_tensorboard": ("train.tensorboard", False),
}
OLD_TYPES = {
    "order": {"choices": ORDERS},
    "lr_schedule": {"choices": LR_SCHEDULES},
    "lr_schedule_dynamics": {"choices": LR_SCHEDULES},
    "image_loss": {"choices": IMAGE_LOSSES},
    "latent_activation": {"choices": LATENT_ACTIVATIONS},
    "pred_rollout": {"choices": PRED_ROLLOUTS},
    "action_loss_units": {"choices": ACTION_LOSS_UNITS},
    "decoder_start": {"type": int, "choices": DECODER_STARTS},
    "augment": {"action": argparse.BooleanOptionalAction},
    "augment_vflip": {"action": argparse.BooleanOptionalAction},
    "theta_as_trig": {"action": argparse.BooleanOptionalAction},
    "encoder_coords": {"action": argparse.BooleanOptionalAction},
}
FLOAT_FLAGS = {
    "lr",
    "lr_dynamics",
    "lr_finetune",
    "w_action",
    "w_dyn",
    "w_pred",
    "dice_weight",
    "pos_weight",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ropedyn.models import MODEL_NAMES

    add = parser.add_argument
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "Every other setting is a config key, set with --set KEY=VALUE (repeatable); the\n"
        "preset's values are shown below for --model lld (ropedyn model-summary --preset NAME\n"
        "--model NAME shows a model's parts). Launched by torchrun with several processes,\n"
        "train runs with DistributedDataParallel by itself: train.batch_size stays the global\n"
        "batch; rank 0 writes the run folder.\n\n" + config_keys_text()
    )
    add("--data", required=True, help="HDF5 dataset file")
    options.add_out(parser, "run folder (created; resumed when it holds a run)")
    add("--model", default="lld", choices=MODEL_NAMES, help="model name (default: lld)")
    add("--preset", default="default", choices=PRESET_NAMES, help="preset (default: default)")
    add("--epochs", type=int, help="maximum epochs of every stage (default: the preset's)")
    add(
        "--init-autoencoder",
        metavar="RUN",
        help="start from RUN's autoencoders (a run folder or pretrained:NAME), skip their stage",
    )
    options.add_seed(parser, default=None)
    options.add_device(parser)
    options.add_threads(parser, default=None)  # the preset's: auto, or a family's measured count
    add("--force-new", action="store_true", help="discard a run already in --out")
    add("--max-epochs-this-call", type=int, help="stop after this many epochs (resumable)")
    options.add_set(parser, "the run config, as section.field (train.lr=1e-3, model_config.rank=4)")
    for flag in OLD_FLAGS:
        kind = OLD_TYPES.get(flag, {"type": float if flag in FLOAT_FLAGS else int})
        add("--" + flag.replace("_", "-"), help=argparse.SUPPRESS, **kind)
    for flag in OLD_SWITCHES:
        add("--" + flag.replace("_", "-"), action="store_true", help=argparse.SUPPRESS)


def config_keys_text(preset: str = "default") -> str:
    """The config keys a run has, with the preset's values, for --help."""
    from ropedyn.config import flat_keys

    keys = flat_keys(preset_for(preset, "lld").to_dict())
    lines = [f"config keys (--set KEY=VALUE), with the {preset!r} preset's values:"]
    for key, value in keys.items():
        if key not in ("model", "preset"):
            lines.append(f"  {key}={json.dumps(value)}")
    return "\n".join(lines)


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The preset with the command line's overrides applied."""
    overrides: dict[str, Any] = {"model": args.model}
    if args.epochs is not None:
        for stage in ("autoencoder", "dynamics", "joint"):
            overrides[f"train.epochs_{stage}"] = args.epochs
    if args.init_autoencoder is not None:
        overrides["train.init_autoencoder"] = args.init_autoencoder
    for flag, key in NAMED.items():
        if getattr(args, flag) is not None:
            overrides[key] = getattr(args, flag)
    old = []
    for flag, key in OLD_FLAGS.items():
        if getattr(args, flag) is not None:
            overrides[key] = getattr(args, flag)
            old.append(f"--{flag.replace('_', '-')} is --set {key}={json.dumps(overrides[key])}")
    for flag, (key, value) in OLD_SWITCHES.items():
        if getattr(args, flag):
            overrides[key] = value
            old.append(f"--{flag.replace('_', '-')} is --set {key}={json.dumps(value)}")
    if old:
        warnings.warn(
            "; ".join(old) + " (the named flags are kept for older command lines)",
            Note,
            stacklevel=2,
        )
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
