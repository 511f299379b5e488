"""Fixtures shared by every test folder."""

import pytest
import torch


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: the test machine is small and shared, and results stay reproducible."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped), as a killed writer leaves."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid
