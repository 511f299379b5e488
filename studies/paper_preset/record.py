"""Gather the `paper` preset's budgeted run into results/paper-preset/ for its study page.

    python studies/paper_preset/record.py --autoencoder-run runs/paper-s0 \
        --dynamics-run runs/paper-dyn-s0 --evaluate runs/paper/evaluate-sealed-image \
        --plan runs/paper/plan-sealed-bce --stop "..." [--out results/paper-preset]

The two stages ran as two runs: the autoencoder stage's run was stopped after its budget of
epochs, and the dynamics stage trained from its best autoencoder (`--init-autoencoder`), which
is the two-stage schedule itself. Writes training.json (each stage's epochs, seconds,
throughput and validation losses, read from the runs' metrics.csv and config.json), and copies
the evaluation's metrics.json and comparison.png and the planning's plan.json.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

from ropedyn.atomic import write_json_atomic
from ropedyn.machine import machine_info

ROOT = Path(__file__).resolve().parents[2]


def stage_rows(run: Path, stage: str) -> list[dict]:
    with (run / "metrics.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["stage"] == stage]
    if not rows:
        raise SystemExit(f"{run}/metrics.csv has no epoch of the {stage} stage")
    return [
        {
            "epoch": int(r["epoch"]),
            "seconds": float(r["seconds"]),
            "samples_per_s": float(r["samples_per_s"]),
            "train_total": float(r["train_total"]),
            "val_total": float(r["val_total"]),
            "best": r["best"] == "1",
        }
        for r in rows
    ]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--autoencoder-run", type=Path, required=True)
    p.add_argument("--dynamics-run", type=Path, required=True)
    p.add_argument("--evaluate", type=Path, required=True)
    p.add_argument("--plan", type=Path, help="the planning's folder, once it has finished")
    p.add_argument("--stop", required=True, help="how the autoencoder stage's budget was set")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "paper-preset")
    args = p.parse_args(argv)
    config = json.loads((args.dynamics_run / "config.json").read_text())
    ae_config = json.loads((args.autoencoder_run / "config.json").read_text())
    if config["preset"] != "paper" or ae_config["preset"] != "paper":
        raise SystemExit("both runs must be of the paper preset")
    record = {
        "preset": "paper",
        "model": config["model"],
        "data": Path(config["data"]).name,
        "train": {k: config["train"][k] for k in ("batch_size", "lr", "window", "seed")},
        "threads": config["train"]["num_threads"],
        "paper_epochs": {"autoencoder": 500, "dynamics": 500},
        "budget": {
            "autoencoder": args.stop,
            "dynamics": f"{config['train']['epochs_dynamics']} epochs",
        },
        "stages": {
            "autoencoder": stage_rows(args.autoencoder_run, "autoencoder"),
            "dynamics": stage_rows(args.dynamics_run, "dynamics"),
        },
        "machine": machine_info(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "training.json", record)
    copies = [
        (args.evaluate / "metrics.json", "evaluate-sealed-image/metrics.json"),
        (args.evaluate / "comparison.png", "evaluate-sealed-image/comparison.png"),
    ]
    if args.plan is not None:
        copies.append((args.plan / "plan.json", "plan-sealed/plan.json"))
    for src, name in copies:
        (args.out / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, args.out / name)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
