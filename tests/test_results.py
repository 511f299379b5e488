"""Result sets (`ropedyn.results`): one writer per output folder, the set published whole, a
record written last that readers trust only when every file matches it."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from ropedyn import results
from ropedyn.errors import CommandError
from ropedyn.lock import LockedError
from ropedyn.results import MANIFEST, ResultSet, complete_set


def write_set(out, files: dict[str, str], command: str = "test") -> dict:
    with ResultSet(out, command) as rs:
        for name, text in files.items():
            (rs.staging / name).parent.mkdir(parents=True, exist_ok=True)
            (rs.staging / name).write_text(text)
    return json.loads((out / MANIFEST).read_text())


def test_a_published_set_is_complete_and_its_record_names_every_file(tmp_path):
    out = tmp_path / "out"
    record = write_set(out, {"a.json": "{}", "sub/b.csv": "x,y\n"}, "evaluate")
    assert record["command"] == "evaluate"
    assert sorted(record["files"]) == ["a.json", "sub/b.csv"]
    assert record["files"]["sub/b.csv"]["bytes"] == 4
    assert complete_set(out, ("a.json",)) == record
    assert complete_set(out, ("missing.json",)) is None  # a set without what a reader needs
    assert sorted(p.name for p in out.iterdir()) == [
        "a.json",
        MANIFEST,
        "sub",
    ]  # no lock, no staging


def test_a_changed_cut_or_missing_file_makes_the_set_incomplete(tmp_path):
    out = tmp_path / "out"
    write_set(out, {"a.json": '{"x": 1}', "b.txt": "hello"})
    (out / "a.json").write_text('{"x": 2}')  # same size, other bytes
    assert complete_set(out) is None
    assert complete_set(out, verify=False) is not None  # sizes alone cannot tell
    write_set(out, {"a.json": '{"x": 1}', "b.txt": "hello"})
    (out / "b.txt").write_text("hel")
    assert complete_set(out) is None
    write_set(out, {"a.json": '{"x": 1}', "b.txt": "hello"})
    (out / "b.txt").unlink()
    assert complete_set(out) is None
    for damaged in ("", "{", "[]", '{"format": "other", "files": {}}'):
        (out / MANIFEST).write_text(damaged)
        assert complete_set(out) is None


def test_the_new_set_replaces_the_old_and_leaves_other_files_alone(tmp_path):
    out = tmp_path / "out"
    write_set(out, {"a.json": "old", "figure.png": "old"})
    (out / "notes.txt").write_text("mine")  # a file no set wrote
    write_set(out, {"a.json": "new"})
    assert (out / "a.json").read_text() == "new"
    assert not (out / "figure.png").exists()  # the old set's, not the new one's
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(complete_set(out)["files"]) == ["a.json"]


def test_an_error_before_publishing_keeps_the_old_set_whole(tmp_path):
    out = tmp_path / "out"
    old = write_set(out, {"a.json": "old", "b.csv": "old"})
    with pytest.raises(RuntimeError, match="work failed"):
        with ResultSet(out, "test") as rs:
            (rs.staging / "a.json").write_text("new")
            raise RuntimeError("work failed")
    assert (out / "a.json").read_text() == "old"
    assert complete_set(out) == old
    assert not any(p.name.startswith(".staging") for p in out.iterdir())


def test_a_crash_while_publishing_leaves_no_record_so_readers_redo_the_work(tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_set(out, {"a.json": "old", "b.csv": "old"})
    real = results.move_into_place
    calls = []

    def dies_on_the_second_file(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise KeyboardInterrupt  # the process stops between two renames
        real(src, dst)

    monkeypatch.setattr(results, "move_into_place", dies_on_the_second_file)
    with pytest.raises(KeyboardInterrupt):
        write_set(out, {"a.json": "new", "b.csv": "new"})
    assert (out / "a.json").read_text() == "new" and (out / "b.csv").read_text() == "old"
    assert not (out / MANIFEST).exists()  # a mix, and it reads as one: incomplete
    assert complete_set(out) is None


def test_a_second_writer_is_refused_while_the_first_works(tmp_path):
    out = tmp_path / "out"
    with ResultSet(out, "evaluate"):
        with pytest.raises(
            LockedError, match=f"output folder {out} is in use by process {os.getpid()}"
        ):
            with ResultSet(out, "plan"):
                pass
    write_set(out, {"a.json": "{}"})  # free again once the first is done


def test_links_are_replaced_or_refused_never_written_through(tmp_path):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    target = elsewhere / "precious.json"
    target.write_text("keep me")
    (out / "a.json").symlink_to(target)
    write_set(out, {"a.json": "result"})
    assert target.read_text() == "keep me"
    assert not (out / "a.json").is_symlink() and (out / "a.json").read_text() == "result"
    (out / "sub").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(CommandError, match="is a symbolic link"):
        write_set(out, {"sub/precious.json": "result"})
    assert target.read_text() == "keep me"


def test_a_record_naming_files_outside_the_folder_removes_nothing_there(tmp_path):
    out = tmp_path / "out"
    outside = tmp_path / "outside.txt"
    outside.write_text("keep me")
    write_set(out, {"a.json": "{}"})
    record = json.loads((out / MANIFEST).read_text())
    record["files"]["../outside.txt"] = {"bytes": 7, "sha256": "0"}
    record["files"][str(outside)] = {"bytes": 7, "sha256": "0"}
    (out / MANIFEST).write_text(json.dumps(record))
    write_set(out, {"a.json": "{}"})
    assert outside.read_text() == "keep me"


def test_staging_of_a_killed_process_is_removed_and_a_live_ones_kept(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    stale = out / f".staging-{int(dead.stdout)}"
    live = out / f".staging-{os.getppid()}"
    for folder in (stale, live):
        folder.mkdir()
        (folder / "metrics.json").write_text("{")
    write_set(out, {"a.json": "{}"})
    assert not stale.exists() and live.exists()
    assert "metrics.json" not in complete_set(out)["files"]


def test_a_refused_call_leaves_no_folder_behind(tmp_path):
    out = tmp_path / "new" / "out"
    with pytest.raises(ValueError):
        with ResultSet(out, "evaluate"):
            raise ValueError("bad input")
    assert not out.exists()


def test_out_that_is_a_file_is_refused(tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(CommandError, match="is a file, not a folder"):
        with ResultSet(path, "evaluate"):
            pass
