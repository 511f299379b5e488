"""Fixtures shared by every test folder."""

import pytest
import torch


@pytest.fixture(scope="session", autouse=True)
def one_thread_for_the_session():
    """One torch thread from the start: module-scoped fixtures (simulated files, a tiny
    reproduction) are set up before any function-scoped fixture, `one_thread` included."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: the test machine is small and shared, and results stay reproducible.
    (Set again for every test, since a test may change it.)"""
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


@pytest.fixture(scope="session")
def small_rope_file(tmp_path_factory: pytest.TempPathFactory):
    """30 simulated transitions (seed 4), shared read-only by the tests that need the rope's
    centrelines and true motion (tests/data/test_flow.py, tests/studies/)."""
    from ropedyn.sim.collect import collect

    return collect(tmp_path_factory.mktemp("ropes") / "ropes.h5", 30, seed=4, progress=False)
