"""A run folder is never lost, shared or mixed up: refusals, the lock, the data file, faults."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from ropedyn import lock
from ropedyn.cli import main
from ropedyn.lock import LOCK_NAME, LockedError, exclusive_lock
from ropedyn.training import RunFolderError, train
from synthetic import make_rope_data


def snapshot(run: Path) -> dict[str, bytes]:
    """Every file of a run folder by relative path (tb/ aside: its event files are open)."""
    return {
        str(p.relative_to(run)): p.read_bytes()
        for p in sorted(run.rglob("*"))
        if p.is_file() and "tb" not in p.relative_to(run).parts
    }


def cli_args(data: Path, out: Path, *extra: str) -> list[str]:
    base = ["train", "--data", str(data), "--out", str(out), "--preset", "tiny", "--epochs", "1"]
    return [*base, "--threads", "1", "--device", "cpu", "--set", "train.tensorboard=false", *extra]


@pytest.fixture
def finished(tmp_path, rope_file, tiny_config) -> Path:
    run = tmp_path / "run"
    train(tiny_config, rope_file, run)
    return run


@pytest.mark.slow
def test_results_without_last_pt_are_refused(finished, rope_file, tiny_config) -> None:
    (finished / "checkpoints" / "last.pt").unlink()
    before = snapshot(finished)
    refused = r"best.pt, metrics.csv\) but no.*last.pt.*force_new=True"
    with pytest.raises(RunFolderError, match=refused):
        train(tiny_config, rope_file, finished)
    assert snapshot(finished) == before
    # a run cut off in its first epoch has only a header in metrics.csv: it just starts again
    cut = finished.parent / "cut"
    cut.mkdir()
    (cut / "metrics.csv").write_text("global_epoch,stage\n")
    assert len(train(tiny_config, rope_file, cut)) == 4


def test_a_second_process_is_locked_out(tmp_path, rope_file, tiny_config, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from ropedyn.lock import exclusive_lock\n"
            f"with exclusive_lock({str(run / LOCK_NAME)!r}, 'run'):\n"
            "    print('held', flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline() == "held\n"
        with pytest.raises(LockedError, match=rf"in use by process {holder.pid} "):
            train(tiny_config, rope_file, run)
        assert main(cli_args(rope_file, run)) == 2
        assert f"run folder {run} is in use by process {holder.pid}" in capsys.readouterr().err
        assert sorted(p.name for p in run.iterdir()) == [LOCK_NAME]  # nothing written
    finally:
        holder.kill()  # SIGKILL: its lock file stays behind, with a dead pid
        holder.wait()
        holder.stdin.close()
        holder.stdout.close()
    assert (run / LOCK_NAME).read_text().strip() == str(holder.pid)
    assert len(train(tiny_config, rope_file, run)) == 4  # the stale lock is taken over
    assert not (run / LOCK_NAME).exists()  # and released at the end


@pytest.mark.parametrize("flock", [True, False], ids=["flock", "exclusive-create"])
def test_lock_is_exclusive_and_a_stale_one_is_taken_over(
    tmp_path, monkeypatch, dead_pid, flock
) -> None:
    if not flock:
        monkeypatch.setattr(lock, "fcntl", None)  # as on a system without flock
    path = tmp_path / LOCK_NAME
    with exclusive_lock(path, "folder"):
        assert path.read_text() == f"{os.getpid()}\n"
        with pytest.raises(LockedError, match=rf"folder is in use by process {os.getpid()} "):
            with exclusive_lock(path, "folder"):
                pass
    assert not path.exists()
    path.write_text(f"{dead_pid}\n")
    with exclusive_lock(path, "folder"):
        assert path.read_text() == f"{os.getpid()}\n"
    assert not path.exists()
    with pytest.raises(RuntimeError, match="boom"), exclusive_lock(path, "folder"):
        raise RuntimeError("boom")
    assert not path.exists()  # released on errors too


def test_force_new_checks_everything_before_deleting(
    finished, rope_file, tiny_config, tmp_path
) -> None:
    before = snapshot(finished)
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(rope_file.read_bytes()[:3000])
    with pytest.raises(ValueError, match="truncated"):
        train(tiny_config, truncated, finished, force_new=True)
    assert snapshot(finished) == before
    with pytest.raises(ValueError, match="truncated"):  # a new folder is not left behind
        train(tiny_config, truncated, tmp_path / "new")
    assert not (tmp_path / "new").exists()
    if not torch.cuda.is_available():
        cuda = tiny_config.with_overrides({"train.device": "cuda"})
        with pytest.raises(ValueError, match="no CUDA device"):
            train(cuda, rope_file, finished, force_new=True)
        assert snapshot(finished) == before
    bad_init = tiny_config.with_overrides({"train.init_autoencoder": str(tmp_path / "none")})
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(bad_init, rope_file, finished, force_new=True)
    assert snapshot(finished) == before
    # its own autoencoders can seed the new run: they are read before the old run goes
    own = tiny_config.with_overrides({"train.init_autoencoder": str(finished)})
    history = train(own, rope_file, finished, force_new=True)
    assert [r["stage"] for r in history] == ["dynamics", "dynamics"]


def test_force_new_removes_what_belongs_to_the_old_run(tmp_path, rope_file, tiny_config) -> None:
    """The old run's mask threshold and evaluation go with it; files that are not a run's stay."""
    run = tmp_path / "run"
    train(tiny_config, rope_file, run, max_epochs_this_call=1)
    (run / "calibration.json").write_text('{"threshold": 0.25}')
    (run / "evaluate").mkdir()
    (run / "evaluate" / "metrics.json").write_text("{}")
    (run / "notes.txt").write_text("mine")
    train(tiny_config, rope_file, run, force_new=True, max_epochs_this_call=1)
    assert not (run / "calibration.json").exists() and not (run / "evaluate").exists()
    assert (run / "notes.txt").read_text() == "mine" and (run / "checkpoints").is_dir()


def test_resume_needs_the_same_data_file(tmp_path, rope_file, tiny_config) -> None:
    run = tmp_path / "run"
    train(tiny_config, rope_file, run, max_epochs_this_call=1)
    recorded = json.loads((run / "config.json").read_text())
    assert recorded["data_bytes"] == rope_file.stat().st_size
    assert len(recorded["data_sha256"]) == 64
    from ropedyn.data import save_dataset

    other = save_dataset(tmp_path / "other.h5", make_rope_data(n_episodes=10, steps=6, seed=4))
    with pytest.raises(RunFolderError, match=rf"trained on {rope_file} .*{other} is another"):
        train(tiny_config, other, run)
    assert json.loads((run / "config.json").read_text()) == recorded
    # the same bytes under another name are the same data
    moved = shutil.copy(rope_file, tmp_path / "moved.h5")
    assert len(train(tiny_config, moved, run, max_epochs_this_call=1)) == 2
    assert json.loads((run / "config.json").read_text())["data"] == str(moved)
    # a config.json from before the digest: compared by path, then by the old file's bytes
    old_style = {k: v for k, v in recorded.items() if k not in ("data_bytes", "data_sha256")}
    (run / "config.json").write_text(json.dumps(old_style))
    with pytest.raises(RunFolderError, match="is another file"):
        train(tiny_config, other, run)
    assert len(train(tiny_config, moved, run)) == 4


def test_out_that_is_a_file_or_under_one(tmp_path, rope_file, capsys) -> None:
    file = tmp_path / "file"
    file.write_text("not a folder")
    assert main(cli_args(rope_file, file)) == 2
    assert f"{file} is a file, not a run folder" in capsys.readouterr().err
    assert main(cli_args(rope_file, file / "run")) == 2
    assert "Not a directory" in capsys.readouterr().err
    assert file.read_text() == "not a folder"


def test_ctrl_c_is_a_message_and_the_run_resumes(tmp_path, rope_file, monkeypatch, capsys) -> None:
    from ropedyn.training.trainer import Trainer

    out = tmp_path / "run"
    epoch = Trainer._epoch
    calls = []

    def interrupted(self) -> None:
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        epoch(self)

    monkeypatch.setattr(Trainer, "_epoch", interrupted)
    assert main(cli_args(rope_file, out)) == 130
    err = capsys.readouterr().err
    assert "ropedyn train: interrupted; rerun the same command to resume" in err
    assert not (out / LOCK_NAME).exists()
    assert not [p for p in out.rglob(".*") if ".tmp-" in p.name]
    assert main(cli_args(rope_file, out)) == 0
    assert "dynamics: 1 epochs" in capsys.readouterr().out


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_is_one_line_and_leaves_no_temporary_file(tmp_path, rope_file, capsys) -> None:
    out = tmp_path / "run"
    checkpoints = out / "checkpoints"
    checkpoints.mkdir(parents=True)
    # This process's temporary best.pt writes to /dev/full, which is always full.
    (checkpoints / f".best.pt.tmp-{os.getpid()}").symlink_to("/dev/full")
    assert main(cli_args(rope_file, out)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"no space left on device while writing {checkpoints / 'best.pt'}" in err
    assert sorted(p.name for p in checkpoints.iterdir()) == []  # no temporary file, no best.pt
    assert not (out / LOCK_NAME).exists()
    assert main(cli_args(rope_file, out)) == 0  # space again: the same command trains
    assert (checkpoints / "best.pt").is_file()


def test_metrics_csv_on_a_full_disk_names_the_file(tmp_path, monkeypatch) -> None:
    from ropedyn.training.metrics import MetricsLog

    log = MetricsLog(tmp_path, tensorboard=False)
    log.reset([])

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("csv.DictWriter.writerow", full)
    with pytest.raises(OSError, match="metrics.csv") as caught:
        log.append({"global_epoch": 1, "stage": "autoencoder", "epoch": 1})
    assert caught.value.errno == errno.ENOSPC
    with pytest.raises(OSError, match="metrics.csv"):
        log.reset([{"global_epoch": 1}])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.csv"]  # no temporary file


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--epochs", "0"], "--epochs must be at least 1, got 0"),
        (["--max-epochs-this-call", "0"], "--max-epochs-this-call must be at least 1, got 0"),
        (["--max-epochs-this-call", "-1"], "--max-epochs-this-call must be at least 1, got -1"),
        (["--lr", "nan"], "train.lr=nan: must be a positive number"),
        (["--lr", "inf"], "train.lr=inf: must be a positive number"),
        (["--w-pred", "inf"], "model_config.w_pred=inf: must be a number >= 0"),
        (["--pos-weight", "0"], "model_config.pos_weight=0.0: must be a positive number"),
    ],
)
def test_bad_numbers_are_refused_before_a_folder_exists(
    tmp_path, rope_file, capsys, extra, message
) -> None:
    out = tmp_path / "run"
    assert main(cli_args(rope_file, out, *extra)) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_no_epochs_at_all_is_refused(tmp_path, rope_file, tiny_config) -> None:
    none = tiny_config.with_overrides({"train.epochs_autoencoder": 0, "train.epochs_dynamics": 0})
    with pytest.raises(ValueError, match="every training stage has 0 epochs"):
        train(none, rope_file, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_data_directory_is_named_as_one(tmp_path, capsys) -> None:
    assert main(cli_args(tmp_path, tmp_path / "run")) == 2
    assert f"data file {tmp_path} is a directory" in capsys.readouterr().err


def test_stale_temporary_files_of_dead_processes_are_removed(
    tmp_path, rope_file, tiny_config, dead_pid
) -> None:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    stale = [run / f".config.json.tmp-{dead_pid}", run / "checkpoints" / f".last.pt.tmp-{dead_pid}"]
    live = run / "checkpoints" / f".last.pt.tmp-{os.getppid()}"  # a live process's: kept
    for path in (*stale, live):
        path.write_bytes(b"half a file")
    train(tiny_config, rope_file, run, max_epochs_this_call=1)
    assert not any(p.exists() for p in stale)
    assert live.exists()


def test_the_command_names_the_flag_where_the_library_names_the_argument(
    finished, rope_file, capsys
) -> None:
    from ropedyn.cli import main

    (finished / "checkpoints" / "last.pt").unlink()
    argv = ["train", "--data", str(rope_file), "--out", str(finished), "--preset", "tiny"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "pass --force-new to discard them" in err and "force_new=True" not in err
