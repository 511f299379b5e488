"""How predictable one drag is from the mask: the same drag from states the mask cannot tell apart.

    python studies/predictability/predictability.py --data test2k.h5 --run runs/lrd6e-4-s0 \
        --out results/predictability.json

A model sees the rope only through its 50x50 mask, a pixel of which spans 14-32 mm of table.
Many simulator states draw the same mask. This restores held-out transitions exactly from
their stored simulator states, shifts the whole rope by d mm in a random direction (a rigid
move of the rope's root body; seed 0), and performs the recorded drag from the exact state
and from the shifted one. A "twin" whose mask before the drag is identical to the exact
state's is a state no model could tell apart from it. The IoU and Chamfer distance between
the twins' masks after the drag then say how well even the simulator itself would predict
step 1 if it were handed a state consistent with the mask. That is an estimate of what the
mask allows, not a strict bound: a predictor that hedges between outcomes can score somewhat
more than one outcome scores against another. With `--run`, the run's one-step prediction of
the same transitions (cut at its calibrated threshold) and `copy` (x(t+1) = x(t)) are scored
beside, and so is x(t) moved by the rope's true motion (`true_motion_warp`): the best that a
predictor which moves the pixels of x(t) could do.

d = 0 is the control: the same state twice must give the same masks (the simulator is
deterministic), and the exact state's masks must be the stored ones.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch

from ropedyn.atomic import write_json_atomic
from ropedyn.machine import machine_info

SHIFTS_MM = (0.0, 0.1, 0.5, 2.0)


def _pair_scores(pred: np.ndarray, truth: np.ndarray) -> dict[str, np.ndarray]:
    """Per-pair IoU and Chamfer px of N x 50 x 50 binary masks."""
    from ropedyn.evaluation.metrics import chamfer_px, iou

    p = torch.from_numpy(np.asarray(pred, dtype=np.float32))
    t = torch.from_numpy(np.asarray(truth, dtype=np.float32))
    return {"iou": iou(p, t).numpy(), "chamfer_px": chamfer_px(p, t).numpy()}


def _summary(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"mean": float("nan"), "se": float("nan"), "median": float("nan"), "n": 0}
    se = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else float("nan")
    return {"mean": float(v.mean()), "se": se, "median": float(np.median(v)), "n": int(v.size)}


def shift_rope(sim: Any, offset_m: np.ndarray) -> None:
    """Move the whole rope rigidly by (dx, dy) metres in the table plane (its root body)."""
    import mujoco

    model, data = sim.model, sim.data
    adr = model.jnt_qposadr[model.body_jntadr[sim.body_ids[0]]]
    data.qpos[adr : adr + 2] += offset_m
    mujoco.mj_forward(model, data)


def choose_transitions(data: Any, n: int, seed: int) -> np.ndarray:
    """n valid transitions of the file, drawn without replacement (sorted), seeded."""
    valid = data.valid_transitions()
    if valid.size == 0:
        raise SystemExit("the data file has no valid transitions")
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(valid, size=min(n, valid.size), replace=False))


def twin_outcomes(data: Any, frames: np.ndarray, shifts_mm: tuple[float, ...], seed: int):
    """For each frame and shift: the masks before and after the recorded drag, exact and twin."""
    from ropedyn.sim.config import SimConfig
    from ropedyn.sim.rope import RopeSim

    if data.sim_states is None:
        raise SystemExit("the data file has no simulator states: it needs a simulated file")
    sim = RopeSim(SimConfig.from_dict(data.settings["sim"]))
    rng = np.random.default_rng(seed)
    angles = rng.uniform(0, 2 * np.pi, (len(shifts_mm), len(frames)))
    exact_before, exact_after, stored_ok = [], [], []
    twins = {mm: {"before": [], "after": [], "reason": []} for mm in shifts_mm}
    for j, i in enumerate(frames):
        u = data.actions[i].astype(np.float64)
        sim.set_state(data.sim_states[i])
        before = sim.observe()
        sim.execute(u)
        after = sim.observe()
        exact_before.append(before)
        exact_after.append(after)
        stored_ok.append(
            bool(np.array_equal(before, data.masks[i]) and np.array_equal(after, data.masks[i + 1]))
        )
        for s, mm in enumerate(shifts_mm):
            sim.set_state(data.sim_states[i])
            a = angles[s, j]
            shift_rope(sim, mm / 1000 * np.array([np.cos(a), np.sin(a)]))
            twins[mm]["before"].append(sim.observe())
            twins[mm]["reason"].append(sim.execute(u).reason)
            twins[mm]["after"].append(sim.observe())
    return np.stack(exact_before), np.stack(exact_after), np.array(stored_ok), twins


def true_motion_warp(data: Any, frames: np.ndarray, cut: float = 0.5) -> np.ndarray:
    """x(t) moved by the rope's true motion, cut at `cut`: N x 50 x 50 binary masks.

    Each output pixel takes x(t) (sampled bilinearly) at itself minus the displacement, from
    t to t+1, of the centreline point nearest to it at t+1 (`ropedyn.data.flow.rope_motion`:
    the centrelines as the camera sees them, each segment split in four). What a predictor
    that moves the pixels of x(t), as `lld-warp` does, would score with a perfect field."""
    from ropedyn.data.flow import has_centrelines, rope_motion
    from ropedyn.models.lld_warp import DragWarp

    if not has_centrelines(data):
        raise SystemExit("the data file has no centrelines: it needs a simulated file")
    motion = torch.from_numpy(rope_motion(data, frames))
    x = torch.from_numpy(data.masks[frames].astype(np.float32))[:, None]
    size = data.masks.shape[-1]
    moved = DragWarp.sample(x, DragWarp.pixel_grid(size) - motion)  # as lld-warp moves x(t)
    return (moved[:, 0] > cut).numpy()


def predictability(
    data_path: str, run: str | None = None, n: int = 300, seed: int = 0
) -> dict[str, Any]:
    from ropedyn.data.format import load_dataset

    data = load_dataset(data_path)
    frames = choose_transitions(data, n, seed)
    start = time.perf_counter()
    before, after, stored_ok, twins = twin_outcomes(data, frames, SHIFTS_MM, seed)
    seconds = time.perf_counter() - start
    rows = []
    for mm in SHIFTS_MM:
        t = twins[mm]
        same = np.array([np.array_equal(b, e) for b, e in zip(t["before"], before, strict=True)])
        pre = _pair_scores(np.stack(t["before"]), before)
        post = _pair_scores(np.stack(t["after"]), after)
        rows.append(
            {
                "shift_mm": mm,
                "mask_before_identical": float(same.mean()),
                "before_iou": _summary(pre["iou"]),
                "after_iou_all": _summary(post["iou"]),
                "after_chamfer_px_all": _summary(post["chamfer_px"]),
                "after_iou_identical_before": _summary(post["iou"][same]),
                "after_chamfer_px_identical_before": _summary(post["chamfer_px"][same]),
                "twin_drag_ok": float(np.mean([r == "ok" for r in t["reason"]])),
            }
        )
    copy = _pair_scores(before, after)
    moved = _pair_scores(true_motion_warp(data, frames), after)
    out: dict[str, Any] = {
        "data": str(data_path),
        "transitions": int(len(frames)),
        "seed": seed,
        "exact_matches_stored_masks": float(stored_ok.mean()),
        "simulation_seconds": round(seconds, 1),
        "twins": rows,
        "copy": {"iou": _summary(copy["iou"]), "chamfer_px": _summary(copy["chamfer_px"])},
        "true_motion_warp": {
            "iou": _summary(moved["iou"]),
            "chamfer_px": _summary(moved["chamfer_px"]),
        },
        "machine": machine_info(),
    }
    if run is not None:
        out["run"] = _run_scores(run, data, frames, after)
    return out


def _run_scores(run: str, data: Any, frames: np.ndarray, after: np.ndarray) -> dict[str, Any]:
    from ropedyn.evaluation.calibration import read_threshold
    from ropedyn.training.run import load_run

    model, _ = load_run(run)
    threshold, _source = read_threshold(run)
    x = torch.from_numpy(data.masks[frames].astype(np.float32))[:, None]
    u = torch.from_numpy(data.actions[frames].astype(np.float32))
    with torch.no_grad():
        batches = zip(x.split(256), u.split(256), strict=True)
        prob = torch.cat([model.step(xb, ub) for xb, ub in batches])
    pred = (prob[:, 0] > threshold).numpy()
    s = _pair_scores(pred, after)
    return {
        "run": str(run),
        "threshold": threshold,
        "iou": _summary(s["iou"]),
        "chamfer_px": _summary(s["chamfer_px"]),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="a simulated HDF5 file (with simulator states)")
    p.add_argument("--run", help="a run folder whose one-step prediction to score beside")
    p.add_argument("--transitions", type=int, default=300, help="transitions to replay")
    p.add_argument("--seed", type=int, default=0, help="seed of the transitions and shifts")
    p.add_argument("--out", required=True, help="JSON file to write")
    args = p.parse_args(argv)
    if args.transitions < 1:
        p.error("--transitions must be >= 1")
    torch.set_num_threads(1)
    result = predictability(args.data, args.run, args.transitions, args.seed)
    print(
        f"{result['transitions']} transitions; exact replay matches the stored masks on "
        f"{result['exact_matches_stored_masks']:.3f}; {result['simulation_seconds']} s"
    )
    for row in result["twins"]:
        a, b = row["after_iou_identical_before"], row["after_iou_all"]
        same = row["mask_before_identical"]
        print(
            f"shift {row['shift_mm']:4.1f} mm: mask before identical {same:.3f}"
            f"  IoU after, identical-before twins {a['mean']:.3f} (n {a['n']}), all {b['mean']:.3f}"
            f"  Chamfer all {row['after_chamfer_px_all']['mean']:.3f} px"
        )
    for name in ("copy", "true_motion_warp"):
        c = result[name]
        print(f"{name}: IoU {c['iou']['mean']:.3f}  Chamfer {c['chamfer_px']['mean']:.3f} px")
    if "run" in result:
        r = result["run"]
        print(
            f"{r['run']} (cut {r['threshold']}): IoU {r['iou']['mean']:.3f}  Chamfer "
            f"{r['chamfer_px']['mean']:.3f} px"
        )
    write_json_atomic(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
