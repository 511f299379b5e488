"""What every command shares (`ropedyn.cli.main`): Ctrl-C, a closed stdout, OS errors."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ropedyn.cli import main
from ropedyn.data import RopeData, save_dataset


@pytest.fixture
def data_file(tmp_path):
    """Three empty frames: enough for `info` to print several lines."""
    data = RopeData(
        masks=np.zeros((3, 50, 50), np.uint8),
        actions=np.zeros((3, 4), np.float32),
        valid=np.zeros(3, bool),
        episode_starts=np.zeros(1, np.int64),
    )
    return save_dataset(tmp_path / "rope.h5", data)


def test_ctrl_c_is_one_line_and_exit_130(data_file, monkeypatch, capsys) -> None:
    def interrupted(args) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr("ropedyn.commands.info.run", interrupted)
    assert main(["info", str(data_file)]) == 130
    err = capsys.readouterr().err
    assert err == "ropedyn info: interrupted; rerun the same command to resume\n"


@pytest.mark.slow
def test_a_closed_stdout_ends_quietly(data_file) -> None:
    """`ropedyn info F | head -1`, with the reader gone before the first byte is written."""
    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "ropedyn.cli", "info", str(data_file)],
            stdout=write,
            stderr=subprocess.PIPE,
            timeout=60,
        )
    finally:
        os.close(write)
    assert done.stderr.decode() == ""
    assert done.returncode == 1


@pytest.mark.parametrize(
    ("error", "message"),
    [
        (
            OSError(errno.ENOSPC, "No space left on device", "runs/x/checkpoints/last.pt"),
            "no space left on device while writing runs/x/checkpoints/last.pt; free some space "
            "and rerun the same command",
        ),
        (PermissionError(errno.EACCES, "Permission denied", "/data"), "Permission denied: /data"),
        (
            OSError(errno.EROFS, "Read-only file system", "/mnt/ro/x"),
            "Read-only file system: /mnt/ro/x",
        ),
        (
            OSError(errno.EXDEV, "Invalid cross-device link", "a", None, "b"),
            "Invalid cross-device link: a -> b",
        ),
        (OSError(errno.EIO, "Input/output error"), "Input/output error"),
    ],
    ids=["disk-full", "permission", "read-only", "two-paths", "no-path"],
)
def test_os_errors_about_files_are_one_line(data_file, monkeypatch, capsys, error, message):
    def failing(args) -> int:
        raise error

    monkeypatch.setattr("ropedyn.commands.info.run", failing)
    assert main(["info", str(data_file)]) == 2
    assert capsys.readouterr().err == f"ropedyn info: error: {message}\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--out", "{tmp}/s.h5", "--transitions", "10"],
        ["demo", "--out", "{tmp}/demo"],
        ["reproduce", "--out", "{tmp}/repro", "--scale", "tiny"],
        ["sweep", "--data", "d.h5", "--test", "t.h5", "--out", "{tmp}/sweep", "--grid",
         "train.seed=0,1"],
    ],
)  # fmt: skip
def test_worker_counts_beyond_the_machine_are_refused_before_any_start(
    argv, tmp_path, capsys
) -> None:
    """100,000 simulation workers once exhausted the memory of a 24 GB machine."""
    from ropedyn.threads import max_workers

    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main([*argv, "--workers", "100000"]) == 2
    err = capsys.readouterr().err
    assert f"--workers 100000 is more than this machine runs: at most {max_workers()}" in err
    assert list(tmp_path.iterdir()) == []


def test_outputs_inside_the_installed_package_are_refused(tmp_path, capsys) -> None:
    import ropedyn

    inside = Path(ropedyn.__file__).parent / "results-here"
    fixture = "tests/fixtures/small-30.h5"
    for argv in (
        ["train", "--data", fixture, "--out", str(inside), "--preset", "tiny"],
        ["evaluate", "--runs", "pretrained:default", "--data", fixture, "--out", str(inside)],
        ["simulate", "--out", str(inside / "s.h5"), "--transitions", "5"],
    ):
        assert main(argv) == 2
        assert "lies inside the installed ropedyn package" in capsys.readouterr().err
        assert not inside.exists()


def test_a_run_folder_is_not_another_commands_out(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text("{}")
    (run / "metrics.csv").write_text("epoch\n")
    argv = ["evaluate", "--runs", "pretrained:default", "--data", "tests/fixtures/small-30.h5"]
    assert main([*argv, "--out", str(run)]) == 2
    assert "is a trained run's folder" in capsys.readouterr().err
    assert (run / "metrics.csv").read_text() == "epoch\n"


@pytest.mark.parametrize(
    "setting, message",
    [
        ("preset=paper", "--set preset: choose it with --preset"),
        ("model=e2c", "--set model: choose it with --model"),
        ("model_config.latent_state=16.5", "model_config.latent_state=16.5: must be an integer"),
        ("model_config.latent_state=1e308", "model_config.latent_state=1e+308: must be an integer"),
        ("train.progress=3", "train.progress=3: must be true or false"),
    ],
)
def test_train_set_is_checked_before_a_folder_exists(tmp_path, capsys, setting, message) -> None:
    out = tmp_path / "run"
    argv = ["train", "--data", "tests/fixtures/small-30.h5", "--out", str(out), "--preset", "tiny"]
    assert main([*argv, "--set", setting]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_a_name_too_long_is_one_line_naming_it(tmp_path, capsys) -> None:
    out = tmp_path / ("x" * 300 + ".h5")
    assert main(["simulate", "--out", str(out), "--transitions", "5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ropedyn simulate: error: File name too long: ") and err.count("\n") == 1


def test_names_that_are_not_utf8_are_refused_before_any_work(tmp_path, capsys) -> None:
    """`evaluate --out $'e\\xffv'` once did the work, then failed writing the path into its
    JSON and left a header-only metrics.csv."""
    out = str(tmp_path) + "/e" + b"\xff".decode("utf-8", "surrogateescape") + "v"
    assert main(["evaluate", "--runs", "pretrained:default", "--data", "d.h5", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "is not valid UTF-8" in err and "\\xff" in err
    assert list(tmp_path.iterdir()) == []
