"""Training with DistributedDataParallel: two gloo processes on this machine against one.

One distributed run is a real `torchrun --standalone --nproc-per-node 2 -m ropedyn train`
(three Python processes that each import torch, seconds apiece). The other launches go
through the same elastic agent that torchrun runs (`torch.distributed.launcher`), started
from this process, with each rank forked from a server that has ropedyn imported already:
the same rendezvous and rank environment, the same `ropedyn train` command line, without
the imports. Two processes with one global batch must follow one process's loss curve: the
same windows, augmentation and gradients, only float additions in another order. Measured on
the tiny preset: relative differences up to ~1e-7 in float32; RTOL leaves room for other
machines.
"""

from __future__ import annotations

import contextlib
import csv
import faulthandler
import multiprocessing
import multiprocessing.forkserver
import os
import shutil
import signal
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from ropedyn.distributed import torch_ddp
from ropedyn.training import load_run, read_run_config, train
from ropedyn.training.trainer import shard

RTOL = 1e-5
"""Relative tolerance of every loss term of metrics.csv, two processes against one."""

LOSS_TIMEOUT_S = 180

TRAIN_FLAGS = ("--preset", "tiny", "--threads", "1", "--device", "cpu")


def torchrun(*args: str, nproc: int = 2) -> subprocess.CompletedProcess:
    """`ropedyn train ARGS` under torchrun with `nproc` gloo processes, one thread each."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    for key in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(key, None)
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    command += ["--nproc-per-node", str(nproc), "-m", "ropedyn", "train", *args, *TRAIN_FLAGS]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=LOSS_TIMEOUT_S)


@dataclass
class Launch:
    status: dict[int, int]
    """Each rank's exit status of `ropedyn train` (`ropedyn.cli.main`'s return value)."""
    stdout: str
    stderr: str
    """Every rank's output, rank 0's first."""


def rank_main(argv: list[str], logs: str) -> int:
    """One rank (run in the worker process): `ropedyn train ARGV`, its output to LOGS/RANK.*"""
    rank = os.environ["RANK"]
    for fd, name in ((1, "stdout"), (2, "stderr")):
        file = os.open(f"{logs}/{rank}.{name}", os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(file, fd)
        os.close(file)
    from ropedyn.cli import main

    # a rank that hangs writes every thread's stack to its stderr log and exits before the
    # test's own alarm, so that a failure says where it stopped
    faulthandler.dump_traceback_later(LOSS_TIMEOUT_S - 30, exit=True)
    try:
        return main(argv)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()


@pytest.fixture(scope="module")
def launch(tmp_path_factory: pytest.TempPathFactory):
    """`launch(*ARGS)`: `ropedyn train ARGS` on two gloo ranks from torch's elastic agent, as
    `torchrun --standalone --nproc-per-node 2` starts them; the ranks fork from a server that
    imported ropedyn once for the module (then stopped)."""
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    preload = ["ropedyn.cli", "ropedyn.commands.train", "ropedyn.training.run"]
    # torch._dynamo: building a model first counts its parameters on the meta device, whose
    # torch.eye imports it (seconds)
    preload += ["ropedyn.evaluation.calibration", "torch._dynamo"]
    multiprocessing.set_forkserver_preload(preload)
    multiprocessing.forkserver.ensure_running()
    root = tmp_path_factory.mktemp("launches")

    def timed_out(signum, frame):
        raise TimeoutError(f"the ranks ran past {LOSS_TIMEOUT_S} s")

    def run(*args: str) -> Launch:
        logs = root / uuid.uuid4().hex
        logs.mkdir()
        config = LaunchConfig(
            min_nodes=1,
            max_nodes=1,
            nproc_per_node=2,
            run_id=logs.name,
            rdzv_backend="c10d",
            rdzv_endpoint="localhost:0",  # torchrun --standalone: a store on a free port
            max_restarts=0,
            start_method="forkserver",
        )
        # the agent installs its own handlers for these; they are this process's again after
        kept = [signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT, signal.SIGALRM]
        handlers = {sig: signal.getsignal(sig) for sig in kept}
        signal.signal(signal.SIGALRM, timed_out)  # the agent stops the ranks on the way out
        signal.alarm(LOSS_TIMEOUT_S)
        try:
            status = elastic_launch(config, rank_main)(["train", *args, *TRAIN_FLAGS], str(logs))
        except TimeoutError as err:  # with where each rank stopped (rank_main's stack dumps)
            tails = {f.name: f.read_text()[-4000:] for f in sorted(logs.glob("*.stderr"))}
            raise TimeoutError(f"{err}; the ranks' stderr: {tails}") from None
        finally:
            signal.alarm(0)
            for sig, handler in handlers.items():
                signal.signal(sig, handler)
        out = {name: "".join((logs / f"{r}.{name}").read_text() for r in (0, 1))
               for name in ("stdout", "stderr")}  # fmt: skip
        return Launch(dict(sorted(status.items())), out["stdout"], out["stderr"])

    yield run
    with contextlib.suppress(AttributeError):  # the server's private handle (CPython 3.8+)
        multiprocessing.forkserver._forkserver._stop()


def rows(run: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(open(run / "metrics.csv")))


def assert_same_curve(one: Path, two: Path) -> float:
    """Every loss term of every epoch agrees within RTOL; returns the largest relative gap."""
    a, b = rows(one), rows(two)
    assert [(r["stage"], r["epoch"], r["best"]) for r in a] == [
        (r["stage"], r["epoch"], r["best"]) for r in b
    ]
    worst = 0.0
    for ra, rb in zip(a, b, strict=True):
        for key in ra:
            if key.startswith(("train_", "val_")) and ra[key]:
                x, y = float(ra[key]), float(rb[key])
                gap = abs(x - y) / max(abs(x), 1e-12)
                assert gap <= RTOL, (ra["global_epoch"], key, x, y)
                worst = max(worst, gap)
    return worst


def run_ok(result: subprocess.CompletedProcess) -> None:
    assert result.returncode == 0, result.stdout + result.stderr


def launch_ok(result: Launch) -> None:
    assert result.status == {0: 0, 1: 0}, result.stdout + result.stderr


@pytest.fixture(scope="module")
def two_process_run(rope_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """torchrun: two processes, global batch 37 of the 38 training windows: the last batch
    has one window, so rank 0's slice of it is empty."""
    run = tmp_path_factory.mktemp("ddp") / "run"
    run_ok(torchrun("--data", str(rope_file), "--out", str(run), "--batch-size", "37"))
    return run


