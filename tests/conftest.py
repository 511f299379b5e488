"""Fixtures shared by every test folder."""

from pathlib import Path

import pytest
import torch

from fixtures.make_fixtures import FIXTURES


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


def simulated(name: str) -> Path:
    """A simulated file of tests/fixtures/ (read-only: copy it to change it)."""
    path = FIXTURES[name].path
    if not path.is_file():
        pytest.fail(f"{path} is missing; write it with python tests/fixtures/make_fixtures.py")
    return path


@pytest.fixture(scope="session")
def small_rope_file() -> Path:
    """30 simulated transitions (seed 4), shared read-only by the tests that need the rope's
    centrelines and true motion (tests/data/test_flow.py, tests/studies/)."""
    return simulated("small-30")


@pytest.fixture(scope="session")
def train_ropes() -> Path:
    """500 simulated training transitions (seed 0), for the learning tests."""
    return simulated("train-500")


@pytest.fixture(scope="session")
def held_out_ropes() -> Path:
    """150 simulated transitions of a seed no training file (and no shipped weights) used."""
    return simulated("held-out-150")


@pytest.fixture(scope="session")
def short_ropes() -> Path:
    """120 simulated transitions in episodes of at most 6 actions (seed 3): about 20 episodes."""
    return simulated("short-120")


@pytest.fixture(scope="session")
def tiny_reproduction_files() -> dict[str, Path]:
    """The data of `ropedyn reproduce --scale tiny` ('train', 'test'), byte for byte what its
    simulate stage writes (MuJoCo states included)."""
    return {"train": simulated("tiny-train-40"), "test": simulated("tiny-test-24")}


@pytest.fixture
def collect_calls(monkeypatch) -> list[tuple]:
    """The simulator's `collect` replaced by a recorder: each call appends (file name,
    transitions, seed, workers, SimConfig) and raises KeyboardInterrupt, which stops the
    pipeline that called it before anything is simulated."""
    import importlib

    collect = importlib.import_module("ropedyn.sim.collect")  # the module, not the function
    calls: list[tuple] = []

    def record(path, n, seed, workers, config, **kwargs):
        calls.append((Path(path).name, n, seed, workers, config))
        raise KeyboardInterrupt

    monkeypatch.setattr(collect, "collect", record)
    return calls


def pytest_collection_modifyitems(config, items):
    """The files of slow tests first (those whose every test is slow before the rest): the
    two workers (`-n 2 --dist loadfile`) take whole files in this order, so the longest start
    early and the end of the run is short files on both workers, not one long file on one."""

    def weight(item) -> int:
        marks = getattr(getattr(item, "module", None), "pytestmark", [])
        marks = marks if isinstance(marks, list) else [marks]
        if any(m.name == "slow" for m in marks):
            return 0
        return 1 if item.path in slow_files else 2

    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=weight)  # stable: the order within a file is kept
