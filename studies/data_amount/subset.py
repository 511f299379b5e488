"""The first episodes of a dataset file, for learning curves over the amount of data.

    python studies/data_amount/subset.py --data train20k.h5 --episodes 252 --out train50pct.h5

A simulated file's episodes depend only on (seed, index), so the result is the file that
`ropedyn simulate` with the same seed writes for that many episodes (docs/models.md, "How much
data the autoencoder needs"). Written atomically; an existing --out is refused.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ropedyn.data.format import load_dataset, save_dataset


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="HDF5 dataset file")
    p.add_argument("--episodes", type=int, required=True, help="how many episodes to keep")
    p.add_argument("--out", required=True, help="new HDF5 file")
    args = p.parse_args(argv)
    if Path(args.out).exists():
        p.error(f"--out {args.out} exists: choose a new file")
    data = load_dataset(args.data).first_episodes(args.episodes)
    save_dataset(args.out, data)
    print(
        f"{args.out}: the first {data.n_episodes} episodes of {args.data}, {data.n_frames} "
        f"frames, {len(data.valid_transitions())} valid transitions"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
