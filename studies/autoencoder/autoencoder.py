"""The autoencoder study: held-out reconstruction of candidate state autoencoders at equal time.

    python studies/autoencoder/autoencoder.py --train train20k.h5 --test test2k.h5 \
        --candidate narrow --budget-s 720 --out results/ae-study/narrow.json --threads 1

Trains the autoencoder stage of the `default` preset with one candidate's changes for a fixed
wall-clock budget, and after every epoch scores the reconstruction decode(encode(x)) of every
frame of the held-out file (another simulator seed): IoU, Chamfer distance, summed BCE and the
number of live latent units (those whose value is not constant over the frames), at the 0.5
cut and at the cut that the training file's validation frames choose (`calibration.GRID`; a
loss that weights rope pixels moves the probability at which a pixel is best called rope).
Each candidate is a named set of config overrides (`CANDIDATES`), so a study is reproducible
from its name, its seed and its budget; the JSON it writes holds the per-epoch curve and the
machine.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
import torch

from ropedyn.atomic import write_json_atomic
from ropedyn.config import get_preset
from ropedyn.machine import machine_info

_PLAIN = {"train.augment_world": 0}  # the study's candidates predate the preset's copies
CANDIDATES: dict[str, dict[str, Any]] = {
    # the default preset's narrow widths, as they were: ReLU latent, shifts and both flips
    "narrow-relu-paperaug": {
        **_PLAIN,
        "model_config.encoder_channels": [8, 16, 32, 32, 32],
        "model_config.decoder_channels": [32, 32, 16, 16, 8],
        "model_config.latent_activation": "relu",
        "train.augment_shift": 10,
        "train.augment_vflip": True,
    },
    "narrow": {
        **_PLAIN,
        "model_config.encoder_channels": [8, 16, 32, 32, 32],
        "model_config.decoder_channels": [32, 32, 16, 16, 8],
    },
    "mid": _PLAIN,  # the default preset's widths since this study
    "paper-widths": {
        **_PLAIN,
        "model_config.encoder_channels": [32, 64, 128, 128, 128],
        "model_config.decoder_channels": [128, 128, 128, 64, 32],
    },
    "mid-noaug": {**_PLAIN, "train.augment": False},
    # the default plus rigid copies of each training episode (ropedyn.data.rigid)
    "mid-world4": {"train.augment_world": 4},
    "mid-world8": {"train.augment_world": 8},
    # where the rope lies, through the pools: coordinate planes into the encoder; and a decoder
    # that draws the mask with one more conv at full resolution
    "mid-world4-coords": {"train.augment_world": 4, "model_config.encoder_coords": True},
    "mid-world4-refine": {"train.augment_world": 4, "model_config.decoder_refine": 16},
    # the decoder's FC writes a finer map itself (32 x 9 x 9 or 32 x 15 x 15, not 64 x 3 x 3)
    "mid-world4-start9": {"train.augment_world": 4, "model_config.decoder_start": 9},
    "mid-world4-start15": {"train.augment_world": 4, "model_config.decoder_start": 15},
    # the finest start: 16 x 27 x 27 from the FC, one transposed conv (kernel 2) to 50 x 50
    "mid-world4-start27": {"train.augment_world": 4, "model_config.decoder_start": 27},
    # the loss: a soft Dice term per mask beside the summed BCE; rope pixels weighted
    "mid-world4-start15-dice100": {
        "train.augment_world": 4,
        "model_config.decoder_start": 15,
        "model_config.dice_weight": 100.0,
    },
    "mid-world4-start15-posw3": {
        "train.augment_world": 4,
        "model_config.decoder_start": 15,
        "model_config.pos_weight": 3.0,
    },
}


def reconstruction(
    model: torch.nn.Module, masks: np.ndarray, cuts: tuple[float, ...] = ()
) -> dict[str, Any]:
    """Mean IoU, Chamfer (px), BCE summed per mask, and live units of decode(encode(x)); with
    cuts, also "iou_by_cut", the mean IoU at each, from the same pass.

    The scores and the live-unit rule are `ropedyn evaluate`'s (`evaluation.reconstruction`);
    its per-pixel BCE is reported here as the sum over the 2,500 pixels of a mask."""
    from ropedyn.evaluation.reconstruction import live_units, reconstruct

    masks_t = torch.from_numpy(np.ascontiguousarray(masks))[:, None]
    scores, latents = reconstruct(model, masks_t, cuts=cuts)
    units = live_units(latents)
    result = {
        "iou": float(scores["iou"].mean()),
        "chamfer_px": float(scores["chamfer_px"].mean()),
        "bce": float(scores["bce"].mean()) * masks.shape[-1] * masks.shape[-2],
        "live_units": units["live"],
        "latent_units": units["total"],
        "n_frames": int(len(masks)),
    }
    if cuts:
        result["iou_by_cut"] = [float(v) for v in scores["iou_by_cut"].double().mean(dim=0)]
    return result


def iou_by_cut(model: torch.nn.Module, masks: np.ndarray, batch_size: int = 256) -> list[float]:
    """Mean IoU of decode(encode(x)) against x at each cut of `calibration.GRID`."""
    from ropedyn.evaluation.calibration import GRID
    from ropedyn.evaluation.reconstruction import reconstruct

    masks_t = torch.from_numpy(np.ascontiguousarray(masks))[:, None]
    scores, _ = reconstruct(model, masks_t, batch_size, cuts=GRID)
    return [float(v) for v in scores["iou_by_cut"].double().mean(dim=0)]


def chosen_cut(val_by_cut: list[float], test_by_cut: list[float]) -> dict[str, float]:
    """The cut of `calibration.GRID` with the best validation IoU, and the test IoU there."""
    from ropedyn.evaluation.calibration import GRID

    if len(val_by_cut) != len(GRID) or len(test_by_cut) != len(GRID):
        raise ValueError(f"need one IoU per cut of calibration.GRID ({len(GRID)})")
    best = int(np.argmax(val_by_cut))
    return {"cut": GRID[best], "iou_cut": test_by_cut[best], "val_iou_cut": val_by_cut[best]}


def run_candidate(
    train_path: str,
    test_path: str,
    name: str,
    budget_s: float,
    seed: int = 0,
    max_epochs: int | None = None,
) -> dict[str, Any]:
    """Train candidate `name`'s autoencoder stage for budget_s seconds, or max_epochs epochs
    if they come first (to compare at equal epochs); the per-epoch curve."""
    if max_epochs is not None and max_epochs < 1:
        raise ValueError(f"max_epochs must be at least 1, got {max_epochs}")
    from ropedyn.data.format import load_dataset
    from ropedyn.evaluation.calibration import GRID
    from ropedyn.evaluation.reconstruction import window_frames
    from ropedyn.models import build_model
    from ropedyn.training.run import training_windows
    from ropedyn.training.trainer import Trainer

    overrides = {
        "train.seed": seed,
        "train.epochs_autoencoder": 1000,
        "train.epochs_dynamics": 0,
        "train.patience": 0,
        "train.progress": False,
        "train.tensorboard": False,
        **CANDIDATES[name],
    }
    config = get_preset("default").with_overrides(overrides)
    torch.manual_seed(seed)
    model = build_model(config.model, config.model_config)
    data, test = load_dataset(train_path), load_dataset(test_path)
    start = time.perf_counter()  # making the training windows (rigid copies) counts too
    train_set, val_set = training_windows(data, config.train, k=1)
    prepare_s = time.perf_counter() - start
    trainer = Trainer(model, config, train_set, val_set)
    val_masks = data.masks[window_frames(val_set, np.arange(len(val_set)))]
    curve = []
    while time.perf_counter() - start < budget_s and len(curve) < (max_epochs or float("inf")):
        trainer.fit(max_epochs_this_call=1)
        row = trainer.history[-1]
        rec = reconstruction(model, test.masks, cuts=GRID)  # decodes the held-out frames once
        rec.update(chosen_cut(iou_by_cut(model, val_masks), rec.pop("iou_by_cut")))
        rec.update(
            epoch=row["epoch"],
            train_state=row["train_state"],
            val_state=row["val_state"],
            elapsed_s=round(time.perf_counter() - start, 1),
        )
        curve.append(rec)
        print(json.dumps({"candidate": name, **rec}), flush=True)
    return {
        "candidate": name,
        "overrides": CANDIDATES[name],
        "seed": seed,
        "budget_s": budget_s,
        "max_epochs": max_epochs,
        "train": str(train_path),
        "train_windows": len(train_set),
        "prepare_s": round(prepare_s, 1),
        "test": str(test_path),
        "parameters": sum(
            p.numel()
            for n, p in model.named_parameters()
            if n.startswith(("state_encoder", "state_decoder"))
        ),
        "threads": torch.get_num_threads(),
        "machine": machine_info(),
        "torch": torch.__version__,
        "curve": curve,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", required=True)
    p.add_argument("--test", required=True)
    p.add_argument("--candidate", required=True, choices=sorted(CANDIDATES))
    p.add_argument("--budget-s", type=float, default=720.0)
    p.add_argument("--max-epochs", type=int, default=None, help="stop after this many epochs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.max_epochs is not None and args.max_epochs < 1:
        p.error(f"--max-epochs must be at least 1, got {args.max_epochs}")
    result = run_candidate(
        args.train, args.test, args.candidate, args.budget_s, args.seed, args.max_epochs
    )
    write_json_atomic(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
