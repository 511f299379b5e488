"""Parallel, resumable dataset collection and the `ropedyn simulate` / `info` commands.

Episodes are kept short (max_episode_actions=3), so that 12 transitions are four episodes and
cost 12 actions, and the rope settles for at most 0.15 s of simulated time after each action (the
default allows 1 s): a third of the simulation's cost, and nothing here depends on it.
One uninterrupted single-worker run is the reference every other run must match byte for byte.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ropedyn.cli import main
from ropedyn.data.format import RopeData, load_dataset
from ropedyn.lock import exclusive_lock
from ropedyn.sim import SimConfig, collect
from ropedyn.sim.collect import SHARD_FORMAT, lock_path, shard_dir

CONFIG = SimConfig(max_episode_actions=3, settle_max_time=0.15)
TRANSITIONS = 12
SEED = 1
ARRAYS = ("masks", "actions", "valid", "episode_starts", "centrelines", "sim_states")


def assert_same_data(a: RopeData, b: RopeData) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), f"{name} differs"
    assert a.seed == b.seed and a.settings == b.settings and a.camera == b.camera


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "sim.h5"
    collect(out, TRANSITIONS, seed=SEED, workers=1, config=CONFIG, progress=False)
    return out


def test_reference_file(reference: Path) -> None:
    data = load_dataset(reference)
    assert data.n_frames - data.n_episodes == TRANSITIONS  # exactly the transitions asked for
    assert data.seed == SEED and data.settings["sim"] == CONFIG.to_dict()
    assert data.valid.sum() > TRANSITIONS // 2  # most actions are valid
    assert not shard_dir(reference).exists()  # shards are removed after success
    assert sorted(p.name for p in reference.parent.iterdir()) == ["sim.h5"]  # no temp files


def test_two_workers_give_the_same_bytes(reference: Path, tmp_path: Path) -> None:
    out = collect(
        tmp_path / "w2.h5", TRANSITIONS, seed=SEED, workers=2, config=CONFIG, progress=False
    )
    assert_same_data(load_dataset(out), load_dataset(reference))
    assert not shard_dir(out).exists()


def test_another_seed_gives_other_data(reference: Path, tmp_path: Path) -> None:
    out = collect(tmp_path / "s2.h5", 3, seed=SEED + 1, workers=1, config=CONFIG, progress=False)
    other, ref = load_dataset(out), load_dataset(reference)
    assert other.n_frames - other.n_episodes == 3
    assert not np.array_equal(other.masks[0], ref.masks[0])
    assert not np.array_equal(other.actions[:3], ref.actions[:3])


def test_resume_after_a_stop(reference: Path, tmp_path: Path) -> None:
    """A run stopped after two episodes resumes from its shards and gives the same bytes.

    One of the two shards is then cut short (say a copy that ran out of disk): it is simulated
    again instead of crashing the run.
    """
    out = tmp_path / "resumed.h5"
    collect(out, TRANSITIONS, seed=SEED, workers=1, config=CONFIG, progress=False, max_episodes=2)
    parts = shard_dir(out)
    assert not out.exists()
    names = ["episode_000000.npz", "episode_000001.npz", "meta.json"]
    assert sorted(p.name for p in parts.iterdir()) == names
    assert json.loads((parts / "meta.json").read_text())["seed"] == SEED
    shard = parts / names[1]
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    collect(out, TRANSITIONS, seed=SEED, workers=1, config=CONFIG, progress=False)
    assert_same_data(load_dataset(out), load_dataset(reference))
    assert not parts.exists()


def simulate_args(out: Path, *extra: str) -> list[str]:
    return [
        "simulate",
        "--out",
        str(out),
        "--transitions",
        str(TRANSITIONS),
        "--seed",
        str(SEED),
        "--workers",
        "1",
        "--max-episode-actions",
        str(CONFIG.max_episode_actions),
        "--set",
        f"settle_max_time={CONFIG.settle_max_time}",
        "--no-progress",
        *extra,
    ]


def wait_for_a_shard(proc: subprocess.Popen, parts: Path, timeout: float = 60) -> None:
    """Until the simulation `proc` has written its first episode shard into `parts`."""
    deadline = time.monotonic() + timeout
    while not list(parts.glob("episode_*.npz")):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, f"no shard appeared within {timeout:g} s"
        time.sleep(0.02)


def start_simulation(out: Path, *extra: str, **popen) -> subprocess.Popen:
    """`ropedyn simulate` of `simulate_args(out, *extra)` in a subprocess, stderr piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "ropedyn.cli", *simulate_args(out, *extra)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        **popen,
    )


