"""`ropedyn simulate`: collect episodes in parallel into one HDF5 dataset, resumably.

Episode e is simulated from the generator seeded by (seed, e), so the file depends on the seed
alone, not on the number of worker processes. Each finished episode is written at once to its
own shard in `FILE.h5.parts/` (to a temporary name, then renamed, so a shard is either complete
or absent). An interrupted run therefore loses at most the episodes in flight; rerunning the same
command reuses the shards. The final file is assembled from the shards and written atomically,
so a reader never sees a half-written dataset; the shards are removed afterwards.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import zipfile
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ropedyn.sim.config import SimConfig
from ropedyn.sim.episodes import Episode, simulate_episode

SHARD_FORMAT = "ropedyn-episode-shards"
# Bumped whenever a change to the simulator changes the episodes a seed produces, so that shards
# of an older simulator are never mixed with new ones when a collection resumes.
SIM_DATA_VERSION = 3

_WORKER_SIM = None  # one RopeSim per worker process, built once


def shard_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _shard_path(parts: Path, index: int) -> Path:
    return parts / f"episode_{index:06d}.npz"


def _write_atomic_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _read_shard(path: Path) -> Episode | None:
    """A finished shard, or None when it is missing or unreadable (it is then simulated again)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return Episode.from_arrays(z)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # truncated -> BadZipFile
        return None


def _init_worker(config: dict) -> None:
    global _WORKER_SIM
    from ropedyn.sim.rope import RopeSim

    _WORKER_SIM = RopeSim(SimConfig.from_dict(config))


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
                f"delete it or choose another --out"
            )
    else:
        parts.mkdir(parents=True, exist_ok=True)
        tmp = meta_path.with_name(".meta.json.tmp")
        tmp.write_text(json.dumps(meta, sort_keys=True))
        os.replace(tmp, meta_path)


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
    if transitions < 1:
        raise ValueError(f"--transitions must be >= 1, got {transitions}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    config = config or SimConfig()
    parts = shard_dir(out)
    meta = {
        "format": SHARD_FORMAT,
        "code_version": SIM_DATA_VERSION,
        "seed": int(seed),
        "sim": config.to_dict(),
    }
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
        with ctx.Pool(workers, initializer=_init_worker, initargs=(config.to_dict(),)) as pool:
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


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, type=Path, help="dataset file to write (.h5)")
    p.add_argument("--transitions", type=int, default=1000, help="transitions to collect")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--workers",
        type=int,
        default=max(1, min(os.cpu_count() or 1, 8)),
        help="simulation processes (default: the CPU count, at most 8)",
    )
    p.add_argument(
        "--max-episode-actions",
        type=int,
        default=None,
        help=f"actions per episode before a reset (default {SimConfig.max_episode_actions})",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    if out.exists() and not args.overwrite:
        raise ValueError(f"{out} already exists; pass --overwrite to replace it")
    overrides = {}
    if args.max_episode_actions is not None:
        overrides["max_episode_actions"] = args.max_episode_actions
    config = SimConfig(**overrides)
    collect(out, args.transitions, args.seed, args.workers, config, progress=not args.no_progress)
    print(f"wrote {out}")
    return 0
