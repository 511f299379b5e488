"""The paper's study end to end, in one folder: `ropedyn reproduce --out DIR --scale S`.

    from ropedyn.pipelines.reproduce import run_reproduce
    from ropedyn.pipelines.scales import SCALES
    run_reproduce(SCALES["small"], "repro-small", workers=2)

Stages, each with a progress line, each skipped when an earlier call finished it:

1. simulate   DIR/data/train.h5 (seed S) and DIR/data/test.h5 (held out: seed S + 1, or the
              sealed test file's seed at the `full` scale)
2. train      every model of the comparison and the ablations (`training_jobs`), as a job
              graph (`ropedyn.distributed.jobs`): local processes, or Ray tasks
3. evaluate   ten-step prediction of every run beside `copy`, in image-feedback and latent
              mode: DIR/evaluate/{image,latent}/metrics.json
4. plan       Table I's one-step goals in closed loop for every run, and goals k actions away
              by model-predictive control for the compared models, beside ground truth,
              random and no-op: DIR/plan/*.json
5. report     DIR/report.md, DIR/results.json, DIR/*.csv and the figures
              (`ropedyn.pipelines.reproduce_report`)

Rerunning the same call resumes: simulation resumes from its shards, each training run from
its last checkpoint (a finished run is kept), each planned run is read back from its file.
DIR/stages.json keeps each stage's wall time over all calls.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable
from dataclasses import MISSING, asdict, fields
from pathlib import Path
from typing import Any

from ropedyn.atomic import write_json_atomic
from ropedyn.config import DEFAULT_THREADS
from ropedyn.lock import LOCK_NAME, exclusive_lock
from ropedyn.pipelines.scales import BEYOND, COMPARED, Scale
from ropedyn.results import ResultSet

REPORT_LOCK = ".report.lock"
"""Held only while the report's set is published: a `partial` call publishes one beside a full
call, which holds the folder's `.lock` throughout."""


def training_jobs(scale: Scale, data: str | Path, runs: str | Path) -> list:
    """The TrainJobs of a reproduction, in RUNS/NAME.

    `ae` trains the state and action autoencoders once (the preset's autoencoder stage);
    `lld`, `global` and `lld-noact` train their dynamics from it. `lld-joint` trains
    everything at once; `e2c` and `e2c++` train jointly with their own VAE. The ablations
    `lld-pN` (latent state N) and `lld-qN` (latent action N) each train their own
    autoencoders, then their dynamics, as `lld` does in two runs. The models beyond the paper
    (`BEYOND`: `centreline`) train with their own family's settings."""
    from ropedyn.config import for_model, get_preset
    from ropedyn.distributed.jobs import TrainJob

    runs = Path(runs)
    base = get_preset(scale.preset)
    budget = {f"train.epochs_{stage}": n for stage, n in scale.epochs.items()}
    common = {**budget, "train.seed": scale.seed, "train.progress": False}
    if scale.augment_world is not None:
        common["train.augment_world"] = scale.augment_world
    p, q = base.model_config.latent_state, base.model_config.latent_action
    lr_dyn = base.train.lr_dynamics or base.train.lr

    def job(name: str, after: tuple[str, ...] = (), **overrides: Any) -> TrainJob:
        config = base.with_overrides({**common, **overrides})
        return TrainJob(name, config.to_dict(), str(data), str(runs / name), after)

    from_ae = {"train.init_autoencoder": str(runs / "ae"), "train.lr": lr_dyn}
    e2c = {"train.order": "joint", "train.window": 1}
    e2c.update({f"train.epochs_{s}": scale.e2c_epochs for s in ("autoencoder", "dynamics")})
    e2c["train.epochs_joint"] = scale.e2c_epochs
    jobs = [
        job("ae", **{"train.epochs_dynamics": 0}),
        job("lld", ("ae",), **from_ae),
        job("global", ("ae",), model="global", **from_ae),
        job("lld-noact", ("ae",), model="lld-noact", **from_ae),
        job("lld-joint", **{"train.order": "joint"}),
        job("e2c", model="e2c", **e2c),
        job("e2c++", model="e2c++", **e2c),
    ]
    jobs += [
        job(f"lld-p{n}", **{"model_config.latent_state": n}) for n in scale.state_sizes if n != p
    ]
    jobs += [
        job(f"lld-q{n}", **{"model_config.latent_action": n}) for n in scale.action_sizes if n != q
    ]
    # beyond the paper: each with its family's settings and the scale's budget and seed; the
    # scale's rigid copies are the image models' (the family presets decide their own)
    beyond = {k: v for k, v in common.items() if k != "train.augment_world"}
    for name in BEYOND:
        config = for_model(base, name).with_overrides(beyond)
        jobs.append(TrainJob(name, config.to_dict(), str(data), str(runs / name)))
    return jobs


