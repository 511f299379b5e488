"""Getting hold of a Ray cluster for `ropedyn.sim.collect` (and later for other jobs).

Ray is an optional extra, so every Ray import happens inside a function: `import ropedyn`
(and `ropedyn --help`) never imports it, and a missing Ray is one clear message
(`RayNotInstalled`) at the point where it is asked for, not an ImportError at start-up.
"""

from __future__ import annotations

import contextlib
import logging
import socket
from collections.abc import Iterator
from types import ModuleType

INSTALL_HINT = 'Ray is not installed; pip install "ropedyn[distributed]"'
LOCAL = "local"
"""The address that means: start a cluster on this machine for the duration of the block."""


class RayNotInstalled(ImportError):
    """Ray was asked for but cannot be imported; str(err) is the install hint."""


def require_ray() -> ModuleType:
    """The `ray` module, or RayNotInstalled with the install hint (one line a command prints)."""
    try:
        import ray
    except ImportError as err:
        raise RayNotInstalled(INSTALL_HINT) from err
    return ray


@contextlib.contextmanager
def connect(address: str | None, num_cpus: int | None = None) -> Iterator[ModuleType]:
    """Yield `ray`, connected to a cluster; on exit shut Ray down only if this call started it.

    address None or "local": start a fresh local cluster of `num_cpus` CPUs (None: all of this
    machine's), quietly: no dashboard, no worker output on this terminal. Any other address is
    handed to `ray.init`: "auto" (the cluster this machine belongs to), "HOST:6379" or
    "ray://HOST:10001" (Ray Client); `num_cpus` is then ignored, as the cluster has its own.
    When this process is already connected (`ray.is_initialized()`, e.g. a test fixture or a
    caller that runs several collections on one cluster), that connection is used as it is and
    left open, so a caller's cluster is never torn down under it.
    """
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    quiet = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address in (None, LOCAL):
        ray.init(address=LOCAL, num_cpus=num_cpus, include_dashboard=False, **quiet)
    else:
        _check_reachable(address)
        ray.init(address=address, **quiet)
    try:
        yield ray
    finally:
        ray.shutdown()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """ConnectionError unless something accepts a TCP connection at a HOST:PORT address.

    `ray.init` given an address where nothing listens retries for many minutes, logging a
    warning every few seconds; a typo should be one line at once instead. Addresses without a
    port ("auto") are left to Ray."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as err:
        raise ConnectionError(f"nothing answers at {address} ({err.strerror or err})") from err


def cluster_cpus(ray: ModuleType) -> int:
    """CPUs of the connected cluster (at least 1): how many tasks can run at once."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))
