"""Which network along the rope predicts the centreline's motion best: conv, transformer, mlp.

    python studies/centreline/dynamics_network.py --data train20k.h5 --network conv \
        --epochs 12 --seed 0 --out studies/centreline/results

Each candidate is the `centreline` model with the default preset's settings but for its
network, trained (dynamics stage only: the classical perception needs no training) on the
training split of --data and scored on that file's validation split, the file that decides:
mean vertex error per step of ten-step rollouts from the true first centreline, and step-1 IoU
of the whole model (perceived, predicted, drawn) beside `copy`. One JSON per candidate and
seed, with the per-epoch validation loss, the wall time and the machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from ropedyn.atomic import write_json_atomic
from ropedyn.config import CENTRELINE_NETWORKS, preset_for
from ropedyn.data.format import RopeData, load_dataset, save_dataset
from ropedyn.machine import machine_info
from ropedyn.training.run import load_run, train

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import one_step_iou, rollout_errors_mm  # noqa: E402

DEFAULT_EPOCHS = 12
"""The family's default (`train.epochs_dynamics`); other counts are tagged `-eN`."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="the training file (its val split decides)")
    parser.add_argument("--network", required=True, choices=CENTRELINE_NETWORKS)
    parser.add_argument(
        "--epochs", type=int, default=DEFAULT_EPOCHS, help="dynamics epochs (default 12)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--runs", type=Path, default=Path("runs/study-dynamics"))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--masks-only",
        action="store_true",
        help="train on a copy of --data without its centrelines (as an imported folder is): "
        "the dynamics then learn from the perceived centrelines; scored as the others",
    )
    args = parser.parse_args(argv)
    extra = dict(kv.split("=", 1) for kv in args.set)
    torch.set_num_threads(args.threads)
    config = preset_for("default", "centreline").with_overrides(
        {
            "model_config.centreline.network": args.network,
            "train.epochs_dynamics": args.epochs,
            "train.seed": args.seed,
            "train.num_threads": args.threads,
            "train.progress": False,
            "train.tensorboard": False,
            **{k: _value(v) for k, v in extra.items()},
        }
    )
    tag = f"{args.network}-s{args.seed}" + "".join(
        f"-{k.split('.')[-1]}{v}" for k, v in extra.items()
    )
    if args.epochs != DEFAULT_EPOCHS:
        tag += f"-e{args.epochs}"
    train_file = args.data
    if args.masks_only:
        tag += "-masks-only"
        train_file = args.runs / f"{Path(args.data).stem}-masks-only.h5"
        if not train_file.exists():
            full = load_dataset(args.data)
            stripped = RopeData(
                full.masks,
                full.actions,
                full.valid,
                full.episode_starts,
                source="reference",
                seed=full.seed,
                settings=full.settings,
            )
            save_dataset(train_file, stripped)
    run_dir = args.runs / tag
    start = time.perf_counter()
    history = train(config, train_file, run_dir)
    train_s = time.perf_counter() - start
    model, _ = load_run(run_dir)
    data = load_dataset(args.data)
    result = {
        "study": "centreline dynamics network",
        "decided_on": f"{args.data}, validation split",
        "network": args.network,
        "seed": args.seed,
        "overrides": extra,
        "masks_only": args.masks_only,
        "epochs": args.epochs,
        "train_seconds": round(train_s, 1),
        "threads": args.threads,
        "parameters": sum(p.numel() for p in model.dynamics.parameters()),
        "history": [
            {"epoch": r["epoch"], "val_pred_mm": r["val_pred"], "seconds": r["seconds"]}
            for r in history
        ],
        "rollout": rollout_errors_mm(model, data, "val"),
        "one_step": one_step_iou(model, data, "val"),
        "machine": machine_info(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / f"dynamics_network-{tag}.json", result)
    r = result["rollout"]["vertex_error_mm"]
    one = result["one_step"]["iou"]
    print(f"{tag}: step 1 {r[0]:.2f} mm, step 10 {r[-1]:.2f} mm, IoU@1 {one:.3f}")
    return 0


def _value(text: str):
    import json

    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


if __name__ == "__main__":
    raise SystemExit(main())
