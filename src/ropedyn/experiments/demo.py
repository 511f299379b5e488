"""The demo as a function: the whole pipeline at small sizes, in one folder.

    from ropedyn.experiments.demo import DemoSettings, run_demo
    summary = run_demo(DemoSettings(transitions=800), "demo-run")

simulate a training and a held-out test set -> train ours (lld) and the globally linear model
-> predict one rollout -> evaluate ten-step prediction beside `copy` -> plan (Table I trials
and multi-step goals in closed loop in the simulator, beside no-op). Each stage reuses what an
earlier, interrupted demo left in the folder: simulation and training resume, and a finished
training run is kept. `ropedyn demo` (`ropedyn.commands.demo`) is a thin layer over it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

STEPS = 10
"""Prediction steps of `predict` and `evaluate` in the demo."""


@dataclass(frozen=True)
class DemoSettings:
    transitions: int = 800
    """Training transitions."""
    test_transitions: int = 200
    """Held-out transitions, simulated with seed + 1."""
    epochs: int = 8
    """Maximum epochs per training stage."""
    trials: int = 10
    """One-step planning trials; goal trials are a fifth of them (at least one) per distance."""
    workers: int = 2
    seed: int = 0
    models: tuple[str, ...] = ("lld", "global")

    def check(self) -> None:
        """DemoSettingError naming the first bad setting (before anything is simulated)."""
        from ropedyn.config import known_models

        for name in ("transitions", "test_transitions", "epochs", "trials", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise DemoSettingError(name, f" must be at least 1, got {value!r}")
        if self.test_transitions < STEPS:
            raise DemoSettingError(
                "test_transitions",
                f" must be at least {STEPS} (the demo predicts {STEPS} steps), "
                f"got {self.test_transitions}",
            )
        if self.trials > self.test_transitions:
            raise DemoSettingError(
                "trials",
                f" {self.trials} is more than the {self.test_transitions} held-out "
                "transitions they are drawn from",
            )
        if not self.models:
            raise DemoSettingError("models", " must name at least one model")
        unknown = [m for m in self.models if m not in known_models()]
        if unknown:
            raise DemoSettingError(
                "models", f": unknown model {unknown[0]!r}; choose from {', '.join(known_models())}"
            )
        twice = sorted({m for m in self.models if self.models.count(m) > 1})
        if twice:
            raise DemoSettingError("models", f" names {', '.join(twice)} more than once")


class DemoSettingError(ValueError):
    """A bad DemoSettings field: `field`, and `text`, the rest of the message."""

    def __init__(self, field: str, text: str) -> None:
        super().__init__(field + text)
        self.field, self.text = field, text


def run_demo(
    settings: DemoSettings, out: str | Path, log: Callable[[str], None] = print
) -> dict[str, Any]:
    """Run the demo into `out`; returns {"metrics": metrics.json's tree, "plan": plan.json's}.

    log(line) reports each stage as it starts."""
    settings.check()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is a file, not a folder")
    (out / "data").mkdir(parents=True, exist_ok=True)
    train_h5, test_h5 = out / "data" / "train.h5", out / "data" / "test.h5"
    _simulate(settings, train_h5, test_h5, log)
    runs = _train(settings, out, train_h5, log)
    data_test = _load(test_h5)
    _predict(out / "predict.png", runs[settings.models[0]], data_test, log)
    metrics = _evaluate(out / "evaluate", runs, data_test, test_h5, log)
    plan = _plan(settings, out / "plan", runs, data_test, test_h5, log)
    return {"metrics": metrics, "plan": plan}


def _load(path: Path):
    from ropedyn.data.format import load_dataset

    return load_dataset(path)


def _simulate(settings: DemoSettings, train_h5: Path, test_h5: Path, log) -> None:
    from ropedyn.sim.collect import collect

    for path, n, seed in (
        (train_h5, settings.transitions, settings.seed),
        (test_h5, settings.test_transitions, settings.seed + 1),
    ):
        if path.exists():
            log(f"simulate: {path} exists, reused")
            continue
        log(f"simulate: {n} transitions, seed {seed} -> {path}")
        collect(path, n, seed, settings.workers, progress=True)


def _train(settings: DemoSettings, out: Path, train_h5: Path, log) -> dict[str, tuple]:
    from ropedyn.config import get_preset
    from ropedyn.training.run import load_run, train

    runs = {}
    for model in settings.models:
        run_dir = out / "runs" / model
        overrides = {"model": model, "train.seed": settings.seed}
        for stage in ("autoencoder", "dynamics", "joint"):
            overrides[f"train.epochs_{stage}"] = settings.epochs
        config = get_preset("default").with_overrides(overrides)
        log(
            f"train: {model}, preset default, at most {settings.epochs} epochs a stage -> {run_dir}"
        )
        train(config, train_h5, run_dir)  # resumes an interrupted run, keeps a finished one
        model_, config_ = load_run(run_dir, "best", "cpu")
        runs[model] = (model_, config_, run_dir)
    return runs


def _predict(path: Path, run: tuple, data, log) -> None:
    from ropedyn.data.windows import RopeWindows
    from ropedyn.evaluation.figures import draw_rollout
    from ropedyn.evaluation.metrics import iou
    from ropedyn.evaluation.rollouts import predict_windows

    model, _, run_dir = run
    windows = RopeWindows(data, STEPS, "all")
    masks, actions = windows.batch([0])
    pred = predict_windows(model, masks, actions, mode="image")[0]
    ious = iou(pred, masks[0, 1:]).tolist()
    title = f"{Path(run_dir).name}: held-out window 0, image rollout"
    draw_rollout(masks[0, :, 0].numpy(), pred[:, 0].numpy(), ious, path, title)
    log(f"predict: {path} (IoU at step 1 {ious[0]:.3f}, at step {STEPS} {ious[-1]:.3f})")


def _evaluate(out: Path, runs: dict, data, data_path: Path, log) -> dict:
    from ropedyn.data.windows import RopeWindows
    from ropedyn.evaluation.protocol import EvaluationSettings, evaluate_runs

    log(f"evaluate: {STEPS}-step prediction of {', '.join(runs)} beside copy -> {out}")
    windows = RopeWindows(data, STEPS, "all")
    result = evaluate_runs(runs, data, windows, EvaluationSettings(STEPS, "all"), data_path)
    result.write(out)
    return result.metrics


def _plan(settings: DemoSettings, out: Path, runs: dict, data, data_path: Path, log) -> dict:
    from ropedyn.planning import report
    from ropedyn.planning.protocol import PlanStudy, run_study

    study = PlanStudy(
        trials=settings.trials,
        split="all",
        seed=settings.seed,
        goal_trials=max(1, settings.trials // 5),
    )
    log(f"plan: {settings.trials} one-step trials, goals 3 and 5 actions away -> {out}")
    models = {name: run[0] for name, run in runs.items()}
    result = run_study(study, data, models, progress=lambda m: log(f"plan: {m}"))
    run_dirs = {name: run[2] for name, run in runs.items()}
    configs = {name: run[1] for name, run in runs.items()}
    plan = report.build_report(result, data, data_path, run_dirs, configs, "best")
    out.mkdir(parents=True, exist_ok=True)
    report.write_json(out / "plan.json", plan)
    report.write_csv(out / "trials.csv", report.csv_rows(result))
    report.write_figures(out, result, data, plan)
    return plan


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """The headline numbers: per run, prediction beside copy and planning beside no-op."""
    metrics, plan = summary["metrics"], summary["plan"]
    copy = metrics["baselines"]["copy"]
    no_op = plan["baselines"]["no_op"]["closed_loop"]
    head = (
        f"{'':<10} {'IoU@1':>7} {'IoU@10':>7} {'Chamfer@1':>10} {'plan IoU':>9} {'norm. no-op':>12}"
    )
    lines = [head]

    def row(name, m, closed, norm):
        plan_iou = "-" if closed is None else f"{closed['iou']['mean']:.3f}"
        norm = "-" if norm is None else f"{norm:.2f}"
        return (
            f"{name:<10} {m['iou']['mean'][0]:7.3f} {m['iou']['mean'][-1]:7.3f} "
            f"{m['chamfer_px']['mean'][0]:10.2f} {plan_iou:>9} {norm:>12}"
        )

    for name, m in metrics["runs"].items():
        closed = plan["runs"][name]["closed_loop"]
        norm = None if closed is None else closed["normalised_vs_no_op"]["mean"]
        lines.append(row(name, m, closed, norm))
    lines.append(row("copy", copy, None, None))
    if no_op is not None:
        lines.append(
            f"{'no-op':<10} {'':>7} {'':>7} {'':>10} {no_op['iou']['mean']:9.3f} {'0':>12}"
        )
    return lines
