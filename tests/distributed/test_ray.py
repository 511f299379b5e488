"""Work on a local two-CPU Ray cluster, started once here (a start takes seconds): `collect`
and `ropedyn simulate --ray`, and a sweep's training jobs as Ray tasks.

The collection's reference is an uninterrupted single-process run (the local pool with one
worker); every Ray run must give the same data and the same file bytes, also when a worker is
killed mid-task or the collection is interrupted and resumed.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from ropedyn.cli import main
from ropedyn.data.format import load_dataset
from ropedyn.distributed.ray_cluster import INSTALL_HINT, RayNotInstalled, connect, require_ray
from ropedyn.sim import SimConfig, collect
from ropedyn.sim.collect import EpisodeFailed, shard_dir

# four short episodes, the rope settling for at most 0.15 s after an action (default 1 s)
CONFIG = SimConfig(max_episode_actions=3, settle_max_time=0.15)
TRANSITIONS = 12
SEED = 3
ARRAYS = ("masks", "actions", "valid", "episode_starts", "centrelines", "sim_states")


def assert_same_file(path: Path, reference: Path) -> None:
    """The same arrays (dtype, shape, bytes) and attributes; and, as it happens, the same file."""
    a, b = load_dataset(path), load_dataset(reference)
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), f"{name} differs"
    assert (a.seed, a.source, a.settings, a.camera) == (b.seed, b.source, b.settings, b.camera)
    assert path.read_bytes() == reference.read_bytes()
    assert not shard_dir(path).exists()


@pytest.fixture(scope="module")
def cluster() -> Iterator[None]:
    """A local Ray cluster of two CPUs for the whole module; `collect` uses it as it is."""
    with connect(None, num_cpus=2):
        yield


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "sim.h5"
    return collect(out, TRANSITIONS, seed=SEED, workers=1, config=CONFIG, progress=False)


def ray_collect(out: Path, **kwargs) -> Path:
    return collect(
        out,
        TRANSITIONS,
        seed=SEED,
        workers=2,
        config=CONFIG,
        progress=False,
        ray_address="local",
        **kwargs,
    )


@pytest.mark.slow
def test_a_killed_worker_is_retried(cluster: None, reference: Path, tmp_path: Path) -> None:
    """Episode 1's first attempt kills its worker process outright; Ray runs it again."""
    killed, attempts = tmp_path / "killed", tmp_path / "attempts"

    def kill_once(index: int) -> None:  # runs in the worker (pickled by value: a local function)
        if index != 1:
            return
        with open(attempts, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        if not killed.exists():
            killed.write_text(f"{os.getpid()}\n")
            os._exit(1)  # as a crash or the OOM killer would: no exception, no cleanup

    assert_same_file(ray_collect(tmp_path / "killed.h5", task_hook=kill_once), reference)
    victim = killed.read_text().split()
    assert len(victim) == 1  # killed once
    tries = attempts.read_text().split()
    assert len(tries) == 2 and tries[0] == victim[0] != tries[1]  # then run on a new worker


def test_a_task_failing_every_time_stops_the_run(cluster: None, tmp_path: Path) -> None:
    def fail(index: int) -> None:
        if index == 0:
            raise RuntimeError("simulator exploded")

    out = tmp_path / "failed.h5"
    with pytest.raises(EpisodeFailed, match=r"episode 0 failed on the Ray cluster 4 times") as e:
        ray_collect(out, task_hook=fail)
    assert "simulator exploded" in str(e.value) and "\n" not in str(e.value)
    assert not out.exists()
    assert sorted(p.name for p in shard_dir(out).iterdir()) == ["meta.json"]


def test_ray_resumed_by_the_command_gives_the_single_process_file(
    cluster: None, reference: Path, tmp_path: Path, capsys
) -> None:
    """Stopped after two episodes, only their shards exist (nothing half-done from the tasks
    in flight); `ropedyn simulate --ray` then simulates the rest and gives the file of the
    uninterrupted single-process run, byte for byte."""
    assert load_dataset(reference).n_episodes >= 3  # several tasks, some of them in parallel
    out = tmp_path / "resumed.h5"
    ray_collect(out, max_episodes=2)
    assert not out.exists()
    names = ["episode_000000.npz", "episode_000001.npz", "meta.json"]
    assert sorted(p.name for p in shard_dir(out).iterdir()) == names
    args = ["simulate", "--out", str(out), "--transitions", str(TRANSITIONS), "--seed", str(SEED)]
    args += ["--max-episode-actions", str(CONFIG.max_episode_actions), "--no-progress", "--ray"]
    args += ["--set", f"settle_max_time={CONFIG.settle_max_time}"]
    assert main(args) == 0
    assert capsys.readouterr().out == f"wrote {out}\n"
    assert_same_file(out, reference)


def test_missing_ray_is_one_clear_message(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(RayNotInstalled, match="Ray is not installed") as caught:
        require_ray()
    assert str(caught.value) == 'Ray is not installed; pip install "ropedyn[distributed]"'
    assert isinstance(caught.value, ImportError)
    out = tmp_path / "none.h5"
    assert main(["simulate", "--out", str(out), "--transitions", "5", "--ray", "auto"]) == 2
    assert capsys.readouterr().err == f"ropedyn simulate: error: {INSTALL_HINT}\n"
    assert not out.exists() and not shard_dir(out).exists()  # refused before simulating


def test_an_address_where_nothing_listens_fails_at_once(tmp_path: Path, monkeypatch, capsys):
    """Not Ray's many minutes of retries: one line. (The module's own connection is hidden, as
    `connect` would otherwise use it whatever the address.)"""
    import ray

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    out = tmp_path / "nowhere.h5"
    assert main(["simulate", "--out", str(out), "--transitions", "5", "--ray", "127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ropedyn simulate: error: cannot reach the Ray cluster at 127.0.0.1:1: ")
    assert err.count("\n") == 1 and "nothing answers at 127.0.0.1:1" in err


def test_importing_ropedyn_does_not_import_ray() -> None:
    code = (
        "import sys, ropedyn.sim, ropedyn.commands.simulate, ropedyn.distributed.ray_cluster\n"
        "assert 'ray' not in sys.modules, 'ray was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_a_sweep_on_a_local_ray_cluster_completes_and_resumes(cluster, tiny_h5, tmp_path):
    """Two tiny training jobs as Ray tasks: run folders as `train` writes them, kept on a
    rerun. (`run_sweep` asked for a local cluster uses the one this process is connected to.)"""
    from ropedyn.config import get_preset
    from ropedyn.distributed.sweep import grid_jobs, run_sweep

    grid = {"model": ["lld", "global"]}
    tiny = {"train.epochs_autoencoder": 1, "train.epochs_dynamics": 1, "train.progress": False}
    jobs = grid_jobs(get_preset("tiny").with_overrides(tiny), grid, tiny_h5, tmp_path / "ray")
    log: list[str] = []
    first = run_sweep(jobs, tmp_path / "ray", grid, 2, "local", log.append)
    assert [r["result"]["epochs_now"] for r in first["runs"]] == [2, 2]
    for job in jobs:
        assert (tmp_path / "ray" / job.name / "checkpoints" / "last.pt").is_file()
        assert (tmp_path / "ray" / job.name / "metrics.csv").read_text().count("\n") == 3
    again = run_sweep(jobs, tmp_path / "ray", grid, 2, "local", log.append)
    assert [r["result"]["epochs_now"] for r in again["runs"]] == [0, 0]
