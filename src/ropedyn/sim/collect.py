"""Collect simulated episodes in parallel into one HDF5 dataset, resumably.

Episode e is simulated from the generator seeded by (seed, e), so the file depends on the seed
alone, not on the number of worker processes. Each finished episode is written at once to its
own shard in `FILE.h5.parts/` (to a temporary name, then renamed, so a shard is either complete
or absent). An interrupted run therefore loses at most the episodes in flight; rerunning the same
command reuses the shards. The final file is assembled from the shards and written atomically,
so a reader never sees a half-written dataset; the shards are removed afterwards.

Episodes come from one of two backends behind the same loop (`_run_episodes`): a local process
pool (`_PoolSource`, the default) or Ray tasks (`_RaySource`, `ray_address=`), local or on a
cluster. With Ray the workers return the episode's arrays and the driver writes the shard, so the
shards, and with them resuming, live on the driver's disk and remote nodes need no shared
filesystem. The episodes depend on (seed, index) only, so both give the same file.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from tqdm import tqdm

from ropedyn.atomic import read_npz, remove_stale_temps, write_npz_atomic, write_text_atomic
from ropedyn.lock import exclusive_lock
from ropedyn.sim.config import SimConfig
from ropedyn.sim.episodes import Episode, simulate_episode

if TYPE_CHECKING:
    from ropedyn.sim.rope import RopeSim

SHARD_FORMAT = "ropedyn-episode-shards"
# Bumped whenever a change to the simulator changes the episodes a seed produces, so that shards
# of an older simulator are never mixed with new ones when a collection resumes.
SIM_DATA_VERSION = 3

_WORKER_SIM = None  # one RopeSim per worker process, built once
_RAY_SIM: tuple[str, RopeSim] | None = None  # (config key, RopeSim) of a Ray worker process
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def shard_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _shard_path(parts: Path, index: int) -> Path:
    return parts / f"episode_{index:06d}.npz"


def _read_shard(path: Path) -> Episode | None:
    """A finished shard, or None when it is missing or unreadable (it is then simulated again)."""
    arrays = read_npz(path)
    try:
        return None if arrays is None else Episode.from_arrays(arrays)
    except KeyError:  # an array missing
        return None


def _init_worker(config: dict, parent: int) -> None:
    global _WORKER_SIM
    from ropedyn.sim.rope import RopeSim

    # Ctrl-C reaches the whole process group; the parent alone turns it into its message and
    # stops the pool, which terminates the workers (SIGTERM).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    _stop_with_parent(parent)
    _WORKER_SIM = RopeSim(SimConfig.from_dict(config))


def _exit_on_sigterm(signum: int, frame: object) -> None:
    """SIGTERM as SystemExit, so a shard being written removes its temporary file."""
    raise SystemExit(128 + signum)


def _stop_with_parent(parent: int) -> None:
    """SIGTERM this worker when the process `parent` dies (killed, even by SIGKILL).

    Linux: the kernel sends it (prctl PR_SET_PDEATHSIG); elsewhere a thread watches for the
    worker being handed to another parent. Either way a worker never simulates on alone."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) == 0
    except (AttributeError, OSError, TypeError):  # no prctl: not Linux
        armed = False
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if os.getppid() != parent:  # the parent died before the signal was armed
        os.kill(os.getpid(), signal.SIGTERM)


