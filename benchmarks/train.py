"""Training speed of the `paper` and `default` presets side by side, and time to converge.

    python benchmarks/train.py                      # samples/s of each stage, both presets
    python benchmarks/train.py --data rope20k.h5    # also: full default training, wall time

Throughput: a few timed optimiser steps per stage on a fixed random batch (batch 32 unless
--batch), after one warm-up step; "dynamics-cached" is the dynamics stage as the trainer runs
it, the frozen encoder's latents looked up rather than computed. Convergence:
`ropedyn.training.train` with the default preset on --data, run to its early stop, with the
validation losses it reached. Results go
to benchmarks/results/train.json (merged: a throughput run keeps earlier convergence figures)
with the machine they were measured on.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from machine import machine_info, record  # benchmarks/machine.py, beside this script
from ropedyn.config import get_preset
from ropedyn.models import build_model

RESULTS = Path(__file__).parent / "results" / "train.json"


def machine() -> dict:
    return machine_info(
        torch=torch.__version__,
        torch_threads=str(torch.get_num_threads()),
        cuda=torch.cuda.get_device_name() if torch.cuda.is_available() else "none",
    )


def random_batch(b: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Masks B x 2 x 1 x 50 x 50 with a rope-sized blob each, actions B x 1 x 4."""
    g = torch.Generator().manual_seed(0)
    masks = torch.zeros(b, 2, 1, 50, 50)
    for i in range(b):
        r, c = torch.randint(10, 35, (2,), generator=g).tolist()
        masks[i, :, 0, r : r + 3, c : c + 15] = 1
    low = torch.tensor([0.0, 0.0, 0.01, 0.0])
    u = low + torch.rand(b, 1, 4, generator=g) * torch.tensor([50.0, 50.0, 0.14, 2 * torch.pi])
    return masks.to(device), u.to(device)