@pytest.mark.slow
def test_kill_and_rerun(reference: Path, tmp_path: Path) -> None:
    """SIGKILL mid-run leaves only complete shards; rerunning the command completes the data."""
    out = tmp_path / "killed.h5"
    parts = shard_dir(out)
    # Its own process group, so the kill takes the pool worker too (as a crash or OOM would).
    proc = start_simulation(out, start_new_session=True)
    try:
        wait_for_a_shard(proc, parts)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert not out.exists()
    for path in parts.iterdir():
        if path.name.startswith("."):
            continue  # a temporary file, never read as a shard
        if path.name == "meta.json":
            assert json.loads(path.read_text())["format"] == SHARD_FORMAT
            continue
        assert path.name.startswith("episode_") and path.suffix == ".npz", path.name
        with np.load(path, allow_pickle=False) as shard:
            assert shard["masks"].shape[0] == shard["actions"].shape[0] >= 2
    assert main(simulate_args(out)) == 0
    assert_same_data(load_dataset(out), load_dataset(reference))
    assert not parts.exists()


def test_existing_shards_of_another_seed_are_an_error(tmp_path: Path, capsys) -> None:
    out = tmp_path / "other.h5"
    parts = shard_dir(out)
    parts.mkdir()
    meta = {"format": SHARD_FORMAT, "seed": SEED + 5, "sim": CONFIG.to_dict()}
    (parts / "meta.json").write_text(json.dumps(meta))
    assert main(simulate_args(out)) == 2
    err = capsys.readouterr().err
    assert "holds episodes of another simulation" in err and str(parts) in err
    assert not out.exists()


def test_existing_output_needs_overwrite(reference: Path, capsys) -> None:
    before = reference.read_bytes()
    assert main(simulate_args(reference)) == 2
    assert "already exists; pass --overwrite" in capsys.readouterr().err
    assert reference.read_bytes() == before


def test_a_second_simulation_into_the_same_file_is_refused(tmp_path: Path, capsys) -> None:
    """Two `simulate --out same.h5` at once: the second once failed on the first's temporary
    file; now it is refused at the start and the first runs undisturbed."""
    out = tmp_path / "same.h5"
    with exclusive_lock(lock_path(out), "a test"):  # the first simulation, still at work
        assert main(simulate_args(out)) == 2
    assert f"data file {out} is in use by process {os.getpid()}" in capsys.readouterr().err
    assert not out.exists() and not shard_dir(out).exists()