class Stages:
    """DIR/stages.json: per stage its wall seconds over all calls and whether it is done.

    A running stage's time is written at each `progress()` too (the train stage calls it as each
    job starts or ends), so a call that is killed loses only the time since the last one."""

    def __init__(self, path: Path, log: Callable[[str], None], record: bool = True) -> None:
        self.path, self.log, self.record = path, log, record
        self.data: dict[str, Any] = json.loads(path.read_text()) if path.is_file() else {}
        self._clock = 0.0
        self._before = 0.0  # the running stage's seconds from earlier calls
        self._running: str | None = None

    def start(self, index: int, name: str, what: str) -> None:
        self.log(f"[{index}/5] {name}: {what}")
        self._clock = time.perf_counter()
        self._before = float(self.data.get(name, {}).get("seconds", 0.0))
        self._running = name

    def progress(self) -> None:
        """Write the running stage's seconds so far."""
        if self._running is None:
            return
        entry = self.data.setdefault(self._running, {"seconds": 0.0})
        entry["seconds"] = self._before + time.perf_counter() - self._clock
        if self.record:
            write_json_atomic(self.path, self.data)

    def finish(self, name: str) -> None:
        self.data.setdefault(name, {"seconds": 0.0})["done"] = True
        self.progress()
        self._running = None
        self.log(f"      {name}: done ({self.data[name]['seconds']:.0f} s over all calls)")


def run_reproduce(
    scale: Scale,
    out: str | Path,
    workers: int = 2,
    ray_address: str | None = None,
    log: Callable[[str], None] = print,
    partial: bool = False,
    threads: int | str = DEFAULT_THREADS,
) -> dict[str, Any]:
    """Run (or resume) every stage into `out`; returns results.json's tree.

    workers: simulation processes and training jobs at a time; ray_address: train (and
    simulate) on a Ray cluster instead ('local' starts one here). partial: train nothing;
    evaluate, plan and report the runs that have finished so far (while another call may be
    training the rest in the same folder; stages.json is left to that call). threads: torch
    CPU threads of this process, which evaluates and plans (0: torch's default; each training
    job has the one thread of its config)."""
    from ropedyn.threads import torch_threads

    with torch_threads(threads):
        return _reproduce(scale, out, workers, ray_address, log, partial)


def _reproduce(
    scale: Scale,
    out: str | Path,
    workers: int,
    ray_address: str | None,
    log: Callable[[str], None],
    partial: bool,
) -> dict[str, Any]:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    _check_same_scale(out, scale)
    if partial:  # beside a full call that may be training the rest: no lock of the folder
        return _stages(scale, out, workers, None, log, partial=True)
    with contextlib.ExitStack() as stack:
        stack.enter_context(exclusive_lock(out / LOCK_NAME, f"reproduction folder {out}"))
        if ray_address is not None:  # one connection for every stage (each would reuse it)
            from ropedyn.distributed.ray_cluster import connect

            stack.enter_context(connect(ray_address, num_cpus=workers))
        return _stages(scale, out, workers, ray_address, log)


def finished_runs(runs: Path, names: list[str]) -> list[str]:
    """The names whose RUNS/NAME/checkpoints/last.pt says every stage is done."""
    from ropedyn.training.checkpoint import CheckpointError, load_checkpoint

    done = []
    for name in names:
        last = runs / name / "checkpoints" / "last.pt"
        try:
            if last.is_file() and load_checkpoint(last).get("stage") == "done":
                done.append(name)
        except (CheckpointError, OSError):  # being written by a running job: not finished
            continue
    return done


def _partial_training(jobs: list, runs: Path, log) -> tuple[dict, list[str]]:
    """jobs.json's entries of the finished runs, and those runs' names (nothing is trained)."""
    from dataclasses import asdict

    from ropedyn.distributed.jobs import JobResult
    from ropedyn.training.metrics import epoch_summary

    done = finished_runs(runs, [j.name for j in jobs])
    log(f"      partial: {len(done)} of {len(jobs)} runs finished ({', '.join(done) or 'none'})")
    trained = {}
    for name in done:
        epochs, seconds, stages = epoch_summary(runs / name)
        trained[name] = asdict(JobResult(name, str(runs / name), epochs, 0, seconds, 0.0, stages))
    return trained, done


