"""`ropedyn demo`: the whole pipeline at small sizes, in one folder.

simulate a training and a held-out test set -> train ours (lld) and the globally linear model
-> predict one rollout -> evaluate ten-step prediction -> plan (Table I protocol and closed
loop in the simulator). Each stage reuses what an earlier, interrupted demo left in --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ropedyn.commands import options
from ropedyn.errors import CommandError


def add_arguments(p: argparse.ArgumentParser) -> None:
    options.add_out(p, "output folder (default: demo-run)", default=Path("demo-run"))
    p.add_argument("--transitions", type=int, default=800, help="training transitions")
    p.add_argument("--test-transitions", type=int, default=200, help="held-out transitions")
    p.add_argument("--epochs", type=int, default=8, help="maximum epochs per training stage")
    p.add_argument("--trials", type=int, default=10, help="planning trials")
    p.add_argument("--workers", type=int, default=2, help="simulation processes")
    options.add_seed(p)
    p.add_argument("--models", nargs="+", default=["lld", "global"], help="models to train")


def _cli(argv: list[str]) -> None:
    """Run `ropedyn ARGV` as a user would type it, its output and errors as the command's own.

    The one command that imports `ropedyn.cli`: the demo is a script of other commands."""
    from ropedyn.cli import main

    print(f"\n$ ropedyn {' '.join(argv)}", flush=True)
    status = main(argv)
    if status != 0:
        raise CommandError(f"'ropedyn {argv[0]}' failed with exit status {status}")


STEPS = 10  # the prediction steps that `predict` and `evaluate` run


def check_args(args: argparse.Namespace) -> None:
    """Every flag checked before anything is simulated: each stage's own checks come only
    after the simulation before it (30-40 s at the defaults)."""
    from ropedyn.models import MODEL_NAMES

    for flag in ("transitions", "test_transitions", "epochs", "trials", "workers"):
        value = getattr(args, flag)
        if value < 1:
            raise CommandError(f"--{flag.replace('_', '-')} must be at least 1, got {value}")
    if args.test_transitions < STEPS:
        raise CommandError(
            f"--test-transitions must be at least {STEPS} (the demo predicts {STEPS} steps), "
            f"got {args.test_transitions}"
        )
    if args.trials > args.test_transitions:
        raise CommandError(
            f"--trials {args.trials} is more than the {args.test_transitions} held-out "
            "transitions they are drawn from (--test-transitions)"
        )
    unknown = [m for m in args.models if m not in MODEL_NAMES]
    if unknown:
        raise CommandError(
            f"--models: unknown model {unknown[0]!r}; choose from {', '.join(MODEL_NAMES)}"
        )
    twice = sorted({m for m in args.models if args.models.count(m) > 1})
    if twice:
        raise CommandError(f"--models names {', '.join(twice)} more than once")
    options.check_out_folder(args.out)


def run(args: argparse.Namespace) -> int:
    check_args(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    train_h5, test_h5 = out / "data" / "train.h5", out / "data" / "test.h5"
    train_h5.parent.mkdir(exist_ok=True)
    for path, n, seed in (
        (train_h5, args.transitions, args.seed),
        (test_h5, args.test_transitions, args.seed + 1),
    ):
        if not path.exists():
            _cli(
                [
                    "simulate",
                    "--out",
                    str(path),
                    "--transitions",
                    str(n),
                    "--seed",
                    str(seed),
                    "--workers",
                    str(args.workers),
                ]
            )
    _cli(["info", str(train_h5)])

    runs = []
    for model in args.models:
        run_dir = out / "runs" / model
        _cli(
            [
                "train",
                "--data",
                str(train_h5),
                "--out",
                str(run_dir),
                "--model",
                model,
                "--preset",
                "default",
                "--epochs",
                str(args.epochs),
                "--seed",
                str(args.seed),
            ]
        )
        runs.append(str(run_dir))

    _cli(
        [
            "predict",
            "--run",
            runs[0],
            "--data",
            str(test_h5),
            "--split",
            "all",
            "--index",
            "0",
            "--steps",
            str(STEPS),
            "--out",
            str(out / "predict.png"),
        ]
    )
    _cli(
        [
            "evaluate",
            "--runs",
            *runs,
            "--data",
            str(test_h5),
            "--split",
            "all",
            "--steps",
            str(STEPS),
            "--out",
            str(out / "evaluate"),
        ]
    )
    _cli(
        [
            "plan",
            "--runs",
            *runs,
            "--data",
            str(test_h5),
            "--split",
            "all",
            "--trials",
            str(args.trials),
            "--goal-trials",
            str(max(1, args.trials // 5)),
            "--out",
            str(out / "plan"),
            "--seed",
            str(args.seed),
        ]
    )

    metrics = json.loads((out / "evaluate" / "metrics.json").read_text())["runs"]
    plan = json.loads((out / "plan" / "plan.json").read_text())["runs"]
    print(f"\ndemo finished in {time.time() - start:.0f} s; results in {out}/")
    print(
        "(a smoke run of the whole pipeline: at this size the models are far too little trained "
        "to predict sharp masks; the README's Results section has the full-size commands)"
    )
    print(
        f"{'run':<10} {'IoU@1':>7} {'IoU@10':>7} {'Chamfer@1':>10} "
        f"{'action score':>13} {'norm. random':>13} {'norm. no-op':>12}"
    )
    for name, m in metrics.items():
        p = plan.get(name, {})
        closed = p.get("closed_loop") or {}
        norms = [(closed.get(k) or {}).get("mean") for k in ("normalised", "normalised_vs_no_op")]
        norms = [float("nan") if v is None else v for v in norms]
        print(
            f"{name:<10} {m['iou']['mean'][0]:7.3f} {m['iou']['mean'][-1]:7.3f} "
            f"{m['chamfer_px']['mean'][0]:10.2f} {p['action_score']['mean']:13.2f} "
            f"{norms[0]:13.2f} {norms[1]:12.2f}"
        )
    return 0
