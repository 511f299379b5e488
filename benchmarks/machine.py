"""What every benchmark records beside its figures: the machine (`ropedyn.machine`), and one
way to write them (`record`)."""

from pathlib import Path

from ropedyn.atomic import write_json_atomic
from ropedyn.machine import machine_info

__all__ = ["machine_info", "median_ms_per_item", "record", "speed_probe"]


def record(path: str | Path, figures: object) -> Path:
    """Write a benchmark's figures to `path` as JSON, atomically (making its folder), and say
    where; returns the path. A dict of figures gets the host's `speed_probe` when recorded
    (under "speed_probe", unless it has one), so that figures of two days can be compared."""
    if isinstance(figures, dict) and "speed_probe" not in figures:
        figures = {**figures, "speed_probe": speed_probe()}
    written = write_json_atomic(path, figures)
    print(f"wrote {path}")
    return written


def speed_probe() -> dict[str, float]:
    """Seconds of two fixed pieces of work on one thread, to say how fast the host was when a
    benchmark ran: the same 2-core machine has run at half its speed on another hour of the
    same day (docs/architecture.md), so timings are compared together with these."""
    import time

    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        a = torch.randn(512, 512, generator=torch.Generator().manual_seed(0))
        start = time.perf_counter()
        for _ in range(200):
            a @ a
        matmul = time.perf_counter() - start
    finally:
        torch.set_num_threads(threads)
    start = time.perf_counter()
    total = 0
    for i in range(3_000_000):
        total += i
    loop = time.perf_counter() - start
    return {"matmul_512_x200_s": round(matmul, 3), "python_loop_3m_s": round(loop, 3)}


def median_ms_per_item(call, items: int, reps: int):
    """(median milliseconds per item over `reps` timed calls of `call()`, which handles
    `items` items at once, and what the first, untimed warm-up call returned)."""
    import statistics
    import time

    result = call()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times) / items, result
