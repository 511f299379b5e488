"""A graph of training jobs run one after another, in local processes, or as Ray tasks.

    jobs = [TrainJob("ae", config_a, "train.h5", "runs/ae"),
            TrainJob("lld", config_b, "train.h5", "runs/lld", after=("ae",))]
    results = run_jobs(jobs, workers=2)             # two local processes
    results = run_jobs(jobs, ray_address="auto")    # tasks on a Ray cluster

Each job is `ropedyn.training.train` on its own run folder, so it resumes an interrupted run
and keeps a finished one: rerunning a graph redoes nothing that is done. A job starts once
the jobs it comes `after` have finished (a dynamics model after the autoencoder it starts
from). A failed job does not stop the others; the jobs that needed it are not started, and
`JobsFailed` lists both once everything else is done. Every process trains with the run's own
`train.num_threads`; 'auto' there becomes the cores split between the jobs that run side by
side (two processes with two threads each on two cores fall off a cliff, docs/reliability.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ropedyn.errors import CommandError
from ropedyn.threads import AUTO, auto_threads


@dataclass(frozen=True)
class TrainJob:
    """One `train` call: a RunConfig as a dict (`RunConfig.to_dict`), its data and run folder."""

    name: str
    config: dict[str, Any]
    data: str
    run_dir: str
    after: tuple[str, ...] = ()
    """Names of jobs that must finish first."""
    evaluate_on: str = ""
    """A held-out data file: after training, evaluate the run's ten-step prediction beside
    `copy` on every window of it, into RUN/evaluate/ (kept while newer than best.pt)."""


@dataclass
class JobResult:
    name: str
    run_dir: str
    epochs: int
    """Epochs of the run in all (this call's and earlier calls')."""
    epochs_now: int
    """Epochs trained by this call; 0 for a run that was finished before."""
    train_seconds: float
    """Sum of the run's epoch times (metrics.csv), all calls together."""
    wall_seconds: float
    """Wall time of this call's job, start-up included."""
    stages: dict[str, int] = field(default_factory=dict)
    """Epochs per stage."""
    evaluation: dict[str, Any] | None = None
    """With `evaluate_on`: per-step IoU and Chamfer means of the run and of `copy`."""


class JobsFailed(CommandError):
    """Some jobs failed (and the jobs after them were not started); the rest finished. A
    CommandError, so that the command line reports it in one line; a rerun retries them."""

    def __init__(self, failed: dict[str, str], skipped: list[str], results: dict) -> None:
        self.failed, self.skipped, self.results = failed, skipped, results
        lines = [f"{name}: {why}" for name, why in failed.items()]
        if skipped:
            lines.append(f"not started, as they come after a failed job: {', '.join(skipped)}")
        super().__init__(f"{len(failed)} training job(s) failed; " + "; ".join(lines))


def run_train_job(job: TrainJob) -> JobResult:
    """Train (or resume, or keep) one job's run; the same call in every backend."""
    from ropedyn.config import RunConfig
    from ropedyn.evaluation.calibration import calibrate_after_training
    from ropedyn.training.metrics import epoch_summary
    from ropedyn.training.run import resolve_device, train

    start = time.perf_counter()
    run_dir = Path(job.run_dir)
    before, _, _ = epoch_summary(run_dir)
    config = RunConfig.from_dict(job.config)
    train(config, job.data, run_dir)
    # as `ropedyn train` does: the run's mask threshold, from its file's validation split
    calibrate_after_training(run_dir, job.data, resolve_device(config.train.device))
    evaluation = _evaluate(job.name, run_dir, job.evaluate_on) if job.evaluate_on else None
    epochs, seconds, stages = epoch_summary(run_dir)
    wall = time.perf_counter() - start
    return JobResult(
        job.name, job.run_dir, epochs, epochs - before, seconds, wall, stages, evaluation
    )


def _evaluate(name: str, run_dir: Path, data_path: str) -> dict[str, Any]:
    """RUN/evaluate/ (kept while newer than best.pt) and its headline: per-step IoU and
    Chamfer means of the run and of `copy`."""
    from ropedyn.evaluation.protocol import (
        EvaluationSettings,
        evaluate_run_folders,
        fresh_metrics,
    )

    out, run_dirs = run_dir / "evaluate", {name: run_dir}
    settings = EvaluationSettings(10, "all")
    metrics = fresh_metrics(out, run_dirs, data_path, settings)
    if metrics is None:  # none, cut, of another data file or settings: evaluated (again)
        metrics = evaluate_run_folders(run_dirs, data_path, out, settings)
    entries = {name: metrics["runs"][name], "copy": metrics["baselines"]["copy"]}
    return {
        who: {"iou": e["iou"]["mean"], "chamfer_px": e["chamfer_px"]["mean"]}
        for who, e in entries.items()
    }


def check_graph(jobs: list[TrainJob]) -> None:
    """ValueError for a repeated name, two jobs on one run folder, an unknown `after` or a
    cycle, before anything runs."""
    names = [j.name for j in jobs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"job name {twice[0]!r} is used more than once")
    folders = [str(Path(j.run_dir).resolve()) for j in jobs]
    shared = sorted({f for f in folders if folders.count(f) > 1})
    if shared:
        raise ValueError(f"two jobs train in the same run folder {shared[0]}")
    for job in jobs:
        unknown = [a for a in job.after if a not in names]
        if unknown:
            raise ValueError(f"job {job.name!r} comes after {unknown[0]!r}, which is no job")
    done: set[str] = set()
    left = list(jobs)
    while left:
        ready = [j for j in left if set(j.after) <= done]
        if not ready:
            raise ValueError(f"the jobs {', '.join(j.name for j in left)} wait on each other")
        done |= {j.name for j in ready}
        left = [j for j in left if j.name not in done]


