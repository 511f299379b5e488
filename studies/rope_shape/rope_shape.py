"""How the simulated rope bends: turning angles between neighbouring capsules, per setting.

    python studies/rope_shape/rope_shape.py --out results/rope-shape --episodes 6

For each bending stiffness (with the damping that keeps it stable) it simulates the same
episodes (seed 0) and measures, on every frame after the first (the shapes drags made), the
angle between neighbouring capsules of the centreline in the table plane. A rope that folds into
zigzag kinks has many large angles; one that bends in arcs has small ones. Writes
`rope_shape.json` (the distributions' mean and percentiles and the time per action) and
`rope_shape.png` (histograms, and frames of one episode for each setting).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ropedyn.atomic import write_json_atomic
from ropedyn.machine import machine_info

SETTINGS = (
    # (bend = twist stiffness in Pa, joint damping in N m s / rad)
    (3e3, 2e-5),  # the simulator before data version 3
    (3e4, 2e-5),
    (1e5, 1e-4),  # data version 3 (SimConfig's default)
    (3e5, 3e-4),
)


def turning_angles(centreline: np.ndarray) -> np.ndarray:
    """Absolute angles (radians) between consecutive segments of a V x 3 centreline, in x-y."""
    d = np.diff(centreline[:, :2], axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    return np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)


def measure(bend: float, damping: float, episodes: int, seed: int = 0) -> dict[str, Any]:
    from ropedyn.sim.config import SimConfig
    from ropedyn.sim.episodes import simulate_episode
    from ropedyn.sim.rope import RopeSim

    sim = RopeSim(SimConfig(bend_stiffness=bend, twist_stiffness=bend, joint_damping=damping))
    start, angles, lengths, frames = time.perf_counter(), [], [], None
    for i in range(episodes):
        ep = simulate_episode(sim, seed, i)
        lengths.append(ep.n_transitions)
        angles += [turning_angles(c) for c in ep.centrelines[1:]]
        if frames is None:
            frames = ep.masks
    seconds = time.perf_counter() - start
    a = np.degrees(np.concatenate(angles))
    return {
        "bend_stiffness": bend,
        "joint_damping": damping,
        "episodes": episodes,
        "episode_lengths": lengths,
        "transitions": int(sum(lengths)),
        "ms_per_action": round(1000 * seconds / max(1, sum(lengths)), 1),
        "turn_deg": {
            "mean": round(float(a.mean()), 2),
            "p50": round(float(np.quantile(a, 0.5)), 2),
            "p90": round(float(np.quantile(a, 0.9)), 2),
            "p99": round(float(np.quantile(a, 0.99)), 2),
            "frac_over_30": round(float((a > 30).mean()), 4),
        },
        "_angles": a,
        "_frames": frames,
    }


def draw(results: list[dict[str, Any]], path: Path, n_frames: int = 8) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = len(results)
    fig = plt.figure(figsize=(2 + 1.3 * n_frames, 1.5 * rows + 0.5))
    grid = fig.add_gridspec(rows, n_frames + 2)
    for r, res in enumerate(results):
        ax = fig.add_subplot(grid[r, :2])
        ax.hist(res["_angles"], bins=np.linspace(0, 180, 37), density=True, color="C0")
        t = res["turn_deg"]
        ax.set_title(
            f"bend {res['bend_stiffness']:g} Pa: mean {t['mean']:.0f}, p99 {t['p99']:.0f} deg",
            fontsize=7,
        )
        ax.tick_params(labelsize=6)
        frames = res["_frames"]
        for c in range(n_frames):
            ax = fig.add_subplot(grid[r, 2 + c])
            if c < len(frames):
                ax.imshow(frames[c], cmap="gray_r", vmin=0, vmax=1, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"t={c}", fontsize=7)
    fig.suptitle("turning angle between neighbouring capsules (deg), and episode 0", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for bend, damping in SETTINGS:
        res = measure(bend, damping, args.episodes, args.seed)
        print(json.dumps({k: v for k, v in res.items() if not k.startswith("_")}), flush=True)
        results.append(res)
    draw(results, out / "rope_shape.png")
    summary = {
        "seed": args.seed,
        "machine": machine_info(),
        "settings": [{k: v for k, v in r.items() if not k.startswith("_")} for r in results],
    }
    write_json_atomic(out / "rope_shape.json", summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
