"""A command's output folder as one result set: one writer, and a record of the set written last.

    with ResultSet(out, "evaluate") as results:
        ...  # the work, then every output file written under results.staging
    complete_set(out)  # the record, or None while a set is missing, mixed or damaged

Entering takes the folder's lock (`OUT/.lock`: a second command on the same folder is refused
while the first runs) and makes a private staging folder inside it. The command writes its
files there. Leaving the block without an error publishes them: the old set's record
`OUT/manifest.json` is removed first, so from then on the folder reads as incomplete; each file
is renamed into place (a symbolic link in the way is replaced, never written through); files
of the old set that the new one does not have are removed; the new record is written last,
with each file's size and SHA-256. An error, Ctrl-C or a kill leaves the old set as it was
(an error before publishing) or a folder without a record (a kill while publishing), which
every reader treats as not done. Files in the folder that no set wrote are left alone.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

from ropedyn.atomic import file_sha256, move_into_place, pid_alive, write_json_atomic
from ropedyn.errors import CommandError
from ropedyn.lock import LOCK_NAME, exclusive_lock

MANIFEST = "manifest.json"
"""The record of a complete set, written last."""
FORMAT = "ropedyn-results"
STAGING = re.compile(r"\.staging-(?P<pid>\d+)")


class ResultSet:
    """The output folder `out` of one `command` (see the module docstring)."""

    def __init__(self, out: str | Path, command: str, lock_name: str = LOCK_NAME) -> None:
        """lock_name: the folder's lock file; a pipeline that holds `.lock` for its whole call
        while another call may publish reports into the same folder (`reproduce --partial`)
        gives its report set a lock of its own."""
        self.folder = Path(out)
        self.command = command
        self.lock_name = lock_name
        self.staging = self.folder / f".staging-{os.getpid()}"
        self._lock: contextlib.ExitStack | None = None
        self._created = False

    def __enter__(self) -> ResultSet:
        if self.folder.is_symlink() and not self.folder.exists():
            raise CommandError(f"{self.folder} is a broken symbolic link")
        if self.folder.exists() and not self.folder.is_dir():
            raise CommandError(f"{self.folder} is a file, not a folder")
        self._created = not self.folder.exists()
        self.folder.mkdir(parents=True, exist_ok=True)
        stack = contextlib.ExitStack()
        stack.enter_context(
            exclusive_lock(self.folder / self.lock_name, f"output folder {self.folder}")
        )
        self._lock = stack
        try:
            remove_stale_staging(self.folder)
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging.mkdir()
        except BaseException:
            stack.close()
            raise
        return self

    def __exit__(self, kind, error, trace) -> None:
        try:
            if kind is None:
                self.publish()
        finally:
            shutil.rmtree(self.staging, ignore_errors=True)
            if self._lock is not None:
                self._lock.close()
            if self._created:  # a call refused before writing leaves no folder behind
                with contextlib.suppress(OSError):  # rmdir refuses a folder that is not empty
                    self.folder.rmdir()

    def publish(self) -> dict[str, Any]:
        """Move the staged files into the folder and write the record last; returns it."""
        staged = sorted(
            p.relative_to(self.staging).as_posix() for p in self.staging.rglob("*") if p.is_file()
        )
        for name in staged:
            _check_inside(self.folder, name)
        old = read_manifest(self.folder)
        (self.folder / MANIFEST).unlink(missing_ok=True)
        files = {}
        for name in staged:
            source, target = self.staging / name, self.folder / name
            files[name] = {"bytes": source.stat().st_size, "sha256": file_sha256(source)}
            target.parent.mkdir(parents=True, exist_ok=True)
            move_into_place(source, target)
        for name in (old or {}).get("files", {}):
            if name not in files:  # the old set's, which the new one replaces
                with contextlib.suppress(OSError, CommandError):
                    _check_inside(self.folder, name)
                    (self.folder / name).unlink(missing_ok=True)
        record = {
            "format": FORMAT,
            "command": self.command,
            "written": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "files": files,
        }
        write_json_atomic(self.folder / MANIFEST, record)
        return record


def _check_inside(folder: Path, name: str) -> None:
    """A CommandError when `name` would leave `folder`: an absolute name, a '..', or a
    sub-folder that is a symbolic link (it would carry the file elsewhere)."""
    parts = Path(name).parts
    if Path(name).is_absolute() or ".." in parts or not parts:
        raise CommandError(f"{name!r} is not a file name inside {folder}")
    for i in range(1, len(parts)):
        step = folder.joinpath(*parts[:i])
        if step.is_symlink():
            raise CommandError(
                f"{step} is a symbolic link; results are not written through links "
                "(remove it, or write elsewhere)"
            )


def read_manifest(folder: str | Path) -> dict[str, Any] | None:
    """The folder's record as written, or None when it is missing or unreadable."""
    try:
        record = json.loads((Path(folder) / MANIFEST).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        return None
    if not isinstance(record.get("files"), dict):
        return None
    return record


def complete_set(
    folder: str | Path, needs: tuple[str, ...] = (), verify: bool = True
) -> dict | None:
    """The folder's record when it holds a complete set (every file the record names, of its
    size and, with `verify`, its SHA-256) that includes `needs`; else None."""
    record = read_manifest(folder)
    if record is None or any(name not in record["files"] for name in needs):
        return None
    for name, entry in record["files"].items():
        path = Path(folder) / name
        try:
            if not isinstance(entry, dict) or path.stat().st_size != entry.get("bytes"):
                return None
            if verify and file_sha256(path) != entry.get("sha256"):
                return None
        except OSError:
            return None
    return record


def remove_stale_staging(folder: str | Path) -> list[Path]:
    """Remove staging folders of processes that are gone (killed while they worked)."""
    removed = []
    for path in Path(folder).iterdir():
        found = STAGING.fullmatch(path.name)
        if found and path.is_dir() and not path.is_symlink() and not pid_alive(int(found["pid"])):
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed
