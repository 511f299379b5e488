"""Parallel, resumable dataset collection and the `ropedyn simulate` / `info` commands.

Episodes are kept short (max_episode_actions=8) so that 30 transitions cost about 32 actions.
One uninterrupted single-worker run is the reference every other run must match byte for byte.
"""

from __future__ import annotations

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
from ropedyn.sim import SimConfig, collect
from ropedyn.sim.collect import SHARD_FORMAT, shard_dir

CONFIG = SimConfig(max_episode_actions=8)
TRANSITIONS = 30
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
    out = collect(tmp_path / "s2.h5", 5, seed=SEED + 1, workers=1, config=CONFIG, progress=False)
    other, ref = load_dataset(out), load_dataset(reference)
    assert other.n_frames - other.n_episodes == 5
    assert not np.array_equal(other.masks[0], ref.masks[0])
    assert not np.array_equal(other.actions[:5], ref.actions[:5])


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
        "--no-progress",
        *extra,
    ]


def test_kill_and_rerun(reference: Path, tmp_path: Path) -> None:
    """SIGKILL mid-run leaves only complete shards; rerunning the command completes the data."""
    out = tmp_path / "killed.h5"
    parts = shard_dir(out)
    # Its own process group, so the kill takes the pool worker too (as a crash or OOM would).
    proc = subprocess.Popen(
        [sys.executable, "-m", "ropedyn.cli", *simulate_args(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not list(parts.glob("episode_*.npz")):
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no shard appeared within 60 s"
            time.sleep(0.02)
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


def test_info_reads_the_result(reference: Path, capsys) -> None:
    assert main(["info", str(reference)]) == 0
    text = capsys.readouterr().out
    assert f"transitions      {TRANSITIONS}" in text and "source           simulation" in text
    assert main(["info", "--json", str(reference)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["transitions"] == TRANSITIONS and summary["seed"] == SEED
