"""The machine a result came from, recorded beside every benchmark figure and study result.

One description for all of them, so that numbers from different scripts can be compared by
what they ran on: platform, CPU model, cores, load at the start, Python, torch and its
threads when torch is loaded, and the date."""

from __future__ import annotations

import datetime
import os
import platform
import sys
from pathlib import Path
from typing import Any

from ropedyn.threads import available_cores


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, else platform's processor or machine."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux's MemAvailable; elsewhere the free
    physical pages), or None when the system does not say."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def machine_info(**versions: str) -> dict[str, Any]:
    """Platform, CPU model, cores, load, Python, torch (when imported) and the given package
    versions, and the date (UTC)."""
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "cores_available": available_cores(),
        "cpu_count": os.cpu_count(),
        "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
    }
    torch = sys.modules.get("torch")  # described when in use, never imported for it
    if torch is not None:
        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    info.update(versions)
    info["date"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return info


def machine_line(info: dict[str, Any] | None = None) -> str:
    """One line for a report: 'Intel Xeon ..., 2 cores, Linux-..., torch 2.13.0 (1 thread)'."""
    info = machine_info() if info is None else info
    text = f"{info['cpu']}, {info['cores_available']} cores, {info['platform']}"
    if info.get("torch"):
        text += f", torch {info['torch']} ({info['torch_threads']} thread(s))"
    if info.get("cuda"):
        text += f", GPU {info['cuda']}"
    return text
