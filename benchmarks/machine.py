"""What every benchmark records beside its figures: the machine (`ropedyn.machine`), and one
way to write them (`record`)."""

from pathlib import Path

from ropedyn.atomic import write_json_atomic
from ropedyn.machine import machine_info

__all__ = ["machine_info", "record"]


def record(path: str | Path, figures: object) -> Path:
    """Write a benchmark's figures to `path` as JSON, atomically (making its folder), and say
    where; returns the path."""
    written = write_json_atomic(path, figures)
    print(f"wrote {path}")
    return written
