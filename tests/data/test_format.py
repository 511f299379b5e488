"""RopeData validation, exact save/load round trip, atomic writes and bad files."""

from __future__ import annotations

import dataclasses
import errno
import os

import h5py
import numpy as np
import pytest

from ropedyn.data import (
    FORMAT_NAME,
    DatasetError,
    RopeData,
    load_dataset,
    read_attrs,
    save_dataset,
)

ARRAYS = ("masks", "actions", "valid", "episode_starts", "centrelines", "sim_states")
META = ("source", "seed", "settings", "camera")


def assert_same(a: RopeData, b: RopeData) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape, name
            np.testing.assert_array_equal(x, y, err_msg=name)
    for name in META:
        assert getattr(a, name) == getattr(b, name), name


@pytest.mark.parametrize("extras", [True, False])
def test_round_trip_is_exact(tmp_path, make_rope, extras):
    data = make_rope(extras=extras)
    path = save_dataset(tmp_path / "d.h5", data)
    assert_same(load_dataset(path), data)
    attrs = read_attrs(path)
    assert attrs["format"] == FORMAT_NAME and attrs["format_version"] == 1
    assert (attrs["n_frames"], attrs["n_episodes"]) == (9, 2)
    assert attrs["centreline_vertices"] == (7 if extras else None)
    assert attrs["settings"] == data.settings and attrs["camera"] == data.camera


def test_the_same_data_writes_the_same_bytes(tmp_path, make_rope):
    """No time stamps in the file: a dataset's sha256 depends on its content only."""
    data = make_rope(extras=True)
    a, b = save_dataset(tmp_path / "a.h5", data), save_dataset(tmp_path / "b.h5", data)
    with h5py.File(a) as f:
        names = list(f)
        assert set(names) == set(ARRAYS)
        for name in names:  # HDF5 writes a time here unless told not to (0: none)
            info = h5py.h5o.get_info(f[name].id)
            assert (info.ctime, info.mtime) == (0, 0), name
    assert a.read_bytes() == b.read_bytes()


def test_uncompressed_and_dtypes_on_disk(tmp_path, data):
    path = save_dataset(tmp_path / "d.h5", data, compression=None)
    with h5py.File(path) as f:
        assert f["masks"].dtype == np.uint8 and f["valid"].dtype == np.uint8
        assert f["actions"].dtype == np.float32 and f["episode_starts"].dtype == np.int64
    assert_same(load_dataset(path), data)


def test_episode_helpers(data):
    assert (data.n_frames, data.n_episodes) == (9, 2)
    np.testing.assert_array_equal(data.episode_lengths(), [5, 4])
    np.testing.assert_array_equal(data.episode_of_frame(), [0] * 5 + [1] * 4)
    np.testing.assert_array_equal(data.transition_mask(), [1, 1, 1, 1, 0, 1, 1, 1, 0])
    np.testing.assert_array_equal(data.valid_transitions(), [0, 1, 3, 5, 6, 7])


def test_concat_offsets_episodes(make_rope):
    a, b = make_rope((5, 4), seed=1), make_rope((3,), invalid=(), seed=2)
    c = RopeData.concat([a, b])
    np.testing.assert_array_equal(c.episode_starts, [0, 5, 9])
    np.testing.assert_array_equal(c.masks, np.concatenate([a.masks, b.masks]))
    assert c.seed == -1 and c.settings == {"parts": [a.settings, b.settings]}
    assert RopeData.concat([a, b], seed=7).seed == 7


def test_first_episodes_is_the_files_prefix(make_rope):
    a, b = make_rope((5, 4), seed=1), make_rope((3,), invalid=(), seed=2)
    both = RopeData.concat([a, b], seed=3)
    assert_same(both.first_episodes(2), dataclasses.replace(a, seed=3, settings=both.settings))
    one = both.first_episodes(1)
    assert one.n_frames == 5 and one.valid[-1] == 0 and one.centrelines.shape[0] == 5
    assert_same(both.first_episodes(2).first_episodes(1), one)
    assert_same(both.first_episodes(3), both)
    for bad in (0, 4, 1.5, True):
        with pytest.raises(DatasetError, match=r"first_episodes: n must be an integer in \[1, 3\]"):
            both.first_episodes(bad)


