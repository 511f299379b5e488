"""`ropedyn info FILE`: a readable summary of a dataset file, or the same as JSON
(`ropedyn.data.info`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ropedyn.data.format import load_dataset, read_attrs
from ropedyn.data.info import format_summary, summarise


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="an HDF5 dataset written by ropedyn")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    attrs = read_attrs(args.file)  # fails fast, before loading masks, on a foreign file
    summary = summarise(load_dataset(args.file))  # a full load also validates every array
    file_keys = {"file": str(args.file), "file_bytes": args.file.stat().st_size}
    summary = {**file_keys, "compression": attrs["compression"], **summary}
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0
