"""One writer per folder: an exclusive lock on a file that holds its owner's pid.

    with exclusive_lock(run_dir / LOCK_NAME, f"run folder {run_dir}"):
        ...  # a second process gets LockedError naming the first one's pid

On POSIX the lock is `flock` on the file, which the kernel releases when its process dies,
however it dies: a lock file left by a killed process is simply taken over, and two processes
can never both take it over. Where `flock` is missing or unsupported (Windows, some network
file systems) the file is created with O_CREAT | O_EXCL and one whose pid is dead is removed
and created again. The owner removes the file when it is done, errors and Ctrl-C included.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator
from pathlib import Path

from ropedyn.atomic import pid_alive
from ropedyn.errors import CommandError

try:
    import fcntl
except ImportError:  # not POSIX
    fcntl = None

LOCK_NAME = ".lock"
_NO_FLOCK = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EINVAL)


class LockedError(CommandError):
    """Another live process holds the lock."""


@contextlib.contextmanager
def exclusive_lock(path: str | Path, what: str) -> Iterator[None]:
    """Hold the lock file `path` (its folder must exist) for the block.

    what: the thing locked, for the message ("run folder runs/lld")."""
    path = Path(path)
    fd = _flock(path, what) if fcntl is not None else None
    if fd is None:
        _create_exclusive(path, what)
    try:
        yield
    finally:
        # Removed while still held, so a process that opened this file meanwhile finds it
        # gone after its flock succeeds and retries on a new one.
        with contextlib.suppress(FileNotFoundError):
            if fd is not None or _owner(path) == os.getpid():
                path.unlink()
        if fd is not None:
            os.close(fd)


def _flock(path: Path, what: str) -> int | None:
    """The locked descriptor of `path` with this pid written in; None: flock unsupported."""
    for _ in range(100):  # another holder's release replaces the file: open the new one
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise LockedError(_message(path, what)) from None
        except OSError as err:
            os.close(fd)
            if err.errno in _NO_FLOCK:
                return None
            raise
        try:
            current = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            current = False
        if current:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)
    raise LockedError(f"{what}: could not take the lock {path}; try again")


def _create_exclusive(path: Path, what: str) -> None:
    for _ in range(100):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            owner = _owner(path)
            if owner is None:  # being written right now, or left empty by a crash
                hint = f"; delete {path} if no ropedyn process is using it"
                raise LockedError(_message(path, what) + hint) from None
            if pid_alive(owner):
                raise LockedError(_message(path, what)) from None
            with contextlib.suppress(FileNotFoundError):  # stale: its process is gone
                path.unlink()
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        return
    raise LockedError(f"{what}: could not take the lock {path}; try again")


def _owner(path: Path) -> int | None:
    """The pid in a lock file, None when it is missing or holds none."""
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def _message(path: Path, what: str) -> str:
    owner = _owner(path)
    by = f"process {owner}" if owner is not None else "another process"
    return f"{what} is in use by {by} (lock file {path}); wait for it to finish"