def test_atomic_write_keeps_old_file(tmp_path, data, make_rope, monkeypatch):
    path = save_dataset(tmp_path / "d.h5", data)
    before = path.read_bytes()
    real = h5py.Group.create_dataset
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(args)
        if len(calls) == 2:  # after masks are written, in the middle of the file
            raise RuntimeError("disk full")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        save_dataset(path, make_rope(seed=5))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]
    calls.clear()
    with pytest.raises(RuntimeError):
        save_dataset(tmp_path / "new.h5", data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_names_the_file_and_leaves_no_temporary_file(tmp_path, data):
    path = tmp_path / "d.h5"
    # This process's temporary file writes to /dev/full, which is always full.
    (tmp_path / f".d.h5.tmp-{os.getpid()}").symlink_to("/dev/full")
    with pytest.raises(OSError, match=f"No space left on device: '{path}'") as caught:
        save_dataset(path, data)
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(path)
    assert sorted(tmp_path.iterdir()) == []


def test_a_folder_is_not_overwritten(tmp_path, data):
    (tmp_path / "d.h5").mkdir()
    with pytest.raises(DatasetError, match="d.h5 is a folder"):
        save_dataset(tmp_path / "d.h5", data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found: .*nope.h5"):
        load_dataset(tmp_path / "nope.h5")


def test_random_bytes_and_truncated(tmp_path, data):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(DatasetError, match="junk.h5 is not a readable HDF5"):
        load_dataset(junk)
    good = save_dataset(tmp_path / "good.h5", data).read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(good[: len(good) // 2])
    with pytest.raises(DatasetError, match="cut.h5"):
        load_dataset(cut)


def test_corrupt_chunk(tmp_path, data):
    path = save_dataset(tmp_path / "d.h5", data)
    with h5py.File(path) as f:
        info = f["masks"].id.get_chunk_info(0)
    raw = bytearray(path.read_bytes())
    raw[info.byte_offset : info.byte_offset + info.size] = b"\xff" * info.size
    path.write_bytes(bytes(raw))
    read_attrs(path)  # the header is intact
    with pytest.raises(DatasetError, match="d.h5 is not a readable HDF5 file"):
        load_dataset(path)


def rewrite(path, fn):
    with h5py.File(path, "r+") as f:
        fn(f)
    return path


def test_wrong_format_and_version(tmp_path, data):
    p = save_dataset(tmp_path / "d.h5", data)
    rewrite(p, lambda f: f.attrs.__setitem__("format", "something-else"))
    with pytest.raises(
        DatasetError,
        match="not a ropedyn-dataset file: 'format' is 'something-else'",
    ):
        load_dataset(p)
    p = save_dataset(tmp_path / "d.h5", data)
    rewrite(p, lambda f: f.attrs.__setitem__("format_version", 2))
    with pytest.raises(DatasetError, match="format_version 2; .* only format_version 1"):
        read_attrs(p)


def test_missing_dataset_and_wrong_shape(tmp_path, data):
    p = rewrite(save_dataset(tmp_path / "d.h5", data), lambda f: f.__delitem__("valid"))
    with pytest.raises(DatasetError, match="no 'valid' dataset"):
        load_dataset(p)

    def shrink(f):
        del f["actions"]
        f["actions"] = np.zeros((9, 3), np.float32)

    p = rewrite(save_dataset(tmp_path / "d.h5", data), shrink)
    with pytest.raises(DatasetError, match=r"d.h5: actions must have shape \(9, 4\)"):
        load_dataset(p)


def test_datasets_stored_outside_the_file_are_refused(tmp_path, data):
    """External links, soft links, external raw storage and virtual datasets would read other
    files (or /dev/zero) on this machine: refused by name, before any array is read."""
    other = save_dataset(tmp_path / "other.h5", data)
    raw = tmp_path / "raw.bin"
    raw.write_bytes(b"x" * 4096)

    def external_link(f):
        del f["actions"]
        f["actions"] = h5py.ExternalLink(str(other), "/actions")

    def soft_link(f):
        f.move("actions", "stored_actions")
        f["actions"] = h5py.SoftLink("/stored_actions")

    def external_storage(f):
        del f["valid"]
        f.create_dataset("valid", shape=(9,), dtype=np.uint8, external=[(str(raw), 0, 9)])

    def virtual(f):
        layout = h5py.VirtualLayout(shape=f["valid"].shape, dtype=f["valid"].dtype)
        layout[:] = h5py.VirtualSource(str(other), "valid", shape=f["valid"].shape)
        del f["valid"]
        f.create_virtual_dataset("valid", layout)

    for change, message in (
        (external_link, "'actions' is an external link"),
        (soft_link, "'actions' is a soft link"),
        (external_storage, "'valid' is stored in another file"),
        (virtual, "'valid' is a virtual dataset"),
    ):
        p = rewrite(save_dataset(tmp_path / "d.h5", data), change)
        for read in (load_dataset, read_attrs):
            with pytest.raises(DatasetError, match=message):
                read(p)


def test_layouts_and_attributes_are_checked_before_anything_is_read(tmp_path, data):
    """A scalar `masks`, a 1-D `sim_states` or an array `seed` once crashed `read_attrs`; each
    is now named, by the file's metadata, by both readers."""
    n = data.n_frames

    def replace_with(name, value):
        def change(f):
            del f[name]
            f[name] = value

        return change

    def seed_array(f):
        f.attrs["seed"] = np.array([1, 2])

    def text_masks(f):
        del f["masks"]
        f.create_dataset("masks", data=np.full((n, 50, 50), b"a", dtype="S1"))

    for change, message in (
        (replace_with("masks", 3), r"'masks' must have 3 dimensions, got shape \(\)"),
        (replace_with("sim_states", np.zeros(n)), r"'sim_states' must have 2 dimensions"),
        (replace_with("valid", np.ones(n + 5, bool)), rf"'valid' has {n + 5} rows for {n} frames"),
        (seed_array, r"attribute 'seed' must be an integer, got array\(\[1, 2\]\)"),
        (text_masks, r"'masks' must hold numbers, got dtype \|S1"),
    ):
        p = rewrite(save_dataset(tmp_path / "d.h5", data), change)
        for read in (load_dataset, read_attrs):
            with pytest.raises(DatasetError, match=message):
                read(p)


def test_a_file_declaring_more_than_it_holds_is_refused_before_allocating(
    tmp_path, data, monkeypatch
):
    """A few kB of file whose `masks` declare 25 GB of chunks never written once read as
    zeros until memory ran out; and a file too large for this machine's memory is named."""

    def unwritten_chunks(f):
        del f["masks"]
        f.create_dataset("masks", shape=(10**7, 50, 50), dtype="u1", chunks=(1, 50, 50))

    p = rewrite(save_dataset(tmp_path / "d.h5", data), unwritten_chunks)
    assert p.stat().st_size < 1_000_000
    for read in (load_dataset, read_attrs):
        with pytest.raises(
            DatasetError, match=r"'masks' declares 25.0 GB but the file stores 0 bytes"
        ):
            read(p)
    from ropedyn import machine

    good = save_dataset(tmp_path / "good.h5", data)
    monkeypatch.setattr(machine, "available_memory", lambda: 1000)
    with pytest.raises(DatasetError, match=r"declares .* of data, more than the 1.0 kB of memory"):
        load_dataset(good)


def replaced(data, **kw):
    return dataclasses.replace(data, **kw)


def test_bad_values(data):
    u = data.actions.copy()
    u[3, 2] = np.nan
    with pytest.raises(DatasetError, match="actions row 3 is not finite"):
        replaced(data, actions=u)
    u = data.actions.copy()
    u[1, 0] = 60.0
    with pytest.raises(DatasetError, match=r"actions row 1 \(valid\) x=60"):
        replaced(data, actions=u)
    u[1, 0] = 25.0
    u[2, 2] = 0.5  # row 2 is invalid: out of range is allowed there
    replaced(data, actions=u)
    m = data.masks.copy()
    m[4, 10, 11] = 2
    with pytest.raises(DatasetError, match=r"masks must be 0 or 1, found 2 at index \(4, 10, 11\)"):
        replaced(data, masks=m)


def test_centrelines_and_states_must_be_finite_and_physical(tmp_path, data):
    """NaN or 1e30 centrelines once loaded unchecked, and plan.json then held a bare NaN,
    which is not JSON."""
    for value in (np.nan, 1e30):
        lines = data.centrelines.copy()
        lines[2, 5, 0] = value
        with pytest.raises(DatasetError, match=r"centrelines row 2 holds values that are NaN, inf"):
            replaced(data, centrelines=lines)
    states = data.sim_states.copy()
    states[4, 0] = np.inf
    with pytest.raises(
        DatasetError, match=r"sim_states row 4 holds values that are NaN or infinite"
    ):
        replaced(data, sim_states=states)
    p = save_dataset(tmp_path / "d.h5", data)
    with h5py.File(p, "r+") as f:
        f["centrelines"][1, 0, 1] = np.nan
    with pytest.raises(DatasetError, match=r"d.h5: centrelines row 1 holds values"):
        load_dataset(p)


@pytest.mark.parametrize(
    "starts, message",
    [
        ([1, 5], "must start at 0"),
        ([0, 5, 5], r"strictly increasing: episode_starts\[2\]=5 follows 5"),
        ([0, 9], "episode_starts\\[-1\\]=9 is not below 9 frames"),
        ([], "non-empty"),
        ([0, 3], r"valid\[2\] is True but frame 2 is an episode's last frame"),
    ],
)
def test_bad_episode_starts(data, starts, message):
    valid = data.valid.copy()
    valid[2] = True
    with pytest.raises(DatasetError, match=message):
        replaced(data, episode_starts=np.array(starts, dtype=np.int64), valid=valid)


def test_last_frame_must_be_invalid(data):
    valid = data.valid.copy()
    valid[4] = True
    with pytest.raises(DatasetError, match=r"valid\[4\] is True"):
        replaced(data, valid=valid)