def run_jobs(
    jobs: list[TrainJob],
    workers: int = 1,
    ray_address: str | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, JobResult]:
    """Run every job once the jobs it comes after are done; returns name -> JobResult.

    workers: parallel jobs (1: one after another in this process; more: that many local
    processes, or Ray tasks of one CPU each at most that many in flight). ray_address: run
    on Ray ('local' starts a local cluster of `workers` CPUs). Raises JobsFailed when a job
    failed, after every job that could run has run."""
    check_graph(jobs)
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    jobs = [_threads_shared(job, workers) for job in jobs]
    if ray_address is not None:
        from ropedyn.distributed.ray_cluster import connect

        with connect(ray_address, num_cpus=workers):
            return _schedule(jobs, _RayPool(workers), log)
    if workers == 1:
        return _schedule(jobs, _InlinePool(), log)
    return _schedule(jobs, _ProcessPool(workers), log)


def _threads_shared(job: TrainJob, workers: int) -> TrainJob:
    """The job with 'auto' threads made a count: the free cores split between `workers` jobs."""
    train = job.config.get("train", {})
    if train.get("num_threads") != AUTO:
        return job
    count, _ = auto_threads(share=workers)
    return replace(job, config={**job.config, "train": {**train, "num_threads": count}})


class _InlinePool:
    """One job at a time in this process (errors are caught like a worker's)."""

    slots = 1

    def __init__(self) -> None:
        self._done: list[tuple[str, Any, BaseException | None]] = []

    def submit(self, job: TrainJob) -> None:
        try:
            self._done.append((job.name, run_train_job(job), None))
        except Exception as err:  # reported with the job's name; the others go on
            self._done.append((job.name, None, err))

    def wait(self) -> list[tuple[str, Any, BaseException | None]]:
        done, self._done = self._done, []
        return done

    def close(self) -> None:
        pass


class _ProcessPool:
    """Jobs in `workers` spawned processes (torch and MuJoCo are not fork-safe)."""

    def __init__(self, workers: int) -> None:
        from concurrent.futures import ProcessPoolExecutor
        from multiprocessing import get_context

        self.slots = workers
        self._pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"))
        self._running: dict[Any, str] = {}

    def submit(self, job: TrainJob) -> None:
        self._running[self._pool.submit(run_train_job, job)] = job.name

    def wait(self) -> list[tuple[str, Any, BaseException | None]]:
        from concurrent.futures import FIRST_COMPLETED, wait

        finished, _ = wait(list(self._running), return_when=FIRST_COMPLETED)
        out = []
        for future in finished:
            name = self._running.pop(future)
            err = future.exception()
            out.append((name, None if err else future.result(), err))
        return out

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class _RayPool:
    """Jobs as Ray tasks of one CPU each; a task whose worker dies is retried by Ray."""

    def __init__(self, workers: int) -> None:
        import ray

        self.slots = workers
        self._ray = ray
        self._remote = ray.remote(num_cpus=1, max_retries=2)(run_train_job)
        self._running: dict[Any, str] = {}

    def submit(self, job: TrainJob) -> None:
        self._running[self._remote.remote(job)] = job.name

    def wait(self) -> list[tuple[str, Any, BaseException | None]]:
        ready, _ = self._ray.wait(list(self._running), num_returns=1)
        out = []
        for ref in ready:
            name = self._running.pop(ref)
            try:
                out.append((name, self._ray.get(ref), None))
            except Exception as err:  # RayTaskError wraps the job's own exception
                out.append((name, None, getattr(err, "cause", None) or err))
        return out

    def close(self) -> None:
        pass


def _schedule(jobs: list[TrainJob], pool: Any, log: Callable[[str], None]) -> dict:
    results: dict[str, JobResult] = {}
    failed: dict[str, str] = {}
    waiting = list(jobs)
    running: set[str] = set()
    total = len(jobs)
    try:
        while waiting or running:
            stuck = _blocked(failed, jobs)  # never startable: after a failed job
            waiting = [j for j in waiting if j.name not in stuck]
            ready = [j for j in waiting if set(j.after) <= set(results)]
            while ready and len(running) < pool.slots:
                job = ready.pop(0)
                waiting.remove(job)
                running.add(job.name)
                log(f"train {job.name}: started -> {job.run_dir}")
                pool.submit(job)
            if not running:
                break
            for name, result, err in pool.wait():
                running.discard(name)
                if err is not None:
                    failed[name] = f"{type(err).__name__}: {err}"
                    log(f"train {name}: FAILED ({failed[name]})")
                    continue
                results[name] = result
                what = (
                    "finished before, kept"
                    if result.epochs_now == 0
                    else f"{result.epochs_now} epochs in {result.wall_seconds:.0f} s"
                )
                log(f"train {name}: {what} [{len(results)}/{total} done]")
    finally:
        pool.close()
    if failed:
        skipped = [j.name for j in jobs if j.name not in results and j.name not in failed]
        raise JobsFailed(failed, skipped, results)
    return results


def _blocked(failed: dict[str, str], jobs: list[TrainJob]) -> set[str]:
    """Every job that comes, directly or not, after a failed one."""
    out: set[str] = set()
    grew = True
    while grew:
        grew = False
        for job in jobs:
            if job.name not in out and set(job.after) & (set(failed) | out):
                out.add(job.name)
                grew = True
    return out
