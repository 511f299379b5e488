"""The demo as a function: the whole pipeline at small sizes, in one folder.

    from ropedyn.pipelines.demo import DemoSettings, run_demo
    summary = run_demo(DemoSettings(), "demo-run")            # the shipped weights
    summary = run_demo(DemoSettings(train=True), "demo-run")  # everything from scratch

By default: simulate a small held-out set (a seed the shipped weights never saw) -> predict
one rollout with the pretrained `lld` (`ropedyn.pretrained`) -> evaluate ten-step prediction
of it, the pretrained `global` and `centreline` beside `copy` -> plan one-step goals and goals
3 and 5 actions away in closed loop in the simulator, beside no-op and random -> DIR/report.md with
the numbers and figures. With `train`: also simulate a training set and train the models
from scratch at that small size, evaluated and planned beside the pretrained `lld`.
Each stage reuses what an earlier, interrupted demo left in the folder: simulation and
training resume, and a finished training run is kept. `ropedyn demo` (`ropedyn.commands.demo`)
is a thin layer over it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ropedyn.config import DEFAULT_THREADS
from ropedyn.errors import SettingError
from ropedyn.threads import check_threads, check_workers

STEPS = 10
"""Prediction steps of `predict` and `evaluate` in the demo."""
PRETRAINED = {"lld": "default", "global": "global", "centreline": "centreline"}
"""Model -> the name of its shipped weights (`ropedyn.pretrained`)."""


@dataclass(frozen=True)
class DemoSettings:
    transitions: int = 800
    """Training transitions."""
    test_transitions: int = 200
    """Held-out transitions, simulated with seed + 1."""
    epochs: int = 8
    """Maximum epochs per training stage."""
    trials: int = 10
    """One-step planning trials; goal trials are half as many (at least one) per distance."""
    workers: int = 2
    seed: int = 0
    models: tuple[str, ...] = ("lld", "global", "centreline")
    """Models: with `train`, trained from scratch; else the shipped weights of these models."""
    train: bool = False
    """Train from scratch (at this small size) instead of using the shipped weights."""
    threads: int | str = DEFAULT_THREADS
    """torch CPU threads of the demo's own process (prediction, evaluation, planning; the
    training runs have their own, `TrainConfig.num_threads`): 'auto' (the free cores), a
    count, or 0 for torch's default."""
    sim: dict[str, Any] = field(default_factory=dict)
    """SimConfig fields to change from the defaults (e.g. settle_max_time); the shipped
    weights were trained on the defaults."""

    def sim_config(self):
        """The simulator's settings: the defaults with `sim` applied (ValueError naming a bad
        field)."""
        import dataclasses

        from ropedyn.sim.config import SimConfig

        return SimConfig.from_dict({**dataclasses.asdict(SimConfig()), **self.sim})

    def check(self) -> None:
        """SettingError naming the first bad setting (before anything is simulated)."""
        from ropedyn.config import known_models

        for name in ("transitions", "test_transitions", "epochs", "trials", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SettingError(name, f" must be at least 1, got {value!r}")
        try:
            check_workers(self.workers, "workers")
        except ValueError as err:
            raise SettingError("workers", " " + str(err).removeprefix("workers ")) from None
        try:
            check_threads(self.threads)
        except ValueError as err:
            raise SettingError("threads", " " + str(err).removeprefix("threads ")) from None
        if self.test_transitions < STEPS:
            raise SettingError(
                "test_transitions",
                f" must be at least {STEPS} (the demo predicts {STEPS} steps), "
                f"got {self.test_transitions}",
            )
        if self.trials > self.test_transitions:
            raise SettingError(
                "trials",
                f" {self.trials} is more than the {self.test_transitions} held-out "
                "transitions they are drawn from",
            )
        try:
            self.sim_config()
        except (TypeError, ValueError) as err:
            raise SettingError("set", f" sim: {err}") from None
        if not self.models:
            raise SettingError("models", " must name at least one model")
        unknown = [m for m in self.models if m not in known_models()]
        if unknown:
            raise SettingError(
                "models", f": unknown model {unknown[0]!r}; choose from {', '.join(known_models())}"
            )
        twice = sorted({m for m in self.models if self.models.count(m) > 1})
        if twice:
            raise SettingError("models", f" names {', '.join(twice)} more than once")
        if not self.train:
            missing = [m for m in self.models if m not in PRETRAINED]
            if missing:
                raise SettingError(
                    "models",
                    f": no shipped weights for {missing[0]!r} (shipped: "
                    f"{', '.join(PRETRAINED)}); train it with the demo's train option",
                )


def run_demo(
    settings: DemoSettings, out: str | Path, log: Callable[[str], None] = print
) -> dict[str, Any]:
    """Run the demo into `out`; returns {"metrics": metrics.json's tree, "plan": plan.json's,
    "report": the path of report.md, "seconds": {stage: wall seconds}}.

    log(line) reports each stage as it starts."""
    from ropedyn.results import ResultSet
    from ropedyn.threads import torch_threads

    settings.check()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is a file, not a folder")
    # one demo per folder; predict.png and report.md published together at the end
    with torch_threads(settings.threads), ResultSet(out, "demo") as results:
        summary = _run(settings, out, results.staging, log)
    summary["report"] = out / "report.md"
    return summary


def _run(
    settings: DemoSettings, out: Path, staging: Path, log: Callable[[str], None]
) -> dict[str, Any]:
    import time

    (out / "data").mkdir(parents=True, exist_ok=True)
    train_h5, test_h5 = out / "data" / "train.h5", out / "data" / "test.h5"
    seconds: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        seconds[stage] = seconds.get(stage, 0.0) + now - clock
        clock = now

    _simulate(settings, out, log)
    lap("simulate")
    runs = _pretrained_runs(settings, log)
    if settings.train:
        trained = _train(settings, out, train_h5, log)
        shipped = _pretrained_runs(DemoSettings(models=("lld",)), log)["lld"]
        runs = {**trained, "pretrained-lld": shipped}
    lap("train" if settings.train else "load")
    data_test = _load(test_h5)
    first = next(iter(runs))
    _predict(staging / "predict.png", runs[first], data_test, log, out / "predict.png")
    metrics = _evaluate(out / "evaluate", runs, data_test, test_h5, log)
    lap("predict and evaluate")
    plan = _plan(settings, out / "plan", runs, data_test, test_h5, log)
    lap("plan")
    summary = {"metrics": metrics, "plan": plan, "seconds": seconds}
    write_report(staging, settings, summary)
    return summary


def _pretrained_runs(settings: DemoSettings, log) -> dict[str, tuple]:
    from ropedyn import pretrained

    if settings.train:
        return {}
    runs = {}
    for model in settings.models:
        spec = pretrained.PREFIX + PRETRAINED[model]
        log(f"load: {spec} (shipped weights of {model})")
        m, config = pretrained.load(spec)
        runs[model] = (m, config, spec)
    return runs


def _load(path: Path):
    from ropedyn.data.format import load_dataset

    return load_dataset(path)


def _data_files(settings: DemoSettings, out: Path) -> list[tuple[Path, int, int]]:
    """(path, transitions, seed) of the files the demo simulates into `out`."""
    # The shipped weights were trained on data of seed 0: the held-out set never uses it.
    test_seed = settings.seed + 1 if settings.seed + 1 != 0 else 1
    jobs = [(out / "data" / "test.h5", settings.test_transitions, test_seed)]
    if settings.train:
        jobs.insert(0, (out / "data" / "train.h5", settings.transitions, settings.seed))
    return jobs


def reuse_problem(settings: DemoSettings, out: str | Path) -> str | None:
    """Why a data file already in `out` cannot be reused for these settings (another seed,
    number of transitions, simulator settings or code: `collect.kept_file_problem`), or None.
    The demo raises it as a ValueError before it simulates or loads anything."""
    from ropedyn.sim.collect import kept_file_problem

    config = settings.sim_config()
    for path, n, seed in _data_files(settings, Path(out)):
        problem = path.exists() and kept_file_problem(path, n, seed, config)
        if problem:
            return f"{problem}; remove it or use another --out"
    return None


def _simulate(settings: DemoSettings, out: Path, log) -> None:
    from ropedyn.sim.collect import collect

    problem = reuse_problem(settings, out)
    if problem:
        raise ValueError(problem)
    config = settings.sim_config()
    for path, n, seed in _data_files(settings, out):
        if path.exists():
            log(f"simulate: {path} exists, reused")
            continue
        log(f"simulate: {n} transitions, seed {seed} -> {path}")
        collect(path, n, seed, settings.workers, config=config, progress=True)


def _train(settings: DemoSettings, out: Path, train_h5: Path, log) -> dict[str, tuple]:
    from ropedyn.config import preset_for
    from ropedyn.evaluation.calibration import calibrate_after_training
    from ropedyn.training.run import load_run, train

    runs = {}
    for model in settings.models:
        run_dir = out / "runs" / model
        # no rigid copies: they would make each epoch five passes over the file, and this
        # demo is the short from-scratch check (about 2.5 minutes), not the preset's result
        overrides = {"model": model, "train.seed": settings.seed, "train.augment_world": 0}
        for stage in ("autoencoder", "dynamics", "joint"):
            overrides[f"train.epochs_{stage}"] = settings.epochs
        config = preset_for("default", model).with_overrides(overrides)
        log(
            f"train: {model}, preset default, at most {settings.epochs} epochs a stage -> {run_dir}"
        )
        train(config, train_h5, run_dir)  # resumes an interrupted run, keeps a finished one
        calibrate_after_training(run_dir, train_h5)  # its mask threshold, as `ropedyn train`
        model_, config_ = load_run(run_dir, "best", "cpu")
        runs[model] = (model_, config_, run_dir)
    return runs


def _predict(path: Path, run: tuple, data, log, published: Path) -> None:
    """predict.png written at `path`, named in the log as where it is `published`."""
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
    log(f"predict: {published} (IoU at step 1 {ious[0]:.3f}, at step {STEPS} {ious[-1]:.3f})")


def _evaluate(out: Path, runs: dict, data, data_path: Path, log) -> dict:
    from ropedyn.data.windows import RopeWindows
    from ropedyn.evaluation.protocol import KEPT, EvaluationSettings, evaluate_runs

    log(f"evaluate: {STEPS}-step prediction of {', '.join(runs)} beside copy -> {out}")
    windows = RopeWindows(data, STEPS, "all")
    settings = EvaluationSettings(STEPS, "all")
    result = evaluate_runs(runs, data, windows, settings, data_path, kept=out / KEPT)
    result.publish(out)
    return result.metrics


def _plan(settings: DemoSettings, out: Path, runs: dict, data, data_path: Path, log) -> dict:
    from ropedyn.planning import report
    from ropedyn.planning.journal import FOLDER, Journal, study_scopes
    from ropedyn.planning.protocol import PlanStudy, run_study
    from ropedyn.results import ResultSet
    from ropedyn.training.run import data_fingerprint

    study = PlanStudy(
        trials=settings.trials,
        split="all",
        seed=settings.seed,
        goal_trials=max(1, settings.trials // 2),
    )
    log(f"plan: {settings.trials} one-step trials, goals 3 and 5 actions away -> {out}")
    models = {name: run[0] for name, run in runs.items()}
    # each model's trials stay in OUT/.trials: a second call (--train beside the shipped
    # model, a demo cut short) plans only what it has not planned yet
    run_dirs = {name: run[2] for name, run in runs.items()}
    sha = data_fingerprint(data_path)["data_sha256"]
    journals = study_scopes(Journal(out / FOLDER), study, sha, run_dirs)
    result = run_study(study, data, models, lambda m: log(f"plan: {m}"), journals)
    configs = {name: run[1] for name, run in runs.items()}
    plan = report.build_report(result, data, data_path, run_dirs, configs, "best")
    with ResultSet(out, "plan") as results:
        report.write_outputs(results.staging, result, data, plan)
    return plan


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """The headline numbers: per run, prediction beside copy and planning beside no-op."""
    metrics, plan = summary["metrics"], summary["plan"]
    head = f"{'':<16} {'IoU@1':>7} {'Chamfer@1':>10} {'Chamfer@10':>11} {'plan IoU':>9}"
    lines = [head]
    planned = {**plan["runs"], "no_op": plan["baselines"]["no_op"]}
    for name, m in {**metrics["runs"], **metrics["baselines"], "no_op": None}.items():
        closed = (planned.get(name) or {}).get("closed_loop")
        plan_iou = "-" if closed is None else f"{closed['iou']['mean']:.3f}"
        if m is None:
            lines.append(f"{name:<16} {'':>7} {'':>10} {'':>11} {plan_iou:>9}")
            continue
        lines.append(
            f"{name:<16} {m['iou']['mean'][0]:7.3f} {m['chamfer_px']['mean'][0]:10.2f} "
            f"{m['chamfer_px']['mean'][-1]:11.2f} {plan_iou:>9}"
        )
    return lines


REPORT_STEPS = (1, 3, 5, 10)


def write_report(out: Path, settings: DemoSettings, summary: dict[str, Any]) -> Path:
    """DIR/report.md: what ran, prediction beside copy, planning beside no-op, the figures."""
    from ropedyn.atomic import write_text_atomic
    from ropedyn.evaluation.tables import fixed, markdown_steps
    from ropedyn.machine import machine_line

    metrics, plan = summary["metrics"], summary["plan"]
    runs = {**metrics["runs"], **metrics["baselines"]}
    steps = [s for s in REPORT_STEPS if s <= len(metrics["baselines"]["copy"]["iou"]["mean"])]
    source = (
        f"trained here from scratch on {settings.transitions} transitions (seed {settings.seed}, "
        f"at most {settings.epochs} epochs a stage), beside the shipped `lld`"
        if settings.train
        else "the weights shipped in the package (`ropedyn.pretrained`: trained on 20,000 "
        "simulated transitions of seed 0; the README's Results section)"
    )
    lines = [
        "# ropedyn demo",
        "",
        f"Models: {', '.join(metrics['runs'])}, {source}. Held-out data: "
        f"{settings.test_transitions} transitions simulated now with another seed "
        f"({metrics['data']['n_windows']} ten-step windows)."
        + (
            " Simulator settings changed from the defaults: "
            + ", ".join(f"{k}={v}" for k, v in sorted(settings.sim.items()))
            + "."
            if settings.sim
            else ""
        ),
        "",
        "## Prediction, ten steps (image-feedback rollouts), beside `copy` (x(t+k) = x(t))",
        "",
    ]
    for key, label, better in (
        ("iou", "IoU", "higher"),
        ("chamfer_px", "Chamfer distance, px", "lower"),
        ("centreline_m_all", "centreline error, m", "lower"),
    ):
        if key not in runs[next(iter(runs))]:
            continue
        lines += [f"{label} ({better} is better):", ""]
        lines += markdown_steps({name: entry[key]["mean"] for name, entry in runs.items()}, steps)
        lines.append("")
    lines += [
        "![one rollout](predict.png)",
        "",
        "![metrics per step](evaluate/metrics.png)",
        "",
        "## Planning in closed loop (MuJoCo), beside doing nothing",
        "",
        f"{plan['settings']['trials']} one-step goals x(t) -> x(t+1): closed-loop IoU of the "
        "executed plan against the goal; normalised: 0 = doing nothing, 1 = the true action.",
        "",
        "| policy | IoU | centreline cm | normalised vs no-op |",
        "|---|---|---|---|",
    ]
    for name, r in {**plan["runs"], **plan["baselines"]}.items():
        c = r["closed_loop"]
        if c is None:
            continue
        norm = (c.get("normalised_vs_no_op") or {}).get("mean")
        lines.append(
            f"| `{name}` | {fixed(c['iou']['mean'])} | {fixed(100 * c['centreline_m']['mean'], 2)}"
            f" | {fixed(norm, 2)} |"
        )
    goal_rows = {n: r["goals"] for n, r in {**plan["runs"], **plan["baselines"]}.items()}
    goal_rows = {n: g for n, g in goal_rows.items() if g}
    if goal_rows:
        ks = list(next(iter(goal_rows.values())))
        lines += [
            "",
            f"Goals k true actions away, model-predictive control for up to "
            f"{plan['settings']['max_actions']} actions; success: the centreline within "
            f"{100 * plan['settings']['success_m']:.0f} cm "
            f"({max(plan['settings']['goal_trials'].values())} trials per k: a glimpse; "
            "the README's Results section has 20-40 per k).",
            "",
            "| policy | " + " | ".join(f"k={k} success | k={k} final cm" for k in ks) + " |",
            "|---" * (2 * len(ks) + 1) + "|",
        ]
        for name, g in goal_rows.items():
            cells = []
            for k in ks:
                cells += [
                    fixed(g[k]["success_rate"], 2),
                    fixed(100 * g[k]["centreline_m"]["mean"], 2),
                ]
            lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    lines += [
        "",
        "![planned actions](plan/overlay.png)",
        "",
        "![a multi-step episode](plan/episode.png)",
        "",
        "![success rate against actions taken](plan/success.png)",
        "",
        "## Run",
        "",
        "Wall time per stage: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in summary["seconds"].items())
        + f". Machine: {machine_line()}.",
        "Every number here is also in evaluate/metrics.json and plan/plan.json.",
        "",
    ]
    path = out / "report.md"
    write_text_atomic(path, "\n".join(lines))
    return path
