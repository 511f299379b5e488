"""Wall time of `ropedyn train` as a user types it: the command's default flags.

    python benchmarks/train_command.py --data train20k.h5 --model centreline \
        [--flags "--threads 2"] [--out benchmarks/results/train_centreline.json]

Runs `ropedyn train --data DATA --out RUN --model MODEL` (a fresh run folder, then removed),
once per --flags setting ("" is the defaults), and records each wall time, the epochs the run
trained and their seconds, with the machine, in --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import machine_info, record  # benchmarks/machine.py, beside this script


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--model", default="centreline")
    parser.add_argument("--flags", action="append", default=None, help='extra flags ("" default)')
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    settings = args.flags if args.flags is not None else [""]
    out = args.out or Path(__file__).parent / "results" / f"train_{args.model}.json"
    results, machine = [], machine_info()  # the load before the first run, not after the last
    for flags in settings:
        run = Path(tempfile.mkdtemp(prefix="ropedyn-bench-")) / "run"
        command = [
            sys.executable,
            "-m",
            "ropedyn",
            "train",
            "--data",
            args.data,
            "--out",
            str(run),
            "--model",
            args.model,
            "--set",
            "train.progress=false",
            *shlex.split(flags),
        ]
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        seconds = time.perf_counter() - start
        rows = list(csv.DictReader((run / "metrics.csv").open()))
        recorded = json.loads((run / "config.json").read_text())["train"]["num_threads"]
        results.append(
            {
                "flags": flags or "(defaults)",
                "threads": recorded,  # the count `--threads auto` chose, or the one given
                "wall_s": round(seconds, 1),
                "epochs": len(rows),
                "epoch_seconds": [float(r["seconds"]) for r in rows],
            }
        )
        print(f"{flags or '(defaults)'}: {seconds:.0f} s, {len(rows)} epochs")
        shutil.rmtree(run.parent, ignore_errors=True)
    record(out, {"model": args.model, "data": args.data, "runs": results, "machine": machine})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
