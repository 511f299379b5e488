"""The reference-layout importer: round trip through write_reference_layout, and bad folders."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from ropedyn.actions import to_reference
from ropedyn.cli import main
from ropedyn.data import DatasetError, import_reference, load_dataset, write_reference_layout
from ropedyn.data.reference import ACTIONS_FILE


@pytest.fixture
def ref(tmp_path, make_rope):
    """A reference folder of 8 images; transition 2 invalid. Returns (folder, data)."""
    data = make_rope((8,), invalid=(2,), extras=False)
    return write_reference_layout(tmp_path / "ref", data.masks, data.actions, data.valid), data


def rows(folder):
    return np.load(folder / ACTIONS_FILE)


def test_round_trip(ref):
    folder, data = ref
    out = import_reference(folder)
    np.testing.assert_array_equal(out.masks, data.masks)  # these masks survive JPEG exactly
    np.testing.assert_allclose(out.actions, data.actions, atol=1e-6)
    np.testing.assert_array_equal(out.valid, data.valid)
    assert out.episode_starts.tolist() == [0, 3] and out.source == "reference"  # after row 2
    assert out.settings["n_images"] == 8 and out.settings["threshold"] == 0.3
    assert out.settings["n_episodes"] == 2 and out.settings["n_jumps"] == 0


def test_cli_writes_dataset(ref, tmp_path, capsys):
    folder, data = ref
    assert main(["import-reference", str(folder), "--out", str(tmp_path / "r.h5")]) == 0
    assert "8 frames, 6 of 7 valid, 2 episodes (0 started at a jump" in capsys.readouterr().out
    np.testing.assert_array_equal(load_dataset(tmp_path / "r.h5").masks, data.masks)


def test_cli_refuses_to_overwrite_and_to_write_a_folder(ref, tmp_path, capsys, dead_pid):
    folder, data = ref
    out = tmp_path / "r.h5"
    out.write_bytes(b"an earlier import")
    assert main(["import-reference", str(folder), "--out", str(out)]) == 2
    assert f"{out} already exists; pass --overwrite" in capsys.readouterr().err
    assert out.read_bytes() == b"an earlier import"
    stale = tmp_path / f".r.h5.tmp-{dead_pid}"  # left by an import that was killed
    stale.write_bytes(b"half a file")
    assert main(["import-reference", str(folder), "--out", str(out), "--overwrite"]) == 0
    np.testing.assert_array_equal(load_dataset(out).masks, data.masks)
    assert not stale.exists()
    assert main(["import-reference", str(folder), "--out", str(tmp_path)]) == 2
    assert f"--out {tmp_path} is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5", "ref"]


def test_short_action_file_is_padded_and_last_row_forced_invalid(ref):
    folder, data = ref
    r = rows(folder)
    r[-1, 4] = 1.0  # the last image's row claims valid: it leads nowhere
    np.save(folder / ACTIONS_FILE, r)
    assert not import_reference(folder).valid[-1]
    np.save(folder / ACTIONS_FILE, r[:-1])
    out = import_reference(folder)
    assert out.n_frames == 8 and not out.valid[-1] and not out.actions[-1].any()


def test_invalid_rows_keep_usable_actions_and_zero_garbage(ref):
    folder, data = ref
    r = rows(folder)
    r[2, 3] = 9.0  # invalid row with l = 9 m: zeroed
    r[4, 4] = 0.0  # a usable action flagged invalid: kept
    r[5, :4] = np.nan
    r[5, 4] = 0.0  # NaN in an invalid row: zeroed
    np.save(folder / ACTIONS_FILE, r)
    out = import_reference(folder)
    assert not out.actions[[2, 5]].any() and not out.valid[[2, 4, 5]].any()
    np.testing.assert_allclose(out.actions[4], data.actions[4], atol=1e-6)
    assert out.settings["n_invalid_zeroed"] == 2


def test_errors_in_actions(ref, tmp_path):
    folder, _ = ref
    r = rows(folder)
    bad = r.copy()
    bad[3, 0] = np.nan
    np.save(folder / ACTIONS_FILE, bad)
    with pytest.raises(DatasetError, match="row 3 is flagged valid but holds"):
        import_reference(folder)
    bad = r.copy()
    bad[1, 3] = 0.5
    np.save(folder / ACTIONS_FILE, bad)
    with pytest.raises(DatasetError, match="row 1 l=0.5 .* flagged valid"):
        import_reference(folder)
    np.save(folder / ACTIONS_FILE, r[:5])
    with pytest.raises(DatasetError, match="has 5 action rows for 8 images"):
        import_reference(folder)
    np.save(folder / ACTIONS_FILE, r[:, :4])
    with pytest.raises(DatasetError, match=r"\(N, 5\) .* got shape \(8, 4\)"):
        import_reference(folder)
    np.save(folder / ACTIONS_FILE, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(DatasetError, match="cannot read the action array"):
        import_reference(folder)
    (folder / ACTIONS_FILE).unlink()
    with pytest.raises(FileNotFoundError, match=f"no {ACTIONS_FILE}"):
        import_reference(folder)
    with pytest.raises(FileNotFoundError, match="reference folder not found"):
        import_reference(tmp_path / "nowhere")


def test_errors_in_images(ref):
    folder, _ = ref
    (folder / "img_00003.jpg").rename(folder / "moved.jpg")
    with pytest.raises(DatasetError, match="img_00003.jpg is missing"):
        import_reference(folder)
    (folder / "moved.jpg").write_bytes(b"not a jpeg at all")
    (folder / "moved.jpg").rename(folder / "img_00003.jpg")
    with pytest.raises(DatasetError, match="img_00003.jpg: cannot read the image"):
        import_reference(folder)
    good = (folder / "img_00000.jpg").read_bytes()
    (folder / "img_00003.jpg").write_bytes(good[: len(good) // 2])  # truncated
    with pytest.raises(DatasetError, match="img_00003.jpg: cannot read the image"):
        import_reference(folder)
    (folder / "img_00003.jpg").write_bytes(good)
    Image.new("L", (240, 240), 0).save(folder / "img_00005.jpg")
    with pytest.raises(DatasetError, match="img_00005.jpg is 240x240 pixels.*resize=True"):
        import_reference(folder)


def png_header_claiming(width: int, height: int) -> bytes:
    """A 1x1 PNG whose header says width x height (its CRC fixed): what a decompression bomb
    looks like to a reader that trusts the header."""
    import io
    import struct
    import zlib

    buffer = io.BytesIO()
    Image.new("L", (1, 1), 0).save(buffer, format="PNG")
    raw = bytearray(buffer.getvalue())
    start = raw.index(b"IHDR")
    raw[start + 4 : start + 12] = struct.pack(">II", width, height)
    crc = zlib.crc32(bytes(raw[start : start + 17]))
    raw[start + 17 : start + 21] = struct.pack(">I", crc)
    return bytes(raw)


def test_images_too_large_and_files_that_block_are_refused_before_reading(ref):
    """A 20000 x 20000 image once gave Pillow's DecompressionBombError as a traceback, and a
    FIFO among the images blocked the import forever."""
    import os
    import threading

    folder, _ = ref
    (folder / "img_00002.jpg").write_bytes(png_header_claiming(20000, 20000))
    with pytest.raises(DatasetError, match=r"img_00002.jpg is too large to decode .*; at most"):
        import_reference(folder)
    (folder / "img_00002.jpg").write_bytes(png_header_claiming(5000, 4000))
    with pytest.raises(DatasetError, match=r"img_00002.jpg is 5000x4000 pixels; at most"):
        import_reference(folder)
    (folder / "img_00002.jpg").unlink()
    fifo = folder / "img_00002.jpg"
    os.mkfifo(fifo)

    def unblock() -> None:  # should the check ever regress, a reader fails instead of hanging
        with open(fifo, "wb"):
            pass

    threading.Thread(target=unblock, daemon=True).start()
    with pytest.raises(DatasetError, match=r"img_00002.jpg is a FIFO; only regular files"):
        import_reference(folder)
    with open(fifo, "rb"):  # let the helper finish
        pass


def test_resize_from_240(tmp_path, ref):
    folder, data = ref
    big = np.kron(data.masks[5], np.ones((5, 5), np.uint8))  # 250x250 blocks, then 240x240
    Image.fromarray(big[5:245, 5:245] * 255).save(folder / "img_00005.jpg", quality=95)
    out = import_reference(folder, resize=True)
    assert out.masks[5].sum() > 0.8 * data.masks[5].sum()
    assert out.settings["resize"] is True


def test_threshold_checked(ref):
    with pytest.raises(ValueError, match="threshold must lie in"):
        import_reference(ref[0], threshold=1.5)


def test_layout_writer_names_files(tmp_path, make_rope):
    data = make_rope((3,), invalid=(), extras=False)
    folder = write_reference_layout(tmp_path / "x", data.masks, data.actions[:2], data.valid[:2])
    assert sorted(p.name for p in folder.iterdir()) == [
        "img_00000.jpg",
        "img_00001.jpg",
        "img_00002.jpg",
        ACTIONS_FILE,
    ]
    np.testing.assert_allclose(rows(folder), to_reference(data.actions[:2], data.valid[:2]))


def test_episodes_start_after_invalid_rows_and_at_jumps(tmp_path, make_rope, capsys):
    data = make_rope((6, 6), invalid=(2,), extras=False)  # rows 2 and 5 (episode end) invalid
    masks, actions, valid = data.masks.copy(), data.actions.copy(), data.valid.copy()
    valid[5], actions[5] = True, (25.0, 25.0, 0.05, 1.0)  # the layout shows no episode end
    masks[6:] = np.roll(masks[6:], -12, axis=1)  # the second episode 12 rows up: a jump
    masks[6:, 38:] = 0  # (what wrapped round)
    folder = write_reference_layout(tmp_path / "ref", masks, actions, valid)
    out = import_reference(folder)
    assert out.episode_starts.tolist() == [0, 3, 6]  # after invalid row 2, at the jump 5 -> 6
    assert out.valid.tolist() == [1, 1, 0, 1, 1, 0, 1, 1, 1, 1, 1, 0]
    np.testing.assert_allclose(out.actions[5], actions[5], atol=1e-6)  # kept, now invalid
    assert out.settings["n_jumps"] == 1 and out.settings["max_jump_px"] == 6.0
    assert out.settings["n_valid"] == 9
    kept = import_reference(folder, max_jump_px=float("inf"))  # the jump rule turned off
    assert kept.episode_starts.tolist() == [0, 3] and kept.valid[5]
    assert kept.settings["max_jump_px"] is None  # strict JSON in the file
    assert import_reference(folder, max_jump_px=100.0).episode_starts.tolist() == [0, 3]
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="max_jump_px must be > 0"):
            import_reference(folder, max_jump_px=bad)
    argv = ["import-reference", str(folder), "--out", str(tmp_path / "r.h5")]
    assert main([*argv, "--max-jump-px", "0"]) == 2
    assert "--max-jump-px must be > 0" in capsys.readouterr().err
    assert not (tmp_path / "r.h5").exists()
    assert main(argv) == 0
    assert "12 frames, 9 of 11 valid, 3 episodes (1 started at a jump" in capsys.readouterr().out
    assert main([*argv, "--overwrite", "--max-jump-px", "inf"]) == 0
    assert load_dataset(tmp_path / "r.h5").settings["max_jump_px"] is None
    assert "2 episodes (jump rule off)" in capsys.readouterr().out


def test_an_empty_mask_after_a_rope_is_a_jump(tmp_path, make_rope):
    data = make_rope((5,), invalid=(), extras=False)
    masks = data.masks.copy()
    masks[3] = 0  # the rope left the view
    folder = write_reference_layout(tmp_path / "ref", masks, data.actions, data.valid)
    out = import_reference(folder)
    assert out.episode_starts.tolist() == [0, 3, 4] and out.settings["n_jumps"] == 2


def test_valid_flags_must_be_0_or_1(ref):
    folder, _ = ref
    r = rows(folder)
    for flag in (0.5, 2.0, np.nan, -1.0):
        bad = r.copy()
        bad[3, 4] = flag
        bad[6, 4] = 0.5
        np.save(folder / ACTIONS_FILE, bad)
        with pytest.raises(DatasetError, match=rf"row 3 has the valid flag {flag!r}; .* 0 or 1 "):
            import_reference(folder)
    bad = r.copy()
    bad[-1, 4] = np.nan  # the last row too, although its flag is forced to 0
    np.save(folder / ACTIONS_FILE, bad)
    with pytest.raises(DatasetError, match=r"row 7 has the valid flag nan; .*\(1 rows are"):
        import_reference(folder)


def test_random_bytes_are_not_a_npy_file(ref, capsys, tmp_path):
    folder, _ = ref
    (folder / ACTIONS_FILE).write_bytes(np.random.default_rng(0).bytes(300))
    with pytest.raises(DatasetError, match=r"is not a valid \.npy file \(no NumPy header"):
        import_reference(folder)
    (folder / ACTIONS_FILE).write_bytes(b"")
    assert main(["import-reference", str(folder), "--out", str(tmp_path / "r.h5")]) == 2
    err = capsys.readouterr().err
    assert "is not a valid .npy file" in err and "pickled" not in err