@pytest.mark.slow
def test_two_processes_follow_one(tmp_path, rope_file, tiny_config, two_process_run) -> None:
    config = tiny_config.with_overrides({"train.batch_size": 37})
    train(config, rope_file, tmp_path / "one")
    assert_same_curve(tmp_path / "one", two_process_run)
    # one run folder, written once: rank 0's (the mask threshold too, once training is done)
    assert read_run_config(two_process_run) == config
    assert sorted(p.name for p in two_process_run.iterdir()) == [
        "calibration.json", "checkpoints", "config.json", "metrics.csv"
    ]  # fmt: skip
    assert sorted(p.name for p in (two_process_run / "checkpoints").iterdir()) == [
        "best.pt", "last.pt"
    ]  # fmt: skip
    assert len(rows(two_process_run)) == 4


@pytest.mark.slow
def test_two_processes_follow_one_with_augmentation(
    tmp_path, rope_file, tiny_config, launch
) -> None:
    """Every rank draws the whole batch's augmentation: the windows are one process's.
    Batch 5: uneven slices, and the last validation batch (one window) leaves rank 0 none."""
    config = tiny_config.with_overrides({"train.batch_size": 5, "train.augment": True})
    train(config, rope_file, tmp_path / "one")
    run = tmp_path / "two"
    launch_ok(launch("--data", str(rope_file), "--out", str(run), "--batch-size", "5", "--augment"))
    assert_same_curve(tmp_path / "one", run)


@pytest.mark.slow
def test_resumed_distributed_run_ends_where_an_uninterrupted_one_does(
    tmp_path, rope_file, two_process_run, launch
) -> None:
    run = tmp_path / "cut"
    args = ("--data", str(rope_file), "--out", str(run), "--batch-size", "37")
    launch_ok(launch(*args, "--max-epochs-this-call", "3"))  # stops inside the dynamics stage
    assert len(rows(run)) == 3
    result = launch(*args)
    launch_ok(result)
    assert result.stdout.count("run folder:") == 1  # rank 0 alone prints the summary
    for which in ("last", "best"):
        full = load_run(two_process_run, which)[0].state_dict()
        resumed = load_run(run, which)[0].state_dict()
        assert all(torch.equal(full[k], resumed[k]) for k in full), which
    strip = ("seconds", "samples_per_s")
    assert [{k: v for k, v in r.items() if k not in strip} for r in rows(run)] == [
        {k: v for k, v in r.items() if k not in strip} for r in rows(two_process_run)
    ]


def test_refused_run_folder_stops_every_rank(tmp_path, rope_file, two_process_run, launch):
    """Rank 0's verdict reaches the other rank: both stop, none waits forever."""
    run = tmp_path / "copy"
    shutil.copytree(two_process_run, run)
    result = launch("--data", str(rope_file), "--out", str(run), "--lr", "0.5")
    assert result.status == {0: 2, 1: 2}  # each rank ends with its one-line error
    assert "another config" in result.stderr and "rank 0 stopped" in result.stderr
    assert "force_new" not in result.stderr  # the hint names the flag, --force-new


def test_helpers_without_a_process_group(monkeypatch) -> None:
    for key in ("WORLD_SIZE", "RANK", "LOCAL_RANK"):
        monkeypatch.delenv(key, raising=False)
    assert not torch_ddp.launched() and not torch_ddp.active()
    assert (torch_ddp.rank(), torch_ddp.world_size(), torch_ddp.local_rank()) == (0, 1, 0)
    assert torch_ddp.is_main() and torch_ddp.broadcast_object("x") == "x"
    torch_ddp.barrier()
    assert torch_ddp.all_reduce_sum({"b": torch.tensor(2.5), "a": 1}) == {"a": 1.0, "b": 2.5}
    monkeypatch.setenv("WORLD_SIZE", "1")  # torchrun with one process: a plain run
    assert not torch_ddp.launched()
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    assert torch_ddp.launched() and torch_ddp.rank() == 1 and not torch_ddp.is_main()
    with pytest.raises(ValueError, match="every process on one GPU"):
        torch_ddp.rank_device("cuda:1")


@pytest.mark.parametrize("n", [0, 1, 5, 37, 64])
@pytest.mark.parametrize("world", [1, 2, 3])
def test_shards_cover_a_batch_once(n, world) -> None:
    parts = [range(n)[shard(n, r, world)] for r in range(world)]
    assert [i for part in parts for i in part] == list(range(n))
    assert max(map(len, parts)) - min(map(len, parts)) <= 1