def _stages(
    scale: Scale, out: Path, workers: int, ray_address: str | None, log, partial: bool = False
) -> dict:
    from ropedyn.distributed.jobs import run_jobs
    from ropedyn.pipelines import reproduce_report

    stages = Stages(out / "stages.json", log, record=not partial)
    train_h5, test_h5 = out / "data" / "train.h5", out / "data" / "test.h5"

    stages.start(1, "simulate", f"{scale.transitions} + {scale.test_transitions} transitions")
    for path, n, seed in (
        (train_h5, scale.transitions, scale.seed),
        (test_h5, scale.test_transitions, scale.held_out_seed),
    ):
        _simulate(path, n, seed, workers, ray_address, log, scale.sim_config())
    stages.finish("simulate")

    jobs = training_jobs(scale, train_h5, out / "runs")
    if partial:
        stages.start(2, "train", "partial report: nothing is trained")
        trained, done = _partial_training(jobs, out / "runs", log)
    else:
        stages.start(2, "train", f"{len(jobs)} runs, {workers} at a time -> {out / 'runs'}")

        def job_log(message: str) -> None:
            log(f"      {message}")
            stages.progress()  # a killed call keeps the training time up to its last job event

        results = run_jobs(jobs, workers, ray_address, log=job_log)
        trained = {j.name: asdict(results[j.name]) for j in jobs}
        write_json_atomic(out / "runs" / "jobs.json", trained)
        done = list(trained)
    stages.finish("train")

    names = [j.name for j in jobs if j.name != "ae" and j.name in done]
    if not names:
        raise ValueError(f"no run in {out / 'runs'} has finished yet: nothing to report")
    stages.start(3, "evaluate", f"{len(names)} runs beside copy, image and latent mode")
    evaluation = {
        mode: _evaluate(scale, out / "evaluate" / mode, test_h5, out / "runs", names, mode, log)
        for mode in ("image", "latent")
    }
    stages.finish("evaluate")

    ks = " and ".join(map(str, scale.goal_steps))
    stages.start(4, "plan", f"one-step goals for every run, goals {ks} away for the compared")
    refs, planned = _plan(scale, out / "plan", test_h5, out / "runs", names, log)
    stages.finish("plan")

    stages.start(5, "report", f"{out / 'report.md'}")
    with ResultSet(out, "reproduce", REPORT_LOCK) as report:  # the report's files as one set
        tree = reproduce_report.write(
            report.staging,
            scale,
            evaluation,
            {"baselines": refs, "runs": planned},
            trained,
            stages.data,
            missing=[j.name for j in jobs if j.name not in done],
        )
    stages.finish("report")
    return tree


def _check_same_scale(out: Path, scale: Scale) -> None:
    """DIR/scale.json: a folder holds one scale; another is an error naming both."""
    path = out / "scale.json"
    mine = json.loads(json.dumps(asdict(scale)))  # tuples as lists, as read back
    if path.is_file():
        found = json.loads(path.read_text())
        # a folder written before a field existed holds that field's default
        for f in fields(Scale):
            if f.name in found:
                continue
            if f.default is not MISSING:
                found[f.name] = f.default
            elif f.default_factory is not MISSING:
                found[f.name] = f.default_factory()
        if found != mine:
            raise ValueError(
                f"{out} holds a reproduction at scale {found.get('name')!r} with other settings; "
                f"use another folder for scale {scale.name!r}"
            )
        return
    write_json_atomic(path, mine)


def _simulate(path: Path, n: int, seed: int, workers: int, ray_address, log, config) -> None:
    from ropedyn.sim.collect import collect, kept_file_problem

    if path.is_file():
        problem = kept_file_problem(path, n, seed, config)
        if problem:
            raise ValueError(f"{problem}; move it away to simulate it again")
        log(f"      {path}: simulated before, kept")
        return
    log(f"      {path}: {n} transitions, seed {seed}")
    kwargs = {} if ray_address is None else {"ray_address": ray_address}
    collect(path, n, seed, workers, config=config, progress=True, **kwargs)


def _evaluate(scale: Scale, out: Path, data_path: Path, runs: Path, names, mode, log) -> dict:
    from ropedyn.evaluation.protocol import (
        EvaluationSettings,
        evaluate_run_folders,
        fresh_metrics,
    )

    run_dirs = {name: runs / name for name in names}
    settings = EvaluationSettings(10, "all", mode, max_windows=scale.max_windows)
    metrics = fresh_metrics(out, run_dirs, data_path, settings)
    if metrics is not None:
        log(f"      {mode}: evaluated before, kept")
        return metrics
    log(f"      {mode}: evaluating {len(names)} runs -> {out}")
    return evaluate_run_folders(run_dirs, data_path, out, settings)


def _plan(scale: Scale, out: Path, data_path: Path, runs: Path, names, log):
    from ropedyn.data.format import load_dataset
    from ropedyn.pipelines.planning import plan_each
    from ropedyn.planning.protocol import PlanStudy

    study = PlanStudy(
        trials=scale.plan_trials,
        split="all",
        seed=scale.seed,
        goal_trials=scale.goal_trials,
        goal_steps=scale.goal_steps,
        max_actions=scale.max_actions,
        cem=scale.cem_config(),
        **({} if scale.random_draws is None else {"random_draws": scale.random_draws}),
    )
    goals = (*COMPARED, *BEYOND)
    candidates = {name: (str(runs / name), {"goals": name in goals}) for name in names}
    stale = [
        name
        for name in names
        if (out / f"{name}.json").is_file()
        and (runs / name / "checkpoints" / "best.pt").stat().st_mtime
        > (out / f"{name}.json").stat().st_mtime
    ]
    for name in stale:  # retrained since it was planned
        (out / f"{name}.json").unlink()
    refs, planned = plan_each(
        study, load_dataset(data_path), data_path, candidates, out, log=lambda m: log(f"      {m}")
    )
    return refs, planned
