"""torch CPU threads for the work a command does in its own process.

Every command that computes takes --threads: a count, 0 (torch's own default, one per core),
or `auto` (the default): the cores this process may use, less the machine's one-minute load,
at least one. On an idle 2-core machine `auto` takes both cores; beside another busy process it
takes one, because OpenMP threads that spin while another process holds a core fall off a
cliff (docs/reliability.md, "Threads on a busy machine"). `auto` is decided once, when the
work starts. On this project's CPU build one and two threads give bit-identical results for
these models (tests/test_threads.py), so the choice changes the time a run takes, not what it
computes.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

AUTO = "auto"
MAX_THREADS = 1024
"""Counts above this are refused: torch can crash allocating that many thread pools."""


def available_cores() -> int:
    """The CPU cores this process may run on (its affinity where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def machine_load() -> float | None:
    """The one-minute load average, or None where the OS has none."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None


def check_threads(threads: int | str) -> None:
    """ValueError unless `threads` is 'auto' or an integer in [0, MAX_THREADS]."""
    if threads == AUTO:
        return
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(
            f"threads must be 'auto' or an integer >= 0 (0: torch's default), got {threads!r}"
        )
    if threads > MAX_THREADS:
        raise ValueError(f"threads must be at most {MAX_THREADS}, got {threads}")


WORKERS_PER_CORE = 4
"""Local worker processes allowed per core: each simulates or trains at full speed on one
core, so more than a few per core only adds memory (each simulation worker holds its own
simulator, and too many of them exhaust the memory and take the machine's other processes
with them)."""


def max_workers() -> int:
    """The most local worker processes a command starts: WORKERS_PER_CORE per available core."""
    return WORKERS_PER_CORE * available_cores()


def check_workers(workers: int, what: str = "workers") -> None:
    """ValueError unless `workers` is an integer in [1, max_workers()], naming `what`."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"{what} must be an integer >= 1, got {workers!r}")
    cap = max_workers()
    if workers > cap:
        raise ValueError(
            f"{what} {workers} is more than this machine runs: at most {cap} "
            f"({WORKERS_PER_CORE} per core, {available_cores()} cores); a Ray cluster takes more"
        )


def auto_threads(share: int | None = None) -> tuple[int, str]:
    """(count, why) for `auto`: the free cores, at least one. share: processes that will run
    side by side and split the cores between them (a job graph's workers); None: torchrun's
    LOCAL_WORLD_SIZE where it is set, else 1."""
    if share is None:
        share = int(os.environ.get("LOCAL_WORLD_SIZE", "1") or 1)
    cores, load = available_cores(), machine_load()
    per_process = max(1, cores // max(1, share))
    if load is None:
        return per_process, f"auto: {cores} cores, load unknown"
    free = int(cores - load + 0.5)
    count = max(1, min(per_process, free))
    return count, f"auto: {cores} cores, one-minute load {load:.2f}"


def resolve_threads(threads: int | str, share: int | None = None) -> tuple[int, str]:
    """(count, why): `auto` decided now (`auto_threads`); a count as it is (0: torch's)."""
    check_threads(threads)
    if threads == AUTO:
        return auto_threads(share)
    return int(threads), "asked for"


def parse_threads(text: str) -> int | str:
    """--threads's type: 'auto' or an integer (checked by `check_threads` where it is used)."""
    if text == AUTO:
        return AUTO
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"threads must be 'auto' or an integer, got {text!r}") from None


def set_threads(threads: int | str) -> int:
    """Set torch's CPU threads for this process ('auto' decided now; 0 leaves torch's count);
    returns the count it now runs with. A bad count is a ValueError."""
    import torch

    count, _ = resolve_threads(threads)
    if count > 0:
        torch.set_num_threads(count)
    return torch.get_num_threads()


@contextlib.contextmanager
def torch_threads(threads: int | str) -> Iterator[None]:
    """Run the block with `threads` torch CPU threads ('auto' decided now; 0: leave torch's
    count as it is), and restore the count it had afterwards. A bad count is a ValueError."""
    import torch

    before = torch.get_num_threads()
    set_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
