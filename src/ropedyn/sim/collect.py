"""Collect simulated episodes in parallel into one HDF5 dataset, resumably.

Episode e is simulated from the generator seeded by (seed, e), so the file depends on the seed
alone, not on the number of worker processes. Each finished episode is written at once to its
own shard in `FILE.h5.parts/` (to a temporary name, then renamed, so a shard is either complete
or absent). An interrupted run therefore loses at most the episodes in flight; rerunning the same
command reuses the shards. The final file is assembled from the shards and written atomically,
so a reader never sees a half-written dataset; the shards are removed afterwards.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import sys
import threading
import time
import zipfile
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ropedyn.atomic import atomic_path, remove_stale_temps, write_text_atomic
from ropedyn.sim.config import SimConfig
from ropedyn.sim.episodes import Episode, simulate_episode

SHARD_FORMAT = "ropedyn-episode-shards"
# Bumped whenever a change to the simulator changes the episodes a seed produces, so that shards
# of an older simulator are never mixed with new ones when a collection resumes.
SIM_DATA_VERSION = 3

_WORKER_SIM = None  # one RopeSim per worker process, built once
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def shard_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _shard_path(parts: Path, index: int) -> Path:
    return parts / f"episode_{index:06d}.npz"


def _write_atomic_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())


def _read_shard(path: Path) -> Episode | None:
    """A finished shard, or None when it is missing or unreadable (it is then simulated again)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return Episode.from_arrays(z)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # truncated -> BadZipFile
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
    _write_atomic_npz(_shard_path(Path(parts), index), episode.to_arrays())
    return episode.n_transitions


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
) -> Path:
    """Simulate until `transitions` transitions are collected; write the dataset to `out`.

    `max_episodes` stops early after that many new episodes (used to test interruption);
    the shards stay and a later call resumes.
    """
    from ropedyn.data.format import RopeData, save_dataset
    from ropedyn.sim.camera import Camera

    out = Path(out)
    if out.is_dir():  # checked now, not after the simulation
        raise ValueError(f"{out} is a folder; the dataset is written to a file")
    if transitions < 1:
        raise ValueError(f"transitions must be >= 1, got {transitions}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    config = config or SimConfig()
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

    bar = tqdm(
        total=transitions,
        initial=min(sum(counts), transitions),
        unit="transition",
        desc="simulate",
        disable=not progress,
        file=sys.stderr,
    )
    if sum(counts) < transitions:
        ctx = get_context("spawn")
        limit = len(counts) + max_episodes if max_episodes is not None else None
        initargs = (config.to_dict(), os.getpid())
        with ctx.Pool(workers, initializer=_init_worker, initargs=initargs) as pool:
            # Keep 2 x workers episodes in flight and take results in index order, so a slow
            # episode never idles the other workers. Episodes still in flight at the end are
            # cut off when the pool closes; their shards are written atomically, so at worst
            # a finished, unused shard is left behind with the others (and then deleted).
            pending: dict[int, object] = {}
            submit = len(counts)
            while sum(counts) < transitions and (limit is None or len(counts) < limit):
                while len(pending) < 2 * workers and (limit is None or submit < limit):
                    pending[submit] = pool.apply_async(_episode_job, ((seed, submit, str(parts)),))
                    submit += 1
                n = pending.pop(len(counts)).get()
                counts.append(n)
                bar.update(min(n, transitions - bar.n))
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


def _mujoco_version() -> str:
    import mujoco

    return mujoco.__version__
