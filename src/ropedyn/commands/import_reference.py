"""`ropedyn import-reference DIR --out FILE.h5`: the reference dataset layout as an HDF5
dataset (`ropedyn.data.reference`)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ropedyn.atomic import remove_stale_temps
from ropedyn.commands import options
from ropedyn.data.format import DatasetError, save_dataset
from ropedyn.data.reference import DEFAULT_MAX_JUMP_PX, DEFAULT_THRESHOLD, import_reference


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", type=Path, help="folder with img_00000.jpg ... and the .npy")
    options.add_out(parser, "HDF5 file to write")
    parser.add_argument(
        "--threshold", type=float, default=DEFAULT_THRESHOLD, help="binarise at > this"
    )
    parser.add_argument(
        "--resize", action="store_true", help="resize images that are not 50x50 (bilinear)"
    )
    parser.add_argument(
        "--max-jump-px",
        type=float,
        default=DEFAULT_MAX_JUMP_PX,
        help="a new episode starts where consecutive masks are farther apart than this "
        f"(symmetric Chamfer distance, pixels; default {DEFAULT_MAX_JUMP_PX:g}; inf: never)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    options.check_outside_package(out)
    if out.is_dir():  # both checked before thousands of images are read
        raise DatasetError(f"--out {out} is a folder; give the dataset file to write")
    if out.exists() and not args.overwrite:
        raise DatasetError(f"{out} already exists; pass --overwrite to replace it")
    if not args.max_jump_px > 0:
        raise DatasetError(f"--max-jump-px must be > 0 (inf: never), got {args.max_jump_px}")
    remove_stale_temps(out.parent, out.name)  # of an import killed while writing
    try:
        data = import_reference(
            args.dir, threshold=args.threshold, resize=args.resize, max_jump_px=args.max_jump_px
        )
    except DatasetError as err:  # its hints name import_reference()'s arguments
        raise options.in_flags(err, {"import with resize=True": "use --resize"}) from None
    save_dataset(out, data)
    n_valid, n_jumps = int(data.valid.sum()), data.settings["n_jumps"]
    if np.isfinite(args.max_jump_px):
        cuts = f"{n_jumps} started at a jump of more than {args.max_jump_px:g} px"
    else:
        cuts = "jump rule off"
    print(
        f"wrote {out}: {data.n_frames} frames, {n_valid} of {data.n_frames - 1} valid, "
        f"{data.n_episodes} episodes ({cuts})"
    )
    return 0
