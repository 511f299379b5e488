"""Read the reference dataset layout (`ropedyn import-reference DIR --out FILE.h5`).

The layout itself: docs/design.md, Data.

The layout is a folder of 50x50 grey images `img_00000.jpg`, `img_00001.jpg`, ... and
`simplified_clean_actions_all_size50.npy` with rows (x, y, theta, l, valid); row i is the
action taken at image i, leading to image i + 1. The layout has no episode boundaries, so
they are recovered from what it shows (docs/dataset-format.md): a new episode starts after
every invalid row, and after every row flagged valid whose two masks are farther apart than
one drag can move a rope (symmetric Chamfer distance above `max_jump_px`, 6 px by default);
such a row is then stored as invalid. Invalid transitions stay in the data with valid False,
as everywhere in this project.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import numpy as np
from PIL import Image

from ropedyn.actions import IMAGE_SIZE, from_reference, to_reference
from ropedyn.data.format import (
    DatasetError,
    RopeData,
    actions_in_bounds,
    describe_bad_action,
)

ACTIONS_FILE = "simplified_clean_actions_all_size50.npy"
IMAGE_NAME = re.compile(r"img_(\d{5})\.jpg")
DEFAULT_THRESHOLD = 0.3  # the reference preprocessing binarised at > 0.3
# Largest symmetric Chamfer distance (pixels) between the masks of one transition. Measured on
# this project's simulator (20,000 transitions, docs/dataset-format.md): valid transitions had
# at most 9.9 px and 3 above 6 px; consecutive frames across an episode reset had a median of
# 7.0 px and 59 % above 6 px.
DEFAULT_MAX_JUMP_PX = 6.0
NPY_MAGIC = b"\x93NUMPY"


def image_name(i: int) -> str:
    return f"img_{i:05d}.jpg"


def list_images(directory: Path) -> list[Path]:
    """The image files of a reference folder in index order; a gap in the sequence is an error."""
    found = {int(m.group(1)): p for p in directory.iterdir() if (m := IMAGE_NAME.fullmatch(p.name))}
    if not found:
        raise DatasetError(f"{directory} has no images named like {image_name(0)}")
    last = max(found)
    if len(found) != last + 1:
        missing = next(i for i in range(last + 1) if i not in found)
        raise DatasetError(
            f"{directory}: {image_name(missing)} is missing from the image sequence "
            f"({len(found)} images up to {image_name(last)})"
        )
    return [found[i] for i in range(last + 1)]


MAX_IMAGE_PIXELS = 4096 * 4096
"""The largest image decoded: masks are 50 x 50, and a reference frame a few hundred pixels a
side; a 20000 x 20000 image would take 400 MB before it could be refused."""


def check_regular_file(path: Path) -> None:
    """A DatasetError for a FIFO, a device or a socket, which would block or never end when
    read, before it is opened."""
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        raise DatasetError(f"{path}: cannot be read: {err.strerror}") from err
    if not stat.S_ISREG(mode):
        kind = (
            "a FIFO"
            if stat.S_ISFIFO(mode)
            else "a device"
            if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "not a regular file"
        )
        raise DatasetError(f"{path} is {kind}; only regular files are read")


def read_mask(path: Path, threshold: float = DEFAULT_THRESHOLD, resize: bool = False) -> np.ndarray:
    """One image -> (50, 50) uint8 mask: grey levels scaled to [0, 1], then > threshold."""
    check_regular_file(path)
    unreadable = (OSError, SyntaxError, ValueError, Image.DecompressionBombError)
    try:
        im = Image.open(path)
    except Image.DecompressionBombError as err:  # Pillow's own refusal, far above ours
        raise DatasetError(
            f"{path} is too large to decode ({err}); at most {MAX_IMAGE_PIXELS:,} pixels are "
            "decoded"
        ) from None
    except unreadable as err:
        raise DatasetError(f"{path}: cannot read the image (corrupt?): {err}") from err
    with im:
        w, h = im.size  # from the header: checked before anything is decoded
        if w * h > MAX_IMAGE_PIXELS:
            raise DatasetError(
                f"{path} is {w}x{h} pixels; at most {MAX_IMAGE_PIXELS:,} pixels are decoded "
                f"(masks are {IMAGE_SIZE}x{IMAGE_SIZE})"
            )
        try:
            im.load()  # decode now, so a truncated file fails here and names itself
            grey = im.convert("L")
        except unreadable as err:
            raise DatasetError(f"{path}: cannot read the image (corrupt?): {err}") from err
    if grey.size != (IMAGE_SIZE, IMAGE_SIZE):
        if not resize:
            w, h = grey.size
            raise DatasetError(
                f"{path} is {w}x{h} pixels, expected {IMAGE_SIZE}x{IMAGE_SIZE} "
                "(import with resize=True to resize it bilinearly, as the reference "
                "preprocessing did)"
            )
        grey = grey.resize((IMAGE_SIZE, IMAGE_SIZE), Image.Resampling.BILINEAR)
    return (np.asarray(grey, dtype=np.float32) / 255.0 > threshold).astype(np.uint8)


def read_reference_actions(path: Path, n_images: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """Actions (F, 4) float32 and valid (F,) bool for F images, and counts for the settings.

    Accepts F rows (the last one's valid is forced False: its image leads nowhere) or F - 1
    (padded). Invalid rows may hold garbage: their action is kept when it is finite and in
    bounds, else zeroed. A valid row with NaN or out of bounds, and a valid flag other than 0
    or 1, are errors naming the row.
    """
    check_regular_file(path)
    with open(path, "rb") as fh:
        magic = fh.read(len(NPY_MAGIC))
    if magic != NPY_MAGIC:  # np.load would try to unpickle it and call it pickled data
        raise DatasetError(
            f"{path} is not a valid .npy file (no NumPy header; it starts with {magic!r})"
        )
    try:
        rows = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise DatasetError(f"{path}: cannot read the action array: {err}") from err
    if rows.ndim != 2 or rows.shape[1] != 5 or not np.issubdtype(rows.dtype, np.number):
        raise DatasetError(
            f"{path} must hold a numeric (N, 5) array of rows (x, y, theta, l, valid), "
            f"got shape {rows.shape} of {rows.dtype}"
        )
    flags = rows[:, 4]
    odd = np.flatnonzero(~np.isin(flags, (0, 1)))  # NaN, 0.5, 2.0: neither valid nor invalid
    if odd.size:
        i = int(odd[0])
        raise DatasetError(
            f"{path}: row {i} has the valid flag {float(flags[i])!r}; a flag must be 0 or 1 "
            f"({odd.size} rows are neither)"
        )
    n_rows = rows.shape[0]
    if n_rows not in (n_images, n_images - 1):
        raise DatasetError(
            f"{path} has {n_rows} action rows for {n_images} images; expected "
            f"{n_images} (one per image) or {n_images - 1}"
        )
    with np.errstate(invalid="ignore"):
        u, valid = from_reference(rows)
    valid[n_images - 1 :] = False  # the last image leads nowhere, whatever its row says
    in_bounds = actions_in_bounds(u)
    for i in np.flatnonzero(valid & ~in_bounds):
        if not np.isfinite(rows[i]).all():
            raise DatasetError(f"{path}: row {i} is flagged valid but holds {rows[i].tolist()}")
        message = describe_bad_action(u[i], f"row {i}")
        raise DatasetError(f"{path}: {message}, yet the row is flagged valid")
    n_zeroed = int((~in_bounds & ~(u == 0).all(axis=1)).sum())  # rows not already zero
    u[~in_bounds] = 0.0  # only invalid rows get here
    pad = n_images - n_rows
    u = np.concatenate([u, np.zeros((pad, 4))])
    valid = np.concatenate([valid, np.zeros(pad, dtype=bool)])
    valid[-1] = False
    u[-1] = 0.0  # the format's convention for an episode's last frame
    counts = {"n_action_rows": n_rows, "n_invalid_zeroed": n_zeroed}
    return u.astype(np.float32), valid, counts


def recover_episodes(
    masks: np.ndarray, valid: np.ndarray, max_jump_px: float = DEFAULT_MAX_JUMP_PX
) -> tuple[np.ndarray, np.ndarray]:
    """Episode starts (E,) int64 and the rows (J,) int64 cut at a jump, of F frames.

    masks: (F, 50, 50) 0/1; valid: (F,) bool, the rows' flags. A new episode starts at frame
    i + 1 after every invalid row i, and after every valid row whose masks i and i + 1 are
    more than `max_jump_px` apart (symmetric Chamfer distance; an empty mask beside a rope
    counts as 70.7 px): one drag cannot have done that, so the frames are not one episode.
    `max_jump_px` inf turns the second rule off.
    """
    if not max_jump_px > 0:  # NaN fails too
        raise ValueError(f"max_jump_px must be > 0 (inf: no jump rule), got {max_jump_px}")
    rows = np.flatnonzero(valid[:-1])  # candidate rows; invalid ones end an episode anyway
    jumps = np.zeros(0, dtype=np.int64)
    if rows.size and np.isfinite(max_jump_px):
        import torch

        from ropedyn.evaluation.metrics import chamfer_px  # the one home of the distance

        distance = chamfer_px(torch.from_numpy(masks[rows]), torch.from_numpy(masks[rows + 1]))
        jumps = rows[distance.numpy() > max_jump_px].astype(np.int64)
    ends = np.union1d(np.flatnonzero(~valid[:-1]), jumps)  # rows i after which i + 1 starts
    return np.concatenate([[0], ends + 1]).astype(np.int64), jumps


def import_reference(
    directory: str | Path,
    threshold: float = DEFAULT_THRESHOLD,
    resize: bool = False,
    max_jump_px: float = DEFAULT_MAX_JUMP_PX,
) -> RopeData:
    """Read a reference folder into a `RopeData` (source "reference") whose episodes are
    recovered by `recover_episodes`; rows cut at a jump are stored as invalid."""
    directory = Path(directory)
    if not directory.exists():
        raise FileNotFoundError(f"reference folder not found: {directory}")
    if not directory.is_dir():
        raise DatasetError(f"{directory} is not a folder")
    if not 0.0 <= threshold < 1.0:
        raise ValueError(f"threshold must lie in [0, 1), got {threshold}")
    if not max_jump_px > 0:
        raise ValueError(f"max_jump_px must be > 0 (inf: no jump rule), got {max_jump_px}")
    actions_path = directory / ACTIONS_FILE
    if not actions_path.is_file():
        raise FileNotFoundError(f"{directory} has no {ACTIONS_FILE} (the reference actions)")
    images = list_images(directory)
    # Actions first: a bad array fails before thousands of images are decoded.
    actions, valid, counts = read_reference_actions(actions_path, len(images))
    masks = np.stack([read_mask(p, threshold, resize) for p in images])
    starts, jumps = recover_episodes(masks, valid, max_jump_px)
    valid[jumps] = False  # an episode's last frame is never valid
    settings = {
        "dir": directory.name,
        "threshold": float(threshold),
        "resize": bool(resize),
        "max_jump_px": float(max_jump_px) if np.isfinite(max_jump_px) else None,  # None: off
        "n_images": len(images),
        "n_valid": int(valid.sum()),
        "n_episodes": len(starts),
        "n_jumps": len(jumps),
        **counts,
    }
    return RopeData(
        masks=masks,
        actions=actions,
        valid=valid,
        episode_starts=starts,
        source="reference",
        settings=settings,
    )


def write_reference_layout(
    directory: str | Path, masks: np.ndarray, actions_canonical: np.ndarray, valid: np.ndarray
) -> Path:
    """Write a folder in the reference layout (for tests and round trips).

    masks: (F, 50, 50) 0/1, saved as JPEG (quality 95) of mask * 255, so thin or isolated
    pixels may not survive exactly; actions_canonical: (R, 4) (x, y, l, theta), valid: (R,),
    with R = F or F - 1. Returns the folder.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for i, mask in enumerate(np.asarray(masks)):
        grey = (np.asarray(mask) * 255).astype(np.uint8)
        Image.fromarray(grey).save(directory / image_name(i), quality=95)
    np.save(directory / ACTIONS_FILE, to_reference(actions_canonical, valid), allow_pickle=False)
    return directory