def test_info_reads_the_result(reference: Path, capsys) -> None:
    assert main(["info", str(reference)]) == 0
    text = capsys.readouterr().out
    assert f"transitions      {TRANSITIONS}" in text and "source           simulation" in text
    assert main(["info", "--json", str(reference)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["transitions"] == TRANSITIONS and summary["seed"] == SEED


def test_out_folder_is_refused_before_simulating(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "sim.h5"
    folder.mkdir()
    assert main(simulate_args(folder, "--overwrite")) == 2
    assert f"--out {folder} is a folder" in capsys.readouterr().err
    assert not shard_dir(folder).exists()  # nothing was simulated


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_keeps_the_shards_and_the_rerun_cleans_up(
    reference: Path, tmp_path: Path, capsys, dead_pid: int
) -> None:
    out = tmp_path / "full.h5"
    # This process's temporary data file writes to /dev/full, which is always full.
    (tmp_path / f".full.h5.tmp-{os.getpid()}").symlink_to("/dev/full")
    assert main(simulate_args(out)) == 2
    err = capsys.readouterr().err
    assert err == f"ropedyn simulate: error: no space left on device while writing {out}; " + (
        "free some space and rerun the same command\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == [shard_dir(out).name]  # no temp file
    shards = sorted(p.name for p in shard_dir(out).glob("episode_*.npz"))
    assert shards  # the simulated episodes are kept
    # temporary files of processes killed while writing: removed by the next run
    stale = [tmp_path / f".full.h5.tmp-{dead_pid}", shard_dir(out) / f".{shards[0]}.tmp-{dead_pid}"]
    for path in stale:
        path.write_bytes(b"half a file")
    assert main(simulate_args(out)) == 0
    assert_same_data(load_dataset(out), load_dataset(reference))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.h5"]


def test_a_shard_on_a_full_disk_leaves_no_temporary_file(tmp_path: Path, monkeypatch) -> None:
    from ropedyn.atomic import write_npz_atomic

    def full(fh, **arrays):
        fh.write(b"the first bytes of a shard")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    shard = tmp_path / "episode_000000.npz"
    with pytest.raises(OSError, match="No space left on device") as caught:
        write_npz_atomic(shard, {"masks": np.zeros(3)})
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(shard)
    assert list(tmp_path.iterdir()) == []


def live_children(pid: int) -> list[int]:
    """Child processes of pid that are not zombies, from /proc."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, ppid = stat.read_text().rsplit(")", 1)[1].split()[:2]
        except (OSError, IndexError):
            continue  # gone meanwhile
        if int(ppid) == pid and state != "Z":
            found.append(int(stat.parent.name))
    return found


def running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_workers_stop_when_the_parent_is_killed(tmp_path: Path) -> None:
    """SIGKILL of the main process alone (not its group): its workers stop long before their
    first episode would end. Each episode is 200 drags, 20 s or more of simulation, so a worker
    left to itself would go on for at least that long; one that is told stops within the
    10 s allowed for a loaded machine (usually within a tenth of a second)."""
    args = simulate_args(tmp_path / "orphans.h5")
    args[args.index("--transitions") + 1] = "400"
    args[args.index("--max-episode-actions") + 1] = "200"
    args[args.index("--workers") + 1] = "2"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ropedyn.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while len(workers) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, "no workers started"
            workers = [
                pid
                for pid in live_children(proc.pid)
                if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
            ]
            time.sleep(0.05)
        time.sleep(1.0)  # the workers are simulating their first episodes
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while any(running(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [pid for pid in workers if running(pid)], "workers outlived their parent"
    finally:
        for pid in [proc.pid, *workers]:
            if running(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait()


def _sigint_as_a_terminal_leaves_it() -> None:
    """In the child before exec: SIGINT back to its default action. A command started with
    `&` by a shell without job control (a CI script, `nohup ... &`) inherits SIGINT ignored,
    and Python then installs no KeyboardInterrupt handler, so the run would simply go on."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
def test_ctrl_c_is_a_message_and_the_shards_stay(tmp_path: Path) -> None:
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) exits 130 quietly."""
    out = tmp_path / "interrupted.h5"
    parts = shard_dir(out)
    # ten times the file, so that no run can end between the first shard and the signal
    proc = start_simulation(
        out,
        "--transitions",
        "120",
        start_new_session=True,
        preexec_fn=_sigint_as_a_terminal_leaves_it,
    )
    try:
        wait_for_a_shard(proc, parts)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, err.decode()
    assert err.decode() == "ropedyn simulate: interrupted; rerun the same command to resume\n"
    assert not out.exists() and list(parts.glob("episode_*.npz"))
    assert not [p for p in parts.iterdir() if ".tmp-" in p.name]


def test_collect_refuses_more_local_workers_than_the_machine_runs(tmp_path) -> None:
    from ropedyn.threads import max_workers

    with pytest.raises(ValueError, match=f"at most {max_workers()}"):
        collect(tmp_path / "d.h5", 10, workers=max_workers() + 1, progress=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_sigterm_is_a_clean_interruption_and_the_rerun_resumes(reference, tmp_path) -> None:
    """`kill PID` (SIGTERM) ends a simulation as Ctrl-C does: one line, status 143, only
    complete shards left, and the rerun completes the same data."""
    out = tmp_path / "terminated.h5"
    parts = shard_dir(out)
    proc = start_simulation(out)
    try:
        wait_for_a_shard(proc, parts)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, err.decode()
    lines = err.decode().strip().splitlines()
    assert lines == ["ropedyn simulate: terminated (SIGTERM); rerun the same command to resume"]
    assert not out.exists() and not list(parts.glob(".*tmp*"))
    assert main(simulate_args(out)) == 0
    assert_same_data(load_dataset(out), load_dataset(reference))
