"""What every command shares (`ropedyn.cli.main`): Ctrl-C, a closed stdout, OS errors."""

from __future__ import annotations

import errno
import os
import subprocess
import sys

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
    ],
    ids=["disk-full", "permission"],
)
def test_os_errors_about_files_are_one_line(data_file, monkeypatch, capsys, error, message):
    def failing(args) -> int:
        raise error

    monkeypatch.setattr("ropedyn.commands.info.run", failing)
    assert main(["info", str(data_file)]) == 2
    assert capsys.readouterr().err == f"ropedyn info: error: {message}\n"