def throughput(
    preset: str, stage: str, b: int, steps: int, device: torch.device, cached: bool = False
) -> dict:
    """Samples per second of optimiser steps of one stage (lld model). `cached`: the dynamics
    stage as the trainer runs it, with the frozen encoder's latents looked up, not computed
    (ropedyn.training.latents)."""
    torch.manual_seed(0)
    model = build_model("lld", get_preset(preset).model_config).to(device)
    params = model.trainable_parameters(stage)
    ids = {id(p) for p in params}
    for p in model.parameters():
        p.requires_grad_(id(p) in ids)
    opt = torch.optim.Adam(params, lr=1e-3)
    masks, u = random_batch(b, device)
    latents = None
    if cached:
        with torch.no_grad():
            latents = model.encode(masks.flatten(0, 1)).view(b, masks.shape[1], -1)

    def step() -> None:
        extra = {} if latents is None else {"latents": latents}
        loss = model.loss(masks, u, stage, **extra)["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()  # warm-up: allocations, kernel selection
    times = []
    for _ in range(steps):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    mean = sum(times) / len(times)
    return {
        "batch": b,
        "steps": steps,
        "seconds_per_step": round(mean, 4),
        "best_seconds_per_step": round(min(times), 4),
        "samples_per_s": round(b / mean, 1),
    }


def latent_rollouts(preset: str, n: int = 1000, horizon: int = 10) -> dict:
    """Seconds for n candidate latent rollouts of `horizon` steps (best of 5), CPU."""
    model = build_model("lld", get_preset(preset).model_config).eval()
    x0, us = random_batch(1, torch.device("cpu"))
    low = torch.tensor([0.0, 0.0, 0.01, 0.0])
    u = low + torch.rand(n, horizon, 4) * torch.tensor([50.0, 50.0, 0.14, 2 * torch.pi])
    out = {}
    with torch.inference_mode():
        g0 = model.encode(x0[:, 0]).expand(n, -1).contiguous()
        for what, fn in {
            "latent_only_s": lambda: model.latent_rollout(g0, u),
            "latent_and_decode_last_s": lambda: model.decode(model.latent_rollout(g0, u)[:, -1]),
        }.items():
            times = []
            for _ in range(5):
                start = time.perf_counter()
                fn()
                times.append(time.perf_counter() - start)
            out[what] = round(min(times), 4)
    return {"candidates": n, "horizon": horizon, **out}


def summarise(history: list[dict]) -> dict:
    """Epochs, seconds (the trainer's per-epoch times) and best validation losses per stage."""
    stages = {}
    for stage in dict.fromkeys(r["stage"] for r in history):
        rows = [r for r in history if r["stage"] == stage]
        best = min(rows, key=lambda r: r["val_total"])
        stages[stage] = {
            "epochs": len(rows),
            "seconds": round(sum(r["seconds"] for r in rows), 1),
            "best_epoch": best["epoch"],
            "val": {k[4:]: best[k] for k in best if k.startswith("val_") and best[k] is not None},
        }
    return stages


def convergence(data: Path, threads: int, run_dir: Path | None) -> dict:
    """Full default training on `data` (CPU), wall time and the validation losses reached."""
    from ropedyn.training import train

    config = get_preset("default").with_overrides(
        {"train.device": "cpu", "train.num_threads": threads, "train.tensorboard": False}
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = run_dir or Path(tmp) / "run"
        start = time.perf_counter()
        history = train(config, data, out, force_new=True)
        wall = time.perf_counter() - start
    return {"data": str(data), "wall_seconds": round(wall, 1), "stages": summarise(history)}


def from_run(run_dir: Path) -> dict:
    """The convergence figures of a finished run folder, from its last checkpoint's history."""
    from ropedyn.training.checkpoint import load_checkpoint

    ckpt = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    history = ckpt["history"]
    return {
        "run": str(run_dir),
        "model": ckpt["config"]["model"],
        "train_config": ckpt["config"]["train"],
        "finished": ckpt["stage"] == "done",
        "training_seconds": round(sum(r["seconds"] for r in history), 1),
        "stages": summarise(history),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="HDF5 dataset for the convergence run")
    parser.add_argument("--run-dir", type=Path, help="keep the convergence run here")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--steps", type=int, default=5, help="timed steps (paper dynamics: 2)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--presets", nargs="+", default=["paper", "default"])
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--from-runs",
        type=Path,
        nargs="+",
        help="record the convergence of finished run folders instead of timing",
    )
    args = parser.parse_args()
    if args.from_runs:
        results = json.loads(args.out.read_text()) if args.out.exists() else {}
        runs = results.setdefault("runs", {})
        for run_dir in args.from_runs:
            runs[run_dir.name] = {**from_run(run_dir), "recorded_on": machine()}
            print(json.dumps(runs[run_dir.name]["stages"], indent=2))
        record(args.out, results)
        return
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)

    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    results["machine"] = machine()
    speed = results.setdefault("throughput", {})
    for preset in args.presets:
        for name in ("autoencoder", "dynamics", "dynamics-cached"):
            stage, cached = name.removesuffix("-cached"), name.endswith("-cached")
            steps = 2 if (preset, stage) == ("paper", "dynamics") else args.steps
            row = throughput(preset, stage, args.batch, steps, device, cached)
            where = args.device if args.device == "cuda" else f"cpu-{args.threads}-threads"
            speed.setdefault(where, {}).setdefault(preset, {})[name] = row
            print(f"{preset:8s} {name:15s} {row['samples_per_s']:9.1f} samples/s "
                  f"({row['seconds_per_step']:.3f} s/step)", flush=True)  # fmt: skip
    rollouts = results.setdefault("latent_rollouts", {})
    rollouts[f"default/cpu-{args.threads}-threads"] = latent_rollouts("default")
    print("default latent rollouts:", rollouts[f"default/cpu-{args.threads}-threads"])
    if args.data is not None:
        results["convergence"] = convergence(args.data, args.threads, args.run_dir)
        print(json.dumps(results["convergence"], indent=2))
    record(args.out, results)


if __name__ == "__main__":
    main()