def _watch_parent(parent: int, interval_s: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(interval_s)
    os.kill(os.getpid(), signal.SIGTERM)


def _episode_job(job: tuple[int, int, str]) -> int:
    seed, index, parts = job
    episode = simulate_episode(_WORKER_SIM, seed, index)
    write_npz_atomic(_shard_path(Path(parts), index), episode.to_arrays())
    return episode.n_transitions


def _ray_sim(config: dict) -> RopeSim:
    """This Ray worker's RopeSim for `config`, built on its first task and kept, as
    `_init_worker` does for a pool worker (Ray reuses a worker process for many tasks)."""
    global _RAY_SIM
    key = json.dumps(config, sort_keys=True)
    if _RAY_SIM is None or _RAY_SIM[0] != key:
        from ropedyn.sim.rope import RopeSim

        _RAY_SIM = (key, RopeSim(SimConfig.from_dict(config)))
    return _RAY_SIM[1]


def _versions() -> dict:
    """What must agree between the driver and every worker for the episodes to be the same."""
    return {"sim_data_version": SIM_DATA_VERSION, "mujoco": _mujoco_version()}


def _ray_episode(
    config: dict, seed: int, index: int, hook: Callable[[int], None] | None
) -> tuple[dict[str, np.ndarray], dict]:
    """A Ray task: episode `index` as arrays, with the worker's versions (`_versions`).

    The arrays go back to the driver rather than into a shard on the worker's disk: the
    driver's shards are what a rerun resumes from, and a remote node may not share its disk.
    `hook(index)` runs first; tests use it to kill the worker (`collect`'s `task_hook`)."""
    if hook is not None:
        hook(index)
    return simulate_episode(_ray_sim(config), seed, index).to_arrays(), _versions()


class EpisodeFailed(RuntimeError):
    """An episode task failed on every attempt (Ray); the finished shards are kept."""


class _EpisodeSource(Protocol):
    """Where `_run_episodes` gets episodes from: a process pool or Ray tasks.

    `slots` episodes are kept in flight; `submit(index)` starts episode `index`;
    `result(index)` waits for it, makes sure its shard is written and returns its number of
    transitions. Episodes submitted but never asked for are dropped when the source closes."""

    slots: int

    def submit(self, index: int) -> None: ...

    def result(self, index: int) -> int: ...


class _PoolSource:
    """Episodes from a local process pool; each worker writes its own shards."""

    def __init__(self, pool: Any, workers: int, seed: int, parts: Path) -> None:
        self.slots = 2 * workers
        self._pool, self._seed, self._parts = pool, seed, str(parts)
        self._pending: dict[int, Any] = {}

    def submit(self, index: int) -> None:
        job = (self._seed, index, self._parts)
        self._pending[index] = self._pool.apply_async(_episode_job, (job,))

    def result(self, index: int) -> int:
        return self._pending.pop(index).get()


class _RaySource:
    """Episodes as Ray tasks, retried by Ray when they fail; the driver writes the shards."""

    RETRIES = 3

    def __init__(
        self,
        ray: Any,
        seed: int,
        config: SimConfig,
        parts: Path,
        hook: Callable[[int], None] | None,
    ) -> None:
        from ropedyn.distributed.ray_cluster import cluster_cpus

        self._ray, self._seed, self._parts, self._hook = ray, seed, parts, hook
        # A killed worker (node lost, out of memory) is a system failure, retried by
        # max_retries; retry_exceptions retries an exception raised by the task as well.
        self._task = ray.remote(max_retries=self.RETRIES, retry_exceptions=True, num_cpus=1)(
            _ray_episode
        )
        self._config = ray.put(config.to_dict())
        self._versions = _versions()
        self.slots = 2 * cluster_cpus(ray)
        self._pending: dict[int, Any] = {}

    def submit(self, index: int) -> None:
        self._pending[index] = self._task.remote(self._config, self._seed, index, self._hook)

    def result(self, index: int) -> int:
        try:
            arrays, versions = self._ray.get(self._pending.pop(index))
        except self._ray.exceptions.RayError as err:
            cause = getattr(err, "cause", None) or err
            what = (str(cause).strip().splitlines() or [""])[-1]
            raise EpisodeFailed(
                f"episode {index} failed on the Ray cluster {1 + self.RETRIES} times "
                f"({type(cause).__name__}: {what}); rerun the same command to resume"
            ) from err
        if versions != self._versions:
            raise ValueError(
                f"a Ray worker simulates with {versions}, this machine with {self._versions}; "
                "install the same ropedyn and mujoco on every node of the cluster"
            )
        write_npz_atomic(_shard_path(self._parts, index), arrays)
        return len(arrays["masks"]) - 1

    def cancel(self) -> None:
        """Stop the episodes still in flight: their results would be dropped anyway."""
        for ref in self._pending.values():
            with contextlib.suppress(Exception):  # best effort: finished, or cluster gone
                self._ray.cancel(ref)
        self._pending.clear()


@contextlib.contextmanager
def _pool_source(workers: int, seed: int, config: SimConfig, parts: Path) -> Iterator[_PoolSource]:
    initargs = (config.to_dict(), os.getpid())
    ctx = get_context("spawn")
    with ctx.Pool(workers, initializer=_init_worker, initargs=initargs) as pool:
        # Episodes still in flight at the end are cut off when the pool closes; their shards
        # are written atomically, so at worst a finished, unused shard is left behind with the
        # others (and then deleted).
        yield _PoolSource(pool, workers, seed, parts)


@contextlib.contextmanager
def _ray_source(
    address: str,
    workers: int,
    seed: int,
    config: SimConfig,
    parts: Path,
    hook: Callable[[int], None] | None,
) -> Iterator[_RaySource]:
    from ropedyn.distributed.ray_cluster import connect

    with connect(address, num_cpus=workers) as ray:
        source = _RaySource(ray, seed, config, parts, hook)
        try:
            yield source
        finally:
            source.cancel()


def _progress_bar(done: int, transitions: int, progress: bool) -> tqdm:
    return tqdm(
        total=transitions,
        initial=min(done, transitions),
        unit="transition",
        desc="simulate",
        disable=not progress,
        file=sys.stderr,
    )


def _run_episodes(
    source: _EpisodeSource, counts: list[int], transitions: int, limit: int | None, bar: tqdm
) -> None:
    """Simulate episodes len(counts), len(counts) + 1, ... until `transitions` are collected
    (or `limit` episodes exist), appending each one's transitions to `counts`.

    `source.slots` episodes are kept in flight and results are taken in index order, so a slow
    episode never idles the other workers, and the episodes used are the same whatever the
    backend and the number of workers."""
    submitted = len(counts)
    while sum(counts) < transitions and (limit is None or len(counts) < limit):
        while submitted - len(counts) < source.slots and (limit is None or submitted < limit):
            source.submit(submitted)
            submitted += 1
        n = source.result(len(counts))
        counts.append(n)
        bar.update(min(n, transitions - bar.n))


def _check_meta(parts: Path, meta: dict) -> None:
    meta_path = parts / "meta.json"
    if meta_path.exists():
        try:
            found = json.loads(meta_path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(
                f"{meta_path} is corrupt ({err}); delete {parts} to start over"
            ) from err
        if found != meta:
            raise ValueError(
                f"{parts} holds episodes of another simulation (different seed or settings); "
                "delete it or choose another output file"
            )
    else:
        parts.mkdir(parents=True, exist_ok=True)
        write_text_atomic(meta_path, json.dumps(meta, sort_keys=True))


def collect(
    out: str | Path,
    transitions: int,
    seed: int = 0,
    workers: int = 1,
    config: SimConfig | None = None,
    progress: bool = True,
    max_episodes: int | None = None,
    ray_address: str | None = None,
    *,
    task_hook: Callable[[int], None] | None = None,
) -> Path:
    """Simulate until `transitions` transitions are collected; write the dataset to `out`.

    `max_episodes` stops early after that many new episodes (used to test interruption);
    the shards stay and a later call resumes.

    `ray_address` None: a local pool of `workers` processes. Otherwise episodes are Ray tasks:
    "local" starts a cluster of `workers` CPUs on this machine for this call; "auto",
    "HOST:PORT" or "ray://HOST:10001" uses that cluster, with 2 x its CPUs episodes in
    flight (see `ropedyn.distributed.ray_cluster.connect`, also for a process already
    connected to Ray). The file is the same either way.

    `task_hook` (Ray only, for fault-injection tests): called in the worker with the episode's
    index before it is simulated, on every attempt.
    """
    from ropedyn.data.format import RopeData, save_dataset
    from ropedyn.sim.camera import Camera

    out = Path(out)
    if out.is_dir():  # checked now, not after the simulation
        raise ValueError(f"{out} is a folder; the dataset is written to a file")
    if transitions < 1:
        raise ValueError(f"transitions must be >= 1, got {transitions}")
    if ray_address in (None, "local"):  # processes on this machine: bounded by its cores
        from ropedyn.threads import check_workers

        check_workers(workers)
    elif workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if task_hook is not None and ray_address is None:
        raise ValueError("task_hook needs ray_address (it runs in Ray tasks)")
    config = config or SimConfig()
    out.parent.mkdir(parents=True, exist_ok=True)
    with exclusive_lock(lock_path(out), f"data file {out}"):  # one simulation per file
        parts = shard_dir(out)
        meta = {
            "format": SHARD_FORMAT,
            "code_version": SIM_DATA_VERSION,
            "seed": int(seed),
            "sim": config.to_dict(),
        }
        remove_stale_temps(out.parent, out.name)  # of processes killed while writing
        remove_stale_temps(parts)
        _check_meta(parts, meta)

        # Reuse finished shards in episode order; the first gap is where simulation resumes.
        counts: list[int] = []
        while sum(counts) < transitions:
            episode = _read_shard(_shard_path(parts, len(counts)))
            if episode is None:
                break
            counts.append(episode.n_transitions)

        if sum(counts) < transitions:
            limit = len(counts) + max_episodes if max_episodes is not None else None
            if ray_address is None:
                source = _pool_source(workers, seed, config, parts)
            else:
                source = _ray_source(ray_address, workers, seed, config, parts, task_hook)
            with source as started:  # before the bar: a cluster out of reach is an error alone
                bar = _progress_bar(sum(counts), transitions, progress)
                _run_episodes(started, counts, transitions, limit, bar)
        else:
            bar = _progress_bar(sum(counts), transitions, progress)
        bar.close()
        if sum(counts) < transitions:
            return out  # interrupted on purpose (max_episodes); resume later

        episodes, total = [], 0
        for index, _ in enumerate(counts):
            episode = _read_shard(_shard_path(parts, index))
            if episode is None:
                raise RuntimeError(f"shard {index} disappeared from {parts} while collecting")
            if total + episode.n_transitions > transitions:
                episode = episode.truncated(transitions - total)
            episodes.append(episode)
            total += episode.n_transitions

        starts = np.cumsum([0] + [len(e.masks) for e in episodes[:-1]]).astype(np.int64)
        data = RopeData(
            masks=np.concatenate([e.masks for e in episodes]),
            actions=np.concatenate([e.actions for e in episodes]),
            valid=np.concatenate([e.valid for e in episodes]),
            episode_starts=starts,
            centrelines=np.concatenate([e.centrelines for e in episodes]),
            sim_states=np.concatenate([e.sim_states for e in episodes]),
            source="simulation",
            seed=int(seed),
            settings={
                "sim": config.to_dict(),
                "transitions": int(transitions),
                "sim_data_version": SIM_DATA_VERSION,
                "mujoco": _mujoco_version(),
            },
            camera=Camera.from_config(config).to_dict(),
        )
        save_dataset(out, data)
        shutil.rmtree(parts, ignore_errors=True)
        return out


def kept_file_problem(path: Path, transitions: int, seed: int, config: SimConfig) -> str | None:
    """Why the data file at `path` is not what `collect(path, transitions, seed, config=config)`
    would write (another seed, size, simulator settings or simulation code), or None. Pipelines
    that keep a simulated file between calls (the demo, the reproduction) ask this first."""
    import dataclasses

    from ropedyn.data.format import read_attrs

    try:
        attrs = read_attrs(path)
    except (OSError, ValueError) as err:
        return f"{path} exists but cannot be read ({err})"
    stored = attrs["settings"]
    if attrs["seed"] != seed:
        return f"{path} was simulated with seed {attrs['seed']}, not {seed}"
    if stored.get("transitions") != transitions:
        return f"{path} holds a run of {stored.get('transitions')} transitions, not {transitions}"
    if stored.get("sim_data_version") != SIM_DATA_VERSION:
        return (
            f"{path} was simulated by other simulation code (data version "
            f"{stored.get('sim_data_version')}, this code's {SIM_DATA_VERSION})"
        )
    wanted = dataclasses.asdict(config)
    have = {**dataclasses.asdict(SimConfig()), **stored.get("sim", {})}
    differ = sorted(k for k in wanted if have.get(k) != wanted[k])
    if differ:
        return f"{path} was simulated with other simulator settings ({', '.join(differ)})"
    return None


def lock_path(out: Path) -> Path:
    """The lock a simulation into `out` holds: `.NAME.lock` beside the file (the shard folder
    is removed once the file is written)."""
    return out.with_name(f".{out.name}.lock")


def _mujoco_version() -> str:
    import mujoco

    return mujoco.__version__
