"""Prediction speed: 1,000 candidate ten-step rollouts on the CPU (docs/design.md, Targets:
< 0.1 s).

    python benchmarks/predict.py [--run RUN_DIR] [--candidates 1000] [--steps 10]

Times, for one current mask and N candidate action sequences of H steps:
- `final`: latent rollout, decoding only the final mask (what the planner scores);
- `all steps`: latent rollout, decoding all H masks (what evaluation needs);
- `image`: the paper's image-feedback rollout (decode and re-encode at every step).
Without --run an untrained model of the preset is timed (speed does not depend on the weights).
Writes benchmarks/results/predict.json with the machine it ran on.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from machine import machine_info, record

RESULTS = Path(__file__).parent / "results" / "predict.json"


def timed(fn, repeats: int) -> dict:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return {
        "median_s": statistics.median(times),
        "p90_s": times[int(0.9 * (len(times) - 1))],
        "repeats": repeats,
    }


def main() -> None:
    from ropedyn.config import get_preset
    from ropedyn.models import build_model
    from ropedyn.training.run import load_run

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, help="trained run folder (default: untrained model)")
    p.add_argument("--preset", default="default")
    p.add_argument("--model", default="lld")
    p.add_argument("--candidates", type=int, default=1000)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.run:
        model, config = load_run(args.run)
        what = f"trained run {args.run}"
    else:
        config = get_preset(args.preset)
        torch.manual_seed(0)
        model = build_model(args.model, config.model_config).eval()
        what = f"untrained {args.model} ({args.preset} preset)"
    n, h = args.candidates, args.steps
    gen = torch.Generator().manual_seed(0)
    x0 = (torch.rand(1, 1, 50, 50, generator=gen) > 0.97).float()
    low = torch.tensor([0.0, 0.0, 0.01, 0.0])
    high = torch.tensor([50.0, 50.0, 0.15, 6.283])
    u = low + (high - low) * torch.rand(n, h, 4, generator=gen)
    xs = x0.expand(n, 1, 50, 50)

    def final() -> torch.Tensor:
        with torch.no_grad():
            g = model.latent_rollout(model.encode(x0).expand(n, -1), u, xs)
            return model.decode(g[:, -1])

    def all_steps() -> torch.Tensor:
        with torch.no_grad():
            return model.rollout(xs, u, mode="latent")

    def image() -> torch.Tensor:
        with torch.no_grad():
            return model.rollout(xs, u, mode="image")

    rows = {
        "final": timed(final, args.repeats),
        "all steps": timed(all_steps, max(3, args.repeats // 4)),
    }
    rows["image"] = timed(image, 3)
    result = {
        "what": what,
        "candidates": n,
        "steps": h,
        "torch_threads": torch.get_num_threads(),
        "target_s": 0.1,
        "results": rows,
        "machine": machine_info(torch=torch.__version__),
    }
    print(f"{n} candidates x {h} steps, {what}, {torch.get_num_threads()} torch threads")
    for name, r in rows.items():
        flag = "meets" if r["median_s"] < 0.1 else "misses"
        print(f"  {name:<10} median {r['median_s']:.4f} s  p90 {r['p90_s']:.4f} s  ({flag} 0.1 s)")
    record(RESULTS, result)


if __name__ == "__main__":
    main()
