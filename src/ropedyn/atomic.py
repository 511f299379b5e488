"""Atomic file writes: a temporary file in the target's folder, then one rename.

A reader sees the old file or the new one, never half of either; an error (or Ctrl-C) while
writing leaves the old file as it was and removes the temporary one. A full disk is reported
as an OSError naming the file that could not be written (`DISK_FULL`). A process killed
outright (SIGKILL, power loss) cannot remove its temporary file `.NAME.tmp-PID`; the next run
removes those of dead processes (`remove_stale_temps`).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
from collections.abc import Iterator
from pathlib import Path

DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
"""errno values of a write that failed for lack of space (device full, quota exceeded)."""
TEMP_NAME = re.compile(r"\.(?P<name>.+)\.tmp-(?P<pid>\d+)")
"""The name of a temporary file of `atomic_path`: `.NAME.tmp-PID`."""


def temp_path(path: str | Path) -> Path:
    """This process's temporary file for `path`: `.NAME.tmp-PID` in the same folder."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


@contextlib.contextmanager
def reporting_full_disk(path: str | Path) -> Iterator[None]:
    """Re-raise a disk-full OSError from the block as one naming `path` (torch, h5py and
    numpy name no file, or the temporary one)."""
    try:
        yield
    except OSError as err:
        if err.errno not in DISK_FULL:
            raise
        raise OSError(err.errno, os.strerror(err.errno), str(path)) from err


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path`, else it is removed."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        with reporting_full_disk(path):
            yield tmp
            os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (hex), read a megabyte at a time."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


def json_sha256(value: object) -> str:
    """The SHA-256 (hex) of a JSON value with sorted keys; what is not JSON counts as its str:
    the digest of a key that names everything a kept result depends on."""
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()


def write_npz_atomic(path: str | Path, arrays: dict) -> Path:
    """Write arrays as an uncompressed .npz to `path` atomically and to disk (fsync), making
    its folder; returns the path."""
    import numpy as np

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def read_npz(path: str | Path) -> dict | None:
    """The arrays of an .npz file (loaded with allow_pickle=False: nothing is unpickled), or
    None when it is missing, cut or damaged, so that its content is made again."""
    import zipfile

    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # cut: BadZipFile
        return None


def move_into_place(source: str | Path, target: str | Path) -> None:
    """Rename a finished file over `target` in one step (a link at `target` is replaced, not
    followed); both must lie on one file system."""
    os.replace(source, target)


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write `text` to `path` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | Path, value: object) -> Path:
    """Write `value` as indented JSON to `path` atomically, making its folder; returns the path."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(path, json.dumps(value, indent=2) + "\n")


def pid_alive(pid: int) -> bool:
    """Whether process `pid` exists here; True when that cannot be told (not POSIX)."""
    if pid <= 0:
        return False
    if pid == os.getpid() or os.name != "posix":  # on Windows os.kill(pid, 0) sends Ctrl-C
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale_temps(folder: str | Path, name: str | None = None) -> list[Path]:
    """Remove the temporary files `.NAME.tmp-PID` in `folder` whose process is gone.

    name: only those of this file name (for a folder that is not ropedyn's alone, such as a
    data file's); None: every one. Returns the paths removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for path in folder.iterdir():
        found = TEMP_NAME.fullmatch(path.name)
        if found is None or (name is not None and found["name"] != name):
            continue
        if path.is_file() and not pid_alive(int(found["pid"])):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def save_figure_atomic(fig, path: str | Path, dpi: int = 100) -> Path:
    """Save a matplotlib figure to `path` atomically, in the format its suffix names (png
    without one); returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fig.savefig(fh, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    return path
